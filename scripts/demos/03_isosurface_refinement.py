"""Isosurfaces at a coarse sampling distance, with and without refinement.

An isosurface ray caster marches until two successive samples straddle
the iso value; at a sampling distance of 5 voxels the hit is then only
known to within 5 voxels, which shows as terraces ("wood grain") on the
surface.  Refinement bisects the last interval a few times (SPEC
``refine``, default 4), shrinking the depth error by 2^refine at almost no
cost.  The test volume is a sphere given as a signed distance field, so
the true depth of every pixel is a ray-sphere intersection.

You should see:
- the sphere with terraces (refine = 0) beside a smooth one (refine = 4),
  and their depth-error heatmaps (white = 2.5 voxels or more);
- a line with the mean and max depth error in voxels for refine 0 and 4,
  e.g. ``refine 0: mean 1.19 max 2.54; refine 4: mean 0.0792 max 0.249``
  (about 2^4 times smaller; needs mode iso).
"""

from __future__ import annotations

import numpy as np
from _common import heatmap, output, parser, run, side_by_side, view

import glvol
from glvol import io
from glvol.scene import IsoSurface, RenderSettings, Scene, VolumeSource


def sphere_depth(scene: Scene, radius: float) -> np.ndarray:
    """Distance from each ray's start to the sphere |p| = radius (inf where missed)."""
    origin, direction, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    b = np.sum(origin * direction, axis=-1)
    c = np.sum(origin * origin, axis=-1) - radius**2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        s = -b - np.sqrt(disc)
    return np.where(disc >= 0, t_offset + s, np.inf)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, image=192, data="sphere")
    p.add_argument("--step", type=float, default=5.0, help="sampling distance (voxels)")
    args = p.parse_args(argv)
    n = args.size
    volume = glvol.Volume(glvol.synthetic.sphere(n), name=f"sphere {n}^3")
    camera = glvol.Camera(eye=(0.9 * n, 0.6 * n, 2.2 * n), target=(0.0, 0.0, 0.0), fov=35.0)
    base = Scene(
        volume=volume, render=RenderSettings(mode="iso", width=args.image, height=args.image, step=args.step),
        camera=camera, isos=(IsoSurface(0.0, (0.9, 0.75, 0.5), 1.0),),
        source=VolumeSource(synthetic="sphere", size=n),
    )
    truth = sphere_depth(base, glvol.synthetic.sphere_radius(n))
    images, errors, line = [], [], []
    with glvol.Renderer() as renderer:
        for refine in (0, 4):
            colour, depth = renderer.render(base.with_render(refine=refine), depth=True)
            both = np.isfinite(truth) & np.isfinite(depth)
            with np.errstate(invalid="ignore"):  # inf - inf where both miss
                error = np.where(both, np.abs(depth - truth), 0.0)
            images.append(colour)
            errors.append(error)
            line.append(f"refine {refine}: mean {error[both].mean():.3g} max {error[both].max():.3g}")
            io.write_image(output(args, f"03_iso_refine{refine}.png"), colour)
    maps = [heatmap(e, 2.5) for e in errors]
    io.write_image(output(args, "03_isosurface_refinement.png"), side_by_side(*images, *maps))
    print(f"03 sphere {n}^3 at step {args.step:g}: depth error (voxels) " + "; ".join(line))
    view(base.with_render(refine=4), args)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
