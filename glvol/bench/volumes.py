"""``glvol bench volumes``: ms/frame of several volumes in one ray cast (docs/volumes.md).

1, 2 and 4 channels of a 256^3 float32 volume at 512^2 (``--quick``: 32^3 at
64^2), in dvr (``blend = "mix"`` and ``"additive"``) and mip (``"additive"``),
a channel restricted by a label mask, and the single-volume program
(``[volume]``, skipping none) on the same data as the baseline.  Each channel
is the ``blobs`` field rolled along x (its own texture); the mask is
``blobs > 0.5`` as a bool label volume, invisible.  Variants are timed in
interleaved rounds, best kept (a shared machine's load drifts).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import synthetic
from ..camera import Camera
from ..layers import LabelTable, Mask, VolumeLayer, label_volume
from ..renderer import Renderer
from ..scene import RenderSettings, Scene
from ..transfer import TransferFunction
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

REPEATS = 3
COLORS = ((1.0, 0.2, 0.1), (0.1, 1.0, 0.2), (0.2, 0.3, 1.0), (1.0, 0.9, 0.1))


def channel_tf(color: tuple[float, float, float]) -> TransferFunction:
    return TransferFunction(((0.0, *color, 0.0), (0.3, *color, 0.0), (1.0, *color, 0.08)))


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 32 if quick else 256
    image = 64 if quick else 512
    base = synthetic.blobs(n)
    channels = [Volume(np.roll(base, shift=k * n // 7, axis=2), name=f"channel {k}", copy=False) for k in range(4)]
    mask = label_volume(base > 0.5, name="mask")
    camera = Camera(eye=(0.9 * n, 0.7 * n, 2.0 * n), fov=35.0)

    def settings(mode: str, blend: str | None) -> RenderSettings:
        return RenderSettings(width=image, height=image, step=0.5, mode=mode, blend=blend, skipping="none")

    def layers_scene(count: int, mode: str, blend: str | None, masked: bool = False) -> Scene:
        layers = [VolumeLayer(channels[k], channel_tf(COLORS[k]), mask=Mask(count, (1,)) if masked else None)
                  for k in range(count)]
        if masked:
            layers.append(VolumeLayer(mask, labels=LabelTable(), visible=False))
        return Scene.of_layers(layers, render=settings(mode, blend), camera=camera)

    variants: dict[str, tuple[str, str, int, Scene]] = {}
    for mode in ("dvr", "mip"):
        single = settings(mode, None)
        variants[f"{mode} single [volume]"] = (mode, "-", 1, Scene(volume=channels[0], transfer=channel_tf(COLORS[0]),
                                                                    render=single, camera=camera))
        blends = ("mix", "additive") if mode == "dvr" else ("additive",)
        for blend in blends:
            for count in (1, 2, 4):
                variants[f"{mode} {blend} {count}"] = (mode, blend, count, layers_scene(count, mode, blend))
        blend = blends[0]
        variants[f"{mode} {blend} 1 + mask"] = (mode, blend, 1, layers_scene(1, mode, blend, masked=True))
    rows = []
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for _, _, _, scene in variants.values():  # compile and upload outside the timing
            renderer.render(scene)
        times = time_interleaved({name: (lambda s=v[3]: renderer.render(s)) for name, v in variants.items()},
                                 renderer, repeats=REPEATS)
    for name, (mode, blend, count, _) in variants.items():
        rows.append({"variant": name, "mode": mode, "blend": blend, "channels": count,
                     "label_mask": name.endswith("mask"), "volume": f"{n}^3", "image": f"{image}^2",
                     "ms_per_frame": times[name], "device": device})
    print(format_table(rows))
    write_csv(out / "volumes.csv", rows)
    return rows
