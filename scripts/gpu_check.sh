#!/usr/bin/env bash
# The checks to run when a session is lent a GPU machine (the `device` tool:
# NVIDIA EGL, Python 3.12 with numpy and pytest, no network, results back
# through $OUT).  Two steps:
#
#   bash scripts/gpu_check.sh prepare   # here: fetch what the device lacks into .device/
#   bash scripts/gpu_check.sh run       # there, with carry [".device"] and OUT set
#
# `prepare` downloads the cp312 wheels of moderngl and glcontext (the
# versions of this .venv) and the GL loader packages (libegl1, libglvnd0,
# ...) into .device/ (git-ignored).  `run` installs the wheels into a
# temporary folder, unpacks the loaders if the machine lacks libEGL, and
# writes to $OUT: device.txt (GL_RENDERER), render.csv (glvol bench
# render), tf_read.csv (scripts/tf_read_cost.py), mip_bare.csv, brick_price.csv
# (scripts/brick_price.py: does the price of bricking hold on a GPU?),
# value_lists.csv (scripts/value_lists.py: walks or lists for the seeded march?) and
# tests.txt (the GPU-against-reference and closed-form tests).  A few minutes on an H100.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
DEVICE_DIR=.device

prepare() {
    local pip=.venv/bin/pip
    [ -x "$pip" ] || { echo "gpu_check: run scripts/setup.sh first (needs .venv)" >&2; exit 1; }
    mkdir -p "$DEVICE_DIR/wheels" "$DEVICE_DIR/debs"
    local pins=()
    for name in moderngl glcontext; do
        pins+=("$name==$("$pip" show "$name" | sed -n 's/^Version: //p')")
    done
    "$pip" download -q --only-binary=:all: --no-deps --python-version 3.12 \
        --platform manylinux2014_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux_2_28_x86_64 \
        -d "$DEVICE_DIR/wheels" "${pins[@]}"
    (cd "$DEVICE_DIR/debs" && apt-get download libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2 >/dev/null)
    echo "gpu_check: prepared $(ls "$DEVICE_DIR/wheels" "$DEVICE_DIR/debs" | grep -c '\.\(whl\|deb\)$') files in $DEVICE_DIR/"
}

run() {
    local out=${OUT:?gpu_check run: set OUT to the folder for the results}
    if ! ldconfig -p | grep -q 'libEGL\.so\.1'; then
        for deb in "$DEVICE_DIR"/debs/*.deb; do dpkg -x "$deb" /; done
        ldconfig
    fi
    local vendor=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
    [ -f "$vendor" ] && export __EGL_VENDOR_LIBRARY_FILENAMES=$vendor
    if ! "$PYTHON" -c "import moderngl" 2>/dev/null; then
        "$PYTHON" -m pip install -q --no-index --find-links "$DEVICE_DIR/wheels" \
            --target /tmp/glvol-deps moderngl glcontext
        export PYTHONPATH=/tmp/glvol-deps${PYTHONPATH:+:$PYTHONPATH}
    fi
    export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}
    mkdir -p "$out"
    "$PYTHON" - <<'PY' | tee "$out/device.txt"
import glvol
with glvol.Renderer("egl") as r, r.current():
    print(r.ctx.info["GL_RENDERER"], r.ctx.info["GL_VERSION"])
PY
    "$PYTHON" -m glvol.cli bench render --out "$out" | tail -12
    "$PYTHON" scripts/tf_read_cost.py --size 256 --image 1024 --out "$out" | tail -10
    "$PYTHON" scripts/peers/bare_loop.py --size 256 --image 512 --out "$out/mip_bare.csv" | tail -8
    # the price of bricking: on a GPU read its wall-clock columns (CPU time is the driver's, not the GPU's)
    "$PYTHON" scripts/brick_price.py --bricks 126,254 --out "$out/brick_price.csv" | tail -6
    # the seeded march's walks against its lists (which auto takes up to half the bricks occupied): wall columns
    "$PYTHON" scripts/value_lists.py --frames 3 --out "$out/value_lists.csv" | tail -10
    "$PYTHON" -m pytest -q -p no:cacheprovider tests/test_gpu_matches_reference.py tests/test_closed_form.py \
        > "$out/tests.txt" 2>&1 || true
    tail -3 "$out/tests.txt"
}

case "${1:-}" in
    prepare) prepare ;;
    run) run ;;
    *) echo "usage: bash scripts/gpu_check.sh prepare|run" >&2; exit 2 ;;
esac
