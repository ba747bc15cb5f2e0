"""The viewer's brick streaming: a bricked volume's bricks uploaded between frames, and the
coarse level drawn in one texture until they are resident (docs/viewer.md, "Bricked volumes").

Bricked means ``[render] brick_size`` or an axis over the texture limit
(:func:`glvol.gpu.bricks.brick_size_for`).  Until every brick the classification occupies
is resident on the GPU (or the budget is full), frames draw a coarse level
(:func:`glvol.levels.preview_level`) and the title's notice says which and how far the
bricks are; between frames the range pass runs STREAM_SECONDS (SCRIPT_RANGE_STEPS reads in
scripted runs, whose clock is virtual), then up to STREAM_BRICKS bricks are uploaded.
"""

from __future__ import annotations

from typing import Any

from . import levels
from .errors import GlvolError
from .gpu.bricks import brick_size_for
from .renderer import Renderer
from .scene import Scene
from .support import check_bricks_supported

STREAM_BRICKS = 8           # bricked volumes: bricks uploaded between two frames
STREAM_SECONDS = 0.05       # ... after the range pass, which runs this long between two frames
SCRIPT_RANGE_STEPS = 4      # ... or, in scripted runs (a virtual clock), this many reads


class BrickStream:
    """Which of a bricked scene's bricks are resident, the coarse level shown meanwhile, and
    the title's notice about them, for the viewer on ``renderer``.

    Holds no GL object of its own: the bricks live in the renderer's brick cache, the coarse
    level's texture in the renderer's volume textures, which :meth:`frame_scene` releases
    when the first full frame replaces it.  Counts are bricks; ``range_budget`` is the
    range pass' share of one step, ``{"seconds": s}`` or ``{"steps": n}`` (reads).
    """

    def __init__(self, renderer: Renderer, *, scripted: bool) -> None:
        self.renderer = renderer
        self.range_budget: dict[str, Any] = {"steps": SCRIPT_RANGE_STEPS} if scripted else {"seconds": STREAM_SECONDS}
        self.shown_level: levels.Level | None = None  # the level drawn in the last frame (None: full)
        self.stream: dict[str, Any] | None = None  # the bricks of the current scene (BrickPass.prefetch)
        self.error = ""               # why bricks cannot stream (the coarse level stays, the notice says so)
        self._levels: tuple[Any, list[levels.Level]] | None = None

    def bricked(self, scene: Scene) -> int | None:
        """Core voxels per brick of ``scene`` on this renderer, None for one texture."""
        return brick_size_for(scene, self.renderer.max_3d_texture_size)

    @property
    def streaming(self) -> bool:
        """A coarse level is shown and bricks are still to stream in."""
        return self.shown_level is not None and not self.error

    @property
    def notice(self) -> str:
        """What the title says while a coarse level stands in for the full one ("" otherwise)."""
        level = self.shown_level
        if level is None:
            return ""
        nz, ny, nx = level.shape
        stream = self.stream
        if stream is None:
            done = "streaming"
        elif stream["ranges"] < 1.0:
            done = f"streaming, reading brick ranges {int(100 * stream['ranges'])} %"
        else:
            done = f"{stream['resident']}/{stream['occupied']} resident"
        if self.error:
            done = "not streamed"
        return f"coarse level {level.index} ({nx}x{ny}x{nz}), bricks {done}"

    def frame_scene(self, scene: Scene) -> Scene:
        """What a frame of ``scene`` draws: its coarse level while bricks stream, else ``scene``
        itself, releasing the coarse level's texture when the full level first replaces it."""
        level = self.stand_in(scene)
        previous, self.shown_level = self.shown_level, level
        if level is None:
            textures = self.renderer.volume
            if previous is not None and textures.volume is previous.volume:  # the bricks replace it on the GPU
                with self.renderer.current():
                    textures.release()
            return scene
        return level_scene(scene, level)

    def stand_in(self, scene: Scene) -> levels.Level | None:
        """The coarse level to draw instead of ``scene``'s bricked volume while its occupied
        bricks are not all resident; None when the full level can be drawn."""
        brick = self.bricked(scene)
        if brick is None:
            return None
        renderer = self.renderer
        with renderer.current():  # what the full render would refuse, refused now
            features = renderer.features_for(scene)
            renderer.check_supported(scene, features)
            check_bricks_supported(scene, features)
        if self.stream is not None and not self.error and self.stream.get("volume") == id(scene.volume):
            self.stream = {**self.stream, **self.stream_bricks(scene, 0)}  # this scene's occupancy
        if self.stream is not None and not self.error and _streamed(self.stream):
            return None
        volume = scene.volume
        if self._levels is None or self._levels[0] is not volume:
            source = scene.source.path if scene.source is not None else None
            self._levels = (volume, levels.levels(volume, source))
        return levels.preview_level(self._levels[1], renderer.max_3d_texture_size)

    def stream_bricks(self, scene: Scene, limit: int = STREAM_BRICKS) -> dict[str, Any]:
        """Upload up to ``limit`` more of ``scene``'s occupied bricks (:meth:`BrickPass.prefetch`),
        after the range pass, which runs ``range_budget`` per call so that the window stays
        responsive while it reads the volume."""
        renderer = self.renderer
        with renderer.current():
            features = renderer.features_for(scene)
            renderer.transfer.update(scene, features)
            stats = renderer.bricks.prefetch(scene, features, self.bricked(scene), alpha=renderer.transfer.alpha,
                                             limit=limit, **self.range_budget)
        return {**stats, "volume": id(scene.volume)}

    def step(self, scene: Scene) -> bool:
        """Between frames: stream more of ``scene``'s bricks while a coarse level is shown.
        True once they are all resident (the next frame draws the full level).  A GlvolError
        (e.g. a budget that holds no brick) ends the streaming: kept in ``error`` and raised."""
        if not self.streaming or self.bricked(scene) is None:
            return False
        try:
            self.stream = self.stream_bricks(scene)
        except GlvolError as exc:
            self.error = " ".join(str(exc).split())
            raise
        return _streamed(self.stream)


def _streamed(stream: dict[str, Any]) -> bool:
    """The range pass done, and every occupied brick resident or the budget full (the rest
    stream within a frame)."""
    return stream["ranges"] >= 1.0 and (stream["resident"] >= stream["occupied"] or
                                        stream["held"] >= stream["capacity"])


def level_scene(scene: Scene, level: levels.Level) -> Scene:
    """``scene`` with ``level``'s volume in one texture (no bricks): what the viewer draws
    while the full level's bricks stream in."""
    return scene.replace(volume=level.volume).with_render(brick_size=None, memory_budget=None)
