"""Empty-space skipping: samples per pixel with and without it.

Most of a medical volume is air, and wherever the transfer function is
fully transparent a sample contributes nothing — yet a plain ray caster
still takes it.  Empty-space skipping uses a coarse summary of the volume
(a proxy geometry, a min/max hierarchy, or per-ray segments) to jump over
such regions; the image must not change, only the sample count.  The
ray caster's ``steps`` output counts the samples each pixel took.

You should see:
- one image (skipping changes nothing visible) and a samples-per-pixel
  heatmap for ``skipping = "none"`` and for each other method this build
  implements (methods it does not yet implement are listed as such);
- a line with the mean samples per pixel of each method, the ratio to
  ``none`` and the image difference (which must be ~0); for the MRI head
  ``none 42.8`` at 128 px, step 0.5.
"""

from __future__ import annotations

import numpy as np
from _common import demo_scene, heatmap, output, parser, run, side_by_side, view

import glvol
from glvol import io
from glvol.scene import SKIPPING


def main(argv: list[str] | None = None) -> int:
    args = parser(__doc__, image=128).parse_args(argv)
    scene, name = demo_scene(args, step=0.5)
    results, notes = {}, []
    with glvol.Renderer() as renderer:
        for method in SKIPPING:
            try:
                results[method] = renderer.render_outputs(scene.with_render(skipping=method), aov=("steps",))
            except glvol.UnsupportedError:
                notes.append(method)
    none = results["none"]
    vmax = float(none.steps.max())
    pictures = [none.color, heatmap(none.steps, vmax)]
    summary = [f"none {none.steps.mean():.1f}"]
    for method, out in results.items():
        io.write_image(output(args, f"04_steps_{method}.png"), heatmap(out.steps, vmax))
        if method == "none":
            continue
        pictures.append(heatmap(out.steps, vmax))
        ratio = none.steps.mean() / max(out.steps.mean(), 1e-12)
        diff = float(np.abs(out.color - none.color).max())
        summary.append(f"{method} {out.steps.mean():.1f} ({ratio:.2g}x fewer, image max diff {diff:.2g})")
    io.write_image(output(args, "04_image.png"), none.color)
    io.write_image(output(args, "04_empty_space_skipping.png"), side_by_side(*pictures))
    missing = f"; not in this build: {', '.join(notes)}" if notes else ""
    print(f"04 {name}: samples/pixel: " + ", ".join(summary) + missing)
    view(scene, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
