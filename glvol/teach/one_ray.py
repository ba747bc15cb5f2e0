"""Figure "one-ray": one pixel's ray, sample by sample.

Along the ray (world distance t from its origin): the sampled value, the TF
colour and opacity there, each piece's opacity after correction, and the
accumulated colour and opacity, with the entry, the exit and the early
termination marked.  The samples are the reference integrator's own march
(:func:`glvol.reference.trace.trace_ray`); the pixel's GPU value (and its
``steps`` AOV) is read from a :meth:`Renderer.render_outputs` of the same scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SceneError
from ..reference.trace import RayTrace, trace_ray
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from .common import display, pyplot

NAME = "one-ray"
SUMMARY = "one pixel's ray sample by sample: value, TF, corrected opacity, accumulation, termination"
DEFAULT_SCENE = "blobs"


@dataclass
class OneRay:
    scene: Scene
    render: RenderOutput          # GPU render of the whole image
    trace: RayTrace               # the reference's march of the pixel's ray
    gpu: np.ndarray               # (4,) the pixel's GPU RGBA
    gpu_steps: int                # the pixel's steps AOV (skipping none)

    @property
    def difference(self) -> float:
        """max |GPU - reference| over the pixel's RGBA."""
        return float(np.abs(self.gpu - self.trace.final).max())

    def lines(self) -> list[str]:
        tr = self.trace
        px, py = tr.pixel
        fmt = ", ".join
        stop = f"terminated at t = {tr.terminated:.4g}" if tr.terminated is not None else "ran to the exit"
        return [
            f"pixel ({px}, {py}): entry t = {tr.entry:.4g}, exit t = {tr.exit:.4g} (world units), "
            f"{int(tr.used.sum())} samples (GPU steps AOV without skipping {self.gpu_steps}), {stop}",
            f"final RGBA: reference ({fmt(f'{v:.6f}' for v in tr.final)}), "
            f"GPU ({fmt(f'{v:.6f}' for v in self.gpu)}), max |diff| {self.difference:.2g}",
        ]


def default_pixel(out: RenderOutput, full_steps: np.ndarray, termination: float) -> tuple[int, int]:
    """A terminated ray that both took and saved many samples (max of min(taken, saved)); else the most opaque pixel."""
    alpha, steps = out.color[..., 3], out.steps
    stopped = alpha >= termination if termination < 1.0 else np.zeros_like(alpha, dtype=bool)
    score = np.where(stopped, np.minimum(steps, full_steps - steps), -1.0) if stopped.any() else alpha
    py, px = np.unravel_index(int(np.argmax(score)), score.shape)
    return int(px), int(py)


def compute(renderer: Renderer, scene: Scene, pixel: tuple[int, int] | None = None) -> OneRay:
    if scene.render.mode != "dvr":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"dvr\", the scene has {scene.render.mode!r}")
    scene = scene.with_render(samples=1)  # the trace follows one ray, not an average of jittered passes
    out = renderer.render_outputs(scene)
    # the steps AOV without skipping (which skips samples the reference marches) and without the
    # background (which makes every alpha 1)
    bare = renderer.render_outputs(scene.with_render(skipping="none", background=None), aov=("steps",))
    if pixel is None:
        full = renderer.render_outputs(scene.with_render(skipping="none", background=None, termination=1.0),
                                       aov=("steps",))
        pixel = default_pixel(bare, full.steps, scene.render.termination)
    px, py = pixel
    trace = trace_ray(scene, px, py)
    return OneRay(scene, out, trace, out.color[py, px].astype(np.float64), int(bare.steps[py, px]))


