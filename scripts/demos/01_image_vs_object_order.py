"""Image order vs. object order: a ray caster beside a view-aligned slice renderer.

A ray caster works in *image order*: one ray per pixel walks through the
volume and composites its samples front to back.  A slice renderer works in
*object order*: it cuts the volume into textured polygons perpendicular to
the view direction and lets the rasterizer blend them back to front.  Both
evaluate the same emission-absorption integral with the same TF table, so
with the same step they agree up to where their samples sit (per-ray
midpoints vs. planes) and how the last piece at the box exit is counted.

You should see:
- two nearly identical pictures (ray caster left, slices right) and a
  difference image (scaled so its maximum is white), brightest on
  silhouettes and thin features, where the sample positions matter most;
- a line with the max / mean difference and the slice count; for the
  MRI head at 256 px: ``max |diff| 0.062  mean 0.0015  slices 647``.
"""

from __future__ import annotations

import time

import numpy as np
from _common import demo_scene, output, parser, run, side_by_side, view

import glvol
from glvol import io
from glvol.slicer import SliceRenderer


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__).parse_args(argv)
    scene, name = demo_scene(args, step=0.5, background=(0.02, 0.02, 0.03))
    with glvol.Renderer() as renderer, SliceRenderer(renderer) as slicer:
        start = time.perf_counter()
        rays = renderer.render(scene)
        ray_ms = 1000 * (time.perf_counter() - start)
        start = time.perf_counter()
        slices = slicer.render(scene)
        slice_ms = 1000 * (time.perf_counter() - start)
        count = slicer.slice_count
    diff = np.abs(rays - slices)
    scale = float(diff[..., :3].max())
    diff_image = np.concatenate([diff[..., :3] / max(scale, 1e-12), np.ones_like(diff[..., :1])], axis=-1)
    io.write_image(output(args, "01_raycast.png"), rays)
    io.write_image(output(args, "01_slices.png"), slices)
    io.write_image(output(args, "01_difference.png"), diff_image.astype(np.float32))
    io.write_image(output(args, "01_image_vs_object_order.png"), side_by_side(rays, slices, diff_image))
    print(f"01 {name}: max |diff| {scale:.3g}  mean {diff[..., :3].mean():.3g}  slices {count}  "
          f"ray caster {ray_ms:.0f} ms  slices {slice_ms:.0f} ms (first render, includes compile)")
    view(scene, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
