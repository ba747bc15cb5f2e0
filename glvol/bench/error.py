"""``glvol bench error``: how well AOV ``error`` estimates each pixel's error, and what it costs.

On the synthetic scenes of ``glvol bench accuracy`` (slab, sphere and
Gaussian against closed forms; Marschner-Lobb dvr and mip against the
reference on the analytic signal, and they and the spheres also against
the reference on the voxels with the same filter at a fine step, the limit
the estimate is of; blobs with a narrow-peak TF against the reference at a
fine step) and three others (OTHER: blobs of another seed under another TF,
dvr and mip, against the reference at step 1/16; a sphere of 48^3).  The
mip scenes also against the reference at step MIP_FINE (their sampled
maximum converges at first order where the trilinear signal peaks at a
kink, so at 1/8 or 1/16 of a voxel the truth itself errs by more than an
image at step 0.5 can; docs/accuracy.md), at steps 0.5, 1 and 2 voxels,
with and without jitter, and 4
jittered passes: the GPU image with AOV ``error`` against the truth.  Per
pixel, the true error is the largest abs difference of the premultiplied
RGBA channels, as the estimate is (``glvol.error_estimate``).

Columns: ``set`` whether the scene is one of ``bench accuracy``'s;
``above_floor`` the fraction of pixels whose true error exceeds FLOOR; over
those, ``coverage`` the fraction the estimate bounds (estimate >= true
error), ``mean_ratio`` mean(estimate) / mean(true error), ``median_ratio``
the median and ``geometric_ratio`` the geometric mean of the per-pixel
ratios (an estimate of 0 counts as 1e-12); ``scale_at_coverage`` the factor
that, chosen knowing the truth, makes the estimate bound exactly COVERAGE
of those pixels, and ``ratio_at_coverage`` its mean ratio then (above
MAX_RATIO no rule that only rescales the estimate meets both criteria on
that row); ``coverage_all`` over every pixel, a pixel at or below the floor
counting as bounded; ``q`` the observed order (mip, minip; empty for dvr,
whose estimate refines instead, and mip with the filters whose limit it
computes exactly); ``meets`` whether coverage
>= 0.95 and 1/3 <= mean_ratio <= 3 (``below floor`` where no pixel's error
exceeds the floor).  ``OUT/error_cost.csv``: ms/frame without and with the
AOV, interleaved, best of the repeats, as this process's CPU time (the
rasterizer's threads included; on llvmpipe the frame's work, which a shared
machine's load disturbs far less) and as wall time, with the load average
(with the AOV: dvr's refined march, mip's walk to the exact extreme, three more
outputs read back and the estimate in numpy) on frames of COST_IMAGE^2 pixels (blobs, dvr and mip; at
the 64^2 images above, timings are noise).  Writes ``OUT/error.csv``,
``OUT/error_cost.csv`` and, with matplotlib, ``OUT/error.png`` (image, true
error, estimate of four scenes).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import reference, synthetic
from ..camera import Camera
from ..renderer import Renderer
from ..scene import RenderSettings, Scene
from ..synthetic import blobs
from ..transfer import TransferFunction
from ..volume import Volume
from . import accuracy
from .common import format_table, write_csv

FLOOR = 1.0e-4      # premultiplied RGBA: 1/39 of an 8-bit level; float32 sums and the TF table err ~1e-5
COVERAGE = 0.95
MAX_RATIO = 3.0
COST_IMAGE = 256
OTHER = ("blobs3", "blobs3-mip", "sphere48")
MIP_FINE = 1 / 128  # voxels: the mip scenes' finer truth


def error_metrics(estimate: np.ndarray, true: np.ndarray, floor: float = FLOOR) -> dict[str, float | str]:
    """Coverage and ratios of an (H, W) estimate against the (H, W) true abs error (see the module)."""
    above = true > floor
    out: dict[str, float | str] = {"above_floor": float(above.mean()), "true_mean": float(true.mean()),
                                   "estimate_mean": float(estimate.mean())}
    out["coverage_all"] = float(np.mean(above <= (estimate >= true)))
    if not above.any():
        return {**out, "coverage": "", "mean_ratio": "", "median_ratio": "", "geometric_ratio": "",
                "scale_at_coverage": "", "ratio_at_coverage": "", "meets": "below floor"}
    coverage = float(np.mean(estimate[above] >= true[above]))
    mean_ratio = float(estimate[above].mean() / true[above].mean())
    ratios = estimate[above] / true[above]
    median_ratio = float(np.median(ratios))
    geometric_ratio = float(np.exp(np.mean(np.log(np.maximum(ratios, 1e-12)))))
    meets = coverage >= COVERAGE and 1.0 / MAX_RATIO <= mean_ratio <= MAX_RATIO
    # the estimate scaled, knowing the truth, to bound exactly COVERAGE of the pixels: the scale and
    # the mean ratio it then has (above MAX_RATIO: no rule that only rescales it meets both criteria)
    with np.errstate(divide="ignore", invalid="ignore"):
        needed = np.where(estimate[above] > 0, true[above] / estimate[above], np.inf)
    scale = float(np.quantile(needed, COVERAGE))
    ratio_at = scale * mean_ratio if np.isfinite(scale) else float("inf")
    return {**out, "coverage": coverage, "mean_ratio": mean_ratio, "median_ratio": median_ratio,
            "geometric_ratio": geometric_ratio, "scale_at_coverage": scale, "ratio_at_coverage": ratio_at,
            "meets": "yes" if meets else "no"}


def true_error(color: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(H, W) largest abs difference of the premultiplied RGBA channels."""
    return np.abs(np.asarray(color, np.float64) - truth).max(axis=-1)


