"""Figure "mixing": why several media are mixed by adding extinctions, not by blending finished images.

Two layers of a ``[[volume]]`` scene are rendered alone and together: mixed
as media (``blend = "mix"``: extinctions add, emission extinction-weighted,
docs/volumes.md), as the sum of their finished images (``blend =
"additive"``) and as one finished image over the other (``A + (1 − α_A) B``,
what stacking two renders gives).  Where the media overlap the three
differ: mixing lets the nearer medium hide the farther one and tints the
overlap by the extinction-weighted colour; adding images counts both in
full; "over" hides the whole of B behind A, even where B is nearer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SceneError
from ..renderer import Renderer
from ..scene import Scene
from .common import display, pyplot

NAME = "mixing"
SUMMARY = "two media mixed (extinctions add) vs their finished images added or stacked, and where they differ"
DEFAULT_SCENE = "two-media"


@dataclass
class Mixing:
    scene: Scene
    alone: tuple[np.ndarray, np.ndarray]   # (H, W, 4) each layer rendered alone
    mixed: np.ndarray                      # blend "mix"
    added: np.ndarray                      # blend "additive"
    pixel: tuple[int, int]                 # (px, py) where mixing and adding differ most

    @property
    def over(self) -> np.ndarray:
        """The first layer's finished image over the second's: ``A + (1 - alpha_A) B``."""
        a, b = self.alone
        return a + (1.0 - a[..., 3:4]) * b

    @property
    def mix_vs_added(self) -> float:
        return float(np.abs(self.mixed.astype(np.float64) - self.added).max())

    @property
    def mix_vs_over(self) -> float:
        return float(np.abs(self.mixed.astype(np.float64) - self.over).max())

    def lines(self) -> list[str]:
        px, py = self.pixel

        def rgba(x: np.ndarray) -> str:
            return "(" + ", ".join(f"{v:.3f}" for v in x[py, px]) + ")"
        return [
            f"pixel ({px}, {py}): mixed {rgba(self.mixed)}, images added {rgba(self.added)}, "
            f"A over B {rgba(self.over)}",
            f"max |mixed - added| {self.mix_vs_added:.3g}, max |mixed - A over B| {self.mix_vs_over:.3g}",
        ]


def compute(renderer: Renderer, scene: Scene) -> Mixing:
    if len(scene.layers) != 2 or scene.render.mode != "dvr":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"dvr\" and two [[volume]] entries, the scene has "
                         f"mode {scene.render.mode!r} and {len(scene.layers)}")
    scene = scene.with_render(background=None, blend="mix")
    alone = tuple(renderer.render(Scene.of_layers((layer,), render=scene.render, camera=scene.camera))
                  for layer in scene.layers)
    mixed = renderer.render(scene)
    added = renderer.render(scene.with_render(blend="additive"))
    diff = np.abs(mixed - added).max(axis=-1)
    py, px = np.unravel_index(int(np.argmax(diff)), diff.shape)
    return Mixing(scene, alone, mixed, added, (int(px), int(py)))  # type: ignore[arg-type]


def draw(result: Mixing) -> Any:
    plt = pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(14, 9.4), layout="constrained")
    (a, b, c), (d, e, f) = axes
    panels = ((a, result.alone[0], "A ([[volume]] 0) alone"), (b, result.alone[1], "B ([[volume]] 1) alone"),
              (c, result.mixed, "mixed media (blend \"mix\")\nσ = Σσᵢ,  c = Σσᵢcᵢ / σ"),
              (d, result.added, "finished images added\n(blend \"additive\")"),
              (e, result.over, "finished images stacked\nA + (1 − α_A) B"))
    for ax, image, title in panels:
        ax.imshow(display(image), interpolation="nearest")
        ax.set_title(title)
    px, py = result.pixel
    for ax in (c, d, e):
        ax.plot([px], [py], marker="+", color="white", markersize=12)
    diff = np.abs(result.mixed.astype(np.float64) - result.added).max(axis=-1)
    im = f.imshow(diff, cmap="magma", interpolation="nearest")
    fig.colorbar(im, ax=f, label="max |mixed − added| over RGBA")
    f.set_title(f"where mixing differs from adding\nmax {result.mix_vs_added:.3g}; vs stacking "
                f"{result.mix_vs_over:.3g}")
    for ax in axes.flat:
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    fig.suptitle("Mixing media by adding extinctions is not blending finished images")
    return fig
