"""Figure "compositing": front to back vs back to front, and what early termination saves.

The pieces of every ray are recorded from the reference integrator's march
and composited back to front (:func:`glvol.reference.trace.both_orders`,
block by block); the GPU renders the
same scene front to back.  The ``steps`` AOV of two GPU renders (termination
off, and on) gives the samples each pixel evaluates and the saving.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SceneError
from ..reference.trace import both_orders
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from .common import display, pyplot

NAME = "compositing"
SUMMARY = "front-to-back vs back-to-front (identical), early-termination heat map and its measured saving"
DEFAULT_SCENE = "blobs"
DEFAULT_TERMINATION = 0.99  # where the scene's own termination is 1 (off)


@dataclass
class Compositing:
    scene: Scene                 # the scene with termination off
    termination: float
    gpu: RenderOutput            # GPU front to back, termination off, with steps
    early: RenderOutput          # GPU, termination on, with steps
    reference_f2b: np.ndarray    # (H, W, 4) the reference's front-to-back accumulation
    reference_b2f: np.ndarray    # (H, W, 4) the same pieces back to front

    @property
    def order_difference(self) -> float:
        """max |front to back - back to front| of the reference's pieces (float64 rounding)."""
        return float(np.abs(self.reference_f2b - self.reference_b2f).max())

    @property
    def gpu_difference(self) -> np.ndarray:
        """(H, W) max over RGBA of |GPU front to back - reference back to front|."""
        return np.abs(self.gpu.color.astype(np.float64) - self.reference_b2f).max(axis=-1)

    @property
    def samples_full(self) -> float:
        return float(self.gpu.steps.sum())

    @property
    def samples_early(self) -> float:
        return float(self.early.steps.sum())

    @property
    def saving(self) -> float:
        """Percent of the samples early termination saves (steps AOV sums)."""
        return 100.0 * (1.0 - self.samples_early / self.samples_full) if self.samples_full > 0 else 0.0

    @property
    def image_change(self) -> float:
        return float(np.abs(self.gpu.color - self.early.color).max())

    def lines(self) -> list[str]:
        return [
            f"front to back vs back to front (reference pieces): max |diff| {self.order_difference:.2g}; "
            f"GPU front to back vs reference back to front: max |diff| {float(self.gpu_difference.max()):.2g}",
            f"samples {self.samples_full:.0f} -> {self.samples_early:.0f} with termination {self.termination:g} "
            f"({self.saving:.1f} % saved), image change max |diff| {self.image_change:.2g}",
        ]


def compute(renderer: Renderer, scene: Scene) -> Compositing:
    settings = scene.render
    if settings.mode != "dvr":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"dvr\", the scene has {settings.mode!r}")
    # compare the accumulation itself (no background), one ray per pixel (not an average of passes)
    scene = scene.with_render(background=None, samples=1)
    termination = settings.termination if settings.termination < 1.0 else DEFAULT_TERMINATION
    full = scene.with_render(termination=1.0)
    gpu = renderer.render_outputs(full, aov=("steps",))
    early = renderer.render_outputs(full.with_render(termination=termination), aov=("steps",))
    f2b, b2f = both_orders(full)
    shape = (settings.height, settings.width, 4)
    return Compositing(full, termination, gpu, early, f2b.reshape(shape), b2f.reshape(shape))


def draw(result: Compositing) -> Any:
    plt = pyplot()
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(2, 3, figsize=(14, 9.4), layout="constrained")
    (a, b, c), (d, e, f) = axes
    a.imshow(display(result.gpu.color), interpolation="nearest")
    a.set_title("GPU, front to back\nC += (1 − A) α c,  A += (1 − A) α")
    b.imshow(display(result.reference_b2f), interpolation="nearest")
    b.set_title("reference pieces, back to front\nC = α c + (1 − α) C")
    diff = result.gpu_difference
    floor = 1e-9
    im = c.imshow(np.maximum(diff, floor), norm=LogNorm(vmin=floor, vmax=max(1e-3, float(diff.max()))),
                  cmap="magma", interpolation="nearest")
    fig.colorbar(im, ax=c, label="max |GPU f2b − b2f| over RGBA (log)")
    c.set_title(f"difference: max {float(diff.max()):.2g} (float32 GPU)\n"
                f"reference f2b vs b2f: {result.order_difference:.2g} (float64)")
    vmax = float(result.gpu.steps.max())
    for ax, out, title in ((d, result.gpu, "samples per pixel, termination off (1.0)"),
                           (e, result.early, f"samples per pixel, termination {result.termination:g}")):
        im = ax.imshow(out.steps, cmap="viridis", vmin=0, vmax=max(1.0, vmax), interpolation="nearest")
        fig.colorbar(im, ax=ax, label="samples (steps AOV)")
        ax.set_title(f"{title}\ntotal {float(out.steps.sum()):.0f}")
    saved = result.gpu.steps - result.early.steps
    im = f.imshow(saved, cmap="inferno", vmin=0, vmax=max(1.0, float(saved.max())), interpolation="nearest")
    fig.colorbar(im, ax=f, label="samples saved per pixel")
    f.set_title(f"early termination saves {result.saving:.1f} %\n"
                f"image change {result.image_change:.2g} ≤ {1 - result.termination:.2g}")
    for ax in axes.flat:
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    fig.suptitle("Compositing order and early ray termination")
    return fig
