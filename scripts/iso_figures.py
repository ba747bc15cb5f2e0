"""Regenerate the images of docs/iso.md (mode iso) and print their error numbers.

    .venv/bin/python scripts/iso_figures.py [--out docs/images]

The lecture's figure: a sphere distance field (64^3, radius 24 voxels)
ray cast at a sampling distance of 5 voxels, without refinement (the hit is
the midpoint of the bracketing samples: wood-grain rings) and with 4 and 8
bisection steps, and with 2 regula-falsi steps.  Also the dvr gradient
shading comparison and the thin-sheet adaptive-sampling pair.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import glvol
from glvol import io
from glvol.bench.iso import depth_error
from glvol.camera import Camera
from glvol.scene import IsoSurface, Light, RenderSettings, Scene


def error_image(scene: Scene, depth: np.ndarray, full_scale: float) -> np.ndarray:
    """|depth - analytic sphere| in voxels as grey levels (white = full_scale), black where no hit."""
    n = scene.volume.shape[0]
    radius = glvol.synthetic.sphere_radius(n)
    o, d, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    od = np.sum(o * d, axis=-1)
    oo = np.sum(o * o, axis=-1)
    true = t_offset - od - np.sqrt(np.maximum(od**2 - (oo - radius**2), 0.0))
    hit = np.isfinite(depth) & (oo - od**2 < radius**2)
    error = np.where(hit, np.abs(np.where(hit, depth, 0) - np.where(hit, true, 0)) / full_scale, 0.0)
    grey = np.clip(error, 0, 1).astype(np.float32)
    return np.stack([grey, grey, grey, np.ones_like(grey)], axis=-1)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    n, image = 64, 256
    sphere = glvol.Volume(glvol.synthetic.sphere(n), name="sphere")
    camera = Camera(eye=(1.1 * n, 0.8 * n, 1.6 * n), projection="orthographic", ortho_height=0.95 * n)
    lights = (Light((-0.4, -0.6, -1.0), (1.0, 1.0, 1.0), 1.0),)
    with glvol.Renderer() as renderer:
        print("| refinement (step 5 voxels) | max depth error (voxels) | mean (voxels) | image |")
        print("|---|---|---|---|")
        for name, refine, method in (("none", 0, "bisection"), ("bisection 4", 4, "bisection"),
                                     ("bisection 8", 8, "bisection"), ("secant 2", 2, "secant")):
            scene = Scene(volume=sphere, camera=camera, lights=lights, isos=(IsoSurface(0.0, (1.0, 0.6, 0.3)),),
                          render=RenderSettings(mode="iso", width=image, height=image, step=5.0, refine=refine,
                                                refine_method=method, background=(0.05, 0.05, 0.08)))
            color, depth = renderer.render(scene, depth=True)
            err_max, err_mean = depth_error(scene, depth)
            file = f"iso_step5_{method}{refine}.png"
            io.write_image(args.out / file, color)
            io.write_image(args.out / f"iso_step5_{method}{refine}_error.png", error_image(scene, depth, 2.5))
            print(f"| {name} | {err_max:.3f} | {err_mean:.3f} | {file} |")

        # dvr: gradient shading off / on
        blobs = glvol.Volume(glvol.synthetic.blobs(64), name="blobs")
        tf = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.4, 1.0, 0.02),
                                     (0.6, 1.0, 0.6, 0.2, 0.3), (1.0, 1, 1, 1, 0.8)))
        for shading in (False, True):
            scene = Scene(volume=blobs, transfer=tf, camera=Camera(eye=(80, 60, 150), fov=30.0), lights=lights,
                          render=RenderSettings(width=image, height=image, shading=shading,
                                                background=(0.05, 0.05, 0.08)))
            io.write_image(args.out / f"dvr_shading_{'on' if shading else 'off'}.png", renderer.render(scene))

        # thin sheet at base step 4: without / with adaptive sampling
        data = np.zeros((32, 32, 32), np.float32)
        data[16] = 1.0
        for adaptive in (False, True):
            scene = Scene(volume=glvol.Volume(data), camera=Camera(eye=(20, 14, 60), fov=40.0),
                          isos=(IsoSurface(0.5, (1.0, 0.6, 0.3)),),
                          render=RenderSettings(mode="iso", width=128, height=128, step=4.0, adaptive=adaptive,
                                                background=(0.05, 0.05, 0.08)))
            color, depth = renderer.render(scene, depth=True)
            io.write_image(args.out / f"iso_sheet_adaptive_{'on' if adaptive else 'off'}.png", color)
            print(f"sheet, adaptive {adaptive}: {np.isfinite(depth).mean():.3f} of pixels hit")


if __name__ == "__main__":
    main()