def settings(quick: bool) -> list[tuple[str, dict]]:
    """(label, ``[render]`` changes) of each row."""
    if quick:
        return [("step 0.5", {"step": 0.5}), ("step 2 jitter", {"step": 2.0, "jitter": True})]
    rows = []
    for jitter in (False, True):
        for step in (0.5, 1.0, 2.0):
            rows.append((f"step {step:g}" + (" jitter" if jitter else ""), {"step": step, "jitter": jitter}))
    rows.append(("step 1 jitter 4 passes", {"step": 1.0, "jitter": True, "samples": 4}))
    return rows


# Scenes that are not those of ``bench accuracy``, scored beside them: blobs of another seed and
# size under a wider peak TF, their mip, and a sphere of another size (its grid as symmetric).
OTHER_TF = TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.3, 0.6, 1.0, 0.0), (0.4, 1.0, 0.7, 0.3, 0.6),
                             (0.5, 0.3, 0.6, 1.0, 0.0), (1.0, 0, 0, 0, 0)))
MIP_TF = TransferFunction(((0.0, 1, 1, 1, 0), (1.0, 1, 1, 1, 1)))


def other_studies(fine: float) -> list[tuple[accuracy.Study, list[tuple[str, np.ndarray]]]]:
    """The scenes beside the bench's (OTHER_TF), each against the reference at step ``fine`` or its closed form."""
    n = 48
    scene = Scene(volume=Volume(synthetic.blobs(n, count=9, seed=3), name="blobs3"), transfer=OTHER_TF,
                  camera=Camera(eye=(-0.7 * n, 0.9 * n, 1.8 * n), target=(0, 0, 0), fov=35.0),
                  render=RenderSettings(width=64, height=64, termination=1.0))
    mip = scene.replace(transfer=MIP_TF).with_render(mode="mip")
    out = []
    for name, variant in (("blobs3", scene), ("blobs3-mip", mip)):
        truth = reference.render(variant, step=fine).astype(np.float64)
        kind = f"reference, step {fine:g}"
        truths = [(kind, truth)]
        if name == "blobs3-mip":
            finer = reference.render(variant, step=MIP_FINE).astype(np.float64)
            truths.append((f"reference, step {MIP_FINE:g}", finer))
        out.append((accuracy.Study(name, variant, truth, kind, ()), truths))
    sphere = accuracy.sphere_study(48, 64)
    sphere.name = "sphere48"
    out.append((sphere, [(sphere.truth_kind, sphere.truth), _on_the_voxels(sphere.scene, fine)]))
    return out