def draw(result: OneRay) -> Any:
    plt = pyplot()
    tr, scene = result.trace, result.scene
    fig = plt.figure(figsize=(13, 8.5), layout="constrained")
    grid = fig.add_gridspec(4, 2, width_ratios=(1, 2.2))
    image = fig.add_subplot(grid[:2, 0])
    image.imshow(display(result.render.color), interpolation="nearest")
    px, py = tr.pixel
    image.plot([px], [py], marker="+", color="red", markersize=18, markeredgewidth=2)
    image.set_title(f"GPU render, pixel ({px}, {py}) marked")
    image.set_xlabel("x (pixels)")
    image.set_ylabel("y (pixels)")
    note = fig.add_subplot(grid[2:, 0])
    note.axis("off")
    note.text(0.0, 1.0, "\n".join(_wrap(line) for line in result.lines()) + "\n\n" + _legend_text(scene),
              va="top", family="monospace", fontsize=8.5, transform=note.transAxes)
    axes = [fig.add_subplot(grid[i, 1]) for i in range(4)]
    for ax in axes[1:]:
        ax.sharex(axes[0])
    t = tr.t
    axes[0].plot(t, tr.value, ".-", color="k", markersize=3)
    axes[0].set_ylabel("value v\n(data units)")
    axes[0].set_title("sampled value at each piece's sample point")
    for channel, colour in enumerate(("red", "green", "blue")):
        axes[1].plot(t, tr.tf[:, channel], color=colour, lw=1.2, label="rgb"[channel])
    axes[1].plot(t, tr.tf[:, 3], color="k", ls="--", lw=1.2, label="a (per reference step)")
    axes[1].set_ylabel("TF(v)\n(linear, straight)")
    axes[1].set_title("transfer function at the sample: colour and opacity")
    axes[1].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    width = np.median(tr.piece) if len(tr.piece) else 1.0
    axes[2].bar(t, tr.alpha, width=0.8 * width, color="tab:purple")
    d_ref = scene.reference_length
    axes[2].set_ylabel("α_i\n(per piece)")
    axes[2].set_title(f"opacity after correction α_i = 1 − (1 − a)^(Δt_i / d_ref), Δt = {scene.world_step:.3g}, "
                      f"d_ref = {d_ref:.3g} world units" if scene.render.opacity_correction
                      else "opacity per piece (opacity correction off: α_i = a)")
    for channel, colour in enumerate(("red", "green", "blue")):
        axes[3].plot(t, tr.color[:, channel], color=colour, lw=1.2, label=f"C {'rgb'[channel]}")
    axes[3].plot(t, tr.opacity, color="k", lw=1.6, label="A")
    if scene.render.termination < 1.0:
        axes[3].axhline(scene.render.termination, color="k", ls=":", lw=1,
                        label=f"termination {scene.render.termination:g}")
    axes[3].set_ylabel("accumulated\n(premultiplied)")
    axes[3].set_title("front-to-back accumulation C += (1 − A) α_i c_i,  A += (1 − A) α_i")
    axes[3].set_xlabel("t: distance along the ray from its origin (world units)")
    for ax in axes:
        if np.isfinite(tr.entry):
            ax.axvline(tr.entry, color="0.4", ls="--", lw=1)
            ax.axvline(tr.exit, color="0.4", ls="-", lw=1)
        if tr.terminated is not None:
            ax.axvline(tr.terminated, color="red", lw=1.2)
        ax.grid(alpha=0.3)
    if np.isfinite(tr.entry):
        top = axes[0]
        top.text(tr.entry, 0.95, " entry", transform=top.get_xaxis_transform(), va="top", fontsize=8)
        top.text(tr.exit, 0.95, "exit ", transform=top.get_xaxis_transform(), va="top", ha="right", fontsize=8)
        if tr.terminated is not None:
            top.text(tr.terminated, 0.95, " terminated", transform=top.get_xaxis_transform(), va="top",
                     fontsize=8, color="red")
    axes[3].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.suptitle("One ray, sample by sample (reference integrator's march; the GPU pixel for comparison)")
    return fig


def _wrap(line: str, width: int = 58) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(line, width))


def _legend_text(scene: Scene) -> str:
    r = scene.render
    return _wrap(f"scene: {scene.volume.name or 'volume'}, step {r.step:g} voxels, "
                 f"opacity correction {'on' if r.opacity_correction else 'off'}, filter {r.filter}; "
                 "dashed grey: box entry, grey: exit, red: early termination")
