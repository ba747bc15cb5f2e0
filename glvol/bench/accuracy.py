"""``glvol bench accuracy``: what each quality knob buys in error and costs in ms/frame.

Every row renders one scene on the GPU with one knob changed from the
baseline (step 0.5 voxel, hardware trilinear, 4096-entry TF, opacity
correction, plain accumulation, no jitter, no pre-integration), times it,
and compares the image with an exact answer:

- closed forms: a homogeneous slab (``slab``), a homogeneous sphere seen
  orthographically (``sphere``, optical depth = extinction x chord), a
  Gaussian blob with extinction proportional to the value (``gaussian``,
  optical depth an erf);
- the analytic Marschner-Lobb signal (``ml`` dvr, ``ml-mip``), integrated by
  the reference on the function itself at a fine step;
- the reference integrator at a very fine step (``blobs-peak``: blobs with a
  narrow-peak TF), whose own convergence appears as the ``reference`` rows;
- mode iso (``iso-sphere``, the ``sphere`` distance field at value 0): the
  analytic ray-sphere hit (``glvol.bench.iso.depth_error``).

Metrics on premultiplied RGBA: RMSE, max abs error, PSNR (peak 1); for iso
the hit-depth error in voxels (mean in the ``rmse`` column, max in
``max_abs``; the ``metric`` column says which).
Writes ``OUT/accuracy.csv`` and the log-log Pareto plot ``OUT/accuracy.png``
(needs matplotlib, the ``plot`` extra).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import reference, synthetic
from ..camera import Camera
from ..errors import GlvolError
from ..renderer import Renderer
from ..scene import RenderSettings, Scene
from ..transfer import TransferFunction
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

COLOR = (0.9, 0.55, 0.25)
PEAK_TF = TransferFunction(
    ((0.0, 0, 0, 0, 0), (0.45, 0.2, 0.3, 1.0, 0.0), (0.5, 1.0, 0.5, 0.2, 0.9),
     (0.55, 0.2, 0.3, 1.0, 0.0), (1.0, 0, 0, 0, 0))
)


@dataclass
class Study:
    """One scene, its exact answer, and the knobs worth turning on it."""

    name: str
    scene: Scene
    truth: np.ndarray
    truth_kind: str
    knobs: tuple[str, ...]
    convergence: list[dict] | None = None
    depth_error: Callable[[Scene, np.ndarray], tuple[float, float]] | None = None  # iso: (max, mean)


# ------------------------------------------------------------------ scenes


def _ortho_z(height: float, depth: float) -> Camera:
    """Orthographic along -z, image plane outside the box (depth = the box's z extent)."""
    return Camera(eye=(0.0, 0.0, 2.0 * depth), target=(0, 0, 0), projection="orthographic", ortho_height=height)


def _pixel_radius(scene: Scene) -> np.ndarray:
    origin, _, _ = scene.camera.rays(scene.render.width, scene.render.height)
    return np.hypot(origin[..., 0], origin[..., 1])


def _rgba(alpha: np.ndarray) -> np.ndarray:
    return np.concatenate([alpha[..., None] * np.asarray(COLOR), alpha[..., None]], axis=-1)


def slab_study(image: int) -> Study:
    """64 voxels of a thin homogeneous medium, seen along z: alpha = 1 - (1 - a)^64."""
    a = 0.002
    tf = TransferFunction(((0.0, *COLOR, a), (1.0, *COLOR, a)))
    volume = Volume(np.full((64, 8, 8), 0.5, np.float32), name="slab")
    scene = Scene(volume=volume, transfer=tf, camera=_ortho_z(6.0, 64.0),
                  render=RenderSettings(width=image, height=image, termination=1.0))
    truth = _rgba(np.full((image, image), 1.0 - (1.0 - a) ** 64))
    return Study("slab", scene, truth, "closed form", ("step", "no-opacity-correction", "accumulation"))


def sphere_study(n: int, image: int) -> Study:
    """Signed-distance sphere, TF a step at 0: alpha = 1 - (1 - a)^chord (voxels)."""
    a = 0.1
    tf = TransferFunction(((-float(n), *COLOR, 0.0), (0.0, *COLOR, 0.0), (0.0, *COLOR, a), (float(n), *COLOR, a)))
    scene = Scene(volume=Volume(synthetic.sphere(n), name="sphere"), transfer=tf, camera=_ortho_z(float(n), float(n)),
                  render=RenderSettings(width=image, height=image, termination=1.0))
    radius = synthetic.sphere_radius(n)
    rho = _pixel_radius(scene)
    chord = 2.0 * np.sqrt(np.maximum(radius * radius - rho * rho, 0.0))
    truth = _rgba(1.0 - (1.0 - a) ** chord)
    return Study("sphere", scene, truth, "closed form",
                 ("step", "no-opacity-correction", "preintegrated", "jitter", "filter", "tf_resolution"))


def gaussian_study(n: int, image: int) -> Study:
    """v = exp(-r^2 / 2w^2), a(v) = 1 - exp(-kappa v): optical depth kappa * w sqrt(2 pi) * erf."""
    kappa, w = 0.15, n / 8.0
    v = np.linspace(0.0, 1.0, 65)
    tf = TransferFunction(tuple((float(x), *COLOR, float(1.0 - math.exp(-kappa * x))) for x in v))
    c = synthetic.cell_centres(n)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    data = np.exp(-(x * x + y * y + z * z) / (2 * w * w)).astype(np.float32)
    scene = Scene(volume=Volume(data, name="gaussian"), transfer=tf, camera=_ortho_z(float(n), float(n)),
                  render=RenderSettings(width=image, height=image, termination=1.0))
    rho = _pixel_radius(scene)
    half = n / 2.0
    tau = kappa * np.exp(-rho * rho / (2 * w * w)) * w * math.sqrt(2 * math.pi) * math.erf(half / (w * math.sqrt(2)))
    truth = _rgba(1.0 - np.exp(-tau))
    return Study("gaussian", scene, truth, "closed form (erf)",
                 ("step", "no-opacity-correction", "preintegrated", "jitter", "filter", "tf_resolution"))


def _ml_field(n: int) -> Callable[[np.ndarray], np.ndarray]:
    def field(p: np.ndarray) -> np.ndarray:
        q = p / (n / 2.0)
        return synthetic.marschner_lobb_function(q[..., 0], q[..., 1], q[..., 2])

    return field


def ml_study(image: int, fine: float, mode: str) -> Study:
    """Marschner-Lobb 41^3 against the reference on the analytic signal at a fine step."""
    n = 41
    if mode == "dvr":
        tf = TransferFunction(((0.0, 0, 0, 0, 0), (0.4, 0.2, 0.4, 1.0, 0.0), (0.5, 1.0, 0.8, 0.3, 0.3),
                               (0.6, 0.2, 0.4, 1.0, 0.0), (1.0, 0, 0, 0, 0)))
    else:
        tf = TransferFunction(((0.0, 1, 1, 1, 0), (1.0, 1, 1, 1, 1)))
    camera = Camera(eye=(0.0, -1.6 * n, 1.2 * n), fov=35.0)
    scene = Scene(volume=Volume(synthetic.marschner_lobb(n), name="ml"), transfer=tf, camera=camera,
                  render=RenderSettings(mode=mode, width=image, height=image, termination=1.0))
    truth = reference.render(scene, step=fine, field=_ml_field(n)).astype(np.float64)
    name = "ml" if mode == "dvr" else "ml-mip"
    return Study(name, scene, truth, f"reference on the analytic signal, step {fine:g}", ("filter", "step"))


def blobs_study(n: int, image: int, fine: float) -> Study:
    """Blobs with a narrow-peak TF against the reference at a fine step (convergence shown)."""
    volume = Volume(synthetic.blobs(n), name="blobs")
    camera = Camera(eye=(0.8 * n, 0.6 * n, 2.0 * n), target=(0, 0, 0), fov=35.0)
    scene = Scene(volume=volume, transfer=PEAK_TF, camera=camera,
                  render=RenderSettings(width=image, height=image, termination=1.0))
    truth = reference.render(scene, step=fine).astype(np.float64)
    convergence = []
    for coarse in (8 * fine, 4 * fine, 2 * fine):
        start = time.perf_counter()
        image_c = reference.render(scene, step=coarse)
        ms = (time.perf_counter() - start) * 1e3
        convergence.append({"setting": f"reference step {coarse:g}", "ms": ms, **metrics(image_c, truth)})
    return Study("blobs-peak", scene, truth, f"reference, step {fine:g}",
                 ("step", "preintegrated", "jitter", "tf_resolution"), convergence)


# ------------------------------------------------------------------ knobs


def knob_settings(knob: str, study: Study, quick: bool) -> list[tuple[str, dict]]:
    """(label, ``[render]`` changes) for each setting of ``knob`` on ``study``."""
    steps = (0.5, 2.0) if quick else (0.125, 0.25, 0.5, 1.0, 2.0, 4.0)
    coarse = (2.0,) if quick else (0.5, 1.0, 2.0, 4.0)
    if knob == "step":
        return [(f"step {s:g}", {"step": s}) for s in steps]
    if knob == "no-opacity-correction":
        return [(f"step {s:g}", {"step": s, "opacity_correction": False}) for s in coarse]
    if knob == "preintegrated":
        return [(f"step {s:g}", {"step": s, "preintegrated": True}) for s in coarse]
    if knob == "jitter":
        return [(f"step {s:g}", {"step": s, "jitter": True}) for s in coarse]
    if knob == "filter":
        filters = ("linear", "cubic") if quick else ("nearest", "linear", "linear-exact", "cubic", "catmull-rom")
        return [(f, {"filter": f}) for f in filters]
    if knob == "tf_resolution":
        res = (64, 4096) if quick else (16, 64, 256, 1024, 4096)
        return [(f"{r} entries", {"tf_resolution": r}) for r in res]
    if knob in ("refine bisection", "refine secant"):
        refines = (0, 4) if quick else (0, 1, 2, 4, 8)
        method = knob.split()[1]
        return [(f"refine {r}", {"refine": r, "refine_method": method}) for r in refines]
    if knob == "iso step":  # refine 4, bisection
        return [(f"step {s:g}", {"step": s}) for s in ((1.0, 4.0) if quick else (0.5, 1.0, 2.0, 4.0))]
    if knob == "adaptive":  # refine 4, bisection
        return [(f"step {s:g}", {"step": s, "adaptive": True}) for s in ((4.0,) if quick else (1.0, 2.0, 4.0))]
    if knob == "accumulation":
        tiny = (1 / 64,) if quick else (1 / 16, 1 / 64, 1 / 256)
        return [(f"{acc} step 1/{round(1 / s)}", {"step": s, "accumulation": acc})
                for acc in ("plain", "log") for s in tiny]
    raise GlvolError(f"bench accuracy: unknown knob {knob!r}")


def curve_name(knob: str, label: str) -> str:
    """Which curve of the plot a row belongs to (accumulation: one per form)."""
    if knob == "accumulation":
        return f"accumulation {label.split()[0]}"
    return knob


def iso_study(n: int, image: int) -> Study:
    """Iso sphere (distance field, value 0) against the analytic hit depth (``glvol bench iso``)."""
    from ..volume import Volume
    from . import iso as iso_bench

    volume = Volume(synthetic.sphere(n), name=f"sphere {n}^3")
    scene = iso_bench.bench_scene(volume, image, step=1.0, refine=4, method="bisection", adaptive=False)
    return Study("iso-sphere", scene, np.zeros((image, image, 4)), "analytic sphere hit",
                 ("refine bisection", "refine secant", "iso step", "adaptive"), depth_error=iso_bench.depth_error)


def metrics(image: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """RMSE, max abs error and PSNR (peak 1) of premultiplied RGBA."""
    diff = np.asarray(image, np.float64) - truth
    mse = float(np.mean(diff * diff))
    return {
        "rmse": math.sqrt(mse),
        "max_abs": float(np.max(np.abs(diff))),
        "psnr_db": float("inf") if mse == 0 else 10.0 * math.log10(1.0 / mse),
    }


# ------------------------------------------------------------------ run


def studies(quick: bool) -> list[Study]:
    if quick:
        return [slab_study(8), sphere_study(24, 24), ml_study(24, 0.25, "dvr"), blobs_study(24, 24, 0.125),
                iso_study(24, 24)]
    return [
        slab_study(16), sphere_study(64, 96), gaussian_study(64, 96),
        ml_study(96, 0.125, "dvr"), ml_study(96, 0.125, "mip"), blobs_study(64, 96, 1 / 16),
        iso_study(64, 96),
    ]


def _time_variants(renderer: Renderer, variants: list, repeats: int) -> list[float]:
    """Best ms/frame of each variant: the plain ones in interleaved rounds
    (``time_interleaved``); pre-integrated ones each in a block of its own,
    since alternating steps would rebuild their table every frame.
    """
    def frame(v: tuple) -> Callable[[], object]:
        return lambda: renderer.render_features(v[2], v[3])

    best = [math.inf] * len(variants)
    plain = {k: frame(v) for k, v in enumerate(variants) if not v[3].preintegrated}
    for k, ms in time_interleaved(plain, renderer, warmup=0, repeats=repeats).items():
        best[k] = ms
    for k, v in enumerate(variants):
        if v[3].preintegrated:
            renderer.render_features(v[2], v[3])  # rebuild its table, untimed
            best[k] = time_interleaved({k: frame(v)}, renderer, warmup=0, repeats=repeats)[k]
    return best


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    rows: list[dict] = []
    repeats = 2 if quick else 5
    with Renderer(backend) as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for study in studies(quick):
            for row in study.convergence or []:
                rows.append({"scene": study.name, "knob": "reference", "setting": row["setting"],
                             "ms_per_frame": row["ms"], "rmse": row["rmse"], "max_abs": row["max_abs"],
                             "psnr_db": row["psnr_db"], "rebuild_ms": "", "metric": "RGBA", "truth": study.truth_kind,
                             "device": "numpy reference (CPU)"})
            settings = [(k, label, ch) for k in study.knobs for label, ch in knob_settings(k, study, quick)]
            variants = []
            for knob, label, changes in settings:
                scene = study.scene.with_render(**changes)
                features = renderer.features_for(scene, depth=study.depth_error is not None)
                renderer.last_preintegration_ms = None
                output = renderer.render_features(scene, features)  # also builds the tables
                if study.depth_error is not None:
                    worst, mean = study.depth_error(scene, output.depth)
                    measured = {"rmse": mean, "max_abs": worst, "psnr_db": "", "metric": "depth (voxels)"}
                else:
                    measured = {**metrics(output.color, study.truth), "metric": "RGBA"}
                variants.append((knob, label, scene, features, measured, renderer.last_preintegration_ms))
            times = _time_variants(renderer, variants, repeats)
            for (knob, label, _, _, measured, rebuild), ms in zip(variants, times, strict=True):
                rows.append({"scene": study.name, "knob": curve_name(knob, label), "setting": label,
                             "ms_per_frame": ms, "rmse": measured["rmse"], "max_abs": measured["max_abs"],
                             "psnr_db": measured["psnr_db"], "rebuild_ms": rebuild if rebuild is not None else "",
                             "metric": measured["metric"], "truth": study.truth_kind, "device": device})
                r = rows[-1]
                print(f"  {study.name:10s} {r['knob']:22s} {label:18s} {ms:8.2f} ms  rmse {r['rmse']:.3g}", flush=True)
    write_csv(out / "accuracy.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k not in ("device", "truth")} for r in rows]))
    print(f"device: {device}; wrote {out / 'accuracy.csv'}")
    plot(rows, out / "accuracy.png")
    print(f"wrote {out / 'accuracy.png'}")
    return rows


def _short(setting: str) -> str:
    return setting.replace("reference ", "").replace("step ", "").replace(" entries", "")


def plot(rows: list[dict], path: Path) -> None:
    """Log-log Pareto plot: RMSE vs ms/frame, one panel per scene, one curve per knob."""
    try:
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise GlvolError(
            "glvol bench accuracy: the plot needs matplotlib, which is not installed; "
            "install the 'plot' extra (pip install 'glvol[plot]')"
        ) from None
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    cols = min(3, len(scenes))
    nrows = math.ceil(len(scenes) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 4.2 * nrows), squeeze=False)
    knobs = list(dict.fromkeys(r["knob"] for r in rows))
    colours = {k: plt.get_cmap("tab10")(i % 10) for i, k in enumerate(knobs)}
    for ax, scene in zip(axes.ravel(), scenes, strict=False):
        for knob in knobs:
            pts = [r for r in rows if r["scene"] == scene and r["knob"] == knob and r["rmse"] > 0]
            if not pts:
                continue
            ax.plot([r["ms_per_frame"] for r in pts], [r["rmse"] for r in pts], marker="o", ms=4,
                    color=colours[knob], label="reference (numpy, CPU)" if knob == "reference" else knob,
                    linestyle="--" if knob == "reference" else "-")
            for r in pts:  # settings in their own order; label each point
                ax.annotate(_short(r["setting"]), (r["ms_per_frame"], r["rmse"]), fontsize=5.5,
                            color=colours[knob], xytext=(2, 2), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_title(scene)
        ax.set_xlabel("ms / frame")
        depth_panel = any(r["scene"] == scene and r.get("metric") == "depth (voxels)" for r in rows)
        ax.set_ylabel("mean hit-depth error (voxels)" if depth_panel else "RMSE (premultiplied RGBA)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[len(scenes):]:
        ax.axis("off")
    device = next((r["device"] for r in rows if r["knob"] != "reference"), "?")
    fig.suptitle(f"glvol accuracy vs cost ({device})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
