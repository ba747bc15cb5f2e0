"""``glvol bench first``: the first image of a volume, stage by stage.

Every row is a fresh process (cold: its own context, upload, compile),
rendering one 512² image of a dense volume read from an ``.npy`` file:

- ``read_s``: ``np.load`` of the file (page cache warm: it was just written);
- ``convert_s``: ``Volume(data)`` (validation, the private copy);
- ``context_s``: ``Renderer()`` (EGL context);
- ``compile_s``: ``Renderer.program`` for the scene's features;
- ``upload_s``, ``ranges_s``, ``occupancy_s``, ``structure_s``: the time the
  first ``render`` spends in ``Volume.write_texture``,
  ``skipping.reconstruction_ranges``, ``skipping.tf_occupancy`` and the
  structure builders of ``glvol.skipping`` (0 without skipping);
- ``frame_s``: the rest of that first ``render`` (skipping pass, ray cast,
  read-back);
- ``first_s``: compile plus the first ``render`` (what a user waits for after
  the context: everything but reading and converting);
- ``first_cpu_s``, ``later_cpu_ms``: the same in process CPU time
  (llvmpipe renders on this process's threads; robust to a loaded machine);
- ``later_ms``: the median of three more frames;
- ``peak_rss_mib``: the process's peak resident memory (llvmpipe's texture
  lives in host memory too), next to ``data_mib``.

Sizes: 128³, 256³, 512³; set ``GLVOL_BENCH_FIRST_SIZES=128,256,512,1024``
for more (1024³ float32 is 4 GiB of data, and the texture as much again), and
``GLVOL_BENCH_FIRST_DTYPES=uint8,uint16`` for fewer types.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import format_table, write_csv

DTYPES = ("float32", "uint16", "uint8")
SKIPPING = ("none", "auto")
IMAGE = 512
STAGES = ("read_s", "convert_s", "context_s", "compile_s", "upload_s", "ranges_s", "occupancy_s",
          "structure_s", "frame_s", "first_s")
# The functions of glvol.skipping that the renderer calls, by stage.
STRUCTURE_FUNCTIONS = ("boundary_faces", "occupancy_boxes", "box_faces", "pyramid")


def bench_data(n: int, dtype: str) -> np.ndarray:
    """A smooth dense field in [0, 1] (as ``dtype``'s full range for integers), separable so
    that 1024³ takes seconds: ``0.5 + 0.5 sin(ax) sin(by) sin(cz)``."""
    t = (np.arange(n, dtype=np.float32) + 0.5) / n
    fx = np.sin(7.0 * t).astype(np.float32)
    fy = np.sin(5.0 * t + 0.3).astype(np.float32)
    fz = np.sin(3.0 * t + 0.7).astype(np.float32)
    out = np.empty((n, n, n), dtype=np.dtype(dtype))
    for k in range(n):  # one slice at a time: no n³ float temporary beside the output
        plane = 0.5 + 0.5 * fz[k] * np.multiply.outer(fy, fx)
        if dtype == "float32":
            out[k] = plane
        else:
            out[k] = np.round(plane * np.iinfo(dtype).max)
    return out


def _timed(module, name: str, times: dict[str, float], stage: str) -> None:
    """Wrap ``module.name`` so that its calls add their wall time to ``times[stage]``."""
    fn = getattr(module, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            times[stage] = times.get(stage, 0.0) + time.perf_counter() - start

    setattr(module, name, wrapper)


def child(path: str, skipping_setting: str, backend: str) -> dict:
    """One cold first image (run in its own process by :func:`run`)."""
    import resource

    from .. import skipping
    from .. import volume as volume_module
    from ..renderer import Renderer
    from ..scene import Camera, RenderSettings, Scene
    from ..transfer import TransferFunction
    from .render import BENCH_TF

    row: dict = {}
    start = time.perf_counter()
    data = np.load(path)
    row["read_s"] = time.perf_counter() - start
    start = time.perf_counter()
    volume = volume_module.Volume(data, name=Path(path).name)
    row["convert_s"] = time.perf_counter() - start
    del data
    tf = BENCH_TF
    if volume.data.dtype != np.float32:  # the same field, as the integer range
        top = float(np.iinfo(volume.data.dtype).max)
        tf = TransferFunction(tuple((p[0] * top,) + tuple(p[1:]) for p in tf.points))
    extent = float(max(volume.extent))
    scene = Scene(volume=volume, transfer=tf,
                  camera=Camera(eye=(0.9 * extent, 0.7 * extent, 1.6 * extent), target=(0, 0, 0), fov=30.0),
                  render=RenderSettings(width=IMAGE, height=IMAGE, skipping=skipping_setting))
    times: dict[str, float] = {}
    _timed(volume_module.Volume, "write_texture", times, "upload_s")
    _timed(skipping, "reconstruction_ranges", times, "ranges_s")
    _timed(skipping, "tf_occupancy", times, "occupancy_s")
    for name in STRUCTURE_FUNCTIONS:
        _timed(skipping, name, times, "structure_s")
    start = time.perf_counter()
    renderer = Renderer(backend)
    row["context_s"] = time.perf_counter() - start
    with renderer:
        cpu_start = time.process_time()
        start = time.perf_counter()
        features = renderer.features_for(scene)
        choose_s = time.perf_counter() - start  # skipping auto: ranges and occupancy, counted there
        start = time.perf_counter()
        renderer.program(features)
        row["compile_s"] = time.perf_counter() - start
        start = time.perf_counter()
        renderer.render(scene)
        renderer.ctx.finish()
        render_s = time.perf_counter() - start
        row["first_cpu_s"] = time.process_time() - cpu_start
        for stage in ("upload_s", "ranges_s", "occupancy_s", "structure_s"):
            row[stage] = times.get(stage, 0.0)
        row["frame_s"] = render_s + choose_s - sum(row[s] for s in ("upload_s", "ranges_s", "occupancy_s",
                                                                     "structure_s"))
        row["first_s"] = choose_s + row["compile_s"] + render_s
        later, later_cpu = [], []
        for _ in range(3):
            start, cpu = time.perf_counter(), time.process_time()
            renderer.render(scene)
            renderer.ctx.finish()
            later.append((time.perf_counter() - start) * 1e3)
            later_cpu.append((time.process_time() - cpu) * 1e3)
        row["later_ms"] = statistics.median(later)
        row["later_cpu_ms"] = statistics.median(later_cpu)
        row["kind"] = renderer.last_features.skipping
        row["device"] = renderer.ctx.info["GL_RENDERER"]
    row["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


def sizes(quick: bool) -> tuple[int, ...]:
    if quick:
        return (32,)
    env = os.environ.get("GLVOL_BENCH_FIRST_SIZES")
    if not env:
        return (128, 256, 512)
    return tuple(int(s) for s in env.split(","))


def failed_row(n: int, dtype: str, setting: str, message: str) -> dict:
    """A row for a configuration the device refused (its message in ``kind``, no numbers)."""
    row = {"volume": f"{n}^3", "dtype": dtype, "skipping": setting, "kind": f"failed: {message}"}
    row.update({key: float("nan") for key in STAGES + ("first_cpu_s", "later_ms", "later_cpu_ms", "peak_rss_mib")})
    row["data_mib"] = n**3 * np.dtype(dtype).itemsize / 2**20
    row["device"] = ""
    return row


def dtypes() -> tuple[str, ...]:
    env = os.environ.get("GLVOL_BENCH_FIRST_DTYPES")
    return DTYPES if not env else tuple(env.split(","))


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="glvol-bench-first-") as tmp:
        for n in sizes(quick):
            for dtype in dtypes():
                path = Path(tmp) / f"dense{n}_{dtype}.npy"
                np.save(path, bench_data(n, dtype))
                for setting in SKIPPING:
                    code = ("import json, sys; from glvol.bench.first import child; "
                            "print('ROW ' + json.dumps(child(*sys.argv[1:])))")
                    proc = subprocess.run([sys.executable, "-c", code, str(path), setting, backend],
                                          capture_output=True, text=True, check=False)
                    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("ROW ")]
                    last = (proc.stderr.strip().splitlines() or [""])[-1]
                    if proc.returncode != 0 and last.startswith("glvol.errors."):
                        # the device's limit (llvmpipe: a 2 GiB texture is out of memory): a row that says so
                        rows.append(failed_row(n, dtype, setting, last.split(": ", 1)[-1]))
                        print(f"  {n}^3 {dtype} skipping {setting}: {rows[-1]['kind']}", flush=True)
                        continue
                    if proc.returncode != 0 or not lines:
                        raise RuntimeError(f"bench first: {n}^3 {dtype} skipping {setting} failed:\n{proc.stderr}")
                    result = json.loads(lines[-1][4:])
                    row = {"volume": f"{n}^3", "dtype": dtype, "skipping": setting, "kind": result["kind"]}
                    row.update({stage: result[stage] for stage in STAGES})
                    for key in ("first_cpu_s", "later_ms", "later_cpu_ms"):
                        row[key] = result[key]
                    row["data_mib"] = n**3 * np.dtype(dtype).itemsize / 2**20
                    row["peak_rss_mib"] = result["peak_rss_mib"]
                    row["device"] = result["device"]
                    rows.append(row)
                    print(f"  {n}^3 {dtype} skipping {setting} ({row['kind']}): first {row['first_s']:.2f} s, "
                          f"later {row['later_ms']:.0f} ms, peak {row['peak_rss_mib']:.0f} MiB", flush=True)
                path.unlink()
    write_csv(out / "first.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    device = next((r["device"] for r in rows if r["device"]), "none answered")
    print(f"device: {device}; {IMAGE}^2 images; wrote {out / 'first.csv'}")
    return rows
