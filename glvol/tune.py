"""``glvol tune``: the fastest settings that render *this* scene within an error budget.

No closed form exists for a user's scene, so the ground truth is built from
the scene itself: the GPU renderer at a fine step with exact (shader-side,
full-precision) trilinear filtering, the largest TF table, opacity
correction and no early termination -- the contract's limit ``dt -> 0``.
How far that truth still is from the limit comes from step halving: with
``I(h)`` the image at step ``h``, the observed order is
``p = log2(|I(4h) - I(2h)| / |I(2h) - I(h)|)`` and Richardson's estimate of
the truth's own error is ``|I(2h) - I(h)| / (2^p - 1)``.

The knobs are searched together (a full grid over the values each mode
uses, :func:`candidates`), each setting is rendered at a preview size and
timed, and the Pareto front of ms/frame against error is kept.  The fastest
point of the front within the budget is written as a scene file and then
checked at the scene's full size: the predicted error (preview) is printed
next to the one measured at full resolution.

Errors are on premultiplied linear RGBA, the renderer's output: ``rmse``
over all channels, ``max`` the largest absolute difference, ``p99`` the 99th
percentile over pixels of each pixel's largest channel difference (99 %
of the pixels are within it); ``flip``
is NVIDIA's FLIP (the ``flip-evaluator`` package) on the 8-bit sRGB images a
PNG would hold, composited over the scene's background (black if none).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import GlvolError, UnsupportedError
from .scene import Scene

METRICS = ("rmse", "max", "p99", "flip")
# The preview's longest side (pixels).  The knobs change the error along each
# ray, which depends on how many voxels a ray crosses, not on how many rays
# there are; 160 pixels still gives ~25 000 rays, enough for a stable p99
# (250 pixels above it), and the full-resolution check reports the difference.
PREVIEW_SIDE = 160
# Truth: the finest step (voxels) and the two coarser ones of the convergence estimate.
TRUTH_STEP = 1.0 / 16.0
TRUTH_SETTINGS = {
    "filter": "linear-exact", "tf_resolution": 16384, "opacity_correction": True,
    "preintegrated": False, "jitter": False, "termination": 1.0, "skipping": "none",
}


@dataclass(frozen=True)
class Setting:
    """One point of the search: ``[render]`` changes and what they measured."""

    changes: tuple[tuple[str, Any], ...]
    ms: float = math.nan
    errors: tuple[tuple[str, float], ...] = ()

    @property
    def label(self) -> str:
        return " ".join(f"{k}={_fmt(v)}" for k, v in self.changes)

    def error(self, metric: str) -> float:
        return dict(self.errors)[metric]


@dataclass(frozen=True)
class Truth:
    """The fine-step image and how far it is estimated to be from the limit."""

    image: np.ndarray
    step: float
    order: float          # observed convergence order p (nan if the differences vanish)
    limit_error: float    # Richardson estimate of |truth - limit| (RMSE)


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v).lower() if isinstance(v, bool) else str(v)


def preview_scene(scene: Scene, side: int = PREVIEW_SIDE) -> Scene:
    """``scene`` at a size whose longest side is at most ``side`` pixels (aspect kept)."""
    w, h = scene.render.width, scene.render.height
    scale = min(1.0, side / max(w, h))
    return scene.with_render(width=max(1, round(w * scale)), height=max(1, round(h * scale)))


# ------------------------------------------------------------------ metrics


def _srgb8(rgba: np.ndarray, background: tuple[float, float, float] | None) -> np.ndarray:
    rgb = rgba[..., :3] + (1.0 - rgba[..., 3:4]) * np.asarray(background or (0.0, 0.0, 0.0))
    rgb = np.clip(rgb, 0.0, 1.0)
    srgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * np.power(rgb, 1 / 2.4) - 0.055)
    return np.round(srgb * 255.0) / 255.0


def flip_error(image: np.ndarray, truth: np.ndarray, background: tuple[float, float, float] | None) -> float:
    """Mean FLIP of ``image`` against ``truth`` as displayed (sRGB, over the background)."""
    try:
        import flip_evaluator
    except ImportError as exc:
        raise GlvolError("--metric flip needs the flip-evaluator package (pip install 'glvol[tune]')") from exc
    ref = _srgb8(truth, background).astype(np.float32)
    test = _srgb8(image, background).astype(np.float32)
    _, mean, _ = flip_evaluator.evaluate(ref, test, "LDR", inputsRGB=True, applyMagma=False)
    return float(mean)


def errors(image: np.ndarray, truth: np.ndarray, background=None, *, flip: bool = False) -> dict[str, float]:
    """RMSE, max and p99 (and FLIP if asked) of premultiplied RGBA ``image`` against ``truth``."""
    diff = np.abs(np.asarray(image, np.float64) - np.asarray(truth, np.float64))
    per_pixel = diff.max(axis=-1)
    out = {
        "rmse": float(np.sqrt(np.mean(diff * diff))),
        "max": float(diff.max()),
        "p99": float(np.percentile(per_pixel, 99.0, method="inverted_cdf")),  # 99 % of pixels are <= it
    }
    if flip:
        out["flip"] = flip_error(image, truth, background)
    return out


# ------------------------------------------------------------------ truth


def _truth_scene(scene: Scene, step: float) -> Scene:
    changes = dict(TRUTH_SETTINGS, step=step)
    if scene.render.mode != "dvr":
        changes.pop("preintegrated")
        changes.pop("opacity_correction")
    if scene.render.mode == "iso":
        changes.update(refine=8, refine_method="bisection")
    return scene.with_render(**changes)


def ground_truth(render: Callable[[Scene], np.ndarray], scene: Scene, step: float = TRUTH_STEP) -> Truth:
    """The image at ``step`` and its estimated distance to the ``dt -> 0`` limit."""
    images = [np.asarray(render(_truth_scene(scene, s)), np.float64) for s in (4 * step, 2 * step, step)]
    d_coarse = float(np.sqrt(np.mean((images[0] - images[1]) ** 2)))
    d_fine = float(np.sqrt(np.mean((images[1] - images[2]) ** 2)))
    if d_fine == 0.0 or d_coarse == 0.0:
        return Truth(images[2], step, math.nan, d_fine)
    order = math.log2(d_coarse / d_fine)
    # An order <= 0 means no convergence is visible (noise, or a step below what
    # float32 resolves): then the last difference itself is the honest bound.
    limit_error = d_fine / (2.0**order - 1.0) if order > 0.1 else d_fine
    return Truth(images[2], step, order, limit_error)


# ------------------------------------------------------------------ search space


def candidates(scene: Scene, quick: bool = False) -> list[dict[str, Any]]:
    """Every ``[render]`` combination searched for ``scene``'s mode (a full grid)."""
    mode = scene.render.mode
    steps = (2.0, 0.5) if quick else (4.0, 2.0, 1.0, 0.5, 0.25)
    axes: dict[str, Iterable[Any]]
    if mode == "dvr":
        axes = {
            "step": steps,
            "filter": ("linear", "linear-exact"),
            "preintegrated": (False, True),
            "jitter": (False, True),
            "tf_resolution": (1024, 4096) if not quick else (4096,),
            "termination": (0.99, 1.0) if not quick else (0.99,),
        }
    elif mode == "iso":
        axes = {
            "step": steps,
            "refine": (0, 2, 4, 8) if not quick else (0, 4),
            "refine_method": ("bisection", "secant"),
            "adaptive": (False, True) if not quick else (False,),
        }
    else:  # mip, minip, average
        axes = {
            "step": steps,
            "filter": ("nearest", "linear", "linear-exact"),
            "tf_resolution": (1024, 4096) if not quick else (4096,),
        }
    names = list(axes)
    return [dict(zip(names, values, strict=True)) for values in itertools.product(*axes.values())]


