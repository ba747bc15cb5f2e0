"""Figure "adaptive": adaptive sampling catches a thin sheet that a fixed step jumps over.

Three GPU iso renders with their depth output (``render_outputs(depth=True)``)
at the scene's base step: ``adaptive = false`` and ``adaptive = true``,
and the reference integrator at a fine step, which sees every ray's
crossing.  Numbers: the fraction of the rays the reference sees that each
render finds, and the adaptive render's depth error on them, in voxels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import reference
from ..errors import SceneError
from ..renderer import Renderer
from ..scene import Scene
from .common import display, pyplot

NAME = "adaptive"
SUMMARY = "a one-voxel sheet at base step 4: fixed step vs adaptive sampling vs the reference, rays found"
DEFAULT_SCENE = "sheet"
FINE_STEP = 0.1  # voxels: the reference's step


@dataclass
class Adaptive:
    scene: Scene
    fixed: np.ndarray          # (H, W, 4) GPU, adaptive off
    adaptive: np.ndarray       # GPU, adaptive on
    truth: np.ndarray          # reference at FINE_STEP
    fixed_depth: np.ndarray
    adaptive_depth: np.ndarray
    truth_depth: np.ndarray
    fine_step: float

    @property
    def seen(self) -> np.ndarray:
        return np.isfinite(self.truth_depth)

    def found(self, depth: np.ndarray) -> float:
        """Percent of the rays the reference sees a surface on that ``depth`` has a hit for."""
        return 100.0 * float(np.isfinite(depth)[self.seen].mean()) if self.seen.any() else 0.0

    @property
    def adaptive_error(self) -> float:
        """max |adaptive depth - reference depth| over the rays both see, voxels."""
        both = self.seen & np.isfinite(self.adaptive_depth)
        voxel = float(min(self.scene.volume.spacing))
        return float(np.abs(self.adaptive_depth[both] - self.truth_depth[both]).max(initial=0.0)) / voxel

    def lines(self) -> list[str]:
        step = self.scene.render.step
        return [f"rays with a surface in the reference (step {self.fine_step:g}): {int(self.seen.sum())}",
                f"found at base step {step:g}: fixed {self.found(self.fixed_depth):.1f} %, "
                f"adaptive {self.found(self.adaptive_depth):.1f} % (depth error max {self.adaptive_error:.3g} voxels)"]


def compute(renderer: Renderer, scene: Scene, fine_step: float = FINE_STEP) -> Adaptive:
    if scene.render.mode != "iso":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"iso\", the scene has {scene.render.mode!r}")
    scene = scene.with_render(jitter=False, adaptive=False)
    fixed = renderer.render_outputs(scene, depth=True)
    adaptive = renderer.render_outputs(scene.with_render(adaptive=True), depth=True)
    truth = reference.render_outputs(scene, step=fine_step)
    return Adaptive(scene, fixed.color, adaptive.color, truth.color, fixed.depth.astype(np.float64),
                    adaptive.depth.astype(np.float64), truth.depth.astype(np.float64), fine_step)


def draw(result: Adaptive) -> Any:
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 5.3), layout="constrained")
    step = result.scene.render.step
    panels = ((result.fixed, result.fixed_depth, f"fixed step {step:g} voxels"),
              (result.adaptive, result.adaptive_depth, f"adaptive sampling, base step {step:g}"),
              (result.truth, result.truth_depth, f"reference, step {result.fine_step:g}"))
    for ax, (image, _depth, title) in zip(axes, panels, strict=True):
        ax.imshow(display(image), interpolation="nearest")
        ax.set_title(title)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0].set_xlabel(f"finds {result.found(result.fixed_depth):.1f} % of the reference's rays", fontsize=11)
    axes[1].set_xlabel(f"finds {result.found(result.adaptive_depth):.1f} %, depth error max "
                       f"{result.adaptive_error:.3g} voxels", fontsize=11)
    axes[2].set_xlabel(f"{int(result.seen.sum())} rays meet the surface", fontsize=11)
    fig.suptitle("Isosurfaces: a sheet one voxel thick; a Lipschitz bound on the field tells adaptive sampling "
                 "where a crossing may hide between two samples")
    return fig
