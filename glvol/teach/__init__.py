"""Teaching figures (``glvol teach NAME [SCENE] -o FIGURE.png``): the lecture's pictures from the real pipeline.

One module per figure, each with ``NAME``, ``SUMMARY``, ``DEFAULT_SCENE``,
``compute(renderer, scene, ...) -> result`` (numbers and images from the
:class:`~glvol.renderer.Renderer`'s public API and :mod:`glvol.reference`;
``result.lines()`` prints them) and ``draw(result) -> matplotlib Figure``.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import Any

from ..errors import GlvolError
from ..renderer import Renderer
from ..scene import Scene
from . import (
    adaptive,
    compositing,
    hierarchy_walk,
    image_order,
    isosurface,
    mixing,
    one_ray,
    opacity_correction,
    preintegration,
    proxy_geometry,
    ray_setup,
    segment_list,
    skipping,
)
from .common import SCENES, builtin_names, builtin_scene, save_figure, sized

# in the lecture's order
FIGURES: dict[str, ModuleType] = {m.NAME: m for m in (ray_setup, one_ray, image_order, compositing, opacity_correction,
                                                      isosurface, adaptive, preintegration, skipping,
                                                      proxy_geometry, hierarchy_walk, segment_list, mixing)}


def takes_pixel(module: ModuleType) -> bool:
    """Whether the figure's ``compute`` takes a ``pixel`` (the ``--pixel`` flag)."""
    import inspect

    return "pixel" in inspect.signature(module.compute).parameters


def figure(name: str) -> ModuleType:
    if name not in FIGURES:
        raise GlvolError(f"teach: no figure {name!r} (figures: {', '.join(FIGURES)}; glvol teach --list)")
    return FIGURES[name]


def describe() -> str:
    """One line per figure: its name, its default scene and what it shows."""
    return "\n".join(f"{m.NAME:20s} (default scene {m.DEFAULT_SCENE}) {m.SUMMARY}" for m in FIGURES.values())


def scene_for(name: str, scene: Scene | str | Path | None = None, size: int | None = None) -> Scene:
    """The figure's scene: ``scene`` (a Scene, a built-in name or a file), or its default built-in."""
    if scene is None:
        scene = figure(name).DEFAULT_SCENE
    if isinstance(scene, str) and scene in builtin_names():
        scene = builtin_scene(scene)
    elif not isinstance(scene, Scene):  # a scene file
        scene = Scene.load(scene)
    return sized(scene, size)


def make(renderer: Renderer, name: str, scene: Scene, output: Path | None = None, **options: Any) -> Any:
    """Compute figure ``name`` on ``scene``; draw it to ``output`` (PNG) if given; return the result."""
    module = figure(name)
    result = module.compute(renderer, scene, **options)
    if output is not None:
        save_figure(module.draw(result), Path(output))
    return result


PIXEL_FIGURES = tuple(name for name, module in FIGURES.items() if takes_pixel(module))

__all__ = ["FIGURES", "SCENES", "builtin_names", "builtin_scene", "describe", "figure", "make", "scene_for"]
