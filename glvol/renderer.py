"""The GPU renderer: orchestrates the resources and passes of :mod:`glvol.gpu` on one context.

``Renderer`` creates (and then owns) a headless context unless it is handed
one, in which case it never releases it.  Each GPU resource (volume
textures, tables, render target, skipping structures, mesh pass, light
volume, programs) is one object of :mod:`glvol.gpu` that updates itself
from the scene; a render is:

    features_for -> budget check -> volume, TF (and pre-integration) tables
    -> skipping pass -> light volume -> mesh pass -> ray-casting pass -> read back

``release()`` frees everything it created and is safe to call twice.  A
renderer may be used from any thread, one call at a time (a lock): an owned
context is made current in the calling thread for the call and released
from it afterwards (``with renderer.current():`` for direct use of
``renderer.ctx``).  A renderer dropped without ``release()`` releases its
owned context when it is garbage-collected (``weakref.finalize``).
"""

from __future__ import annotations

import contextlib
import threading
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import moderngl
import numpy as np

from . import limits
from .bricks import BrickGrid
from .constants import (
    EFFECT_OCCLUSION,
    EFFECT_SHADOWS,
    LIGHT_VOLUME_UNIT,
    MESH_COLOR_UNIT,
    MESH_S_UNIT,
    TF_IMAGE_UNIT,
    VOLUME_UNIT,
)
from .context import HeadlessContext, create_context
from .error_estimate import pass_errors
from .errors import ContextError, GlvolError
from .features import Features, features_for
from .gpu.base import CompiledProgram, gl_pass
from .gpu.bricks import BrickPass, brick_apron, brick_size_for, march_features
from .gpu.budget import check_budget
from .gpu.layers import LAYERS_FILES, LayerStack
from .gpu.light import LightVolume
from .gpu.mesh import MeshPass
from .gpu.programs import Programs
from .gpu.raycast import RAYCAST_FILES, RaycastPass
from .gpu.skipping import SkippingStructures
from .gpu.tables import PreintegrationTable, TransferTable
from .gpu.targets import COARSE_OUTPUTS, RenderTarget
from .gpu.transfer2d import Transfer2DTable
from .gpu.uniforms import CameraUniforms, LipschitzCache, camera_uniforms, shading_uniforms, shadow_uniforms
from .gpu.volume import VolumeTextures
from .scene import Scene
from .shaders import Source
from .stopwatch import timed
from .stores import LazyVolume
from .support import check_bricks_supported, check_supported


@dataclass
class RenderOutput:
    """Everything one render produced, as numpy arrays with row 0 at the top.

    color : (H, W, 4) float32 premultiplied linear RGBA
    depth : (H, W) float32 world distance from the ray origin, +inf = none
    steps : (H, W) float32 samples taken per pixel (AOV ``steps``)
    normal : (H, W, 3) float32 iso normal at the first hit, 0 where none (AOV ``normal``)
    error : (H, W) float32 estimated abs error of ``color`` (AOV ``error``, :mod:`glvol.error_estimate`)
    coarse : (3, H, W, 4) float32 the outputs ``error`` is estimated from (AOV ``error``;
        :mod:`glvol.error_estimate`), the mean over the passes: dvr image - refined, (margin, 0, 0, 0)
        and 0; mip and minip the differences of the coarser rules
    error_order : mip, minip with the cubic filters: the observed order q the estimate used (AOV ``error``); else None
    """

    color: np.ndarray
    depth: np.ndarray | None = None
    steps: np.ndarray | None = None
    normal: np.ndarray | None = None
    error: np.ndarray | None = None
    coarse: np.ndarray | None = None
    error_order: float | None = None

    def save(self, path: str | Path) -> Path:
        """Write the colour image (PNG 8-bit sRGB or EXR linear float, by extension); see :func:`glvol.save_image`."""
        from .image import save_image

        return save_image(path, self)

    def _repr_png_(self) -> bytes:
        """Jupyter shows a render as the PNG the CLI would write."""
        from .image import png_bytes

        return png_bytes(self.color)


def _release_owned(owned: HeadlessContext) -> None:
    """Finalizer of a renderer dropped without release(): free its context (and with it every object)."""
    owned.release()


