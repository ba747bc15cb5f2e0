"""Object-order volume rendering: view-aligned textured slices, back to front.

The teaching twin of the ray caster (image order).  Planes perpendicular to
the view direction, ``dt`` apart (the scene's step in world units), are cut
with the volume box; each cut polygon is drawn as a triangle fan whose
fragments sample the 3-D texture and the TF table (``glsl/slices.frag``),
and fixed-function blending composites them back to front::

    C = c_i * alpha_i + (1 - alpha_i) * C        (GL_ONE, GL_ONE_MINUS_SRC_ALPHA)

Same volume, TF table and camera matrix as the :class:`~glvol.Renderer` it
is built on (it shares that renderer's context and uploads, through the
renderer's public seam: ``current()`` and ``bind_volume_and_transfer``);
only ``dvr``.
Where it differs from the ray caster: samples lie on planes, not at the
midpoints of each ray's pieces, and the last partial piece at the box exit
is not shortened — the demo ``scripts/demos/01_image_vs_object_order.py``
shows the difference.
"""

from __future__ import annotations

import moderngl
import numpy as np

from .constants import TF_IMAGE_UNIT, VOLUME_UNIT
from .errors import GlvolError, UnsupportedError
from .features import Features
from .gpu.base import CompiledProgram, compile_program, gl_pass, set_uniforms
from .gpu.targets import read_texture
from .gpu.uniforms import camera_uniforms
from .renderer import Renderer
from .scene import Scene
from .shaders import assemble

_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


def slice_polygons(scene: Scene) -> tuple[np.ndarray, int]:
    """Triangles of every slice, back to front: ``(vertices (n, 3) float32, slice count)``.

    Slice ``k`` is the plane ``dot(p - eye, f) = z_k`` with ``z_k`` from the
    far corner of the box towards the near one in steps of ``dt``.
    """
    cam = scene.camera
    f, r, t = cam.basis()
    eye = np.asarray(cam.eye, dtype=np.float64)
    half = 0.5 * scene.volume.extent
    corners = np.array([[(i >> 0 & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i >> 2 & 1) * 2 - 1] for i in range(8)]) * half
    depth = (corners - eye) @ f
    dt = scene.world_step
    z_far, z_near = float(depth.max()), max(float(depth.min()), 0.0)
    triangles: list[np.ndarray] = []
    count = 0
    z = z_far - 0.5 * dt
    while z > z_near:
        points = []
        for a, b in _EDGES:
            da, db = depth[a] - z, depth[b] - z
            if (da < 0) != (db < 0):
                s = da / (da - db)
                points.append(corners[a] + s * (corners[b] - corners[a]))
        if len(points) >= 3:
            pts = np.array(points)
            centre = pts.mean(axis=0)
            angle = np.arctan2((pts - centre) @ t, (pts - centre) @ r)
            pts = pts[np.argsort(angle)]
            for i in range(1, len(pts) - 1):
                triangles.append(np.stack([pts[0], pts[i], pts[i + 1]]))
            count += 1
        z -= dt
    if not triangles:
        return np.zeros((0, 3), np.float32), 0
    return np.concatenate(triangles).astype(np.float32), count


class SliceRenderer:
    """Renders ``dvr`` scenes with view-aligned slices on an existing :class:`Renderer`.

    Owns its program, buffers and framebuffer (``release()``, safe twice);
    the renderer and its context stay the caller's.
    """

    def __init__(self, renderer: Renderer) -> None:
        self.renderer = renderer
        self._programs: dict[Features, CompiledProgram] = {}
        self._vbo: moderngl.Buffer | None = None
        self._vao: moderngl.VertexArray | None = None
        self._fbo: moderngl.Framebuffer | None = None
        self._color: moderngl.Texture | None = None
        self.slice_count = 0
        self._released = False

    def release(self) -> None:
        if self._released:
            return
        self._released = True
        with self.renderer.current() as ctx:
            if self._fbo is not None:
                # moderngl re-binds "the bound framebuffer" whenever it creates
                # one; that must not be our deleted one, so bind framebuffer 0.
                ctx.detect_framebuffer(0).use()
            for obj in (self._vao, self._vbo, self._fbo, self._color, *self._programs.values()):
                if obj is not None:
                    obj.release()
        self._programs.clear()

    def __enter__(self) -> SliceRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def program(self, features: Features) -> CompiledProgram:
        """The slice program for ``features`` (filter, mode dvr), cached."""
        if features not in self._programs:
            sources = {"vertex": assemble("slices.vert", features), "fragment": assemble("slices.frag", features)}
            self._programs[features] = compile_program(self.renderer.ctx, sources, features,
                                                       "slices.vert + slices.frag")
        return self._programs[features]

    def render(self, scene: Scene) -> np.ndarray:
        """(H, W, 4) float32 premultiplied linear RGBA, row 0 at the top."""
        if self._released:
            raise GlvolError("slice renderer: used after release()")
        if scene.render.mode != "dvr":
            raise UnsupportedError(f"slice renderer: only mode 'dvr', got {scene.render.mode!r}")
        with self.renderer.current(), gl_pass("slice pass"):
            return self._render(scene)

    def _render(self, scene: Scene) -> np.ndarray:
        ctx = self.renderer.ctx
        features = self.renderer.features_for(scene)
        compiled = self.program(features)
        tf_map = self.renderer.bind_volume_and_transfer(scene, features)
        vertices, self.slice_count = slice_polygons(scene)
        if self._vao is not None:
            self._vao.release()
            self._vbo.release()  # type: ignore[union-attr]
            self._vao = self._vbo = None
        width, height = scene.render.width, scene.render.height
        if self._color is None or self._color.size != (width, height):
            color = ctx.texture((width, height), 4, dtype="f4")
            fbo = ctx.framebuffer(color_attachments=[color])
            for obj in (self._fbo, self._color):
                if obj is not None:
                    obj.release()
            self._color, self._fbo = color, fbo
        f, _, _ = scene.camera.basis()
        set_uniforms(compiled, {
            "u_view_projection": camera_uniforms(scene).view_projection,
            "u_inv_extent": tuple(1.0 / scene.volume.extent),
            "u_volume_size": scene.volume.size_xyz,
            "u_tf_map": tf_map,
            "u_tf_last": scene.render.tf_resolution - 1,
            "u_eye": scene.camera.eye,
            "u_forward": tuple(f),
            "u_orthographic": int(scene.camera.projection == "orthographic"),
            "u_volume": VOLUME_UNIT,
            "u_tf": TF_IMAGE_UNIT,
        })
        fbo = self._fbo
        assert fbo is not None
        fbo.use()
        fbo.viewport = (0, 0, width, height)
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        if len(vertices):
            self._vbo = ctx.buffer(vertices.tobytes())
            self._vao = ctx.vertex_array(compiled.program, [(self._vbo, "3f", "in_position")])
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            ctx.enable(moderngl.BLEND)
            ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
            self._vao.render(moderngl.TRIANGLES)
            ctx.disable(moderngl.BLEND)
        image = read_texture(self._color, 4)  # type: ignore[arg-type]
        background = scene.render.background
        if background is not None:
            image[..., :3] += (1.0 - image[..., 3:4]) * np.asarray(background, dtype=np.float32)
            image[..., 3] = 1.0
        error = ctx.error
        if error != "GL_NO_ERROR":
            raise GlvolError(f"slice renderer: OpenGL error {error}")
        return image


def slice_count(scene: Scene) -> int:
    """How many slices :class:`SliceRenderer` draws for ``scene``."""
    return slice_polygons(scene)[1]


__all__ = ["SliceRenderer", "slice_count", "slice_polygons"]