def _on_the_voxels(scene: Scene, fine: float) -> tuple[str, np.ndarray]:
    """The limit the estimate is of (the step's error, not the reconstruction's): the reference on the
    voxels with the same filter at step ``fine``, for a scene whose closed form is of the continuous field."""
    return f"reference on the voxels, step {fine:g}", reference.render(scene, step=fine).astype(np.float64)


def studies(quick: bool) -> list[tuple[accuracy.Study, list[tuple[str, np.ndarray]]]]:
    """The six scenes of ``bench accuracy`` (iso has no colour truth) and their truths."""
    if quick:
        chosen = [accuracy.slab_study(8), accuracy.sphere_study(24, 24), accuracy.ml_study(24, 0.25, "dvr"),
                  accuracy.blobs_study(24, 24, 0.125)]
        fine = 0.25
    else:
        image = 64
        chosen = [accuracy.slab_study(16), accuracy.sphere_study(64, image), accuracy.gaussian_study(64, image),
                  accuracy.ml_study(image, 0.125, "dvr"), accuracy.ml_study(image, 0.125, "mip"),
                  accuracy.blobs_study(64, image, 1 / 16)]
        fine = 0.125
    out = []
    for study in chosen:
        truths = [(study.truth_kind, study.truth)]
        if study.name.startswith("ml"):  # what the estimate is of (_on_the_voxels)
            truths.append(_on_the_voxels(study.scene, fine))
        if study.name == "sphere":  # a jump: first order, so a finer truth than ml's (as sphere48's)
            truths.append(_on_the_voxels(study.scene, fine / 2))
        if study.name == "ml-mip":
            truths.append((f"reference on the voxels, step {MIP_FINE:g}",
                           reference.render(study.scene, step=MIP_FINE).astype(np.float64)))
        out.append((study, truths))
    return out if quick else out + other_studies(1 / 16)


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    rows: list[dict] = []
    repeats = 2 if quick else 5
    examples: dict[str, tuple] = {}
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for study, truths in studies(quick):
            for label, changes in settings(quick):
                scene = study.scene.with_render(**changes)
                with_error = renderer.features_for(scene, aov=("error",))
                output = renderer.render_features(scene, with_error)
                q = output.error_order
                for kind, truth in truths:
                    true = true_error(output.color, truth)
                    rows.append({"scene": study.name, "set": "other" if study.name in OTHER else "bench accuracy",
                                 "truth": kind, "setting": label, "q": q, **error_metrics(output.error, true),
                                 "device": device})
                    r = rows[-1]
                    print(f"  {study.name:10s} {label:24s} {kind[:28]:28s} coverage {r['coverage']!s:.5s} "
                          f"mean ratio {r['mean_ratio']!s:.5s}", flush=True)
                    if label == "step 1" and kind == truths[-1][0]:
                        examples[study.name] = (output.color, true, output.error)
                    if label == "step 2" and study.name == "sphere":
                        examples["sphere, fixed grid, step 2"] = (output.color, true, output.error)
        costs = cost_rows(renderer, quick, repeats)
    write_csv(out / "error.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    write_csv(out / "error_cost.csv", costs)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in costs]))
    print(f"device: {device}; wrote {out / 'error.csv'}, {out / 'error_cost.csv'}")
    if plot(examples, out / "error.png"):
        print(f"wrote {out / 'error.png'}")
    return rows


def cost_rows(renderer: Renderer, quick: bool, repeats: int) -> list[dict]:
    """ms/frame without and with AOV error on the blobs scene, dvr and mip, at COST_IMAGE^2 pixels."""
    image = 64 if quick else COST_IMAGE
    n = 32 if quick else 64
    scene = Scene(volume=Volume(blobs(n), name="blobs"), transfer=accuracy.PEAK_TF,
                  camera=Camera(eye=(0.8 * n, 0.6 * n, 2.0 * n), target=(0, 0, 0), fov=35.0),
                  render=RenderSettings(width=image, height=image, termination=1.0))
    rows = []
    for mode in ("dvr", "mip"):
        for step in ((1.0,) if quick else (0.5, 1.0)):
            variant = scene.with_render(mode=mode, step=step)
            # both without skipping (the AOV marches every piece; skipping is exact)
            with_error = renderer.features_for(variant, aov=("error",))
            plain = dataclasses.replace(with_error, aov_error=False)
            wall, cpu = time_wall_and_cpu({
                "without": lambda s=variant, f=plain: renderer.render_features(s, f),
                "with": lambda s=variant, f=with_error: renderer.render_features(s, f),
            }, renderer, repeats=repeats)
            rows.append({"scene": f"blobs {n}^3", "mode": mode, "step": step, "pixels": f"{image}x{image}",
                         "cpu_ms_without": cpu["without"], "cpu_ms_with": cpu["with"],
                         "cpu_cost": cpu["with"] / cpu["without"], "ms_without": wall["without"],
                         "ms_with": wall["with"], "cost": wall["with"] / wall["without"],
                         "load": os.getloadavg()[0], "device": renderer.ctx.info["GL_RENDERER"]})
            print(f"  cost {mode} step {step:g}: CPU {cpu['without']:.1f} -> {cpu['with']:.1f} ms, "
                  f"wall {wall['without']:.1f} -> {wall['with']:.1f} ms", flush=True)
    return rows


def time_wall_and_cpu(renders: dict[str, Callable[[], object]], renderer: Renderer,
                      repeats: int) -> tuple[dict[str, float], dict[str, float]]:
    """Best wall and best process CPU time (ms) of each render, interleaved (one warm-up round).

    The CPU time is this process's, its rasterizer threads included: on llvmpipe that is the
    frame's work, which the other processes on a shared machine slow down far less than its
    wall time.
    """
    for render in renders.values():
        render()
    renderer.ctx.finish()
    wall = {name: float("inf") for name in renders}
    cpu = dict(wall)
    for _ in range(repeats):
        for name, render in renders.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            render()
            renderer.ctx.finish()
            wall[name] = min(wall[name], (time.perf_counter() - start) * 1e3)
            cpu[name] = min(cpu[name], (time.process_time() - start_cpu) * 1e3)
    return wall, cpu


def plot(examples: dict[str, tuple], path: Path) -> bool:
    """Image, true error and estimate (one colour scale per scene) of ml, ml-mip, blobs-peak and the sphere;
    False without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    chosen = [name for name in ("ml", "ml-mip", "blobs-peak", "sphere, fixed grid, step 2") if name in examples]
    if not chosen:
        return False
    fig, axes = plt.subplots(len(chosen), 3, figsize=(9.5, 3.2 * len(chosen)), squeeze=False)
    for row, name in zip(axes, chosen, strict=True):
        color, true, estimate = examples[name]
        white = "mip" not in name  # the mip scenes' TF is white
        row[0].imshow(np.clip(color[..., :3] + white * (1.0 - color[..., 3:]), 0.0, 1.0) ** (1 / 2.2))
        row[0].set_title(f"{name if 'step' in name else name + ', step 1'} (on {'white' if white else 'black'})",
                         fontsize=9)
        top = float(max(true.max(), estimate.max(), 1e-12))
        for ax, image, title in ((row[1], true, "true error"), (row[2], estimate, "AOV error (estimate)")):
            im = ax.imshow(image, cmap="magma", vmin=0.0, vmax=top)
            ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=row[1:], shrink=0.8, label="abs error")
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle("glvol bench error: abs error per pixel, premultiplied RGBA, largest channel", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
