"""Numbers and images of docs/quality-traps.md: shadow acne, pre-integration with
shading, slice terracing.

    .venv/bin/python scripts/quality_traps.py [--out docs/images] [--csv docs/quality_traps_llvmpipe.csv] [--tag after]

Uses the scenes of tests/test_quality_traps.py.  Prints its tables and
writes them as one CSV (``item, case, variant, metric, value``):

- acne: the shaded opaque sphere under one light, for each shadow method,
  GPU and reference: the fraction of its lit hemisphere more than 5 %
  darker than the unshadowed image, the lowest shadowed/unshadowed ratio,
  the ratio's 5-point Laplacian RMS (high-frequency residual), the largest
  ratio in the occluder's umbra, and the GPU-reference max difference;
- bias: the same with smaller shadow biases at steps 0.25, 0.5, 1 (GPU);
- translucent bone: the synthetic CT head in the ct-bone preset, median
  shadowed/unshadowed ratio per shadow method;
- preintegration: RMSE against the reference at step 0.1 of a sharp TF
  feature at steps 2, 1, 0.5, post-classified and pre-integrated, shaded
  and unshaded;
- terracing: the brightness amplitude at the slice frequency (relative to
  the mean) of a tilted bone edge in 0.957 x 0.957 x 1.5 mm voxels at 20,
  30 and 45 degrees, for the analytic field (reference) and each filter,
  jitter and step.

``--tag before`` with ``PYTHONPATH=DIR``, DIR holding only a link ``glvol``
to the package of a checkout without the fixes, measures that glvol with
this branch's scenes (how the "before" rows of the docs were made) and
writes only the acne images.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.append(str(ROOT))  # for tests/ (after PYTHONPATH: see --tag before)

import glvol  # noqa: E402
from glvol import io, iso, reference  # noqa: E402
from glvol.transfer import TransferFunction  # noqa: E402
from tests import test_quality_traps as traps  # noqa: E402
from tests.helpers import blob_scene  # noqa: E402


def shadow_shift(scene, method: str) -> float:
    """The shadow bias of this glvol, or this branch's formula for one without it."""
    if hasattr(iso, "shadow_bias"):
        return iso.shadow_bias(scene.volume, scene.world_step, method == "volume")
    return scene.world_step + (2.0 if method == "volume" else 1.0) * max(scene.volume.spacing)


def acne(renderer, out: Path, tag: str) -> list[tuple]:
    rows = []
    plain = traps.acne_scene()
    images = [renderer.render(plain)]
    for method in ("rays", "volume"):
        scene = traps.acne_scene(shadows=True, shadow_method=method)
        lit, umbra = traps.acne_regions(scene, shadow_shift(scene, method))
        gpu, ref = renderer.render(scene), reference.render(scene)
        images.append(gpu)
        difference = float(np.max(np.abs(gpu.astype(np.float64) - ref)))
        for side, shadowed, unshadowed in (("gpu", gpu, images[0]), ("reference", ref, reference.render(plain))):
            ratio = traps.shadow_ratio(shadowed, unshadowed)
            case = f"{method} {side}"
            rows += [("acne", case, tag, "lit darker by >5 %", float(np.mean(ratio[lit] < 0.95))),
                     ("acne", case, tag, "lit min ratio", float(ratio[lit].min())),
                     ("acne", case, tag, "lit Laplacian RMS", traps.laplacian_rms(ratio, lit)),
                     ("acne", case, tag, "umbra max ratio", float(ratio[umbra].max())),
                     ("acne", case, tag, "gpu - reference max", difference)]
    io.write_image(out / f"quality_acne_{tag}.png", np.concatenate(images, axis=1))
    return rows


BIASES = {"none": lambda volume, step, light_volume: 0.0,
          "one step": lambda volume, step, light_volume: step,
          "one voxel": lambda volume, step, light_volume: max(volume.spacing)}


def bias_scan(renderer) -> list[tuple]:
    """The acne measures with smaller shadow biases than glvol's (iso.shadow_bias
    swapped for the run; the GPU uniforms and the reference both read it)."""
    rows = []
    chosen = iso.shadow_bias
    try:
        for step in (0.25, 0.5, 1.0):
            plain = renderer.render(traps.acne_scene(step=step))
            for label, bias in (*BIASES.items(), ("glvol's", chosen)):
                iso.shadow_bias = bias
                for method in ("rays", "volume"):
                    scene = traps.acne_scene(shadows=True, shadow_method=method, step=step)
                    lit, _ = traps.acne_regions(scene, bias(scene.volume, scene.world_step, method == "volume"))
                    ratio = traps.shadow_ratio(renderer.render(scene), plain)
                    case = f"{method} step {step:g}"
                    rows += [("bias", case, label, "lit darker by >5 %", float(np.mean(ratio[lit] < 0.95))),
                             ("bias", case, label, "lit Laplacian RMS", traps.laplacian_rms(ratio, lit))]
            rows.append(("bias", f"step {step:g}", "unshadowed", "lit Laplacian RMS of the shading",
                         traps.laplacian_rms(plain[..., :3].sum(axis=-1) / 3.0, lit)))
    finally:
        iso.shadow_bias = chosen
    return rows


