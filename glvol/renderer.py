"""The GPU renderer: owns the GL programs, textures and framebuffers of one context.

``Renderer`` creates (and then owns) a headless context unless it is handed
one, in which case it never releases it.  Uploads are cached: the volume by
identity (volumes are read-only), the TF table by its content; a program per
:class:`~glvol.features.Features`.  ``release()`` frees everything it
created and is safe to call twice.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import moderngl
import numpy as np

from . import cubic, preintegration, skipping
from . import iso as iso_params
from .context import HeadlessContext, create_context
from .errors import GlvolError, ShaderError, UnsupportedError, VolumeError
from .features import Features, auto_skipping_kind, features_for
from .scene import MeshSpec, Scene
from .shaders import Source, assemble, describe_compile_error
from .transfer import step_optical_depth_row
from .volume import Volume

# Nodes of the per-pixel segment lists per texture row (lib/segments.glsl).
SEGMENT_ROW = 4096
# First texture unit of empty-space skipping (0-4 are the volume, mesh and
# light volume).
SKIP_UNIT = 8
# Image unit the TF table is read through (lib/transfer.glsl: imageLoad is
# cheaper than texelFetch on llvmpipe); unit 0 is the light volume's output.
TF_IMAGE_UNIT = 1
PREINT_IMAGE_UNIT = 2  # the pre-integration table, likewise
HIERARCHY_IMAGE_UNIT = 3  # the skipping pyramid (lib/hierarchy.glsl), read in the ray loop
HIERARCHY_BOUND_IMAGE_UNIT = 4  # its per-node value bounds (mip, minip: skipping.value_pyramid)


# Auxiliary outputs: components and the value a pixel without a sample keeps.
_AUX_OUTPUTS = {"depth": (1, np.inf), "steps": (1, 0.0), "normal": (4, 0.0)}


@dataclass
class RenderOutput:
    """Everything one render produced, as numpy arrays with row 0 at the top.

    color : (H, W, 4) float32 premultiplied linear RGBA
    depth : (H, W) float32 world distance from the ray origin, +inf = none
    steps : (H, W) float32 samples taken per pixel (AOV ``steps``)
    normal : (H, W, 3) float32 iso normal at the first hit, 0 where none (AOV ``normal``)
    """

    color: np.ndarray
    depth: np.ndarray | None = None
    steps: np.ndarray | None = None
    normal: np.ndarray | None = None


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
        self.make_current()
        self._box_vbo = ctx.buffer(corners.tobytes())
        self._box_ibo = ctx.buffer(triangles.tobytes())
        self._programs: dict[Features, tuple[moderngl.Program, moderngl.VertexArray]] = {}
        self._sources: dict[Features, dict[str, Source]] = {}
        self._volume: Volume | None = None
        self._volume_texture: moderngl.Texture3D | None = None
        self._tf_key: tuple | None = None
        self._tf_texture: moderngl.Texture | None = None
        # filter "cubic": the B-spline coefficients of one volume (float32)
        self._coeff_volume: Volume | None = None
        self._coeff_texture: moderngl.Texture3D | None = None
        # [render] preintegrated: the 2D table for the current TF and step
        self._preint_key: tuple | None = None
        self._preint_texture: moderngl.Texture | None = None
        self.last_preintegration_ms: float | None = None  # time of the last table rebuild
        # Render target: textures of one image size, a framebuffer per output set.
        self._target_size: tuple[int, int] | None = None
        self._target_objects: dict[str, Any] = {}
        self._target_fbos: dict[tuple[str, ...], moderngl.Framebuffer] = {}
        self._target: dict[str, Any] = {}
        self._lipschitz: tuple[Volume, np.ndarray] | None = None
        self._shadow_programs: dict[Features, moderngl.ComputeShader] = {}
        self._shadow_key: tuple | None = None
        self._shadow_texture: moderngl.Texture3D | None = None
        self._mesh_program: moderngl.Program | None = None
        self._meshes: dict[tuple, tuple[moderngl.Buffer, moderngl.Buffer, moderngl.VertexArray, np.ndarray]] = {}
        self._mesh_target_key: tuple | None = None
        self._mesh_target: dict[str, Any] = {}
        self._tf_alpha: np.ndarray | None = None
        # Empty-space skipping (glvol/skipping.py): brick ranges per volume,
        # occupancy per classification, structures per kind and occupancy version.
        self._ranges_key: tuple | None = None  # (volume, reconstruction kind) of _ranges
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

    def make_current(self) -> None:
        """Make this renderer's context current and leave it so.

        Several contexts (EGL, OSMesa, a window) may live in one process.
        moderngl's ``with ctx:`` restores the previous context on exit and
        does not nest, so glvol makes its context current at each entry point
        instead of scoping it.
        """
        self.ctx.__enter__()

    def release(self) -> None:
        """Release every GL object this renderer made, and its context if it owns it."""
        if self._released:
            return
        self._released = True
        self.make_current()
        self._release_objects()
        if self._owned is not None:
            self._owned.release()

    def _release_objects(self) -> None:
        for program, vao in self._programs.values():
            vao.release()
            program.release()
        self._programs.clear()
        for vbo, ibo, vao, _ in self._meshes.values():
            vao.release()
            vbo.release()
            ibo.release()
        self._meshes.clear()
        for compute in self._shadow_programs.values():
            compute.release()
        self._shadow_programs.clear()
        if self._shadow_texture is not None:
            self._shadow_texture.release()
            self._shadow_texture = None
        if self._mesh_program is not None:
            self._mesh_program.release()
            self._mesh_program = None
        self._release_mesh_target()
        self._release_target()
        self._release_skipping()
        for obj in (self._volume_texture, self._tf_texture, self._coeff_texture, self._preint_texture,
                    self._box_vbo, self._box_ibo):
            if obj is not None:
                obj.release()
        self._volume_texture = self._tf_texture = self._coeff_texture = self._preint_texture = None
        self._volume = self._coeff_volume = None
        self._lipschitz = None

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
            self.make_current()
            try:
                program = self.ctx.program(
                    vertex_shader=sources["vertex"].text, fragment_shader=sources["fragment"].text
                )
            except moderngl.Error as exc:
                raise ShaderError(describe_compile_error(str(exc), sources, features)) from None
            if features.mesh:  # a screen-filling triangle from vertex ids alone
                vao = self.ctx.vertex_array(program, [])
            else:
                vao = self.ctx.vertex_array(
                    program, [(self._box_vbo, "3f", "in_corner")], index_buffer=self._box_ibo
                )
            self._programs[features] = (program, vao)
        return self._programs[features]

    def gl_objects(self) -> list[Any]:
        """Every GL object this renderer holds right now (for leak checks).

        Found by walking the renderer's attributes (and the glvol helper
        objects, dicts and tuples they hold), so new caches cannot be missed.
        """
        kinds = tuple(getattr(moderngl, name) for name in (
            "Buffer", "Texture", "Texture3D", "TextureArray", "TextureCube", "Program", "VertexArray",
            "Framebuffer", "Renderbuffer", "ComputeShader", "Sampler", "Query") if hasattr(moderngl, name))
        found: list[Any] = []
        seen: set[int] = set()

        def visit(value: Any) -> None:
            if id(value) in seen:
                return
            seen.add(id(value))
            if isinstance(value, kinds):
                found.append(value)
            elif isinstance(value, dict):
                for item in value.values():
                    visit(item)
            elif isinstance(value, (list, tuple)):
                for item in value:
                    visit(item)
            elif type(value).__module__.startswith("glvol") and hasattr(value, "__dict__"):
                for item in vars(value).values():
                    visit(item)

        for name, value in vars(self).items():
            if name not in ("ctx", "_owned"):
                visit(value)
        return found

    @property
    def program_count(self) -> int:
        return len(self._programs)

    # ------------------------------------------------------------------ uploads

    def _check_size(self, volume: Volume) -> None:
        for axis, n in zip("xyz", volume.size_xyz, strict=True):
            if n > self.max_3d_texture_size:
                raise VolumeError(
                    f"{volume.name}: {n} voxels along {axis} exceed GL_MAX_3D_TEXTURE_SIZE "
                    f"= {self.max_3d_texture_size} of this GL implementation"
                )

    def _texture3d(self, current: moderngl.Texture3D | None, size: tuple[int, int, int], components: int,
                   data: np.ndarray, dtype: str, filter: int) -> moderngl.Texture3D:
        """``data`` in ``current`` if its size and format match (written in place), else in a
        new clamp-to-edge texture that replaces it."""
        if current is not None and current.size == size and current.components == components \
                and current.dtype == dtype:
            if data is not None:
                current.write(np.ascontiguousarray(data), alignment=1)
            return current
        if current is not None:
            current.release()
        tex = self.ctx.texture3d(size, components, None if data is None else np.ascontiguousarray(data),
                                 alignment=1, dtype=dtype)
        tex.repeat_x = tex.repeat_y = tex.repeat_z = False
        tex.filter = (filter, filter)
        return tex

    def _upload_volume(self, volume: Volume) -> moderngl.Texture3D:
        if volume is self._volume and self._volume_texture is not None:
            return self._volume_texture
        self._check_size(volume)
        nx, ny, nz = volume.size_xyz
        storage = volume.storage
        # the filter is set per frame from the features
        tex = self._texture3d(self._volume_texture, (nx, ny, nz), 1, None, storage.moderngl_dtype, moderngl.LINEAR)
        volume.write_texture(tex)
        self._volume_texture = tex
        self._volume = volume
        return tex

    def _upload_coefficients(self, volume: Volume) -> moderngl.Texture3D:
        """The float32 B-spline coefficient texture of ``volume`` (filter ``cubic``)."""
        if volume is self._coeff_volume and self._coeff_texture is not None:
            return self._coeff_texture
        self._check_size(volume)
        data = cubic.texture_coefficients(volume)
        nx, ny, nz = volume.size_xyz
        # clamp to edge is the prefilter's boundary convention too
        tex = self._texture3d(self._coeff_texture, (nx, ny, nz), 1, data, "f4", moderngl.LINEAR)
        self._coeff_texture = tex
        self._coeff_volume = volume
        return tex

    def _upload_preintegration(self, scene: Scene, features: Features) -> tuple[moderngl.Texture, float, float]:
        """The pre-integrated table for the scene's TF and step, rebuilt when either changes."""
        tf = scene.transfer
        n = preintegration.resolution_for(scene.render.tf_resolution)
        ratio = scene.world_step / scene.reference_length if features.opacity_correction else 1.0
        log = features.accumulation == "log"
        key = (tf.points, tf.reference_step, n, ratio, log)
        if key != self._preint_key or self._preint_texture is None:
            start = time.perf_counter()
            table = preintegration.gpu_table(tf, n, ratio, optical_depth=log)
            self.last_preintegration_ms = (time.perf_counter() - start) * 1e3
            tex = self._preint_texture
            if tex is not None and tex.size == (n, n):
                tex.write(table.tobytes())
            else:
                if tex is not None:
                    tex.release()
                tex = self.ctx.texture((n, n), 4, table.tobytes(), dtype="f4")
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)  # interpolated in the shader
                self._preint_texture = tex
            self._preint_key = key
        # texel value -> data units -> table index, as one multiply-add
        storage = scene.volume.storage
        v0, v1 = tf.value_range
        scale = (n - 1) / (v1 - v0)
        return self._preint_texture, storage.scale * scale, (storage.offset - v0) * scale

    def _upload_tf(self, scene: Scene, features: Features) -> tuple[moderngl.Texture, float, float]:
        tf = scene.transfer
        resolution = scene.render.tf_resolution
        ratio = scene.world_step / scene.reference_length if features.opacity_correction else None
        log = features.accumulation == "log"
        key = (tf.points, tf.reference_step, resolution, ratio, log)
        if key != self._tf_key or self._tf_texture is None:
            # Row 0: r, g, b, alpha (or tau with log accumulation); row 1: the
            # step's optical depth in .r (lib/transfer.glsl, tf_step_optical_depth).
            table = np.zeros((2, resolution, 4), np.float32)
            table[0] = tf.table(resolution, step_ratio=ratio, optical_depth=log)
            table[1, :, 0] = step_optical_depth_row(tf, resolution, ratio)
            self._tf_alpha = table[0, :, 3].copy()  # what skipping's occupancy is read from
            texture = self._tf_texture
            if texture is not None and texture.width == resolution:
                texture.write(table.tobytes())
            else:
                if texture is not None:
                    texture.release()
                self._tf_texture = self.ctx.texture((resolution, 2), 4, table.tobytes(), dtype="f4")
                self._tf_texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._tf_key = key
        # texel value -> data units -> table index, as one multiply-add
        storage = scene.volume.storage
        v0, v1 = tf.value_range
        scale = (resolution - 1) / (v1 - v0)
        return self._tf_texture, storage.scale * scale, (storage.offset - v0) * scale

    def _release_target(self) -> None:
        _release_all(self._target_objects)
        _release_all(self._target_fbos)
        self._target_objects = {}
        self._target_fbos = {}
        self._target_size = None
        self._target = {}

    def _render_target(self, width: int, height: int, features: Features) -> dict[str, Any]:
        """The colour texture, the requested auxiliary outputs and a framebuffer for them.

        Textures are kept per image size and shared by the framebuffers of
        every output combination used at that size, so alternating outputs
        (depth on/off) creates nothing; a new size replaces them all.
        """
        ctx = self.ctx
        size = (width, height)
        wanted = tuple(name for name, on in (
            ("depth", features.depth_output), ("steps", features.aov_steps), ("normal", features.aov_normal)) if on)
        old: dict[str, Any] = {}
        if size != self._target_size:
            old = {**self._target_objects, **{f"fbo {k}": v for k, v in self._target_fbos.items()}}
            self._target_objects = {"color": ctx.texture(size, 4, dtype="f4")}
            self._target_fbos = {}
            self._target_size = size
        objects = self._target_objects
        pixels = width * height
        for name in wanted:
            if name not in objects:
                components, fill = _AUX_OUTPUTS[name]
                objects[name] = ctx.texture(size, components, dtype="f4")
                objects[name + "_clear"] = ctx.buffer(np.full(pixels * components, fill, np.float32).tobytes())
        if wanted not in self._target_fbos:
            self._target_fbos[wanted] = ctx.framebuffer(
                color_attachments=[objects["color"], *(objects[name] for name in wanted)]
            )
        fbo = self._target_fbos[wanted]
        # Release replaced objects only now, with the new framebuffer bound:
        # moderngl re-binds the previously bound framebuffer after creating
        # one, and that must still exist.
        fbo.use()
        _release_all(old)
        self._target = {**{k: objects[k] for k in ("color", *wanted, *(n + "_clear" for n in wanted))}, "fbo": fbo}
        return self._target

    # ------------------------------------------------------------------ light volume

    def forget_light_volume(self) -> None:
        """Make the next shadow-volume render recompute it (benchmarks time the pass)."""
        self._shadow_key = None

    def _light_volume(self, scene: Scene, features: Features, volume_tex: moderngl.Texture3D,
                      tf_tex: moderngl.Texture, uniforms: dict[str, Any]) -> moderngl.Texture3D:
        """T_light at every voxel centre (``shadow_volume.comp``), recomputed only when
        the volume, TF, light, step, filter or clip planes change."""
        planes = scene.clip_plane_array()
        key = (id(scene.volume), self._tf_key, uniforms["u_shadow_light"], scene.world_step,
               features.filter, features.opacity_correction, planes.tobytes())
        size = scene.volume.size_xyz
        tex = self._shadow_texture
        if key == self._shadow_key and tex is not None and scene.volume is self._volume:
            return tex
        compute_features = Features(filter=features.filter, opacity_correction=features.opacity_correction,
                                    clip_planes=len(planes), shadows=True)
        compute = self._shadow_programs.get(compute_features)
        if compute is None:
            source = assemble("shadow_volume.comp", compute_features)
            try:
                compute = self.ctx.compute_shader(source.text)
            except moderngl.Error as exc:
                raise ShaderError(describe_compile_error(str(exc), {"compute": source}, compute_features)) from None
            self._shadow_programs[compute_features] = compute
        if tex is None or tex.size != tuple(size):
            if tex is not None:
                tex.release()
            tex = self.ctx.texture3d(tuple(size), 1, dtype="f4")
            tex.repeat_x = tex.repeat_y = tex.repeat_z = False
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            self._shadow_texture = tex
        for name, value in uniforms.items():
            if name in compute:
                _set_uniform(compute[name], value)
        _write_clip_planes(compute, scene, len(planes))
        volume_tex.use(0)
        tf_tex.bind_to_image(TF_IMAGE_UNIT, read=True, write=False)
        tex.bind_to_image(0, read=False, write=True)
        nx, ny, nz = size
        compute.run(-(-nx // 4), -(-ny // 4), -(-nz // 4))
        self.ctx.memory_barrier()
        self._shadow_key = key
        return tex

    # ------------------------------------------------------------------ meshes

    def _mesh_vao(self, spec: MeshSpec) -> tuple[moderngl.VertexArray, np.ndarray]:
        """GL buffers of one mesh, cached by file (and its mtime) and transform."""
        from .mesh import load_mesh

        key = (str(spec.path), spec.path.stat().st_mtime_ns, spec.transform)
        if key not in self._meshes:
            vertices, faces = load_mesh(spec)
            if self._mesh_program is None:
                from .features import Features

                vert, frag = assemble("mesh.vert", Features()), assemble("mesh.frag", Features())
                try:
                    self._mesh_program = self.ctx.program(vertex_shader=vert.text, fragment_shader=frag.text)
                except moderngl.Error as exc:
                    raise ShaderError(
                        describe_compile_error(str(exc), {"vertex": vert, "fragment": frag}, Features())
                    ) from None
            vbo = self.ctx.buffer(vertices.astype(np.float32).tobytes())
            ibo = self.ctx.buffer(faces.astype(np.int32).tobytes())
            vao = self.ctx.vertex_array(self._mesh_program, [(vbo, "3f", "in_position")], index_buffer=ibo)
            self._meshes[key] = (vbo, ibo, vao, vertices)
        _, _, vao, vertices = self._meshes[key]
        return vao, vertices

    def _release_mesh_target(self) -> None:
        for obj in self._mesh_target.values():
            if obj is not None and hasattr(obj, "release"):
                obj.release()
        self._mesh_target = {}
        self._mesh_target_key = None

    def _mesh_pass(self, scene: Scene) -> tuple[moderngl.Texture, moderngl.Texture]:
        """Rasterize every mesh with the scene's camera: (colour, s) textures.

        ``s`` is the ray parameter of the nearest hit (``t = t_offset + s``,
        ``lib/camera.glsl``), ``BIG`` where no mesh covers the pixel; the
        colour is premultiplied with alpha 1 on a mesh, 0 elsewhere.
        """
        width, height = scene.render.width, scene.render.height
        ctx = self.ctx
        meshes = [(spec, *self._mesh_vao(spec)) for spec in scene.meshes]
        key = (width, height)
        if key != self._mesh_target_key:
            target: dict[str, Any] = {
                "color": ctx.texture((width, height), 4, dtype="f4"),
                "s": ctx.texture((width, height), 1, dtype="f4"),
                "depth": ctx.depth_renderbuffer((width, height)),
                "s_clear": ctx.buffer(np.full(width * height, 3.0e38, np.float32).tobytes()),
            }
            for name in ("color", "s"):
                target[name].filter = (moderngl.NEAREST, moderngl.NEAREST)
            target["fbo"] = ctx.framebuffer(
                color_attachments=[target["color"], target["s"]], depth_attachment=target["depth"]
            )
            self._release_mesh_target()
            target["fbo"].use()  # moderngl re-binds its last framebuffer: keep that one alive
            self._mesh_target, self._mesh_target_key = target, key
        target = self._mesh_target
        cam = scene.camera
        f, _, _ = cam.basis()
        eye = np.asarray(cam.eye)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        points = np.concatenate([corners * 0.5 * scene.volume.extent] + [v for _, _, v in meshes])
        depths = (points - eye) @ f
        far = max(float(depths.max()) * 1.01, 1e-6) + 1e-3 * float(np.ptp(depths) + 1.0)
        if cam.projection == "orthographic":
            near = 0.0
        else:
            ahead = depths[depths > 0]
            near = max(0.5 * float(ahead.min()) if ahead.size else 1e-3, far * 1e-6)
        view_projection = cam.view_projection(width / height, near, far)
        uniforms, _ = camera_uniforms(scene)
        uniforms["u_view_projection"] = tuple(view_projection.T.astype(np.float32).ravel())
        uniforms["u_light_travel"] = tuple(scene.light_direction())
        program = self._mesh_program
        assert program is not None
        for name, value in uniforms.items():
            if name in program:
                _set_uniform(program[name], value)
        fbo = target["fbo"]
        fbo.use()
        fbo.viewport = (0, 0, width, height)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        target["s"].write(target["s_clear"])
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        for spec, vao, _ in meshes:
            if "u_mesh_rgb" in program:
                program["u_mesh_rgb"].value = spec.color
            if "u_mesh_shading" in program:
                program["u_mesh_shading"].value = int(spec.shading)
            vao.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.DEPTH_TEST)
        return target["color"], target["s"]

    # ------------------------------------------------------------------ rendering

    def check_supported(self, scene: Scene, features: Features) -> None:
        """Raise :class:`UnsupportedError` for combinations this build cannot render."""
        settings = scene.render
        if settings.preintegrated and (settings.shading or settings.shadows or settings.occlusion):
            raise UnsupportedError(
                "[render] preintegrated = true with shading, shadows or occlusion is not implemented yet"
            )
        if settings.accumulation == "log" and (settings.shadows or settings.occlusion):
            raise UnsupportedError(
                "[render] accumulation = \"log\" with shadows or occlusion is not implemented yet"
            )
        if settings.shading and features.mode not in ("dvr", "iso"):
            raise UnsupportedError(
                f"[render] shading = true: applies to mode dvr (iso is always shaded), not {features.mode!r}"
            )
        if features.aov_normal and features.mode != "iso":
            raise UnsupportedError(f"[render] aov \"normal\": only mode iso has normals, not {features.mode!r}")
        for flag in ("shadows", "occlusion"):
            if getattr(settings, flag) and features.mode != "dvr":
                raise UnsupportedError(f"[render] {flag} = true: implemented for mode \"dvr\" only")
        if features.skipping != "none" and features.mode == "average":
            raise UnsupportedError(
                f"[render] skipping = {features.skipping!r} is not exact for mode 'average' "
                "(every sample is part of the mean); use 'none' or 'auto'"
            )
        if features.skipping != "none" and features.preintegrated:
            raise UnsupportedError(
                f"[render] skipping = {features.skipping!r} with preintegrated = true is not implemented "
                "(a piece after a skipped gap would pair with the sample before the gap); use 'none' or 'auto'"
            )
        if len(scene.all_clip_planes) > features.clip_planes:
            raise GlvolError(
                f"features: clip_planes = {features.clip_planes} but the scene has {len(scene.all_clip_planes)}"
            )
        if bool(scene.meshes) != features.mesh:
            raise GlvolError(f"features: mesh = {features.mesh} but the scene has {len(scene.meshes)} meshes")

    def render(self, scene: Scene, depth: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Render ``scene``.

        Returns the (H, W, 4) float32 premultiplied linear RGBA image, row 0
        at the top; with ``depth=True`` also the (H, W) depth image.
        """
        out = self.render_outputs(scene, depth=depth)
        return (out.color, out.depth) if depth else out.color  # type: ignore[return-value]

    def render_outputs(self, scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = ()) -> RenderOutput:
        """Render ``scene`` and return every requested output (see :class:`RenderOutput`)."""
        return self.render_features(scene, self.features_for(scene, depth=depth, aov=aov))

    def features_for(self, scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = ()) -> Features:
        """:func:`glvol.features.features_for`, with ``skipping = "auto"``
        resolved on this volume's occupancy (:func:`features.auto_skipping_kind`)."""
        features = features_for(scene, depth=depth, aov=aov)
        if scene.render.skipping == "auto" and features.skipping != "none":
            fraction = self.occupied_fraction(scene, features)
            features = dataclasses.replace(features, skipping=auto_skipping_kind(fraction))
        return features

    def occupied_fraction(self, scene: Scene, features: Features) -> float:
        """Fraction of the volume's bricks that ``features``' classification occupies."""
        self._enter()
        _, tf_a, tf_b = self._upload_tf(scene, features) if scene.transfer is not None else (None, 0.0, 0.0)
        occupancy = self._update_occupancy(scene, features, (tf_a, tf_b))
        return float(occupancy.mean())

    def render_features(self, scene: Scene, features: Features) -> RenderOutput:
        """Render with an explicit feature set (benchmarks use this for variants)."""
        self._enter()
        return self._render(scene, features)

    def _enter(self) -> None:
        """Every public entry that touches GL: refuse after release(), make the context current."""
        if self._released:
            raise GlvolError("renderer: used after release()")
        self.make_current()

    def _render(self, scene: Scene, features: Features) -> RenderOutput:
        if not features.mode.startswith("ceiling"):
            self.check_supported(scene, features)
        settings = scene.render
        width, height = settings.width, settings.height
        if max(width, height) > self.max_2d_texture_size:
            raise GlvolError(
                f"[render] width/height: {width}x{height} exceeds GL_MAX_TEXTURE_SIZE = {self.max_2d_texture_size}"
            )
        program, vao = self.program(features)
        self.last_features = features
        if features.filter == "cubic":
            volume_tex = self._upload_coefficients(scene.volume)
        else:
            volume_tex = self._upload_volume(scene.volume)
            volume_tex.filter = (
                (moderngl.LINEAR, moderngl.LINEAR) if features.filter in ("linear", "catmull-rom")
                else (moderngl.NEAREST, moderngl.NEAREST)
            )
        if scene.transfer is not None:
            tf_tex, tf_a, tf_b = self._upload_tf(scene, features)
        else:  # mode iso without [transfer]: the shader never looks the TF up
            tf_tex, tf_a, tf_b = None, 0.0, 0.0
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
            u_tf_last=settings.tf_resolution - 1,
            u_step=scene.world_step,
            u_inv_step=1.0 / scene.world_step,
            u_min_transmittance=1.0 - settings.termination,
            u_background=settings.background or (0.0, 0.0, 0.0),
            u_volume=0,
            u_tf=TF_IMAGE_UNIT,
            u_preint=PREINT_IMAGE_UNIT,
            u_shadow_light=tuple(scene.light_direction()),
            u_occlusion_radius=settings.occlusion_radius * min(scene.volume.spacing),
            u_effects=(int(settings.shadows) * 1) | (int(settings.occlusion) * 2),  # EFFECT_* bits
            u_clip_count=len(scene.all_clip_planes),
            u_mesh_color=2,
            u_mesh_s=3,
        )
        if features.preintegrated:
            preint_tex, pa, pb = self._upload_preintegration(scene, features)
            uniforms["u_preint_map"] = (pa, pb)
            uniforms["u_preint_last"] = preint_tex.width - 1
            preint_tex.bind_to_image(PREINT_IMAGE_UNIT, read=True, write=False)
        uniforms.update(self._shading_uniforms(scene, features))
        for name, value in uniforms.items():
            if name in program:
                _set_uniform(program[name], value)
        _write_clip_planes(program, scene, features.clip_planes)
        if features.shadow_volume:
            self._light_volume(scene, features, volume_tex, tf_tex, uniforms).use(4)
            program["u_shadow_volume"].value = 4
        volume_tex.use(0)
        if tf_tex is not None:
            tf_tex.bind_to_image(TF_IMAGE_UNIT, read=True, write=False)
        if features.mesh:
            mesh_color, mesh_s = self._mesh_pass(scene)
            mesh_color.use(2)
            mesh_s.use(3)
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
        if features.aov_normal:
            target["normal"].write(target["normal_clear"])
        ctx = self.ctx
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        ctx.enable(moderngl.CULL_FACE)
        ctx.front_face = "ccw"
        ctx.cull_face = "front" if back_faces else "back"
        if features.mesh:
            ctx.disable(moderngl.CULL_FACE)
            vao.render(moderngl.TRIANGLES, vertices=3)
        else:
            vao.render(moderngl.TRIANGLES)
        out = RenderOutput(color=_read(target["color"], 4))
        if features.depth_output:
            out.depth = _read(target["depth"], 1)[..., 0]
        if features.aov_steps:
            out.steps = _read(target["steps"], 1)[..., 0]
        if features.aov_normal:
            out.normal = _read(target["normal"], 4)[..., :3]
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
        self._enter()
        self._upload_volume(scene.volume)
        _, tf_a, tf_b = self._upload_tf(scene, features) if scene.transfer is not None else (None, 0.0, 0.0)
        return self._prepare_skipping(scene, features, (tf_a, tf_b))

    def _prepare_skipping(self, scene: Scene, features: Features, tf_map: tuple[float, float]) -> dict[str, Any]:
        self._update_occupancy(scene, features, tf_map)
        kind = features.skipping
        if self._skip_built.get(kind) != self._occupancy_version:
            self._build_structure(kind, scene)
            self._skip_built[kind] = self._occupancy_version
        stats = {"bricks": int(self._occupancy.size), "occupied": int(self._occupancy.sum())}
        stats.update(self._skip.get(kind + "_stats", {}))
        self.last_skipping = stats
        return stats

    def _update_occupancy(self, scene: Scene, features: Features, tf_map: tuple[float, float]) -> np.ndarray:
        """Brick ranges (once per volume and kernel) and occupancy (once per classification)."""
        volume = scene.volume
        ranges_key = (volume, skipping.RANGE_KIND[features.filter])
        if ranges_key != self._ranges_key or self._ranges is None:
            self._ranges = skipping.reconstruction_ranges(volume, features.filter)
            self._ranges_key = ranges_key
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
        return self._occupancy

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
            boxes = skipping.occupancy_boxes(occupancy)
            faces = skipping.box_faces(boxes, ranges, spacing)
            self._face_buffer("segments", faces, "segments.frag")
            self._skip["segments_stats"] = {"boxes": len(boxes)}
        elif kind == "hierarchy":
            pyr = skipping.pyramid(occupancy)
            packed, offsets = pyr.packed()
            if pyr.levels > 16:
                raise GlvolError(f"skipping: {pyr.levels} pyramid levels exceed the shader's 16")
            z, y, x = packed.shape[:3]
            self._skip["hierarchy_tex"] = self._texture3d(
                self._skip.get("hierarchy_tex"), (x, y, z), 2, packed, "f1", moderngl.NEAREST)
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
            target["tex"].use(SKIP_UNIT)
            self._programs[features][0]["u_proxy"].value = SKIP_UNIT
        elif kind == "hierarchy":
            self._skip["hierarchy_tex"].bind_to_image(HIERARCHY_IMAGE_UNIT, read=True, write=False)
            self._programs[features][0]["u_occupancy"].value = HIERARCHY_IMAGE_UNIT
            if features.mode in skipping.VALUE_SIGN:
                self._hierarchy_bounds(features).bind_to_image(HIERARCHY_BOUND_IMAGE_UNIT, read=True, write=False)
                self._programs[features][0]["u_node_bound"].value = HIERARCHY_BOUND_IMAGE_UNIT
        elif kind == "segments":
            program = self._programs[features][0]
            target["heads_tex"].use(SKIP_UNIT)
            self._skip["segment_nodes_tex"].use(SKIP_UNIT + 1)
            program["u_segment_heads"].value = SKIP_UNIT
            program["u_segment_nodes"].value = SKIP_UNIT + 1

    def _hierarchy_bounds(self, features: Features) -> moderngl.Texture3D:
        """The pyramid's value bounds (skipping.value_pyramid), once per brick ranges, mode and tie rule."""
        exact_ties = features.filter in skipping.EXACT_TIE_FILTERS
        key = (self._ranges_key, features.mode, exact_ties)
        if self._skip.get("hierarchy_bound_key") != key:
            bounds = skipping.value_pyramid(self._ranges, features.mode, exact_ties=exact_ties)
            z, y, x = bounds.shape[:3]
            self._skip["hierarchy_bound_tex"] = self._texture3d(
                self._skip.get("hierarchy_bound_tex"), (x, y, z), 2, bounds, "f4", moderngl.NEAREST)
            self._skip["hierarchy_bound_key"] = key
        return self._skip["hierarchy_bound_tex"]

    def _release_skipping(self) -> None:
        targets = [obj for _, target in self._skip_targets.values() for obj in target.values()]
        for obj in list(self._skip.values()) + targets + list(self._skip_programs.values()):
            if hasattr(obj, "release"):
                obj.release()
        self._skip.clear()
        self._skip_targets.clear()
        self._skip_programs.clear()
        self._skip_built.clear()

    def _shading_uniforms(self, scene: Scene, features: Features) -> dict[str, Any]:
        """Iso values, lights, gradient and adaptive-sampling uniforms (see glvol.iso)."""
        volume = scene.volume
        out: dict[str, Any] = {
            "u_spacing": tuple(volume.spacing),
            "u_gradient_epsilon": iso_params.gradient_epsilon(volume),
            "u_shading_gradient": iso_params.shading_gradient(volume),
        }
        if features.num_lights:
            lights = iso_params.scene_lights(scene)
            out["u_light_dir"] = lights.direction
            out["u_light_color"] = lights.color
        if features.mode == "iso":
            out["u_iso_value"] = iso_params.iso_texel_values(scene)
            out["u_iso_color"] = np.array([iso.color for iso in scene.isos])
            out["u_iso_opacity"] = np.array([iso.opacity for iso in scene.isos])
            out["u_refine"] = scene.render.refine
        if features.adaptive:
            if self._lipschitz is None or self._lipschitz[0] is not volume:
                self._lipschitz = (volume, iso_params.lipschitz_bounds(volume))
            out["u_lipschitz"] = tuple(self._lipschitz[1])
            out["u_adaptive_min_step"] = min(iso_params.ADAPTIVE_MIN_STEP * min(volume.spacing), scene.world_step)
        return out


def _set_uniform(member: Any, value: Any) -> None:
    """Set one uniform; numpy arrays (uniform arrays) are written as float32 bytes."""
    if isinstance(value, np.ndarray):
        member.write(value.astype(np.float32).tobytes())
    else:
        member.value = value


def _write_clip_planes(program: Any, scene: Scene, count: int) -> None:
    """Upload ``u_clip_planes`` (``count`` rows, the scene's planes then padding)."""
    if count > 0 and "u_clip_planes" in program:
        planes = scene.clip_plane_array(count).astype(np.float32)
        member = program["u_clip_planes"]
        member.write(planes[: max(member.array_length, 1)].tobytes())


def _release_all(objects: dict[str, Any]) -> None:
    for obj in objects.values():
        if obj is not None and hasattr(obj, "release"):
            obj.release()


def _read(texture: moderngl.Texture, components: int) -> np.ndarray:
    """Read a float texture; the one place where GL's bottom-up rows are flipped."""
    width, height = texture.size
    pixels = np.frombuffer(texture.read(), dtype=np.float32).reshape(height, width, components)
    return np.ascontiguousarray(pixels[::-1])


def camera_uniforms(scene: Scene) -> tuple[dict[str, Any], bool]:
    """Camera, box and rasterization uniforms (float64 maths, float32 upload).

    Also decides which faces of the rasterized proxy (the box grown by about
    a pixel) to draw: front faces when every ray starts outside the proxy,
    else back faces (camera inside or on it, orthographic image plane cutting
    it); returns ``(uniforms, back_faces)``.
    """
    cam = scene.camera
    width, height = scene.render.width, scene.render.height
    aspect = width / height
    f, r, t = cam.basis()
    q, z0 = cam.centre_plane()
    half = 0.5 * scene.volume.extent
    diag = float(np.linalg.norm(2 * half))
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    eye = np.asarray(cam.eye)
    # The rasterized proxy is the box grown by one pixel's footprint at the
    # box's far side (plus a relative margin), so that rays along faces and
    # edges get a fragment whatever the rasterizer's tie rule; every decision
    # below (which faces, near plane) is about that proxy.
    far_depth = max(float(((signs * half - eye) @ f).max()), 0.0)
    if cam.projection == "orthographic":
        footprint = cam.ortho_height / height
    else:
        footprint = 2.0 * math.tan(math.radians(cam.fov) / 2) * far_depth / height
    margin = footprint + 1e-4 * float(half.max())
    # The brick faces of empty-space skipping (faces.vert) need the growth
    # only against tie rules and float32 error (~1e-4 pixel): a sixteenth of
    # a pixel.  A whole pixel there would march ~1.5 voxels of empty space on
    # each side of every occupied brick (segments: 37 instead of 20 samples
    # per ray on `glvol bench ess`).
    brick_margin = footprint / 16.0 + 1e-4 * float(half.max())
    half_proxy = half + margin
    corners = signs * half_proxy
    half = half_proxy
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
        "u_box_half": tuple(0.5 * scene.volume.extent),
        "u_proxy_half": tuple(half_proxy),
        "u_face_margin": brick_margin,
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


