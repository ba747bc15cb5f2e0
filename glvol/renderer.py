"""The GPU renderer: owns the GL programs, textures and framebuffers of one context.

``Renderer`` creates (and then owns) a headless context unless it is handed
one, in which case it never releases it.  Uploads are cached: the volume by
identity (volumes are read-only), the TF table by its content; a program per
:class:`~glvol.features.Features`.  ``release()`` frees everything it
created and is safe to call twice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import moderngl
import numpy as np

from . import skipping
from .context import HeadlessContext, create_context
from .errors import GlvolError, ShaderError, UnsupportedError, VolumeError
from .features import Features, features_for
from .scene import Scene
from .shaders import Source, assemble, describe_compile_error
from .volume import Volume

# Nodes of the per-pixel segment lists per texture row (lib/segments.glsl).
SEGMENT_ROW = 4096

# Which features this build implements; anything else is a clear error.
_UNSUPPORTED_MODES = ("iso",)
_UNSUPPORTED_FILTERS = ("cubic",)


@dataclass
class RenderOutput:
    """Everything one render produced, as numpy arrays with row 0 at the top.

    color : (H, W, 4) float32 premultiplied linear RGBA
    depth : (H, W) float32 world distance from the ray origin, +inf = none
    steps : (H, W) float32 samples taken per pixel (AOV ``steps``)
    """

    color: np.ndarray
    depth: np.ndarray | None = None
    steps: np.ndarray | None = None


def _box_geometry() -> tuple[np.ndarray, np.ndarray]:
    """Corners of [-1, 1]^3 and 12 triangles wound counter-clockwise seen from outside."""
    corners = np.array(
        [[(i & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i >> 2 & 1) * 2 - 1] for i in range(8)],
        dtype=np.float32,
    )
    triangles = []
    for axis in range(3):
        for side in (-1, 1):
            quad = [i for i in range(8) if corners[i, axis] == side]
            a, b, c, d = quad  # two in-plane bits vary: a,b,d,c go round the face
            for tri in ((a, b, d), (a, d, c)):
                p0, p1, p2 = corners[list(tri)]
                normal = np.cross(p1 - p0, p2 - p0)
                if normal[axis] * side < 0:
                    tri = (tri[0], tri[2], tri[1])
                triangles.append(tri)
    return corners, np.array(triangles, dtype=np.int32)


class Renderer:
    """Renders :class:`~glvol.scene.Scene` objects on the GPU.

    Parameters
    ----------
    backend : {"egl", "osmesa", "auto"}
        Headless backend for the context this renderer creates and owns.
    ctx : moderngl.Context, optional
        Render into an existing context instead (e.g. the viewer's window);
        the renderer then never releases it.
    """

    def __init__(self, backend: str = "egl", *, ctx: moderngl.Context | None = None) -> None:
        self._owned: HeadlessContext | None = None
        if ctx is None:
            self._owned = create_context(backend)
            ctx = self._owned.ctx
        self.ctx: moderngl.Context = ctx
        self.backend = self._owned.backend if self._owned else "external"
        self.max_3d_texture_size = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"])
        self.max_2d_texture_size = int(ctx.info["GL_MAX_TEXTURE_SIZE"])
        corners, triangles = _box_geometry()
        self._box_vbo = ctx.buffer(corners.tobytes())
        self._box_ibo = ctx.buffer(triangles.tobytes())
        self._programs: dict[Features, tuple[moderngl.Program, moderngl.VertexArray]] = {}
        self._sources: dict[Features, dict[str, Source]] = {}
        self._volume: Volume | None = None
        self._volume_texture: moderngl.Texture3D | None = None
        self._tf_key: tuple | None = None
        self._tf_texture: moderngl.Texture | None = None
        self._target_key: tuple | None = None
        self._target: dict[str, Any] = {}
        self._tf_alpha: np.ndarray | None = None
        # Empty-space skipping (glvol/skipping.py): brick ranges per volume,
        # occupancy per classification, structures per kind and occupancy version.
        self._ranges_volume: Volume | None = None
        self._ranges: skipping.BrickRanges | None = None
        self._occupancy_key: tuple | None = None
        self._occupancy: np.ndarray | None = None
        self._occupancy_version = 0
        self._skip_built: dict[str, int] = {}
        self._skip: dict[str, Any] = {}
        self._skip_programs: dict[str, moderngl.Program] = {}
        self._skip_targets: dict[str, tuple[tuple[int, int], dict[str, Any]]] = {}
        self._segment_capacity = 0
        self._released = False
        self.last_features: Features | None = None
        self.last_skipping: dict[str, Any] = {}

    # ------------------------------------------------------------------ lifetime

    def release(self) -> None:
        """Release every GL object this renderer made, and its context if it owns it."""
        if self._released:
            return
        self._released = True
        for program, vao in self._programs.values():
            vao.release()
            program.release()
        self._programs.clear()
        self._release_target()
        self._release_skipping()
        for obj in (self._volume_texture, self._tf_texture, self._box_vbo, self._box_ibo):
            if obj is not None:
                obj.release()
        self._volume_texture = self._tf_texture = None
        self._volume = None
        if self._owned is not None:
            self._owned.release()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    # ------------------------------------------------------------------ programs

    def source(self, features: Features) -> dict[str, Source]:
        """The assembled vertex and fragment sources for ``features``."""
        if features not in self._sources:
            self._sources[features] = {
                "vertex": assemble("raycast.vert", features),
                "fragment": assemble("raycast.frag", features),
            }
        return self._sources[features]

    def program(self, features: Features) -> tuple[moderngl.Program, moderngl.VertexArray]:
        """The compiled program for ``features`` (cached per renderer/context)."""
        if features not in self._programs:
            sources = self.source(features)
            try:
                program = self.ctx.program(
                    vertex_shader=sources["vertex"].text, fragment_shader=sources["fragment"].text
                )
            except moderngl.Error as exc:
                raise ShaderError(describe_compile_error(str(exc), sources, features)) from None
            vao = self.ctx.vertex_array(
                program, [(self._box_vbo, "3f", "in_corner")], index_buffer=self._box_ibo
            )
            self._programs[features] = (program, vao)
        return self._programs[features]

    @property
    def program_count(self) -> int:
        return len(self._programs)

    # ------------------------------------------------------------------ uploads

    def _upload_volume(self, volume: Volume) -> moderngl.Texture3D:
        if volume is self._volume and self._volume_texture is not None:
            return self._volume_texture
        nx, ny, nz = volume.size_xyz
        for axis, n in zip("xyz", (nx, ny, nz), strict=True):
            if n > self.max_3d_texture_size:
                raise VolumeError(
                    f"{volume.name}: {n} voxels along {axis} exceed GL_MAX_3D_TEXTURE_SIZE "
                    f"= {self.max_3d_texture_size} of this GL implementation"
                )
        storage = volume.storage
        data = volume.texture_data()
        tex = self._volume_texture
        if tex is not None and tex.size == (nx, ny, nz) and tex.dtype == storage.moderngl_dtype:
            tex.write(data.tobytes(), alignment=1)
        else:
            if tex is not None:
                tex.release()
            tex = self.ctx.texture3d(
                (nx, ny, nz), 1, data.tobytes(), alignment=1, dtype=storage.moderngl_dtype
            )
            tex.repeat_x = tex.repeat_y = tex.repeat_z = False  # clamp to edge
            self._volume_texture = tex
        self._volume = volume
        return tex

    def _upload_tf(self, scene: Scene, features: Features) -> tuple[moderngl.Texture, float, float]:
        tf = scene.transfer
        resolution = scene.render.tf_resolution
        if resolution > self.max_2d_texture_size:
            raise GlvolError(
                f"[render] tf_resolution: {resolution} exceeds GL_MAX_TEXTURE_SIZE = {self.max_2d_texture_size}"
            )
        ratio = scene.world_step / scene.reference_length if features.opacity_correction else None
        key = (tf.points, tf.reference_step, resolution, ratio)
        if key != self._tf_key or self._tf_texture is None:
            table = tf.table(resolution, step_ratio=ratio)
            self._tf_alpha = table[:, 3].copy()
            tex = self._tf_texture
            if tex is not None and tex.width == resolution:
                tex.write(table.tobytes())
            else:
                if tex is not None:
                    tex.release()
                tex = self.ctx.texture((resolution, 1), 4, table.tobytes(), dtype="f4")
                tex.repeat_x = tex.repeat_y = False
                tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
                self._tf_texture = tex
            self._tf_key = key
        # texel value -> data units -> table coordinate, as one multiply-add
        storage = scene.volume.storage
        v0, v1 = tf.value_range
        scale = (resolution - 1) / (v1 - v0) / resolution
        a = storage.scale * scale
        b = (storage.offset - v0) * scale + 0.5 / resolution
        return self._tf_texture, a, b

    def _release_target(self) -> None:
        for obj in self._target.values():
            if obj is not None and hasattr(obj, "release"):
                obj.release()
        self._target = {}
        self._target_key = None

    def _render_target(self, width: int, height: int, features: Features) -> dict[str, Any]:
        key = (width, height, features.depth_output, features.aov_steps)
        if key == self._target_key:
            return self._target
        ctx = self.ctx
        target: dict[str, Any] = {"color": ctx.texture((width, height), 4, dtype="f4")}
        attachments = [target["color"]]
        if features.depth_output:
            target["depth"] = ctx.texture((width, height), 1, dtype="f4")
            target["depth_clear"] = ctx.buffer(np.full(width * height, np.inf, np.float32).tobytes())
            attachments.append(target["depth"])
        if features.aov_steps:
            target["steps"] = ctx.texture((width, height), 1, dtype="f4")
            target["steps_clear"] = ctx.buffer(np.zeros(width * height, np.float32).tobytes())
            attachments.append(target["steps"])
        target["fbo"] = ctx.framebuffer(color_attachments=attachments)
        # Release the old target only now: moderngl re-binds the previously
        # bound framebuffer after creating one, and that must still exist.
        self._release_target()
        self._target, self._target_key = target, key
        return target

    # ------------------------------------------------------------------ rendering

    def check_supported(self, scene: Scene, features: Features) -> None:
        """Raise :class:`UnsupportedError` for what this build cannot render yet."""
        if features.mode in _UNSUPPORTED_MODES:
            raise UnsupportedError(f"[render] mode = {features.mode!r} is not implemented yet")
        if features.filter in _UNSUPPORTED_FILTERS:
            raise UnsupportedError(f"[render] filter = {features.filter!r} is not implemented yet")
        settings = scene.render
        for flag in ("preintegrated", "shading", "shadows"):
            if getattr(settings, flag):
                raise UnsupportedError(f"[render] {flag} = true is not implemented yet")
        if features.skipping != "none" and features.mode == "average":
            raise UnsupportedError(
                f"[render] skipping = {features.skipping!r} is not exact for mode 'average' "
                "(every sample is part of the mean); use 'none' or 'auto'"
            )
        for table, entries in (("clip", scene.clips), ("mesh", scene.meshes)):
            if entries:
                raise UnsupportedError(f"[[{table}]] entries are not implemented yet")

    def render(self, scene: Scene, depth: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Render ``scene``.

        Returns the (H, W, 4) float32 premultiplied linear RGBA image, row 0
        at the top; with ``depth=True`` also the (H, W) depth image.
        """
        out = self.render_outputs(scene, depth=depth)
        return (out.color, out.depth) if depth else out.color  # type: ignore[return-value]

    def render_outputs(self, scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = ()) -> RenderOutput:
        """Render ``scene`` and return every requested output (see :class:`RenderOutput`)."""
        return self.render_features(scene, features_for(scene, depth=depth, aov=aov))

    def render_features(self, scene: Scene, features: Features) -> RenderOutput:
        """Render with an explicit feature set (benchmarks use this for variants)."""
        if self._released:
            raise GlvolError("renderer: used after release()")
        if features.mode != "ceiling":
            self.check_supported(scene, features)
        settings = scene.render
        width, height = settings.width, settings.height
        if max(width, height) > self.max_2d_texture_size:
            raise GlvolError(
                f"[render] width/height: {width}x{height} exceeds GL_MAX_TEXTURE_SIZE = {self.max_2d_texture_size}"
            )
        program, vao = self.program(features)
        self.last_features = features
        volume_tex = self._upload_volume(scene.volume)
        volume_tex.filter = (
            (moderngl.LINEAR, moderngl.LINEAR) if features.filter == "linear" else (moderngl.NEAREST, moderngl.NEAREST)
        )
        tf_tex, tf_a, tf_b = self._upload_tf(scene, features)
        target = self._render_target(width, height, features)
        fbo = target["fbo"]

        uniforms, back_faces = camera_uniforms(scene)
        self.last_skipping = {}
        if features.skipping != "none":
            uniforms.update(self._skipping_pass(scene, features, (tf_a, tf_b), uniforms))
        uniforms.update(
            u_volume_size=scene.volume.size_xyz,
            u_inv_extent=tuple(1.0 / scene.volume.extent),
            u_tf_map=(tf_a, tf_b),
            u_step=scene.world_step,
            u_inv_step=1.0 / scene.world_step,
            u_min_transmittance=1.0 - settings.termination,
            u_background=settings.background or (0.0, 0.0, 0.0),
            u_volume=0,
            u_tf=1,
        )
        for name, value in uniforms.items():
            if name in program:
                program[name].value = value
        volume_tex.use(0)
        tf_tex.use(1)
        if features.skipping != "none":
            self._bind_skipping(features)

        fbo.use()
        fbo.viewport = (0, 0, width, height)
        # Pixels the box does not cover keep the clear value: the background
        # (alpha 1) if the scene has one.  The clear reaches every attachment,
        # so the auxiliary outputs are then reset from their own buffers.
        if settings.background is not None:
            fbo.clear(*settings.background, 1.0)
        else:
            fbo.clear(0.0, 0.0, 0.0, 0.0)
        if features.depth_output:
            target["depth"].write(target["depth_clear"])
        if features.aov_steps:
            target["steps"].write(target["steps_clear"])
        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.enable(moderngl.CULL_FACE)
        ctx.front_face = "ccw"
        ctx.cull_face = "front" if back_faces else "back"
        vao.render(moderngl.TRIANGLES)
        out = RenderOutput(color=_read(target["color"], 4))
        if features.depth_output:
            out.depth = _read(target["depth"], 1)[..., 0]
        if features.aov_steps:
            out.steps = _read(target["steps"], 1)[..., 0]
        error = ctx.error
        if error != "GL_NO_ERROR":
            raise GlvolError(f"OpenGL error after rendering: {error}")
        return out


    # ------------------------------------------------------------------ skipping

    def prepare_skipping(self, scene: Scene, features: Features | None = None) -> dict[str, Any]:
        """Bring occupancy and the structures of ``features.skipping`` up to date; return statistics.

        Brick ranges are computed once per volume; occupancy and the
        structures only when the classification (TF table, mode, iso values)
        changes.  Benchmarks time this call after a TF edit.
        """
        features = features_for(scene) if features is None else features
        if features.skipping == "none":
            return {}
        self._upload_volume(scene.volume)
        _, tf_a, tf_b = self._upload_tf(scene, features) if scene.transfer is not None else (None, 0.0, 0.0)
        return self._prepare_skipping(scene, features, (tf_a, tf_b))

    def _prepare_skipping(self, scene: Scene, features: Features, tf_map: tuple[float, float]) -> dict[str, Any]:
        volume = scene.volume
        if volume is not self._ranges_volume or self._ranges is None:
            self._ranges = skipping.brick_ranges(volume.texture_data(), skipping.BRICK, volume.storage.scale)
            self._ranges_volume = volume
            self._occupancy_key = None
        ranges = self._ranges
        if features.mode == "iso":
            values = tuple(iso.value for iso in scene.isos)
            key: tuple = ("iso", values, volume.storage)
            if key != self._occupancy_key:
                occupancy = skipping.iso_occupancy(ranges, values, volume.storage.scale, volume.storage.offset)
        else:
            rule = skipping.RULE_FOR_MODE.get(features.mode)
            if rule is None:
                raise UnsupportedError(
                    f"[render] skipping = {features.skipping!r}: no occupancy rule for mode {features.mode!r}"
                )
            key = (rule, self._tf_key, tf_map)
            if key != self._occupancy_key:
                occupancy = skipping.tf_occupancy(ranges, self._tf_alpha, tf_map, rule)
        if key != self._occupancy_key:
            self._occupancy, self._occupancy_key = occupancy, key
            self._occupancy_version += 1
        kind = features.skipping
        if self._skip_built.get(kind) != self._occupancy_version:
            self._build_structure(kind, scene)
            self._skip_built[kind] = self._occupancy_version
        stats = {"bricks": int(self._occupancy.size), "occupied": int(self._occupancy.sum())}
        stats.update(self._skip.get(kind + "_stats", {}))
        self.last_skipping = stats
        return stats

    def _face_buffer(self, name: str, vertices: np.ndarray, program_name: str) -> None:
        """(Re-)upload face vertices into buffer ``name`` and make its vertex array."""
        old_vao = self._skip.pop(name + "_vao", None)
        if old_vao is not None:
            old_vao.release()
        count = len(vertices)
        self._skip[name + "_count"] = count
        if count == 0:
            return
        data = vertices.astype(np.float32).tobytes()
        vbo = self._skip.get(name + "_vbo")
        if vbo is not None and vbo.size >= len(data):
            vbo.write(data)
        else:
            if vbo is not None:
                vbo.release()
            vbo = self.ctx.buffer(data)
            self._skip[name + "_vbo"] = vbo
        program = self._skip_program(program_name)
        self._skip[name + "_vao"] = self.ctx.vertex_array(
            program, [(vbo, skipping.FACE_FORMAT, *skipping.FACE_ATTRIBUTES)]
        )

    def _build_structure(self, kind: str, scene: Scene) -> None:
        ranges, occupancy = self._ranges, self._occupancy
        spacing = scene.volume.spacing
        if kind == "proxy":
            faces = skipping.boundary_faces(occupancy, ranges, spacing)
            self._face_buffer("proxy", faces, "proxy.frag")
            self._skip["proxy_stats"] = {"faces": len(faces) // 6}
        elif kind == "segments":
            boxes = skipping.occupancy_boxes(skipping.pyramid(occupancy))
            faces = skipping.box_faces(boxes, ranges, spacing)
            self._face_buffer("segments", faces, "segments.frag")
            self._skip["segments_stats"] = {"boxes": len(boxes)}
        elif kind == "hierarchy":
            pyr = skipping.pyramid(occupancy)
            packed, offsets = pyr.packed()
            if pyr.levels > 16:
                raise GlvolError(f"skipping: {pyr.levels} pyramid levels exceed the shader's 16")
            z, y, x = packed.shape[:3]
            tex = self._skip.get("hierarchy_tex")
            if tex is not None and tex.size == (x, y, z):
                tex.write(packed.tobytes(), alignment=1)
            else:
                if tex is not None:
                    tex.release()
                tex = self.ctx.texture3d((x, y, z), 2, packed.tobytes(), alignment=1, dtype="f1")
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
                tex.repeat_x = tex.repeat_y = tex.repeat_z = False
                self._skip["hierarchy_tex"] = tex
            grid = pyr.any[0].shape[::-1]
            self._skip["hierarchy_uniforms"] = {
                "u_levels": pyr.levels,
                "u_level_offset": tuple(offsets) + (0,) * (16 - len(offsets)),
                "u_grid_size": tuple(int(g) for g in grid),
                "u_skip_budget": 4 * int(sum(grid)) + 4 * pyr.levels + 16,
            }
            self._skip["hierarchy_stats"] = {"levels": pyr.levels}
        else:
            raise GlvolError(f"skipping: unknown kind {kind!r}")

    def _skip_program(self, fragment: str) -> moderngl.Program:
        if fragment not in self._skip_programs:
            sources = {"vertex": assemble("faces.vert", Features()), "fragment": assemble(fragment, Features())}
            try:
                self._skip_programs[fragment] = self.ctx.program(
                    vertex_shader=sources["vertex"].text, fragment_shader=sources["fragment"].text
                )
            except moderngl.Error as exc:
                raise ShaderError(describe_compile_error(str(exc), sources, Features())) from None
        return self._skip_programs[fragment]

    def _skipping_target(self, width: int, height: int, kind: str) -> dict[str, Any]:
        """The per-pixel target of the proxy or segment-list pass (one per kind, re-made on resize)."""
        key = (width, height)
        cached = self._skip_targets.get(kind)
        if cached is not None and cached[0] == key:
            return cached[1]
        ctx = self.ctx
        # moderngl re-binds the framebuffer bound before it makes a new one:
        # bind the live render target so that no released one is re-bound.
        self._target["fbo"].use()
        if kind == "proxy":
            tex = ctx.texture((width, height), 4, dtype="f4")
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        else:
            tex = ctx.texture((width, height), 1, dtype="f1")
        target: dict[str, Any] = {"tex": tex, "fbo": ctx.framebuffer(color_attachments=[tex])}
        if kind == "segments":
            target["heads"] = ctx.buffer(reserve=4 * width * height)
            target["heads_tex"] = ctx.texture((width, height), 1, dtype="u4")
            target["heads_tex"].filter = (moderngl.NEAREST, moderngl.NEAREST)
            target["heads_clear"] = np.full(width * height, 0xFFFFFFFF, np.uint32).tobytes()
            target["counter"] = ctx.buffer(reserve=8)
        if cached is not None:
            for obj in cached[1].values():
                if hasattr(obj, "release"):
                    obj.release()
        self._skip_targets[kind] = (key, target)
        return target

    def _skipping_pass(
        self, scene: Scene, features: Features, tf_map: tuple[float, float], camera: dict[str, Any]
    ) -> dict[str, Any]:
        """Per frame: occupancy up to date, then the proxy or segment-list pass; returns uniforms."""
        self._prepare_skipping(scene, features, tf_map)
        kind = features.skipping
        volume = scene.volume
        uniforms: dict[str, Any] = {}
        if kind == "hierarchy":
            uniforms.update(self._skip["hierarchy_uniforms"])
            n = np.array(volume.size_xyz, dtype=np.float64)
            uniforms["u_brick_scale"] = tuple(n / skipping.BRICK)
            uniforms["u_skip_epsilon"] = 1e-3 * min(volume.spacing)
            return uniforms
        width, height = scene.render.width, scene.render.height
        target = self._skipping_target(width, height, kind)
        program = self._skip_program("proxy.frag" if kind == "proxy" else "segments.frag")
        for name, value in camera.items():
            if name in program:
                program[name].value = value
        ctx = self.ctx
        fbo = target["fbo"]
        fbo.use()
        fbo.viewport = (0, 0, width, height)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        vao = self._skip.get(kind + "_vao")
        # The buffer may be larger than this structure (re-used in place): draw only its faces.
        count = self._skip.get(kind + "_count", 0)
        if kind == "proxy":
            big = 3.0e38
            fbo.clear(big, big, big, big)
            if vao is not None:
                ctx.enable(moderngl.BLEND)
                ctx.blend_func = moderngl.ONE, moderngl.ONE
                ctx.blend_equation = moderngl.MIN
                vao.render(moderngl.TRIANGLES, vertices=count)
                ctx.blend_equation = moderngl.FUNC_ADD
                ctx.disable(moderngl.BLEND)
            return uniforms
        # segments: per-pixel linked lists; grow the node buffer until it fits
        ctx.disable(moderngl.BLEND)
        row = SEGMENT_ROW
        if self._segment_capacity == 0:
            self._segment_capacity = max(row, 4 * width * height)
        used = 0
        while True:
            capacity = -(-self._segment_capacity // row) * row
            nodes = self._skip.get("segment_nodes")
            if nodes is None or nodes.size < 16 * capacity:
                for name in ("segment_nodes", "segment_nodes_tex"):
                    old = self._skip.pop(name, None)
                    if old is not None:
                        old.release()
                nodes = ctx.buffer(reserve=16 * capacity)
                nodes_tex = ctx.texture((row, capacity // row), 4, dtype="u4")
                nodes_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
                self._skip["segment_nodes"], self._skip["segment_nodes_tex"] = nodes, nodes_tex
            target["heads"].write(target["heads_clear"])
            target["counter"].write(np.array([0, capacity], np.uint32).tobytes())
            if vao is None:
                break
            target["heads"].bind_to_storage_buffer(0)
            nodes.bind_to_storage_buffer(1)
            target["counter"].bind_to_storage_buffer(2)
            vao.render(moderngl.TRIANGLES, vertices=count)
            ctx.memory_barrier()
            used = int(np.frombuffer(target["counter"].read(4), np.uint32)[0])
            if used <= capacity:
                break
            self._segment_capacity = 1 << (used - 1).bit_length()
        self.last_skipping["segment_nodes"] = used
        # The ray caster reads the lists as textures (lib/segments.glsl says why).
        target["heads_tex"].write(target["heads"])
        if used:
            self._skip["segment_nodes_tex"].write(
                self._skip["segment_nodes"], viewport=(0, 0, row, -(-used // row))
            )
        return uniforms

    def _bind_skipping(self, features: Features) -> None:
        kind = features.skipping
        target = self._skip_targets[kind][1] if kind in self._skip_targets else {}
        if kind == "proxy":
            target["tex"].use(2)
            self._programs[features][0]["u_proxy"].value = 2
        elif kind == "hierarchy":
            self._skip["hierarchy_tex"].use(3)
            self._programs[features][0]["u_occupancy"].value = 3
        elif kind == "segments":
            program = self._programs[features][0]
            target["heads_tex"].use(4)
            self._skip["segment_nodes_tex"].use(5)
            program["u_segment_heads"].value = 4
            program["u_segment_nodes"].value = 5

    def _release_skipping(self) -> None:
        targets = [obj for _, target in self._skip_targets.values() for obj in target.values()]
        for obj in list(self._skip.values()) + targets + list(self._skip_programs.values()):
            if hasattr(obj, "release"):
                obj.release()
        self._skip.clear()
        self._skip_targets.clear()
        self._skip_programs.clear()
        self._skip_built.clear()


def _read(texture: moderngl.Texture, components: int) -> np.ndarray:
    """Read a float texture; the one place where GL's bottom-up rows are flipped."""
    width, height = texture.size
    pixels = np.frombuffer(texture.read(), dtype=np.float32).reshape(height, width, components)
    return np.ascontiguousarray(pixels[::-1])


def camera_uniforms(scene: Scene) -> tuple[dict[str, Any], bool]:
    """Camera, box and rasterization uniforms (float64 maths, float32 upload).

    Also decides which box faces to rasterize: front faces when every ray
    starts outside the box, else back faces (camera inside or on the box,
    orthographic image plane cutting it); returns ``(uniforms, back_faces)``.
    """
    cam = scene.camera
    width, height = scene.render.width, scene.render.height
    aspect = width / height
    f, r, t = cam.basis()
    q, z0 = cam.centre_plane()
    half = 0.5 * scene.volume.extent
    diag = float(np.linalg.norm(2 * half))
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    eye = np.asarray(cam.eye)
    depths = (corners - eye) @ f
    far = float(depths.max()) + diag
    if cam.projection == "orthographic":
        nearest = float(depths.min())
        back_faces = nearest <= 1e-6 * diag
        near = 0.5 * nearest if not back_faces else 0.0
        near = min(near, far * 0.5)
    else:
        distance = float(np.linalg.norm(np.maximum(np.abs(eye) - half, 0.0)))
        back_faces = distance <= 1e-6 * diag
        tan_half = math.tan(math.radians(cam.fov) / 2)
        cos_corner = 1.0 / math.sqrt(1.0 + tan_half**2 * (1.0 + aspect**2))
        near = 1e-6 * diag if back_faces else 0.5 * distance * cos_corner
        far = max(far, near * 4.0)
    view_projection = cam.view_projection(aspect, near, far)
    return {
        "u_view_projection": tuple(view_projection.T.astype(np.float32).ravel()),
        "u_box_half": tuple(half),
        "u_cam_q": tuple(q),
        "u_cam_f": tuple(f),
        "u_cam_r": tuple(r),
        "u_cam_t": tuple(t),
        "u_cam_z0": z0,
        "u_tan_half_fov": math.tan(math.radians(cam.fov) / 2),
        "u_ortho_half_height": 0.5 * cam.ortho_height,
        "u_orthographic": int(cam.projection == "orthographic"),
        "u_aspect": aspect,
        "u_viewport": (float(width), float(height)),
    }, back_faces


def render(scene: Scene, depth: bool = False, backend: str = "egl") -> Any:
    """One-shot convenience: make a renderer, render, release."""
    with Renderer(backend) as renderer:
        return renderer.render(scene, depth=depth)