def translucent_bone(renderer) -> list[tuple]:
    """The synthetic CT head (96^3) in the ct-bone preset's translucent TF, shaded, one
    light: the median shadowed/unshadowed ratio over its opaque pixels, per method."""
    from glvol import presets
    from glvol.camera import Camera
    from glvol.scene import Light, RenderSettings, Scene

    volume = glvol.Volume(glvol.synthetic.ct_head(96).astype(np.float32), name="ct_head")
    scene = Scene(volume=volume, transfer=presets.preset("ct-bone"),
                  camera=Camera(eye=(40, -120, 120), target=(0, 0, 0), fov=30.0),
                  lights=(Light((-0.8, 0.6, -0.3)),),
                  render=RenderSettings(width=160, height=160, step=0.5, shading=True))
    plain = renderer.render(scene)
    opaque = plain[..., 3] > 0.99
    rows = []
    for method in ("rays", "volume"):
        ratio = traps.shadow_ratio(renderer.render(scene.with_render(shadows=True, shadow_method=method)), plain)
        rows.append(("translucent bone", "ct_head ct-bone", method, "median ratio", float(np.median(ratio[opaque]))))
    return rows


SPIKE = TransferFunction(((0.0, 0.2, 0.4, 1.0, 0.0), (0.55, 0.2, 0.4, 1.0, 0.0), (0.6, 1.0, 0.8, 0.3, 0.9),
                          (0.65, 0.2, 0.4, 1.0, 0.0), (1.0, 0.2, 0.4, 1.0, 0.0)))


def preintegration(renderer) -> list[tuple]:
    rows = []
    for shading in (False, True):
        base = blob_scene(size=24, image=32, shading=shading, tf_resolution=256).replace(
            lights=traps.LIGHTS, transfer=SPIKE)
        exact = reference.render(base.with_render(step=0.1))
        for step in (2.0, 1.0, 0.5):
            for pre in (False, True):
                image = renderer.render(base.with_render(step=step, preintegrated=pre))
                rmse = float(np.sqrt(np.mean((image.astype(np.float64) - exact) ** 2)))
                rows.append(("preintegration", f"{'shaded' if shading else 'unshaded'} step {step:g}",
                             "pre-integrated" if pre else "post-classified", "RMSE vs step 0.1", rmse))
    return rows


TERRACE_VARIANTS = {"linear": {}, "jitter": {"jitter": True}, "step 0.25": {"step": 0.25},
                    "cubic": {"filter": "cubic"}, "catmull-rom": {"filter": "catmull-rom"},
                    "bspline": {"filter": "bspline"}}


def terracing(renderer, out: Path) -> list[tuple]:
    rows = []
    for degrees in (20, 30, 45):
        tilt = np.radians(degrees)
        exact = reference.render(traps.slab_scene(tilt), field=lambda p, t=tilt: traps.slab_edge(p, t))
        rows.append(("terracing", f"tilt {degrees}", "analytic field", "slice amplitude", traps.terracing(exact, tilt)))
        images = {"analytic field": exact}
        for name, render in TERRACE_VARIANTS.items():
            image = renderer.render(traps.slab_scene(tilt, **render))
            images[name] = image
            rows.append(("terracing", f"tilt {degrees}", name, "slice amplitude", traps.terracing(image, tilt)))
        if degrees == 30:
            shown = [images[k] for k in ("analytic field", "linear", "cubic", "bspline")]
            row = np.concatenate(shown, axis=1)
            stretched = row.copy()  # deviations from the analytic image's mean colour, x 10
            mean = exact[..., :3].mean(axis=(0, 1))
            stretched[..., :3] = np.clip(mean + 10.0 * (row[..., :3] - mean), 0.0, 1.0)
            io.write_image(out / "quality_terracing.png", np.concatenate([row, stretched], axis=0))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    parser.add_argument("--csv", type=Path, default=ROOT / "docs" / "quality_traps_llvmpipe.csv")
    parser.add_argument("--tag", default="after", help="label of the acne rows and images (before / after)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    with glvol.Renderer("egl") as renderer:
        rows = acne(renderer, args.out, args.tag)
        if args.tag == "after":
            rows += (bias_scan(renderer) + translucent_bone(renderer) + preintegration(renderer)
                     + terracing(renderer, args.out))
    for item in dict.fromkeys(r[0] for r in rows):
        print(f"\n{item}\n| case | variant | metric | value |\n|---|---|---|---|")
        for _, case, variant, metric, value in (r for r in rows if r[0] == item):
            print(f"| {case} | {variant} | {metric} | {value:.4g} |")
    if args.tag == "after":
        with args.csv.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(("item", "case", "variant", "metric", "value"))
            writer.writerows((*r[:4], f"{r[4]:.6g}") for r in rows)
        print(f"\nwrote {args.csv}")


if __name__ == "__main__":
    main()
