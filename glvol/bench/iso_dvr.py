"""``glvol bench iso-dvr``: the bone isosurface against a bone DVR of the same CT head.

``synthetic.ct_head`` (int16 HU), iso 400 HU (opaque) against the
``ct-bone`` preset (dvr, unshaded and shaded), 512², one sample per voxel,
skipping none and auto.  Each row: ms/frame (best of interleaved rounds),
samples per frame (the ``steps`` AOV: march pieces; iso refinement and
gradient fetches are not counted) and samples/s.  ``iso, hit in loop`` is
the program before ISO_OPAQUE (glvol/features.py): the hit's refinement and
shading inside the march, which a CPU rasterizer executes at every sample.
``iso translucent`` (the bone at opacity 0.5 over the skin at -300 HU,
0.3) and ``iso adaptive`` (the opaque bone with adaptive sub-sampling) take
ISO_DEFERRED; their ``hit in loop`` rows are the programs before it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .. import presets, synthetic
from ..camera import Camera
from ..renderer import Renderer
from ..scene import IsoSurface, RenderSettings, Scene
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

BONE_HU = 400.0
REPEATS = 3


SKIN_HU = -300.0
TRANSLUCENT = (IsoSurface(SKIN_HU, (0.9, 0.6, 0.5), opacity=0.3), IsoSurface(BONE_HU, (0.95, 0.9, 0.8), opacity=0.5))


def bench_scene(volume: Volume, image: int, mode: str, skipping: str, shading: bool = False,
                isos: tuple[IsoSurface, ...] = (IsoSurface(BONE_HU, (0.95, 0.9, 0.8)),),
                adaptive: bool = False) -> Scene:
    """The head seen from the front and a little above, perspective."""
    n = volume.shape[0]
    camera = Camera(eye=(0.3 * n, -1.6 * n, 0.5 * n))
    settings = RenderSettings(mode=mode, width=image, height=image, step=1.0, skipping=skipping, shading=shading,
                              adaptive=adaptive)
    if mode == "iso":
        return Scene(volume=volume, render=settings, camera=camera, isos=isos)
    return Scene(volume=volume, transfer=presets.preset("ct-bone"), render=settings, camera=camera)


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 48 if quick else 256
    image = 64 if quick else 512
    volume = Volume(synthetic.ct_head(n), name=f"ct_head {n}^3")
    rows = []
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for skipping in ("none", "auto"):
            variants = {}
            for label, scene, patch in (
                ("dvr", bench_scene(volume, image, "dvr", skipping), {}),
                ("dvr shaded", bench_scene(volume, image, "dvr", skipping, shading=True), {}),
                ("iso", bench_scene(volume, image, "iso", skipping), {}),
                ("iso, hit in loop", bench_scene(volume, image, "iso", skipping), {"iso_opaque": False}),
                ("iso translucent", bench_scene(volume, image, "iso", skipping, isos=TRANSLUCENT), {}),
                ("iso translucent, hit in loop", bench_scene(volume, image, "iso", skipping, isos=TRANSLUCENT),
                 {"iso_deferred": False}),
                ("iso adaptive", bench_scene(volume, image, "iso", skipping, adaptive=True), {}),
                ("iso adaptive, hit in loop", bench_scene(volume, image, "iso", skipping, adaptive=True),
                 {"iso_deferred": False}),
            ):
                features = dataclasses.replace(renderer.features_for(scene), **patch)
                variants[label] = (scene, features)
            times = time_interleaved({k: (lambda s=s, f=f: renderer.render_features(s, f))
                                      for k, (s, f) in variants.items()}, renderer, repeats=REPEATS)
            for label, (scene, features) in variants.items():
                counted = renderer.render_features(scene, dataclasses.replace(features, aov_steps=True))
                samples = float(np.sum(counted.steps, dtype=np.float64))
                ms = times[label]
                rows.append({
                    "volume": f"{n}^3", "image": f"{image}^2", "renderer": label, "skipping": features.skipping,
                    "ms_per_frame": ms, "samples_per_frame": samples, "msamples_per_s": samples / ms / 1e3,
                    "device": device,
                })
                print(f"  {label} skipping {features.skipping}: {ms:.1f} ms, {samples / 1e6:.2f} Msamples",
                      flush=True)
    write_csv(out / "iso-dvr.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {out / 'iso-dvr.csv'}")
    return rows