def pareto_front(settings: list[Setting], metric: str) -> list[Setting]:
    """Settings no other one beats in both time and error, fastest first."""
    front: list[Setting] = []
    for s in sorted(settings, key=lambda s: (s.ms, s.error(metric))):
        if not front or s.error(metric) < front[-1].error(metric):
            front.append(s)
    return front


def choose(front: list[Setting], metric: str, max_error: float) -> Setting:
    """The fastest front point within ``max_error``; a one-line error if none is."""
    for s in front:
        if s.error(metric) <= max_error:
            return s
    best = min(front, key=lambda s: s.error(metric))
    raise GlvolError(
        f"tune: no setting reaches {metric} <= {max_error:g}; the most accurate searched is "
        f"{best.label} with {metric} {best.error(metric):.3g} ({best.ms:.1f} ms)"
    )


# ------------------------------------------------------------------ the study


@dataclass
class TuneResult:
    """What :func:`tune` measured and chose."""

    metric: str
    max_error: float
    truth: Truth
    settings: list[Setting]
    front: list[Setting]
    chosen: Setting
    preview: tuple[int, int]
    on_front: Setting           # the chosen point as searched (before the skipping kind was timed)
    full_error: dict[str, float] | None = None
    full_ms: float | None = None

    def table(self) -> list[dict[str, Any]]:
        rows = []
        for s in self.front:
            rows.append({"setting": s.label, "preview ms": s.ms, **dict(s.errors),
                         "chosen": "<-" if s is self.on_front else ""})
        return rows


