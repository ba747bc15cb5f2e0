"""``glvol bench ess``: empty-space skipping, ms/frame and samples per ray.

Two scenes, each rendered with skipping none / proxy / hierarchy / segments
on one context in one run:

- ``sparse``: many small structures scattered through a 256^3 box (a few
  per cent of the bricks occupied; the fragmented case SparseLeap was made
  for, where a proxy that only moves the ray's start skips little);
- ``sparse-grey``: the same volume in mip under a grey TF visible from 0:
  the TF occupies every brick, and only skipping by value skips (every
  kind: the seeded march, lib/skipping.glsl value_march, which marches the
  brick of the largest bound first and then only the bricks whose bound
  beats the ray's maximum; along the whole ray in the hierarchy kind, which
  "auto" takes for mip);
- ``sparse-grey-512``: the same at 512^2 and one sample per voxel, the
  sparse MIP case of issue 15 (the peers' settings in scripts/peers/);
- ``dense``: the blobs volume with a TF that is non-zero almost everywhere
  (nearly every brick occupied: skipping can only cost, except by value).

Columns: ``samples_per_ray`` is the mean over the pixels whose ray meets
the box; ``ms_per_frame`` is wall time and ``cpu_ms_per_frame`` this
process's CPU time (llvmpipe's threads included), medians over frames
interleaved across the kinds; ``speedup`` (from CPU time, robust to a
shared machine's load), ``wall_speedup`` and ``sample_reduction`` are
against ``none`` of the same scene and mode; ``update_ms`` is the time to bring occupancy and the
kind's structure up to date after a TF edit (median of alternating edits);
``ranges_ms`` the one-off min-max brick pass over the volume;
``auto_kind`` the kind ``skipping = "auto"`` takes for the scene, and
``auto_occupied_fraction`` the occupancy it decides on.  Every
skipped image is also checked against ``none`` (``max_diff``).
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from .. import skipping, synthetic
from ..features import AUTO_SKIPPING, SKIPPING_EXACT_MODES
from ..renderer import Renderer
from ..scene import Camera, RenderSettings, Scene
from ..transfer import TransferFunction
from ..volume import Volume
from .common import format_table, write_csv

KINDS = ("none", "proxy", "hierarchy", "segments")

SPARSE_TF = TransferFunction(
    ((0.0, 0, 0, 0, 0), (0.2, 0.2, 0.5, 1.0, 0.0), (0.45, 1.0, 0.6, 0.2, 0.4), (1.0, 1, 1, 1, 0.9))
)
# The TF edit timed for update_ms: the threshold moves, so occupancy changes.
SPARSE_TF_EDIT = TransferFunction(
    ((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.0), (0.5, 1.0, 0.6, 0.2, 0.4), (1.0, 1, 1, 1, 0.9))
)
# Visible from the first value on: occupancy alone occupies every brick, only
# skipping by value (mip in the hierarchy) can skip (issue 15).
GREY_TF = TransferFunction(((0.0, 0, 0, 0, 0.05), (1.0, 1, 1, 1, 1.0)))
GREY_TF_EDIT = TransferFunction(((0.0, 0, 0, 0, 0.1), (1.0, 1, 1, 1, 1.0)))
DENSE_TF = TransferFunction(
    ((0.0, 0.1, 0.1, 0.3, 0.004), (0.3, 0.2, 0.5, 1.0, 0.01), (0.7, 1.0, 0.6, 0.2, 0.05), (1.0, 1, 1, 1, 0.2))
)
DENSE_TF_EDIT = TransferFunction(
    ((0.0, 0.1, 0.1, 0.3, 0.006), (0.3, 0.2, 0.5, 1.0, 0.01), (0.7, 1.0, 0.6, 0.2, 0.05), (1.0, 1, 1, 1, 0.2))
)


def sparse_volume(n: int) -> Volume:
    """~n^3/100000 small blobs (at least 8): a few per cent of the 8^3 bricks occupied."""
    return Volume(synthetic.scattered(n), name=f"scattered {n}^3")


def scene_for(volume: Volume, tf: TransferFunction, mode: str, image: int, step: float = 0.5) -> Scene:
    extent = float(max(volume.extent))
    camera = Camera(eye=(0.9 * extent, 0.7 * extent, 1.6 * extent), target=(0, 0, 0), fov=30.0)
    return Scene(volume=volume, transfer=tf, camera=camera,
                 render=RenderSettings(mode=mode, width=image, height=image, step=step))


def _update_ms(renderer: Renderer, scene: Scene, edit: TransferFunction, kind: str, repeats: int) -> float:
    features = dataclasses.replace(renderer.features_for(scene), skipping=kind)
    edited = scene.replace(transfer=edit)
    times = []
    for i in range(2 * repeats):
        target = edited if i % 2 == 0 else scene
        start = time.perf_counter()
        renderer.prepare_skipping(target, features)
        renderer.finish()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def _frame(renderer: Renderer, scene: Scene, features) -> tuple[float, float]:
    """(wall ms, process CPU ms) of one frame, finished on the GPU."""
    wall, cpu = time.perf_counter(), time.process_time()
    renderer.render_features(scene, features)
    renderer.finish()
    return (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3


def _round_robin(renderer: Renderer, scene: Scene, repeats: int) -> dict[str, tuple[float, float]]:
    """Median (wall, CPU) ms/frame per kind, the kinds interleaved frame by frame.

    llvmpipe renders on this process's threads, so process CPU time counts
    the work itself; wall time also counts the neighbours on a shared machine.
    """
    variants = {kind: dataclasses.replace(renderer.features_for(scene), skipping=kind) for kind in KINDS}
    for features in variants.values():
        _frame(renderer, scene, features)  # warm-up: compile, upload, build
    times: dict[str, list[tuple[float, float]]] = {kind: [] for kind in KINDS}
    for _ in range(repeats):
        for kind, features in variants.items():
            times[kind].append(_frame(renderer, scene, features))
    return {kind: (statistics.median(w for w, _ in t), statistics.median(c for _, c in t))
            for kind, t in times.items()}


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 48 if quick else 256
    image = 48 if quick else 256
    repeats = 1 if quick else 7
    sparse = sparse_volume(n)
    # (name, volume, TF, TF edit, modes, image size, step in voxels)
    scenes = [
        ("sparse", sparse, SPARSE_TF, SPARSE_TF_EDIT, ("dvr", "mip"), image, 0.5),
        ("sparse-grey", sparse, GREY_TF, GREY_TF_EDIT, ("mip",), image, 0.5),
        # issue 15's sparse MIP case: 512^2, one sample per voxel, as scripts/peers/ measures the peers
        ("sparse-grey-512", sparse, GREY_TF, GREY_TF_EDIT, ("mip",), 2 * image, 1.0),
        ("dense", Volume(synthetic.blobs(n), name=f"blobs {n}^3"), DENSE_TF, DENSE_TF_EDIT, ("dvr", "mip"),
         image, 0.5),
    ]
    rows = []
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for name, volume, tf, edit, modes, image_size, step in scenes:
            start = time.perf_counter()
            skipping.reconstruction_ranges(volume, "linear")
            ranges_ms = (time.perf_counter() - start) * 1e3
            for mode in modes:
                assert mode in SKIPPING_EXACT_MODES
                scene = scene_for(volume, tf, mode, image_size, step)
                timings = _round_robin(renderer, scene, repeats)
                auto_kind = renderer.features_for(scene).skipping  # what skipping = "auto" renders with
                # the occupancy "auto" decides on (mip: by value too, features.value_skipping)
                auto_occupied = renderer.occupied_fraction(
                    scene, dataclasses.replace(renderer.features_for(scene), skipping=AUTO_SKIPPING))
                base = None
                for kind in KINDS:
                    features = dataclasses.replace(renderer.features_for(scene), skipping=kind)
                    with_steps = dataclasses.replace(features, aov_steps=True)
                    outputs = renderer.render_features(scene, with_steps)
                    stats = dict(renderer.last_skipping) if kind != "none" else {}
                    ms, cpu_ms = timings[kind]
                    if base is None:
                        base = (cpu_ms, outputs, ms)
                        hit = outputs.steps > 0
                    samples = float(outputs.steps[hit].mean()) if hit.any() else 0.0
                    base_samples = float(base[1].steps[hit].mean()) if hit.any() else 0.0
                    occupied = (renderer.prepare_skipping(scene, dataclasses.replace(features, skipping="hierarchy"))
                                if kind == "none" else stats)
                    rows.append({
                        "scene": name, "volume": f"{n}^3", "image": f"{image_size}^2", "step": step, "mode": mode,
                        "skipping": kind,
                        "occupied_fraction": occupied["occupied"] / occupied["bricks"],
                        "ms_per_frame": ms, "cpu_ms_per_frame": cpu_ms, "samples_per_ray": samples,
                        "speedup": base[0] / cpu_ms, "wall_speedup": base[2] / ms,
                        "sample_reduction": base_samples / max(samples, 1e-9),
                        "update_ms": _update_ms(renderer, scene, edit, kind, repeats) if kind != "none" else 0.0,
                        "ranges_ms": ranges_ms,
                        "max_diff": float(np.abs(outputs.color - base[1].color).max()),
                        "auto_kind": auto_kind,
                        "auto_occupied_fraction": auto_occupied,
                        "device": device,
                    })
                    r = rows[-1]
                    print(f"  {name} {mode} {kind}: {ms:.1f} ms ({cpu_ms:.1f} CPU), {samples:.1f} samples/ray, "
                          f"x{r['speedup']:.2f} faster, x{r['sample_reduction']:.1f} fewer samples, "
                          f"update {r['update_ms']:.1f} ms, max diff {r['max_diff']:.2g}", flush=True)
    write_csv(out / "ess.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k not in ("device", "volume", "image")} for r in rows]))
    print(f"device: {device}; {n}^3 volumes, {image}^2 images (sparse-grey-512: {2 * image}^2, step 1); "
          f"wrote {out / 'ess.csv'}")
    return rows
