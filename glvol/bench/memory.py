"""``glvol bench memory``: peak host memory of ``glvol render`` on a ``.npy`` volume.

Each row is a fresh process running the CLI (``glvol.cli.main``) on a scene
whose ``[volume] path`` is a dense ``.npy`` file (``first.bench_data``),
512² image, default settings (``skipping = "auto"``), and reporting its
``VmHWM`` (peak resident set) from ``/proc/self/status``.  The budget is the
data, one staging copy, and the GPU's copy of the texture, which llvmpipe
keeps in host memory too: ``budget_mib = 2 * data + texture`` (the texture
is the data's size for every dtype glvol stores); ``base_mib`` is the same
process rendering a 16³ volume (interpreter, numpy, Mesa).

Sizes: 512³ float32 and int16 (quick: 64³); ``GLVOL_BENCH_MEMORY_VOLUMES``
(e.g. ``512x512x512:float32,512x1024x1024:int16``) for others.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .common import format_table, write_csv
from .first import bench_data

DEFAULT_VOLUMES = ((512, 512, 512, "float32"), (512, 512, 512, "int16"))
QUICK_VOLUMES = ((64, 64, 64, "float32"), (64, 64, 64, "int16"))

CHILD = """
import sys
from glvol import cli
rc = cli.main(sys.argv[1:])
status = open('/proc/self/status').read()
peak = next(int(line.split()[1]) for line in status.splitlines() if line.startswith('VmHWM:'))
print(f'PEAK_KIB {peak} RC {rc}')
"""


def volume_data(shape: tuple[int, int, int], dtype: str) -> np.ndarray:
    """``first.bench_data`` on a cube of the largest side, cut to ``shape``; int16 centred on 0."""
    nz, ny, nx = shape
    if dtype == "int16":
        out = np.empty(shape, dtype=np.int16)
        t = (np.arange(max(shape), dtype=np.float32) + 0.5) / max(shape)
        fx, fy, fz = np.sin(7.0 * t[:nx]), np.sin(5.0 * t[:ny] + 0.3), np.sin(3.0 * t[:nz] + 0.7)
        for k in range(nz):
            out[k] = np.round(2000.0 * fz[k] * np.multiply.outer(fy, fx))
        return out
    if nz == ny == nx:
        return bench_data(nx, dtype)
    return np.ascontiguousarray(bench_data(max(shape), dtype)[:nz, :ny, :nx])


def peak_mib(folder: Path, shape: tuple[int, int, int], dtype: str, backend: str) -> float:
    """Peak RSS (MiB) of one ``glvol render`` of this volume, in a fresh process."""
    path = folder / f"vol_{'x'.join(map(str, shape))}_{dtype}.npy"
    data = volume_data(shape, dtype)
    np.save(path, data)
    lo, hi = float(data.min()), float(data.max())
    del data
    scene = folder / "scene.toml"
    scene.write_text(
        f'[volume]\npath = "{path}"\nspacing = [1, 1, 1]\norientation = "RAS"\n'
        f"[transfer]\npoints = [[{lo}, 0, 0, 0, 0], [{hi}, 1, 1, 1, 0.3]]\n"
        "[render]\nwidth = 512\nheight = 512\nstep = 1.0\n"
    )
    proc = subprocess.run([sys.executable, "-c", CHILD, "render", str(scene), "-o", str(folder / "out.png"),
                           "--backend", backend], capture_output=True, text=True, check=False)
    path.unlink()
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("PEAK_KIB ")]
    if proc.returncode != 0 or not lines or not lines[-1].endswith("RC 0"):
        raise RuntimeError(f"bench memory: {shape} {dtype} failed:\n{proc.stderr}")
    return int(lines[-1].split()[1]) / 1024.0


def volumes(quick: bool) -> tuple[tuple[int, int, int, str], ...]:
    env = os.environ.get("GLVOL_BENCH_MEMORY_VOLUMES")
    if quick or not env:
        return QUICK_VOLUMES if quick else DEFAULT_VOLUMES
    out = []
    for item in env.split(","):
        dims, dtype = item.split(":")
        nz, ny, nx = (int(d) for d in dims.split("x"))
        out.append((nz, ny, nx, dtype))
    return tuple(out)


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="glvol-bench-memory-") as tmp:
        folder = Path(tmp)
        base = peak_mib(folder, (16, 16, 16), "float32", backend)
        for nz, ny, nx, dtype in volumes(quick):
            data_mib = nz * ny * nx * np.dtype(dtype).itemsize / 2**20
            peak = peak_mib(folder, (nz, ny, nx), dtype, backend)
            rows.append({
                "volume": f"{nz}x{ny}x{nx}", "dtype": dtype, "data_mib": data_mib, "base_mib": base,
                "peak_rss_mib": peak, "budget_mib": base + 3 * data_mib, "peak_over_data": (peak - base) / data_mib,
            })
            print(f"  {nz}x{ny}x{nx} {dtype}: peak {peak:.0f} MiB (data {data_mib:.0f}, base {base:.0f})", flush=True)
    write_csv(out / "memory.csv", rows)
    print(format_table(rows))
    print(f"wrote {out / 'memory.csv'}")
    return rows