def tune(
    renderer: Any,
    scene: Scene,
    *,
    max_error: float,
    metric: str = "rmse",
    quick: bool = False,
    preview_side: int = PREVIEW_SIDE,
    truth_step: float = TRUTH_STEP,
    repeats: int = 3,
    verify: bool = True,
    progress: Callable[[Iterable[Any]], Iterable[Any]] | None = None,
) -> TuneResult:
    """Search the knobs of ``scene`` for the fastest setting within ``max_error``.

    ``renderer`` is a :class:`glvol.Renderer`; a time is the minimum of
    ``repeats`` renders at the preview size (what the machine can do; compare
    within one run).  Combinations the renderer refuses are left out.
    Empty-space skipping never changes the image, so it is chosen last, by
    time alone, for the chosen setting.
    """
    from .bench.common import time_interleaved

    if metric not in METRICS:
        raise GlvolError(f"tune: --metric expected one of {', '.join(METRICS)}, got {metric!r}")
    if not (math.isfinite(max_error) and max_error > 0):
        raise GlvolError(f"tune: --max-error expected a number > 0, got {max_error!r}")
    preview = preview_scene(scene, preview_side)
    truth = ground_truth(renderer.render, preview, truth_step)
    flip = metric == "flip"
    bg = scene.render.background
    grid = candidates(scene, quick)
    settings: list[Setting] = []
    iterate = progress(grid) if progress is not None else grid
    for changes in iterate:
        s = preview.with_render(**changes)
        try:
            image = renderer.render(s)
        except UnsupportedError:
            continue
        ms = time_interleaved({0: lambda s=s: renderer.render(s)}, renderer.ctx, warmup=0, repeats=repeats)[0]
        errs = errors(image, truth.image, bg, flip=flip)
        settings.append(Setting(tuple(changes.items()), ms, tuple(errs.items())))
    front = pareto_front(settings, metric)
    on_front = choose(front, metric, max_error)
    chosen = _fastest_skipping(renderer, preview, on_front, repeats)
    result = TuneResult(metric, max_error, truth, settings, front, chosen,
                        (preview.render.width, preview.render.height), on_front)
    if verify:
        full = scene.with_render(**dict(chosen.changes))
        full_truth = renderer.render(_truth_scene(scene, truth_step))
        result.full_error = errors(renderer.render(full), full_truth, bg, flip=flip)
        result.full_ms = time_interleaved({0: lambda: renderer.render(full)}, renderer.ctx,
                                          warmup=1, repeats=repeats)[0]
    return result


