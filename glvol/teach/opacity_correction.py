"""Figure "opacity-correction": the same TF at several steps, with and without opacity correction.

Each panel is a GPU render (:meth:`Renderer.render`) at ``step`` voxels,
with ``opacity_correction`` on or off; the number under it is its RMSE
against the reference integrator (:func:`glvol.reference.render`) at a fine
step with correction on, which converges to the emission-absorption
integral.  At ``step = reference_step`` the correction is the identity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import reference
from ..errors import SceneError
from ..renderer import Renderer
from ..scene import Scene
from .common import display, pyplot, rmse

NAME = "opacity-correction"
SUMMARY = "steps 2, 1, 0.5, 0.25 with and without opacity correction, RMSE against the reference under each"
DEFAULT_SCENE = "blobs"
STEPS = (2.0, 1.0, 0.5, 0.25)
EXACT_STEP = 0.1  # voxels: the reference's step for the "exact" image


@dataclass
class OpacityCorrection:
    scene: Scene
    exact_step: float
    exact: np.ndarray                                   # (H, W, 4) reference at exact_step
    images: dict[tuple[float, bool], np.ndarray] = field(default_factory=dict)   # (step, corrected) -> GPU
    errors: dict[tuple[float, bool], float] = field(default_factory=dict)        # RMSE vs exact

    def lines(self) -> list[str]:
        out = [f"RMSE over RGBA against the reference at step {self.exact_step:g} voxels (correction on):"]
        for (step, corrected), error in self.errors.items():
            out.append(f"step {step:g} correction {'on ' if corrected else 'off'}: RMSE {error:.3g}")
        return out


def compute(renderer: Renderer, scene: Scene, steps: tuple[float, ...] = STEPS,
            exact_step: float = EXACT_STEP) -> OpacityCorrection:
    if scene.render.mode != "dvr":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"dvr\", the scene has {scene.render.mode!r}")
    if scene.render.preintegrated:
        scene = scene.with_render(preintegrated=False)
    scene = scene.with_render(jitter=False)
    exact = reference.render(scene.with_render(opacity_correction=True), step=exact_step).astype(np.float64)
    result = OpacityCorrection(scene, exact_step, exact)
    for corrected in (True, False):
        for step in steps:
            image = renderer.render(scene.with_render(step=step, opacity_correction=corrected))
            result.images[step, corrected] = image
            result.errors[step, corrected] = rmse(image, exact)
    return result


def draw(result: OpacityCorrection) -> Any:
    plt = pyplot()
    steps = sorted({s for s, _ in result.images}, reverse=True)
    fig = plt.figure(figsize=(3.0 * len(steps) + 4.5, 7.2), layout="constrained")
    grid = fig.add_gridspec(2, len(steps) + 1, width_ratios=[1] * len(steps) + [1.5])
    ref_step = result.scene.transfer.reference_step
    for row, corrected in enumerate((True, False)):
        for col, step in enumerate(steps):
            ax = fig.add_subplot(grid[row, col])
            ax.imshow(display(result.images[step, corrected]), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"step {step:g} voxels", fontsize=10)
            ax.set_xlabel(f"RMSE {result.errors[step, corrected]:.3g}", fontsize=11)
            if col == 0:
                ax.set_ylabel("corrected\nα = 1 − (1 − a)^(Δt/d_ref)" if corrected else "uncorrected\nα = a",
                              fontsize=10)
    ax = fig.add_subplot(grid[:, -1])
    for corrected, style in ((True, "o-"), (False, "s--")):
        ax.plot(steps, [result.errors[s, corrected] for s in steps], style,
                label="correction on" if corrected else "correction off")
    ax.axvline(ref_step, color="0.5", lw=1, ls=":")
    ax.text(ref_step, 0.98, " reference_step", transform=ax.get_xaxis_transform(), va="top", fontsize=8)
    ax.set_xscale("log", base=2)
    ax.set_xticks(steps, [f"{s:g}" for s in steps])
    ax.set_yscale("log")
    ax.set_xlabel("step (voxels)")
    ax.set_ylabel("RMSE over RGBA against the reference")
    ax.set_title(f"error vs step (reference at step {result.exact_step:g})")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.suptitle("Opacity correction and the sampling rate: the same TF, GPU renders")
    return fig
