"""``glvol bench effects``: what each effect costs, and what specialization saves.

For each effect (clip plane, crop box, opaque mesh, shadows, ambient
occlusion) on the same volume and camera, in one run on one context:

- ``specialized_off_ms`` / ``specialized_on_ms``: the program compiled for
  the scene without / with the effect (``features_for``); ``on_over_off`` is
  the effect's cost.
- ``uber_off_ms`` / ``uber_on_ms``: one uber-shader (``uber_features``: every
  switchable effect compiled in, ``UBER`` tests a uniform per effect) with
  the effect switched off / on by uniforms; ``uber_over_specialized`` =
  ``uber_on_ms / specialized_on_ms`` (and the same for off) is the price of
  runtime branches.

Each uber image equals the specialized one (``tests/test_effects_gpu.py``),
so the comparison is between two ways of computing the same picture.
Shadows are measured both ways: shadow rays (one per sample with alpha > 0)
and the light-attenuation volume (one compute pass when light or TF
change, then one fetch per sample): once with the volume cached, as in an
interactive session, and once recomputed every frame.  The uber column of
the light-volume rows is the uber-shader's shadow rays.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from .. import synthetic
from ..features import Features, uber_features
from ..renderer import Renderer
from ..scene import Camera, ClipPlane, CropBox, Light, MeshSpec, RenderSettings, Scene
from ..volume import Volume
from .common import format_table, time_frames, write_csv
from .render import BENCH_TF


def _sphere_mesh(out: Path, radius: float) -> Path | None:
    try:
        import trimesh
    except ImportError:
        print("  (mesh row skipped: the 'mesh' extra, trimesh, is not installed)")
        return None
    path = out / "effects-sphere.ply"
    trimesh.creation.icosphere(subdivisions=3, radius=radius).export(path)
    return path


def effect_scenes(n: int, image: int, out: Path) -> tuple[Scene, dict[str, Scene]]:
    """The baseline scene and, per effect, the same scene with that effect on."""
    volume = Volume(synthetic.blobs(n), name=f"blobs {n}^3")
    extent = float(max(volume.extent))
    camera = Camera(eye=(0.9 * extent, 0.7 * extent, 1.6 * extent), target=(0, 0, 0), fov=30.0)
    base = Scene(
        volume=volume,
        transfer=BENCH_TF,
        camera=camera,
        render=RenderSettings(width=image, height=image, step=0.5),
        lights=(Light((-0.5, -1.0, -0.3)),),
    )
    half = 0.5 * extent
    cases = {
        "clip plane": base.replace(clips=(ClipPlane((1.0, 0.2, 0.0), 0.1 * extent),)),
        "crop box": base.replace(
            crop=CropBox((-0.3 * half, -half, -half), (half, 0.6 * half, half))
        ),
        "shadows": base.with_render(shadows=True),
        "shadows (light volume)": base.with_render(shadows=True, shadow_method="volume"),
        "occlusion": base.with_render(occlusion=True),
        "shadows+occlusion+clip": base.with_render(shadows=True, occlusion=True).replace(
            clips=(ClipPlane((1.0, 0.2, 0.0), 0.1 * extent),)
        ),
    }
    mesh = _sphere_mesh(out, 0.25 * extent)
    if mesh is not None:
        cases["mesh"] = base.replace(meshes=(MeshSpec(mesh, color=(0.8, 0.8, 0.8), shading=True),))
    return base, cases


def _round_robin(
    renderer: Renderer, variants: dict[str, Callable[[], object]], repeats: int
) -> dict[str, float]:
    """Median ms/frame of each variant, timed in turns (one frame each per round) so
    that load changes on a shared machine hit every variant alike."""
    times: dict[str, list[float]] = {key: [] for key in variants}
    for frame in variants.values():  # compile, upload, warm caches
        time_frames(frame, renderer, warmup=1, repeats=1)
    for _ in range(repeats):
        for key, frame in variants.items():
            times[key].append(time_frames(frame, renderer, warmup=0, repeats=1))
    return {key: statistics.median(values) for key, values in times.items()}


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n, image = (24, 48) if quick else (64, 192)
    repeats = 2 if quick else 7
    base, cases = effect_scenes(n, image, out)
    rows = []
    with Renderer(backend) as renderer:

        def frame(
            scene: Scene, features: Features, recompute_light_volume: bool = False
        ) -> Callable[[], object]:
            def render() -> object:
                if recompute_light_volume:
                    renderer.forget_light_volume()
                return renderer.render_features(scene, features)

            return render

        off = renderer.features_for(base)
        variants = {
            "specialized off": frame(base, off),
            "uber off": frame(base, uber_features(off)),
        }
        for name, scene in cases.items():
            on = renderer.features_for(scene)
            variants[f"{name} specialized"] = frame(scene, on)
            # the uber-shader switches shadow rays, not the light volume: compare to rays
            variants[f"{name} uber"] = frame(scene, uber_features(replace(on, shadow_volume=False)))
        volume_scene = cases["shadows (light volume)"]
        variants["light volume recomputed"] = frame(volume_scene, renderer.features_for(volume_scene), True)
        ms = _round_robin(renderer, variants, repeats)
        device = renderer.ctx.info["GL_RENDERER"]

        def row(name: str, on_ms: float, uber_on: float) -> dict:
            return {
                "effect": name,
                "volume": f"{n}^3",
                "image": f"{image}^2",
                "specialized_off_ms": ms["specialized off"],
                "specialized_on_ms": on_ms,
                "on_over_off": on_ms / ms["specialized off"],
                "uber_off_ms": ms["uber off"],
                "uber_on_ms": uber_on,
                "uber_over_specialized_off": ms["uber off"] / ms["specialized off"],
                "uber_over_specialized_on": uber_on / on_ms,
                "device": device,
            }

        for name in cases:
            rows.append(row(name, ms[f"{name} specialized"], ms[f"{name} uber"]))
        rows.append(
            row(
                "shadows (light volume, recomputed every frame)",
                ms["light volume recomputed"],
                ms["shadows (light volume) uber"],
            )
        )
    for r in rows:
        print(
            f"  {r['effect']}: off {r['specialized_off_ms']:.1f} ms, on {r['specialized_on_ms']:.1f} ms, "
            f"uber off {r['uber_off_ms']:.1f} ms, uber on {r['uber_on_ms']:.1f} ms"
        )
    write_csv(out / "effects.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {rows[0]['device'] if rows else '?'}; wrote {out / 'effects.csv'}")
    return rows