def _fastest_skipping(renderer: Any, preview: Scene, chosen: Setting, repeats: int) -> Setting:
    """``chosen`` with the fastest exact skipping kind for it (the image is the same for all)."""
    from .bench.common import time_interleaved

    if preview.render.mode == "average":
        return chosen
    base = preview.with_render(**dict(chosen.changes))
    kinds = {}
    for kind in ("auto", "none", "proxy", "hierarchy", "segments"):
        try:
            renderer.render(base.with_render(skipping=kind))
        except UnsupportedError:  # e.g. pre-integration pairs samples across a skipped gap
            continue
        kinds[kind] = base.with_render(skipping=kind)
    times = time_interleaved({k: (lambda s=s: renderer.render(s)) for k, s in kinds.items()}, renderer.ctx,
                             warmup=1, repeats=repeats)
    kind = min(times, key=times.get)
    return dataclasses.replace(chosen, changes=chosen.changes + (("skipping", kind),), ms=times[kind])


def tuned_scene(scene: Scene, result: TuneResult) -> Scene:
    """``scene`` with the chosen ``[render]`` settings."""
    return scene.with_render(**dict(result.chosen.changes))


def plot(result: TuneResult, path: Path) -> None:
    """Log-log plot of every setting, the Pareto front, the budget and the choice."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import matplotlib.ticker
    except ImportError as exc:
        raise GlvolError("--plot needs matplotlib (pip install 'glvol[plot]')") from exc
    m = result.metric
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    ax.scatter([s.ms for s in result.settings], [max(s.error(m), 1e-9) for s in result.settings],
               s=10, color="0.7", label="searched settings")
    ax.plot([s.ms for s in result.front], [max(s.error(m), 1e-9) for s in result.front],
            "o-", color="tab:blue", ms=4, label="Pareto front")
    ax.axhline(result.max_error, color="tab:red", lw=1, ls="--", label=f"budget {m} = {result.max_error:g}")
    ax.plot([result.on_front.ms], [result.on_front.error(m)], "*", color="tab:red", ms=14, label="chosen")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel(f"ms per frame at the {result.preview[0]}x{result.preview[1]} preview")
    ax.set_ylabel(f"{m} vs the fine-step truth (premult. RGBA)")
    label = result.chosen.label.replace(" tf_", "\ntf_")
    ax.set_title(f"glvol tune, chosen: {label}", fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def termination_bound(termination: float) -> float:
    """Largest change early termination at ``termination`` can make to any channel.

    A ray stops once ``A >= termination``; whatever it would still have added
    is ``(1 - A)`` times premultiplied colour and opacity that are at most 1,
    so no channel moves by more than ``1 - termination``.
    """
    return 1.0 - termination


def describe(result: TuneResult) -> list[str]:
    """The report lines the CLI prints after the table."""
    t = result.truth
    order = "n/a" if math.isnan(t.order) else f"{t.order:.2f}"
    m = result.metric
    lines = [
        f"truth: step {t.step:g} voxel, linear-exact, no termination; observed order {order}, "
        f"estimated distance to the dt -> 0 limit {t.limit_error:.2g} (RMSE)",
        f"chosen: {result.chosen.label} -- predicted {m} {result.chosen.error(m):.3g} "
        f"(budget {result.max_error:g}) at {result.chosen.ms:.1f} ms on the "
        f"{result.preview[0]}x{result.preview[1]} preview",
    ]
    if result.full_error is not None:
        lines.append(f"measured at full size: {m} {result.full_error[m]:.3g}, {result.full_ms:.1f} ms/frame")
    term = dict(result.chosen.changes).get("termination")
    if term is not None and term < 1.0:
        lines.append(f"early termination at {term:g} changes no channel by more than {termination_bound(term):.2g}")
    return lines


__all__ = ["METRICS", "Setting", "Truth", "TuneResult", "candidates", "choose", "errors", "ground_truth",
           "pareto_front", "plot", "preview_scene", "termination_bound", "tune", "tuned_scene", "describe"]
