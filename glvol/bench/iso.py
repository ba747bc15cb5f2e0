"""``glvol bench iso``: ms/frame of mode iso against refine steps, refine
method, base step and adaptive sampling, with the hit-depth error beside each.

The volume is the ``sphere`` distance field; the error is the world distance
(= voxels, spacing 1) between the rendered depth and the analytic sphere of
radius ``synthetic.sphere_radius(n)``, over pixels whose ray passes within
0.9 R of the centre (away from the silhouette).  ``limit`` rows give the
converged reference (numpy, refined to 1e-6 voxel) at each step: the
reconstruction's own error, below which no refinement can go.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import reference, synthetic
from ..camera import Camera
from ..renderer import Renderer
from ..scene import IsoSurface, RenderSettings, Scene
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

REPEATS = 5


def bench_scene(volume: Volume, image: int, step: float, refine: int, method: str, adaptive: bool) -> Scene:
    """The sphere seen obliquely, orthographic, filling most of the image."""
    n = volume.shape[0]
    camera = Camera(eye=(1.5 * n, 1.1 * n, 2.2 * n), projection="orthographic", ortho_height=0.95 * n)
    settings = RenderSettings(mode="iso", width=image, height=image, step=step, refine=refine,
                              refine_method=method, adaptive=adaptive)
    return Scene(volume=volume, render=settings, camera=camera, isos=(IsoSurface(0.0, (1.0, 0.6, 0.3)),))


def depth_error(scene: Scene, depth: np.ndarray) -> tuple[float, float]:
    """(max, mean) |depth - analytic| over interior pixels, voxels."""
    n = scene.volume.shape[0]
    radius = synthetic.sphere_radius(n)
    o, d, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    od = np.sum(o * d, axis=-1)
    oo = np.sum(o * o, axis=-1)
    interior = (oo - od**2 < (0.9 * radius) ** 2) & np.isfinite(depth)
    true = t_offset - od - np.sqrt(np.maximum(od**2 - (oo - radius**2), 0.0))
    error = np.abs(depth[interior] - true[interior])
    return float(error.max()), float(error.mean())


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 32 if quick else 128
    image = 96 if quick else 256
    steps = (1.0, 4.0) if quick else (0.5, 1.0, 2.0, 4.0)
    refines = (0, 4, 8) if quick else (0, 1, 2, 4, 8)
    rows = []
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        volume = Volume(synthetic.sphere(n), name=f"sphere {n}^3")
        for step in steps:
            configs = [(r, m, False) for m in ("bisection", "secant") for r in refines]
            configs += [(4, "bisection", True), (4, "secant", True)]
            scenes = [bench_scene(volume, image, step, *c) for c in configs]
            # interleaved rounds, best kept: a shared machine's load drifts
            times = time_interleaved({k: (lambda s=scene: renderer.render(s)) for k, scene in enumerate(scenes)},
                                     renderer, repeats=REPEATS)
            ms_best = [times[k] for k in range(len(scenes))]
            for (refine, method, adaptive), scene, ms in zip(configs, scenes, ms_best, strict=True):
                _, depth = renderer.render(scene, depth=True)
                err_max, err_mean = depth_error(scene, depth)
                rows.append({
                    "volume": f"{n}^3", "image": f"{image}^2", "step": step, "method": method,
                    "refine": refine, "adaptive": adaptive, "ms_per_frame": ms,
                    "depth_err_max_vox": err_max, "depth_err_mean_vox": err_mean, "device": device,
                })
                print(f"  step {step} {method} refine {refine} adaptive {adaptive}: {ms:.1f} ms, "
                      f"error max {err_max:.4f} mean {err_mean:.4f} voxel", flush=True)
            # the reconstruction limit at this step (reference, small image: it is numpy)
            small = bench_scene(volume, 64, step, 0, "bisection", False)
            _, ref_depth = reference.render(small, depth=True)
            err_max, err_mean = depth_error(small, ref_depth)
            rows.append({
                "volume": f"{n}^3", "image": "64^2", "step": step, "method": "limit (reference)",
                "refine": -1, "adaptive": False, "ms_per_frame": float("nan"),
                "depth_err_max_vox": err_max, "depth_err_mean_vox": err_mean, "device": "numpy",
            })
    write_csv(out / "iso.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {out / 'iso.csv'}")
    return rows
