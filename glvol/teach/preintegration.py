"""Figure "preintegration": the 2-D pre-integration table, and a sharp TF post-classified vs pre-integrated.

The table is :func:`glvol.preintegration.gpu_table` for the scene's TF and
step: the very array the renderer uploads (``glvol.gpu.tables``), indexed by
the front and back value of a piece.  The renders are GPU renders at the
scene's (large) step with ``preintegrated`` off and on; the number under
each is its RMSE against the reference integrator at a fine step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import preintegration, reference
from ..errors import SceneError
from ..renderer import Renderer
from ..scene import Scene
from .common import display, pyplot, rmse

NAME = "preintegration"
SUMMARY = "the pre-integration table (front x back value) and a sharp TF post-classified vs pre-integrated"
DEFAULT_SCENE = "shell"
EXACT_STEP = 0.1  # voxels


@dataclass
class Preintegration:
    scene: Scene
    table: np.ndarray           # (N_back, N_front, 4) float32: premultiplied rgb, opacity of a full step
    values: np.ndarray          # (N,) data values of the rows and columns
    post: np.ndarray            # GPU, post-classified
    pre: np.ndarray             # GPU, pre-integrated
    exact: np.ndarray           # reference at EXACT_STEP
    exact_step: float
    left_out: tuple[str, ...] = ()  # the scene's lighting features, left out to compare classification alone

    @property
    def post_error(self) -> float:
        return rmse(self.post, self.exact)

    @property
    def pre_error(self) -> float:
        return rmse(self.pre, self.exact)

    def lines(self) -> list[str]:
        n = len(self.values)
        return [
            f"table {n}x{n} over values {self.values[0]:g}..{self.values[-1]:g}, for a step of "
            f"{self.scene.render.step:g} voxels",
            f"RMSE over RGBA against the reference at step {self.exact_step:g}: post-classified "
            f"{self.post_error:.3g}, pre-integrated {self.pre_error:.3g}",
            *([f"left out of all three images (the lesson compares classification alone): "
               f"{', '.join(self.left_out)}"] if self.left_out else []),
        ]


def compute(renderer: Renderer, scene: Scene, exact_step: float = EXACT_STEP) -> Preintegration:
    if scene.render.mode != "dvr":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"dvr\", the scene has {scene.render.mode!r}")
    r = scene.render
    # lighting is left out of all three images: the lesson compares classification alone
    left_out = tuple(name for name, on in (("shading", r.shading), ("shadows", r.shadows),
                                           ("occlusion", r.occlusion)) if on)
    scene = scene.with_render(jitter=False, preintegrated=False, shading=False, shadows=False, occlusion=False)
    settings = scene.render
    n = preintegration.resolution_for(settings.tf_resolution)
    ratio = scene.world_step / scene.reference_length if settings.opacity_correction else 1.0
    table = preintegration.gpu_table(scene.transfer, n, ratio, optical_depth=settings.accumulation == "log")
    post = renderer.render(scene)
    pre = renderer.render(scene.with_render(preintegrated=True))
    exact = reference.render(scene, step=exact_step)
    return Preintegration(scene, table, preintegration.table_values(scene.transfer, n), post, pre, exact,
                          exact_step, left_out)


def draw(result: Preintegration) -> Any:
    plt = pyplot()
    fig, axes = plt.subplots(1, 5, figsize=(22, 5.2), layout="constrained")
    v = result.values
    extent = (v[0], v[-1], v[0], v[-1])
    log = result.scene.render.accumulation == "log"
    im = axes[0].imshow(result.table[..., 3], origin="lower", extent=extent, cmap="viridis")
    fig.colorbar(im, ax=axes[0], label="optical depth of the piece" if log else "opacity α of the piece")
    axes[0].set_title(f"table: {'optical depth' if log else 'opacity'} for one step of "
                      f"{result.scene.render.step:g} voxels")
    axes[1].imshow(np.clip(display(result.table[..., :3]), 0, 1), origin="lower", extent=extent)
    axes[1].set_title("table: premultiplied colour (sRGB shown)")
    for ax in axes[:2]:
        ax.set_xlabel("front value s_f (data units)")
        ax.set_ylabel("back value s_b (data units)")
    step = result.scene.render.step
    for ax, image, title in ((axes[2], result.post, f"post-classified, step {step:g}"),
                             (axes[3], result.pre, f"pre-integrated, step {step:g}"),
                             (axes[4], result.exact, f"reference, step {result.exact_step:g}")):
        ax.imshow(display(image), interpolation="nearest")
        ax.set_title(title)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[2].set_xlabel(f"RMSE {result.post_error:.3g}", fontsize=12)
    axes[3].set_xlabel(f"RMSE {result.pre_error:.3g}", fontsize=12)
    axes[4].set_xlabel("the exact image (GPU renders' error against it)")
    note = f" (left out: {', '.join(result.left_out)})" if result.left_out else ""
    fig.suptitle("Pre-integration: a piece's colour and opacity looked up by its front and back values" + note)
    return fig
