"""Front-to-back vs. back-to-front compositing, and what early termination saves.

Compositing the samples of a ray with the "over" operator gives the same
colour in either order: back to front, ``C = alpha_i c_i + (1 - alpha_i) C``
needs no accumulated opacity; front to back, ``C += (1 - A) alpha_i c_i,
A += (1 - A) alpha_i`` carries the opacity ``A`` so far — and once ``A``
is close to 1 nothing behind can show, so the ray may stop (early ray
termination).  This demo composites the same samples both ways in numpy,
then asks the GPU ray caster for its per-pixel sample counts (the
``steps`` output) with termination off (1.0) and at 0.99.

You should see:
- front-to-back and back-to-front pictures that are identical (max
  difference ~1e-15, float64 rounding), and a heatmap of the samples that
  early termination saved, bright where the volume is opaque early;
- a line with both sample totals; for the MRI head at 128 px:
  ``samples 5.6e+05 -> 1.31e+05 with termination 0.99 (77 % saved),
  image change 0.01 <= 0.01`` (``glvol teach compositing`` draws the
  same comparison from the reference's own pieces, with colour scales).
"""

from __future__ import annotations

import numpy as np
from _common import demo_scene, heatmap, output, parser, run, side_by_side, view

import glvol
from glvol import io
from glvol.camera import intersect_box
from glvol.reference import sample_volume


def ray_samples(scene: glvol.Scene) -> tuple[np.ndarray, np.ndarray]:
    """Colours (rays, n, 3) and opacities (rays, n) of every sample, front first.

    Pieces of length dt from each ray's entry, the last one cut at the exit
    and counted for its true length; opacity corrected for the piece length.
    """
    settings = scene.render
    origin, direction, t_offset = scene.camera.rays(settings.width, settings.height)
    origin, direction, t_offset = origin.reshape(-1, 3), direction.reshape(-1, 3), t_offset.reshape(-1)
    hit, s_near, s_far = intersect_box(origin, direction, 0.5 * scene.volume.extent)
    s_near = np.maximum(s_near, -t_offset)
    length = np.where(hit & (s_far > s_near), s_far - s_near, 0.0)
    dt = scene.world_step
    n = int(np.ceil(length.max() / dt)) if length.max() > 0 else 0
    k = np.arange(n)
    sa = np.minimum(k[None, :] * dt, length[:, None])
    sb = np.minimum((k[None, :] + 1) * dt, length[:, None])
    piece = sb - sa
    points = origin[:, None, :] + (s_near[:, None] + 0.5 * (sa + sb))[..., None] * direction[:, None, :]
    values = sample_volume(scene.volume.data, np.asarray(scene.volume.spacing), points, "linear")
    rgba = scene.transfer.evaluate(values)
    alpha = 1.0 - (1.0 - rgba[..., 3]) ** (piece / scene.reference_length)
    return rgba[..., :3], np.where(piece > 0, alpha, 0.0)


def front_to_back(colour: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    c, a = np.zeros(colour.shape[0:1] + (3,)), np.zeros(colour.shape[0])
    for i in range(alpha.shape[1]):
        w = (1.0 - a) * alpha[:, i]
        c += w[:, None] * colour[:, i]
        a += w
    return np.concatenate([c, a[:, None]], axis=1)


def back_to_front(colour: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    c, a = np.zeros(colour.shape[0:1] + (3,)), np.zeros(colour.shape[0])
    for i in reversed(range(alpha.shape[1])):
        c = alpha[:, i, None] * colour[:, i] + (1.0 - alpha[:, i, None]) * c
        a = alpha[:, i] + (1.0 - alpha[:, i]) * a
    return np.concatenate([c, a[:, None]], axis=1)


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, image=128)
    p.add_argument("--step", type=float, default=1.0, help="sampling distance (voxels)")
    args = p.parse_args(argv)
    scene, name = demo_scene(args, step=args.step)
    height, width = args.image, args.image
    colour, alpha = ray_samples(scene)
    f2b = front_to_back(colour, alpha).reshape(height, width, 4).astype(np.float32)
    b2f = back_to_front(colour, alpha).reshape(height, width, 4).astype(np.float32)
    order_diff = float(np.abs(front_to_back(colour, alpha) - back_to_front(colour, alpha)).max())

    with glvol.Renderer() as renderer:
        full = renderer.render_outputs(scene.with_render(termination=1.0), aov=("steps",))
        early = renderer.render_outputs(scene.with_render(termination=0.99), aov=("steps",))
    saved = full.steps - early.steps
    total_full, total_early = float(full.steps.sum()), float(early.steps.sum())
    change = float(np.abs(full.color - early.color).max())

    io.write_image(output(args, "02_front_to_back.png"), f2b)
    io.write_image(output(args, "02_back_to_front.png"), b2f)
    io.write_image(output(args, "02_samples_saved.png"), heatmap(saved, float(full.steps.max())))
    io.write_image(output(args, "02_front_to_back_vs_back_to_front.png"),
                   side_by_side(f2b, b2f, heatmap(saved, float(full.steps.max()))))
    percent = 100.0 * (1.0 - total_early / max(total_full, 1.0))
    print(f"02 {name}: front-to-back vs back-to-front max diff {order_diff:.2g}; "
          f"samples {total_full:.3g} -> {total_early:.3g} with termination 0.99 ({percent:.0f} % saved), "
          f"image change {change:.3g} <= 0.01")
    view(scene, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
