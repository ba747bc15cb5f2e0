"""Figure "skipping": samples per pixel for each kind of empty-space skipping, with its speed-up.

Each panel is the ``steps`` AOV of a GPU render (:meth:`Renderer.render_outputs`)
with ``skipping = none | proxy | hierarchy | segments``; the colour scale is
shared.  The speed-up is measured: the median wall time of ``repeats``
renders of each kind after one warm-up render (which builds the kind's
structures), in interleaved rounds, on this machine, against ``none``.  Skipping is exact: the
images are compared with ``none`` too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import SceneError
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from .common import display, pyplot

NAME = "skipping"
SUMMARY = "samples-per-pixel heat maps for skipping none/proxy/hierarchy/segments, each with its measured speed-up"
DEFAULT_SCENE = "sparse"
KINDS = ("none", "proxy", "hierarchy", "segments")
REPEATS = 5


@dataclass
class Skipping:
    scene: Scene
    repeats: int
    outputs: dict[str, RenderOutput] = field(default_factory=dict)
    ms: dict[str, float] = field(default_factory=dict)           # median wall ms per render

    def samples(self, kind: str) -> float:
        return float(self.outputs[kind].steps.sum())

    def speedup(self, kind: str) -> float:
        return self.ms["none"] / self.ms[kind]

    def image_difference(self, kind: str) -> float:
        return float(np.abs(self.outputs[kind].color - self.outputs["none"].color).max())

    def lines(self) -> list[str]:
        r = self.scene.render
        out = [f"{r.width}x{r.height}, median of {self.repeats} renders (ms, wall, this machine):"]
        for kind in self.outputs:
            out.append(f"{kind:9s}: {self.samples(kind):.0f} samples ({self.samples(kind) / r.width / r.height:.1f} "
                       f"per pixel, {100 * self.samples(kind) / max(self.samples('none'), 1):.1f} % of none), "
                       f"{self.ms[kind]:.1f} ms, speed-up {self.speedup(kind):.2f}x, "
                       f"image max |diff| vs none {self.image_difference(kind):.2g}")
        return out


def compute(renderer: Renderer, scene: Scene, repeats: int = REPEATS) -> Skipping:
    if scene.render.mode not in ("dvr", "mip", "minip", "iso"):
        raise SceneError(f"teach {NAME}: mode {scene.render.mode!r} has no exact skipping (dvr, mip, minip, iso)")
    if repeats < 1:
        raise SceneError(f"teach {NAME}: repeats: expected >= 1, got {repeats}")
    result = Skipping(scene, repeats)
    variants = {kind: scene.with_render(skipping=kind) for kind in KINDS}
    for kind, variant in variants.items():  # also the warm-up: compiles, builds the structures
        result.outputs[kind] = renderer.render_outputs(variant, aov=("steps",))
    times: dict[str, list[float]] = {kind: [] for kind in KINDS}
    for _ in range(repeats):  # interleaved rounds: a load change on the machine hits every kind alike
        for kind, variant in variants.items():
            start = time.perf_counter()
            renderer.render(variant)
            times[kind].append(time.perf_counter() - start)
    result.ms = {kind: 1000.0 * float(np.median(t)) for kind, t in times.items()}
    return result


def draw(result: Skipping) -> Any:
    plt = pyplot()
    from matplotlib.colors import PowerNorm

    kinds = list(result.outputs)
    fig, axes = plt.subplots(1, len(kinds) + 1, figsize=(3.6 * (len(kinds) + 1) + 1.2, 4.8), layout="constrained")
    axes[0].imshow(display(result.outputs["none"].color), interpolation="nearest")
    axes[0].set_title("the scene (GPU render)")
    vmax = max(1.0, max(float(o.steps.max()) for o in result.outputs.values()))
    r = result.scene.render
    for ax, kind in zip(axes[1:], kinds, strict=True):
        im = ax.imshow(result.outputs[kind].steps, cmap="inferno", norm=PowerNorm(0.5, vmin=0, vmax=vmax),
                       interpolation="nearest")
        ax.set_title(f"skipping = {kind}\n{result.samples(kind) / r.width / r.height:.1f} samples/pixel, "
                     f"{result.ms[kind]:.1f} ms ({result.speedup(kind):.2f}x)", fontsize=10)
    fig.colorbar(im, ax=axes[1:], label="samples per pixel (steps AOV, square-root scale)", shrink=0.85)
    for ax in axes:
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    fig.suptitle(f"Empty-space skipping: samples per pixel and measured speed-up against none "
                 f"(median of {result.repeats}, wall ms on this machine)")
    return fig