class Renderer:
    """Renders :class:`~glvol.scene.Scene` objects on the GPU.

    Parameters
    ----------
    backend : {"egl", "osmesa", "auto"}
        Headless backend for the context this renderer creates and owns.
    ctx : moderngl.Context, optional
        Render into an existing context instead (e.g. the viewer's window);
        the renderer then never releases it, and may be used only from the
        thread that created it.
    max_texture_size : int, optional
        Use at most this many texels per 3-D texture axis (below the GL
        limit; tests force bricking with it).  A volume with a longer axis is
        rendered in bricks (docs/bricks.md).
    """

    def __init__(self, backend: str = "egl", *, ctx: moderngl.Context | None = None,
                 max_texture_size: int | None = None) -> None:
        self._owned: HeadlessContext | None = None
        self._lock = threading.RLock()
        self._depth = 0
        self._thread = threading.current_thread()
        if ctx is None:
            self._owned = create_context(backend)
            ctx = self._owned.ctx
            self._finalizer = weakref.finalize(self, _release_owned, self._owned)
        else:
            self._finalizer = None
        self.ctx: moderngl.Context = ctx
        self.backend = self._owned.backend if self._owned else "external"
        self._released = False
        self.last_features: Features | None = None
        self.last_skipping: dict[str, Any] = {}
        # Set to a dict to have renders add their stages' wall time (s) to it
        # (``glvol render --timings``); each stage then waits for the GPU.
        self.stage_times: dict[str, float] | None = None
        with self.current():
            self.max_3d_texture_size = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"])
            if max_texture_size is not None:
                self.max_3d_texture_size = min(self.max_3d_texture_size, int(max_texture_size))
            self.max_2d_texture_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
            self.programs = Programs(ctx)
            self.volume = VolumeTextures(ctx)
            self.transfer = TransferTable(ctx)
            self.preintegration = PreintegrationTable(ctx)
            self.transfer2d = Transfer2DTable(ctx)
            self.target = RenderTarget(ctx)
            self.skipping = SkippingStructures(ctx, self.programs)
            self.light_volume = LightVolume(ctx, self.programs)
            self.meshes = MeshPass(ctx, self.programs)
            self.raycast = RaycastPass(ctx, self.programs)
            self.bricks = BrickPass(ctx, self.programs, self.raycast)
            self.layers = LayerStack(ctx)
            self.volume.max_size = self.max_3d_texture_size
        self._lipschitz = LipschitzCache()

    # ------------------------------------------------------------------ lifetime and threads

    def _resources(self) -> tuple[Any, ...]:
        # release order: users of programs first, the programs last
        return (self.layers, self.bricks, self.raycast, self.meshes, self.light_volume, self.skipping, self.target,
                self.preintegration, self.transfer2d, self.transfer, self.volume, self.programs)

    @contextlib.contextmanager
    def current(self) -> Iterator[moderngl.Context]:
        """Hold the renderer for a block: its lock, and its context current in this thread.

        Calls nest; the outermost one releases an owned context from the
        thread again, so that another thread can take it.
        """
        with self._lock:
            if self._released:
                raise GlvolError("renderer: used after release()")
            if self._depth == 0:
                if self._owned is not None:
                    try:
                        self._owned.make_current()
                    except ContextError as exc:
                        raise GlvolError(f"renderer: {exc}") from None
                else:
                    if threading.current_thread() is not self._thread:
                        raise GlvolError(
                            f"renderer: its context was handed to it in thread {self._thread.name!r} and "
                            f"cannot be used from thread {threading.current_thread().name!r}"
                        )
                    self.ctx.__enter__()
            self._depth += 1
            try:
                yield self.ctx
            finally:
                self._depth -= 1
                if self._depth == 0 and self._owned is not None and not self._released:
                    self._owned.release_current()

    def make_current(self) -> None:
        """Make the context current in this thread and leave it so (a handed-in context, e.g. the
        viewer's window; an owned context is made current by every call, see :meth:`current`)."""
        if self._owned is not None:
            self._owned.make_current()
        else:
            self.ctx.__enter__()

    def release(self) -> None:
        """Release every GL object this renderer made, and its context if it owns it."""
        with self._lock:
            if self._released:
                return
            with self.current():
                for resource in self._resources():
                    resource.release()
                self._released = True
            if self._owned is not None:
                self._owned.release()
                self._finalizer.detach()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def gl_error(self) -> str:
        """``ctx.error`` read with the context current (``"GL_NO_ERROR"`` if none)."""
        with self.current() as ctx:
            return ctx.error

    def finish(self) -> None:
        """Wait for the GPU (benchmarks time whole frames)."""
        with self.current() as ctx:
            ctx.finish()

    def gl_objects(self) -> list[Any]:
        """Every GL object this renderer holds right now (for leak checks)."""
        return [obj for resource in self._resources() for obj in resource.gl_objects()]

    @property
    def program_count(self) -> int:
        """Ray-casting programs compiled (one per feature set used)."""
        return self.programs.count(RAYCAST_FILES)

    # ------------------------------------------------------------------ programs

    def source(self, features: Features) -> dict[str, Source]:
        """The assembled vertex and fragment sources of the ray caster for ``features``."""
        return self.programs.sources(LAYERS_FILES if features.volume_count else RAYCAST_FILES, features)

    def program(self, features: Features) -> CompiledProgram:
        """The compiled ray-casting program for ``features`` (cached per renderer/context)."""
        with self.current():
            return self.raycast.program(features)

    def forget_light_volume(self) -> None:
        """Make the next shadow-volume render recompute it (benchmarks time the pass)."""
        self.light_volume.forget()

    @property
    def last_preintegration_ms(self) -> float | None:
        """Time of the last pre-integration table rebuild."""
        return self.preintegration.last_build_ms

    @last_preintegration_ms.setter
    def last_preintegration_ms(self, value: float | None) -> None:
        self.preintegration.last_build_ms = value

    # ------------------------------------------------------------------ features

    def check_supported(self, scene: Scene, features: Features) -> None:
        """Raise :class:`UnsupportedError` for combinations not implemented (:func:`glvol.support.check_supported`)."""
        check_supported(scene, features)

    def features_for(self, scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = ()) -> Features:
        """:func:`glvol.features.features_for` with this renderer's cached occupancy."""
        # bricked renders skip per brick (glvol/gpu/bricks.py): "auto" needs no pass over the volume
        bricked = brick_size_for(scene, self.max_3d_texture_size) is not None
        if bricked:
            return features_for(scene, depth=depth, aov=aov, occupied_fraction=lambda s, f: 1.0,
                                occupied_lower_bound=lambda s, f: 0.0, bricked=True)
        return features_for(scene, depth=depth, aov=aov, occupied_fraction=self.occupied_fraction,
                            sampled_occupancy=self.sampled_occupancy, structures_wanted=self.structures_wanted,
                            sampled_value_ranges=self.skipping.sampled_ranges)

    def occupied_fraction(self, scene: Scene, features: Features) -> float:
        """Fraction of the volume's bricks that ``features``' classification occupies."""
        with self.current():
            self.transfer.update(scene, features)
            return float(self.skipping.update_occupancy(scene, features, self.transfer).mean())

    def occupied_lower_bound(self, scene: Scene, features: Features) -> float:
        """A cheap lower bound of :meth:`occupied_fraction` (features.brick_occupied_lower_bound, cached)."""
        return float(self.sampled_occupancy(scene, features).mean())

    def sampled_occupancy(self, scene: Scene, features: Features) -> np.ndarray:
        """The bricks the sampled ranges occupy (features.brick_sampled_occupancy, cached)."""
        with self.current():
            self.transfer.update(scene, features)
            return self.skipping.sampled_occupancy(scene, features, self.transfer)

    def structures_wanted(self, scene: Scene, features: Features) -> bool:
        """Whether "auto" builds skipping's structures whatever the first-frame model says
        (glvol.first_frame): their brick ranges are built, or this volume is on the GPU
        already, so that this is a later frame (the viewer, animate, the farm render many)."""
        return (self.skipping.has_ranges(scene, features) or self.volume.volume is scene.volume
                or self.volume.coefficients_of is scene.volume)

    # ------------------------------------------------------------------ rendering

    def render(self, scene: Scene, depth: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Render ``scene``.

        Returns the (H, W, 4) float32 premultiplied linear RGBA image, row 0
        at the top; with ``depth=True`` also the (H, W) depth image.
        """
        out = self.render_outputs(scene, depth=depth)
        return (out.color, out.depth) if depth else out.color  # type: ignore[return-value]

    def render_outputs(self, scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = (),
                       first_pass: int = 0) -> RenderOutput:
        """Render ``scene`` and return every requested output (see :class:`RenderOutput`).

        ``first_pass``: with jitter, the ``[render] samples`` passes are the jitter
        passes ``first_pass .. first_pass + samples - 1`` (the viewer refines a still
        view by rendering one further pass at a time).
        """
        with self.current():
            with self._stage("features"):
                features = self.features_for(scene, depth=depth, aov=aov)
            return self._render(scene, features, first_pass)

    def render_features(self, scene: Scene, features: Features) -> RenderOutput:
        """Render with an explicit feature set (benchmarks use this for variants)."""
        with self.current():
            return self._render(scene, features)

    def prepare_skipping(self, scene: Scene, features: Features | None = None) -> dict[str, Any]:
        """Bring occupancy and the structures of ``features.skipping`` up to date; return statistics.

        Brick ranges are computed once per volume; occupancy and the
        structures only when the classification (TF table, mode, iso values)
        changes.  Benchmarks time this call after a TF edit.
        """
        features = self.features_for(scene) if features is None else features
        if features.skipping == "none":
            return {}
        with self.current():
            self.volume.update(scene.volume)
            self.transfer.update(scene, features)
            self.last_skipping = self.skipping.update(scene, features, self.transfer)
            return self.last_skipping

    def bind_volume_and_transfer(self, scene: Scene, features: Features) -> tuple[float, float]:
        """Upload (if changed) and bind the volume texture (``VOLUME_UNIT``, filtered for
        ``features``) and the TF table (``TF_IMAGE_UNIT``); returns ``u_tf_map``.

        The seam other passes on this renderer's context use (the slicer);
        call it inside ``with renderer.current():``.
        """
        with self.current(), gl_pass("upload"):
            texture = self.volume.for_features(scene.volume, features)
            tf_map = self.transfer.update(scene, features)
            VolumeTextures.bind(texture)
            self.transfer.bind()
            return tf_map

    def _render(self, scene: Scene, features: Features, first_pass: int = 0) -> RenderOutput:
        if features.volume_count:  # several volumes: glvol/gpu/layers.py, glsl/volumes.frag
            return self._render_layers(scene, features, first_pass)
        if not features.mode.startswith("ceiling"):
            self.check_supported(scene, features)
        limits.check_gpu(scene, features)
        settings = scene.render
        width, height = settings.width, settings.height
        if max(width, height) > self.max_2d_texture_size:
            raise GlvolError(
                f"[render] width/height: {width}x{height} exceeds GL_MAX_TEXTURE_SIZE = {self.max_2d_texture_size}"
            )
        brick = brick_size_for(scene, self.max_3d_texture_size)
        if brick is not None:
            return self._render_bricked(scene, features, brick, first_pass)
        self.volume.check_size(scene.volume)
        need = check_budget(self.ctx, scene, features, resident_gpu=self._resident_bytes(scene, features))
        with self._stage("compile"), gl_pass("ray-casting program"):
            self.raycast.program(features)
        self.last_features = features
        with self._stage("upload"), gl_pass("upload"):
            volume_texture = self.volume.for_features(scene.volume, features)
            tf_map = self.transfer.update(scene, features)
            fbo = self.target.update(width, height, features)
        error = self.ctx.error  # the driver may fail an allocation without raising
        if error != "GL_NO_ERROR":
            # keep nothing half-made (framebuffer 0 bound first: moderngl re-binds the
            # bound framebuffer when it makes one, and ours are released here)
            self.ctx.detect_framebuffer(0).use()
            for resource in (self.volume, self.transfer, self.target):
                resource.release()
            raise GlvolError(f"upload: OpenGL error {error} allocating about {need.gpu:,} bytes of textures")
        camera = camera_uniforms(scene)
        uniforms = self._uniforms(scene, features, camera, tf_map)
        self.last_skipping = {}
        if features.skipping != "none":
            with self._stage("skipping"):
                uniforms.update(self.skipping.frame(scene, features, self.transfer, camera, fbo))
            self.last_skipping = self.skipping.last
        if features.preintegrated and features.mode == "dvr":  # lib/preintegration.glsl is dvr's
            with gl_pass("pre-integration table"):
                uniforms.update(self.preintegration.update(scene, features))
                self.preintegration.bind()
        if features.transfer_2d:  # [transfer2d]: lib/transfer2d.glsl (shares the pre-integration unit)
            with gl_pass("2-D transfer function table"):
                uniforms.update(self.transfer2d.update(scene, features))
                self.transfer2d.bind()
        if features.shadow_volume and features.mode == "dvr":
            self.transfer.bind()
            self.light_volume.update(scene, features, volume_texture, self.transfer.key,
                                     {**uniforms, **shadow_uniforms(scene, light_volume=True)})
            self.light_volume.bind()
            uniforms["u_shadow_volume"] = LIGHT_VOLUME_UNIT
        if features.mesh:
            self.meshes.update(scene)
            self.meshes.bind()
        VolumeTextures.bind(volume_texture)
        self.transfer.bind()
        if features.skipping != "none":
            self.skipping.bind(features)
        with self._stage("frame"), gl_pass("ray-casting pass"):
            out = self._draw_passes(features, uniforms, settings, first_pass,
                                    lambda: self.raycast.draw(features, uniforms, camera.back_faces))
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GlvolError(f"ray-casting pass: OpenGL error after rendering: {error}")
        return out

    def _render_layers(self, scene: Scene, features: Features, first_pass: int = 0) -> RenderOutput:
        """A scene with ``[[volume]]`` entries: every layer in one ray cast (docs/volumes.md)."""
        self.check_supported(scene, features)
        limits.check_layers_gpu(scene)
        settings = scene.render
        with self._stage("compile"), gl_pass("ray-casting program"):
            self.raycast.program(features, LAYERS_FILES)
        self.last_features = features
        self.last_skipping = {}
        with self._stage("upload"), gl_pass("upload"):
            layer_uniforms = self.layers.update(scene, features)
            self.target.update(settings.width, settings.height, features)
        camera = camera_uniforms(scene)
        uniforms = dict(camera.ray, u_view_projection=camera.view_projection, u_proxy_half=camera.proxy_half,
                        u_step=scene.world_step, u_inv_step=1.0 / scene.world_step, **layer_uniforms)
        if features.termination:
            uniforms["u_min_transmittance"] = 1.0 - settings.termination
        if features.background:
            uniforms["u_background"] = settings.background
        if features.clip_planes > 0:
            uniforms["u_clip_planes"] = scene.clip_plane_array(features.clip_planes)
        self.layers.bind()
        with self._stage("frame"), gl_pass("ray-casting pass"):
            out = self._draw_passes(features, uniforms, settings, first_pass,
                                    lambda: self.raycast.draw(features, uniforms, camera.back_faces, LAYERS_FILES))
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GlvolError(f"ray-casting pass: OpenGL error after rendering: {error}")
        return out

    def _draw_passes(self, features: Features, uniforms: dict[str, Any], settings: Any, first_pass: int,
                     draw: Callable[[], None]) -> RenderOutput:
        """``[render] samples`` passes of ``draw`` (the ray caster, or its bricks), each with its
        own jitter (``u_jitter_pass``): the colour (and AOV error's coarse differences) is their mean
        (summed in float64), steps their total; depth and normal are pass 0's; the error estimate
        is made from every pass's outputs (glvol.error_estimate.pass_errors).
        Twin: glvol/reference/raycast.py:render_outputs."""
        total: np.ndarray | None = None
        coarse: np.ndarray | None = None
        spreads = pass_errors(features.mode, features.filter)
        for jitter_pass in range(settings.samples):
            if features.jitter:
                uniforms["u_jitter_pass"] = first_pass + jitter_pass
            self.target.clear_outputs(settings.background)
            draw()
            color = self.target.read("color")
            if jitter_pass == 0:
                out = RenderOutput(color=color)
                if features.depth_output:
                    out.depth = self.target.read("depth")[..., 0]
                if features.aov_steps:
                    out.steps = self.target.read("steps")[..., 0]
                if features.aov_normal:
                    out.normal = self.target.read("normal")[..., :3]
                if settings.samples > 1:
                    total = color.astype(np.float64)
            else:
                total += color
                if features.aov_steps:
                    out.steps = out.steps + self.target.read("steps")[..., 0]
            if features.aov_error:
                rules = self.target.read_stack(COARSE_OUTPUTS)
                spreads.add(rules)
                coarse = rules if coarse is None else coarse + rules
        if total is not None:
            out.color = (total / settings.samples).astype(np.float32)
        if coarse is not None:
            out.coarse = coarse if settings.samples == 1 else (coarse / settings.samples).astype(np.float32)
            out.error = spreads.estimate(features.mode)
            out.error_order = spreads.order()
        return out

    def _stage(self, name: str) -> contextlib.AbstractContextManager[None]:
        """Add the block's wall time to ``stage_times[name]`` (GPU work finished) when timing."""
        return timed(self.stage_times, name, sync=self.ctx.finish)

    def _render_bricked(self, scene: Scene, features: Features, brick: int, first_pass: int = 0) -> RenderOutput:
        """The volume in bricks (:class:`glvol.gpu.bricks.BrickPass`); the same image as one texture,
        ``[render] samples`` jitter passes as in :meth:`_draw_passes`."""
        check_bricks_supported(scene, features)
        self.last_features = features
        settings = scene.render
        with gl_pass("bricks: upload"):
            tf_map = self.transfer.update(scene, features)
            fbo = self.target.update(settings.width, settings.height, features)
        camera = camera_uniforms(scene)
        uniforms = self._uniforms(scene, features, camera, tf_map)
        if features.preintegrated and features.mode == "dvr":
            with gl_pass("pre-integration table"):
                uniforms.update(self.preintegration.update(scene, features))
                self.preintegration.bind()
        if features.mesh:
            self.meshes.update(scene)
            self.meshes.bind()
        self.transfer.bind()
        self.last_skipping = {}
        skipping = self._in_brick_skipping(scene, features, camera, fbo)
        with gl_pass("bricks: ray-casting passes"):
            out = self._draw_passes(features, uniforms, settings, first_pass, lambda: self.bricks.render(
                scene, features, brick, uniforms=uniforms, camera=camera, fbo=fbo,
                alpha=self.transfer.alpha, max_texture_size=self.max_3d_texture_size,
                skipping_uniforms=skipping))
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GlvolError(f"bricks: OpenGL error after rendering: {error}")
        return out

    def _in_brick_skipping(self, scene: Scene, features: Features, camera: Any,
                           fbo: moderngl.Framebuffer, region: Any = None) -> dict[str, Any] | None:
        """The single texture's hierarchy or segment lists for the skipping inside bricks
        (:func:`glvol.gpu.bricks.march_features`), up to date and bound: their uniforms, or None.
        ``region`` (sort-last): of a lazily read volume, only the voxels its bricks read are read."""
        march = march_features(features)
        if march.skipping == "none":
            return None
        read_box = None
        if region is not None and isinstance(scene.volume, LazyVolume):
            read_box = region.read_box(BrickGrid(scene.volume.size_xyz, scene.render.brick_size, brick_apron(scene)))
        with gl_pass(f"bricks: skipping {march.skipping}"):
            uniforms = self.skipping.frame(scene, march, self.transfer, camera, fbo, read_box)
            self.skipping.bind(march)
        self.last_skipping = self.skipping.last
        return uniforms

    def render_region_states(self, scene: Scene, region: Any,
                             seeds: list[list[np.ndarray]] | None = None,
                             depth: bool = False,
                             rect: tuple[int, int, int, int] | None = None
                             ) -> tuple[Features, list[list[np.ndarray]]]:
        """Sort-last's part of a frame (:mod:`glvol.sortlast`): only ``region``'s bricks of the
        grid of ``[render] brick_size``, each ``[render] samples`` jitter pass's ray state left
        unresolved.  Returns the features and, per pass, the state images
        (:meth:`glvol.gpu.bricks.BrickPass.read_states`).  ``seeds``: per pass, the state images
        the rays start from (``BrickPass.render``'s ``seed``); ``depth``: the depth output's
        features (the state carries the depth); ``rect`` (x0, y0, x1, y1, row 0 at the top):
        only these pixels are drawn (a scissor: the second round's continued rays), the others'
        states stay as uploaded."""
        brick = scene.render.brick_size
        if brick is None:
            raise GlvolError("sort-last: the scene sent to a worker has no [render] brick_size")
        with self.current():
            features = self.features_for(scene, depth=depth)
            check_supported(scene, features)
            check_bricks_supported(scene, features)
            limits.check_gpu(scene, features)
            self.last_features = features
            settings = scene.render
            tf_map = self.transfer.update(scene, features)
            fbo = self.target.update(settings.width, settings.height, features)
            camera = camera_uniforms(scene)
            uniforms = self._uniforms(scene, features, camera, tf_map)
            self.transfer.bind()
            skipping = self._in_brick_skipping(scene, features, camera, fbo, region)
            if rect is not None:  # only these pixels' fragments run (GL's rows count from the bottom)
                x0, y0, x1, y1 = rect
                fbo.scissor = (x0, settings.height - y1, x1 - x0, y1 - y0)
            passes = []
            for jitter_pass in range(settings.samples):
                if features.jitter:
                    uniforms["u_jitter_pass"] = jitter_pass
                self.bricks.render(scene, features, brick, uniforms=uniforms, camera=camera, fbo=fbo,
                                   alpha=self.transfer.alpha, max_texture_size=self.max_3d_texture_size,
                                   region=region, resolve=False,
                                   seed=None if seeds is None else seeds[jitter_pass], skipping_uniforms=skipping)
                passes.append(self.bricks.read_states(features))
            fbo.scissor = None
            error = self.ctx.error
            if error != "GL_NO_ERROR":
                raise GlvolError(f"sort-last region: OpenGL error after rendering: {error}")
            return features, passes

    @property
    def last_bricks(self) -> dict[str, Any]:
        """Statistics of the last bricked render: bricks, occupied, drawn, uploaded, evicted, resident, bytes."""
        return self.bricks.last

    def _resident_bytes(self, scene: Scene, features: Features) -> int:
        """GPU bytes of this render already held (the same volume uploaded before)."""
        held = self.volume.coefficients if features.filter == "cubic" else self.volume.texture
        of = self.volume.coefficients_of if features.filter == "cubic" else self.volume.volume
        if held is None or of is not scene.volume:
            return 0
        nx, ny, nz = held.size
        return nx * ny * nz * held.components * (4 if held.dtype == "f4" else 2 if held.dtype == "nu2" else 1)

    def _uniforms(self, scene: Scene, features: Features, camera: CameraUniforms,
                  tf_map: tuple[float, float]) -> dict[str, Any]:
        """The ray caster's uniforms that do not come from a pass: exactly those its
        active code declares for ``features`` (:func:`glvol.gpu.base.set_uniforms` checks)."""
        settings = scene.render
        uniforms = dict(camera.ray)
        uniforms.update(
            u_view_projection=camera.view_projection,
            u_proxy_half=camera.proxy_half,
            u_volume_size=scene.volume.size_xyz,
            u_inv_extent=tuple(1.0 / scene.volume.extent),
            u_tf_map=tf_map,
            u_tf_last=settings.tf_resolution - 1,
            u_step=scene.world_step,
            u_inv_step=1.0 / scene.world_step,
            u_volume=VOLUME_UNIT,
            u_tf=TF_IMAGE_UNIT,
        )
        if features.termination:
            uniforms["u_min_transmittance"] = 1.0 - settings.termination
        if features.background:
            uniforms["u_background"] = settings.background
        dvr = features.mode == "dvr"  # effects live in modes/dvr.glsl
        if dvr and features.shadows and not features.shadow_volume:  # else the light volume pass reads it
            uniforms.update(shadow_uniforms(scene, light_volume=False))
        if dvr and features.occlusion:
            uniforms["u_occlusion_radius"] = settings.occlusion_radius * min(scene.volume.spacing)
        if features.uber:
            uniforms["u_effects"] = (EFFECT_SHADOWS if settings.shadows else 0) | (
                EFFECT_OCCLUSION if settings.occlusion else 0)
            uniforms["u_clip_count"] = len(scene.all_clip_planes)
        if features.mesh:
            uniforms.update(u_mesh_color=MESH_COLOR_UNIT, u_mesh_s=MESH_S_UNIT)
        if features.clip_planes > 0:
            uniforms["u_clip_planes"] = scene.clip_plane_array(features.clip_planes)
        uniforms.update(shading_uniforms(scene, features, self._lipschitz))
        return uniforms


def render(scene: Scene, depth: bool = False, backend: str = "egl") -> Any:
    """One-shot convenience: make a renderer, render, release."""
    with Renderer(backend) as renderer:
        return renderer.render(scene, depth=depth)
