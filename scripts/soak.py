#!/usr/bin/env python3
"""Soak test: many renders in one process with changing volumes, TFs, modes,
image sizes and outputs; reports RSS and live GL objects at the start
(after a warm-up that fills the program cache) and at the end.

    .venv/bin/python scripts/soak.py                 # 1000 renders
    .venv/bin/python scripts/soak.py --renders 100 --json

Programs are one per feature variant used (``variants``), so they may grow
after the warm-up when a new variant first appears; everything else must
not.  Live GL objects are counted two ways: what the Renderer holds (programs,
textures, framebuffers, buffers), and by asking the driver (glIsTexture,
glIsBuffer, glIsFramebuffer, glIsProgram, glIsVertexArray up to past the
highest name in use; EGL only) — a leak shows as a count that grows.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import glvol  # noqa: E402
from glvol.camera import Camera  # noqa: E402
from glvol.scene import RenderSettings, Scene  # noqa: E402
from glvol.transfer import TransferFunction  # noqa: E402

PROBE_MARGIN = 4096  # names above the highest one the renderer holds
KINDS = ("Texture", "Buffer", "Framebuffer", "Program", "VertexArray")


def rss_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def highest_name(renderer: glvol.Renderer) -> int:
    """The largest GL object name the renderer holds (Mesa does not reuse
    deleted names at once, so names climb; the probe must reach past them)."""
    objects = renderer.gl_objects()
    return max(int(o.glo) for o in objects if hasattr(o, "glo"))


def driver_counts(backend: str, renderer: glvol.Renderer) -> dict[str, int] | None:
    """Live GL names per kind among 1..highest + PROBE_MARGIN, from the driver itself."""
    if backend != "egl":
        return None
    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return None
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    counts = {}
    top = highest_name(renderer) + PROBE_MARGIN
    with renderer.current():  # an owned context is current only inside the renderer's calls
        for kind in KINDS:
            address = egl.eglGetProcAddress(f"glIs{kind}".encode())
            if not address:
                return None
            is_kind = ctypes.CFUNCTYPE(ctypes.c_ubyte, ctypes.c_uint)(address)
            counts[kind] = sum(1 for name in range(1, top + 1) if is_kind(name))
    return counts


def held_counts(renderer: glvol.Renderer) -> dict[str, int]:
    """GL objects the renderer holds (its own bookkeeping)."""
    counts: dict[str, int] = {"raycast programs": renderer.program_count}
    for obj in renderer.gl_objects():
        kind = type(obj).__name__
        counts[kind] = counts.get(kind, 0) + 1
    return counts


def make_scene(i: int, rng: np.random.Generator) -> tuple[Scene, bool]:
    """Scene number i: a fresh Volume every time (re-upload), 3 shapes (the
    texture is rewritten in place or re-created), a new TF, 4 modes, 3 image
    sizes, 3 dtypes, depth on every other render."""
    shape = [(16, 16, 16), (12, 20, 8), (24, 8, 16)][i % 3]
    dtype = [np.float32, np.uint8, np.int16][(i // 3) % 3]
    field = rng.random(shape)
    data = (field * (200 if dtype != np.float32 else 1)).astype(dtype)
    high = float(data.max()) if data.max() > 0 else 1.0
    a = float(rng.uniform(0.05, 0.9))
    tf = TransferFunction(((0.0, 0, 0, 0, 0), (0.5 * high, *rng.random(3), a), (high, 1, 1, 1, min(1.0, 2 * a))))
    size = [(16, 16), (24, 12), (9, 31)][(i // 9) % 3]
    mode = ["dvr", "mip", "minip", "average"][i % 4]
    camera = Camera(eye=tuple(rng.uniform(-40, 40, 3) + (0, 0, 60)), fov=40.0)
    render = RenderSettings(
        mode=mode,
        width=size[0],
        height=size[1],
        step=float(rng.uniform(0.3, 1.5)),
        jitter=bool(i % 5 == 0),
    )
    return Scene(volume=glvol.Volume(data), transfer=tf, camera=camera, render=render), i % 2 == 0


def soak(renders: int = 1000, warmup: int = 64, backend: str = "egl", seed: int = 1) -> dict:
    rng = np.random.default_rng(seed)
    with glvol.Renderer(backend) as renderer:
        start = None
        variants: set = set()
        t0 = time.perf_counter()
        for i in range(renders):
            scene, depth = make_scene(i, rng)
            out = renderer.render(scene, depth=depth)
            variants.add(renderer.last_features)
            image = out[0] if depth else out
            if not np.all(np.isfinite(image)):
                raise AssertionError(f"render {i}: non-finite pixels")
            if i + 1 == warmup:
                start = {
                    "variants": len(variants),
                    "rss": rss_bytes(),
                    "held": held_counts(renderer),
                    "driver": driver_counts(backend, renderer),
                }
        end = {
            "variants": len(variants),
            "rss": rss_bytes(),
            "held": held_counts(renderer),
            "driver": driver_counts(backend, renderer),
        }
        error = renderer.gl_error()
        seconds = time.perf_counter() - t0
    return {
        "renders": renders,
        "warmup": warmup,
        "backend": backend,
        "seconds": round(seconds, 2),
        "start": start,
        "end": end,
        "rss_growth_bytes": end["rss"] - start["rss"],
        "gl_error": error,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--renders", type=int, default=1000)
    # The image size changes every 9 renders and depth every other one; the
    # renderer keeps the targets of the current size, so start and end are
    # compared at the same phase: warm-up and total both 1 more than a
    # multiple of 9 with the same parity (64 and 1000; the test's 100 and 154).
    parser.add_argument("--warmup", type=int, default=64)
    parser.add_argument("--backend", default="egl", choices=("egl", "osmesa"))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    if args.warmup >= args.renders:
        parser.error("--warmup must be smaller than --renders")
    result = soak(args.renders, args.warmup, args.backend)
    if args.json:
        print(json.dumps(result))
        return 0
    mib = 1 / 2**20
    print(f"{result['renders']} renders on {result['backend']} in {result['seconds']} s (warm-up {result['warmup']})")
    for when in ("start", "end"):
        r = result[when]
        print(f"  {when:5s}  RSS {r['rss'] * mib:8.1f} MiB   held {r['held']}   driver {r['driver']}")
    print(f"  RSS growth {result['rss_growth_bytes'] * mib:+.1f} MiB, GL error {result['gl_error']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
