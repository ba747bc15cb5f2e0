"""``glvol bench render``: ms/frame and samples/s of the core ray caster.

For each volume size, mode and step it also times, on the same context, the
``ceiling`` program: the same march and the same texture fetches with no
transfer function and no compositing.  ``achieved / ceiling`` is the share
of the fetch-bound rate that the real mode reaches.

For dvr, which reads the TF table at every sample, it also times
``ceiling-tf``: the ceiling plus that table read, still without compositing.
``tf_read_share`` = (ceiling-tf - ceiling) / ceiling is what classification
alone costs on this device, and ``achieved / ceiling-tf`` what the
compositing costs on top (on llvmpipe the table read is a gather on the CPU,
as dear as the volume fetch itself; on a GPU it hits a small cached texture).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from .. import synthetic
from ..renderer import Renderer
from ..scene import Camera, RenderSettings, Scene
from ..transfer import TransferFunction
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

BENCH_TF = TransferFunction(
    ((0.0, 0, 0, 0, 0), (0.2, 0.1, 0.2, 0.8, 0.0), (0.5, 0.2, 0.6, 1.0, 0.02),
     (0.8, 1.0, 0.7, 0.2, 0.08), (1.0, 1.0, 1.0, 1.0, 0.2))
)


def bench_scene(volume: Volume, mode: str, step: float, size: int = 512) -> Scene:
    """The volume seen from a three-quarter view, filling most of the image."""
    extent = float(max(volume.extent))
    camera = Camera(eye=(0.9 * extent, 0.7 * extent, 1.6 * extent), target=(0, 0, 0), fov=30.0)
    return Scene(
        volume=volume, transfer=BENCH_TF, camera=camera,
        render=RenderSettings(mode=mode, width=size, height=size, step=step),
    )


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    sizes = (32, 64) if quick else (128, 256)
    image = 128 if quick else 512
    rows = []
    with Renderer(backend) as renderer:
        for n in sizes:
            volume = Volume(synthetic.blobs(n), name=f"blobs {n}^3")
            for mode in ("dvr", "mip"):
                for step in (0.5, 1.0):
                    scene = bench_scene(volume, mode, step, image)
                    # The core loop without empty-space skipping (that is `glvol bench ess`).
                    features = dataclasses.replace(renderer.features_for(scene), skipping="none")
                    ceiling = dataclasses.replace(
                        features, mode="ceiling", termination=False, opacity_correction=False
                    )
                    samples = float(renderer.render_features(
                        scene, dataclasses.replace(features, aov_steps=True)).steps.sum())
                    ceiling_samples = float(renderer.render_features(
                        scene, dataclasses.replace(ceiling, aov_steps=True)).steps.sum())
                    renders = {
                        "mode": lambda s=scene, f=features: renderer.render_features(s, f),
                        "ceiling": lambda s=scene, f=ceiling: renderer.render_features(s, f),
                    }
                    if mode == "dvr":
                        ceiling_tf = dataclasses.replace(ceiling, mode="ceiling-tf")
                        renders["ceiling-tf"] = lambda s=scene, f=ceiling_tf: renderer.render_features(s, f)
                    times = time_interleaved(renders, renderer, repeats=3 if quick else 5)
                    ms, ms_ceiling = times["mode"], times["ceiling"]
                    rate = samples / (ms * 1e-3)
                    rate_ceiling = ceiling_samples / (ms_ceiling * 1e-3)
                    # ceiling-tf takes the ceiling's samples: same march, no termination
                    ms_tf = times.get("ceiling-tf", float("nan"))
                    rate_tf = ceiling_samples / (ms_tf * 1e-3)
                    rows.append({
                        "volume": f"{n}^3", "image": f"{image}^2", "mode": mode, "step": step,
                        "ms_per_frame": ms, "samples_per_frame": samples,
                        "msamples_per_s": rate / 1e6,
                        "ceiling_ms": ms_ceiling, "ceiling_msamples_per_s": rate_ceiling / 1e6,
                        "achieved_over_ceiling": rate / rate_ceiling,
                        "ceiling_tf_ms": ms_tf, "tf_read_share": (ms_tf - ms_ceiling) / ms_ceiling,
                        "achieved_over_ceiling_tf": rate / rate_tf,
                        "device": renderer.ctx.info["GL_RENDERER"],
                    })
                    print(f"  {n}^3 {mode} step {step}: {ms:.1f} ms, {rate / 1e6:.1f} Msamples/s, "
                          f"ratio {rate / rate_ceiling:.2f}", flush=True)
    write_csv(out / "render.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {rows[0]['device'] if rows else '?'}; wrote {out / 'render.csv'}")
    return rows
