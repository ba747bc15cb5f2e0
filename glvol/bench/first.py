"""``glvol bench first``: the first image of a volume, stage by stage.

Every row is a fresh process (cold: its own context, upload, compile),
rendering one 512² image of a volume read from an ``.npy`` file: the smooth
dense field (``field`` "dense", :func:`bench_data`), or the same field inside
a centred ball, zero outside, sized so that 10, 30, 50, 70 or 90 % of the
bricks are occupied (``field`` "10 %" ..., :func:`occupancy_data`); with
skipping ``none``, ``auto`` and ``proxy``:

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
- ``later_ms``: the median of three more frames (``later_kind``: their skipping; "auto"
  builds the structures at the second frame of a volume where it did not for the first);
- ``peak_rss_mib``: the process's peak resident memory (llvmpipe's texture
  lives in host memory too), next to ``data_mib``;
- ``occupied``: the fraction of bricks the classification occupies (exact,
  computed after the timings), ``sampled``: the lower bound "auto" decides
  on; for ``auto``, ``model_cost_s`` and ``model_saving_s``: what
  :mod:`glvol.first_frame` estimated building the structures would cost and
  save on the first frame (it builds them where the saving is larger).

Sizes: 128³, 256³, 512³; set ``GLVOL_BENCH_FIRST_SIZES=128,256,512,1024``
for more (1024³ float32 is 4 GiB of data, and the texture as much again),
``GLVOL_BENCH_FIRST_DTYPES=uint8,uint16`` for fewer types, and
``GLVOL_BENCH_FIRST_FIELDS=dense,10,50`` for fewer fields (default: dense
and the five occupancies).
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
SKIPPING = ("none", "auto", "proxy")
FIELDS = ("dense", "10", "30", "50", "70", "90")  # "dense", or the per cent of occupied bricks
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


def ball_fraction(n: int, radius: float, brick: int = 8, apron: int = 1) -> float:
    """Fraction of the bricks of an n³ volume that hold a voxel centre (their apron's too)
    closer than ``radius`` voxels to the centre: the bricks :func:`occupancy_data` occupies."""
    nb = -(-n // brick)
    first = np.maximum(np.arange(nb) * brick - apron, 0) + 0.5  # voxel centres of each window
    last = np.minimum(np.arange(nb) * brick + brick - 1 + apron, n - 1) + 0.5
    centre = 0.5 * n
    gap = np.maximum(np.maximum(first - centre, centre - last), 0.0) ** 2  # per axis, to the nearest centre
    return float((gap[:, None, None] + gap[None, :, None] + gap[None, None, :] < radius**2).mean())


def ball_radius(n: int, fraction: float) -> float:
    """The smallest radius (voxels) at which :func:`ball_fraction` reaches ``fraction``
    (bisection), moved off the voxel centres: their squared distances from the centre
    are integers + 3/4 (half-integer coordinates), and the radius's square lies half
    way to the next, so that no centre is a tie for the arithmetic of either side."""
    lo, hi = 0.0, float(n)  # n exceeds the half diagonal: every brick
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ball_fraction(n, mid) < fraction else (lo, mid)
    return float(np.sqrt(np.floor(hi * hi - 0.75 + 0.5) + 0.75 + 0.5))


def occupancy_data(n: int, dtype: str, fraction: float) -> np.ndarray:
    """:func:`bench_data` raised to [0.3, 1] inside a centred ball and 0 outside, the ball
    sized so that ``fraction`` of the bricks hold a voxel of it (``bench.render.BENCH_TF``
    is transparent below 0.2: the bricks outside are empty under it)."""
    radius = ball_radius(n, fraction)
    centres = np.arange(n, dtype=np.float64) + 0.5 - 0.5 * n
    out = bench_data(n, dtype)
    top = 1.0 if dtype == "float32" else float(np.iinfo(dtype).max)
    r2 = centres[None, :] ** 2 + centres[:, None] ** 2
    for k in range(n):  # one slice at a time
        plane = out[k].astype(np.float32) / np.float32(top)
        plane = np.where(r2 + centres[k] ** 2 < radius**2, 0.3 + 0.7 * plane, 0.0)
        out[k] = plane if dtype == "float32" else np.round(plane * top)
    return out


def field_data(n: int, dtype: str, field: str) -> np.ndarray:
    """The volume of a row: ``"dense"`` (:func:`bench_data`) or a per cent of occupied bricks."""
    return bench_data(n, dtype) if field == "dense" else occupancy_data(n, dtype, float(field) / 100.0)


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
        row["kind"] = renderer.last_features.skipping  # the first frame's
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
        row["later_kind"] = renderer.last_features.skipping  # "auto" builds the structures for later frames
        row["device"] = renderer.ctx.info["GL_RENDERER"]
        row.update(_occupancy_columns(renderer, scene, skipping_setting))
    row["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


def _occupancy_columns(renderer, scene, skipping_setting: str) -> dict:
    """``occupied``, ``sampled`` and (auto) the first-frame model's estimate, after the timings."""
    import dataclasses

    from .. import first_frame
    from ..features import features_for

    features = dataclasses.replace(features_for(scene.with_render(skipping="proxy")), skipping="proxy")
    sampled = renderer.sampled_occupancy(scene, features)
    columns = {"occupied": renderer.occupied_fraction(scene, features), "sampled": float(sampled.mean()),
               "model_cost_s": float("nan"), "model_saving_s": float("nan")}
    if skipping_setting == "auto":
        from ..features import auto_skipping_kind

        estimate = first_frame.first_frame_estimate(scene, sampled, auto_skipping_kind(columns["sampled"]),
                                                    scene.volume.data.dtype.itemsize)
        columns["model_cost_s"], columns["model_saving_s"] = estimate.cost_s, estimate.saving_s
    return columns


def sizes(quick: bool) -> tuple[int, ...]:
    if quick:
        return (32,)
    env = os.environ.get("GLVOL_BENCH_FIRST_SIZES")
    if not env:
        return (128, 256, 512)
    return tuple(int(s) for s in env.split(","))


RESULTS = ("later_kind", "first_cpu_s", "later_ms", "later_cpu_ms", "occupied", "sampled",
           "model_cost_s", "model_saving_s")


def failed_row(n: int, dtype: str, setting: str, message: str, field: str = "dense") -> dict:
    """A row for a configuration the device refused (its message in ``kind``, no numbers)."""
    row = {"volume": f"{n}^3", "field": field, "dtype": dtype, "skipping": setting, "kind": f"failed: {message}"}
    row.update({key: float("nan") for key in STAGES + RESULTS + ("peak_rss_mib",)})
    row["data_mib"] = n**3 * np.dtype(dtype).itemsize / 2**20
    row["device"] = ""
    return row


def dtypes() -> tuple[str, ...]:
    env = os.environ.get("GLVOL_BENCH_FIRST_DTYPES")
    return DTYPES if not env else tuple(env.split(","))


def fields(quick: bool) -> tuple[str, ...]:
    if quick:
        return ("dense", "50")
    env = os.environ.get("GLVOL_BENCH_FIRST_FIELDS")
    return FIELDS if not env else tuple(env.split(","))


def _row(path: Path, n: int, field: str, dtype: str, setting: str, backend: str) -> dict:
    """One row, in a fresh process (:func:`child`)."""
    code = ("import json, sys; from glvol.bench.first import child; "
            "print('ROW ' + json.dumps(child(*sys.argv[1:])))")
    proc = subprocess.run([sys.executable, "-c", code, str(path), setting, backend],
                          capture_output=True, text=True, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("ROW ")]
    last = (proc.stderr.strip().splitlines() or [""])[-1]
    name = f"{n}^3 {field} {dtype} skipping {setting}"
    if proc.returncode != 0 and last.startswith("glvol.errors."):
        # the device's limit (llvmpipe: a 2 GiB texture is out of memory): a row that says so
        row = failed_row(n, dtype, setting, last.split(": ", 1)[-1], field)
        print(f"  {name}: {row['kind']}", flush=True)
        return row
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"bench first: {name} failed:\n{proc.stderr}")
    result = json.loads(lines[-1][4:])
    row = {"volume": f"{n}^3", "field": field, "dtype": dtype, "skipping": setting, "kind": result["kind"]}
    row.update({key: result[key] for key in STAGES + RESULTS})
    row["data_mib"] = n**3 * np.dtype(dtype).itemsize / 2**20
    row["peak_rss_mib"] = result["peak_rss_mib"]
    row["device"] = result["device"]
    print(f"  {name} ({row['kind']}): first {row['first_s']:.2f} s (CPU {row['first_cpu_s']:.2f}), "
          f"later {row['later_ms']:.0f} ms, occupied {row['occupied']:.2f}", flush=True)
    return row


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="glvol-bench-first-") as tmp:
        for n in sizes(quick):
            for field in fields(quick):
                for dtype in dtypes():
                    path = Path(tmp) / f"{field}{n}_{dtype}.npy"
                    np.save(path, field_data(n, dtype, field))
                    for setting in SKIPPING:  # interleaved: the settings of one volume one after the other
                        rows.append(_row(path, n, field, dtype, setting, backend))
                    path.unlink()
    write_csv(out / "first.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    device = next((r["device"] for r in rows if r["device"]), "none answered")
    print(f"device: {device}; {IMAGE}^2 images; wrote {out / 'first.csv'}")
    return rows
