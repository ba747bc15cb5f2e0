"""``glvol bench tf2d``: a 2-D transfer function (value x |grad v|) against the 1-D TF.

``synthetic.ct_head`` 256^3 (int16 HU) at 512^2, dvr, one sample per voxel,
skipping none (a 2-D TF has no occupancy rule yet).  Rows:

- ``1-D TF``: the ``ct-skin-bone`` preset; ``1-D TF, shaded`` adds the
  gradient (6 extra fetches) and Blinn-Phong per visible sample;
- ``2-D TF = 1-D TF``: the same preset as a 2-D table constant along
  |grad v| (the same image up to table interpolation): the cost of the
  gradient at every sample plus the bilinear lookup and the per-sample
  opacity correction, for the same opacities (the same early termination);
- ``2-D TF, shaded``: the same, shaded (the gradient is shared);
- ``2-D TF, boundaries``: Kniss triangles at the air/skin and tissue/bone
  boundaries (a different image: what a user of the feature renders).

Each row: ms/frame (best of interleaved rounds), the ratio to ``1-D TF``,
the fraction of pixels with alpha > 0.01 and the max abs difference of the
image from the ``1-D TF`` one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import presets, synthetic
from ..camera import Camera
from ..renderer import Renderer
from ..scene import RenderSettings, Scene
from ..transfer2d import TransferFunction2D, Widget
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

REPEATS = 3
# |grad v| of ct_head: its boundaries are blended over one voxel, so about
# 500 HU per voxel at a skin edge and up to ~1200 at the skull, at any size
GRADIENT_RANGE = (0.0, 1200.0)


def preset_as_2d(scene: Scene, nodes: int = 4096) -> TransferFunction2D:
    """The scene's 1-D TF as a 2-D table constant along |grad v| (``nodes`` values)."""
    tf = scene.transfer
    v0, v1 = tf.value_range
    row = tf.evaluate(np.linspace(v0, v1, nodes))
    return TransferFunction2D(value_range=(v0, v1), gradient_range=GRADIENT_RANGE, table=np.stack([row, row]),
                              reference_step=tf.reference_step)


def boundary_tf() -> TransferFunction2D:
    """Kniss triangles: the air/skin boundary (apex -500 HU) and the tissue/bone boundary (apex 500 HU)."""
    skin = Widget("triangle", value=-480.0, width=1000.0, gradient=(150.0, 1200.0), color=(0.95, 0.72, 0.58),
                  opacity=0.03)
    bone = Widget("triangle", value=520.0, width=1000.0, gradient=(150.0, 1200.0), color=(0.97, 0.93, 0.85),
                  opacity=0.9)
    return TransferFunction2D(value_range=(-1000.0, 1000.0), gradient_range=GRADIENT_RANGE, widgets=(skin, bone),
                              resolution=(1024, 256))


def scenes(volume: Volume, image: int) -> dict[str, Scene]:
    n = volume.shape[0]
    camera = Camera(eye=(0.3 * n, -1.6 * n, 0.5 * n))
    base = Scene(volume=volume, transfer=presets.preset("ct-skin-bone"), camera=camera,
                 render=RenderSettings(width=image, height=image, step=1.0, skipping="none"))
    shaded = base.with_render(shading=True)
    as_2d = base.replace(transfer=None, transfer2d=preset_as_2d(base))
    return {
        "1-D TF": base,
        "1-D TF, shaded": shaded,
        "2-D TF = 1-D TF": as_2d,
        "2-D TF, shaded": as_2d.with_render(shading=True),
        "2-D TF, boundaries": base.replace(transfer=None, transfer2d=boundary_tf()),
    }


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 48 if quick else 256
    image = 64 if quick else 512
    volume = Volume(synthetic.ct_head(n), name=f"ct_head {n}^3")
    variants = scenes(volume, image)
    rows = []
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        images = {label: renderer.render(scene) for label, scene in variants.items()}
        times = time_interleaved({label: (lambda s=s: renderer.render(s)) for label, s in variants.items()},
                                 renderer, repeats=1 if quick else REPEATS)
        base = times["1-D TF"]
        for label, ms in times.items():
            rows.append({"volume": f"{n}^3", "image": f"{image}^2", "tf": label, "ms_per_frame": ms,
                         "ratio_to_1d": ms / base, "coverage": float(np.mean(images[label][..., 3] > 0.01)),
                         "max_diff_vs_1d": float(np.max(np.abs(images[label] - images["1-D TF"]))),
                         "device": device})
            print(f"  {label}: {ms:.1f} ms", flush=True)
    write_csv(out / "tf2d.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {out / 'tf2d.csv'}")
    return rows
