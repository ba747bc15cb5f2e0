"""The mesh pass: opaque ``[[mesh]]`` triangles rasterized before the ray caster.

Geometry is cached per mesh file (path and mtime) in file units; the
entry's transform is the uniform ``u_model``, so animating it uploads
nothing.  Meshes the current scene does not use are released.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import moderngl
import numpy as np

from ..constants import BIG
from ..features import Features
from ..scene import IDENTITY, MeshSpec, Scene
from .base import Resource, collect_gl_objects, gl_pass, release_objects, set_uniforms
from .programs import Programs
from .uniforms import camera_uniforms

MESH_FILES = ("mesh.vert", "mesh.frag")


@dataclasses.dataclass
class _Geometry:
    vbo: moderngl.Buffer
    ibo: moderngl.Buffer
    vao: moderngl.VertexArray
    vertices: np.ndarray  # (n, 3) float64, file units


class MeshPass(Resource):
    """Per-file geometry and a target of the image size: (colour, s) textures.

    ``s`` is the ray parameter of the nearest hit (``t = t_offset + s``,
    ``lib/camera.glsl``), BIG where no mesh covers the pixel; the colour is
    premultiplied with alpha 1 on a mesh, 0 elsewhere.
    """

    def __init__(self, ctx: moderngl.Context, programs: Programs) -> None:
        super().__init__(ctx)
        self._programs = programs  # shared, not owned
        self.clear()

    def clear(self) -> None:
        self.geometry: dict[tuple[str, int], _Geometry] = {}
        self.target_size: tuple[int, int] | None = None
        self.target: dict[str, Any] = {}

    def gl_objects(self) -> list[Any]:
        return collect_gl_objects([[(g.vbo, g.ibo, g.vao) for g in self.geometry.values()], self.target])

    def release(self) -> None:
        release_objects(self.gl_objects())
        self.clear()

    def _geometry(self, spec: MeshSpec, program: moderngl.Program) -> _Geometry:
        from ..mesh import load_mesh

        key = (str(spec.path), spec.path.stat().st_mtime_ns)
        if key not in self.geometry:
            vertices, faces = load_mesh(dataclasses.replace(spec, transform=IDENTITY))
            vbo = self.ctx.buffer(vertices.astype(np.float32).tobytes())
            ibo = self.ctx.buffer(faces.astype(np.int32).tobytes())
            vao = self.ctx.vertex_array(program, [(vbo, "3f", "in_position")], index_buffer=ibo)
            self.geometry[key] = _Geometry(vbo, ibo, vao, vertices)
        return self.geometry[key]

    def _target(self, width: int, height: int) -> dict[str, Any]:
        if (width, height) != self.target_size:
            ctx = self.ctx
            target: dict[str, Any] = {
                "color": ctx.texture((width, height), 4, dtype="f4"),
                "s": ctx.texture((width, height), 1, dtype="f4"),
                "depth": ctx.depth_renderbuffer((width, height)),
                "s_clear": ctx.buffer(np.full(width * height, BIG, np.float32).tobytes()),
            }
            for name in ("color", "s"):
                target[name].filter = (moderngl.NEAREST, moderngl.NEAREST)
            target["fbo"] = ctx.framebuffer(color_attachments=[target["color"], target["s"]],
                                            depth_attachment=target["depth"])
            target["fbo"].use()  # moderngl re-binds its last framebuffer: keep that one alive
            release_objects(self.target)
            self.target, self.target_size = target, (width, height)
        return self.target

    def update(self, scene: Scene) -> None:
        """Rasterize every mesh of ``scene`` with its camera."""
        with gl_pass("mesh pass"):
            self._draw(scene)

    def _draw(self, scene: Scene) -> None:
        width, height = scene.render.width, scene.render.height
        compiled = self._programs.graphics(*MESH_FILES, Features())
        used = [(spec, self._geometry(spec, compiled.program)) for spec in scene.meshes]
        keep = {(str(spec.path), spec.path.stat().st_mtime_ns) for spec in scene.meshes}
        for key in [k for k in self.geometry if k not in keep]:
            geometry = self.geometry.pop(key)
            release_objects([geometry.vao, geometry.vbo, geometry.ibo])
        target = self._target(width, height)
        world = []
        for spec, geometry in used:
            m = np.asarray(spec.transform, dtype=np.float64)
            world.append(geometry.vertices @ m[:3, :3].T + m[:3, 3])
        cam = scene.camera
        f, _, _ = cam.basis()
        eye = np.asarray(cam.eye)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        points = np.concatenate([corners * 0.5 * scene.volume.extent, *world])
        depths = (points - eye) @ f
        far = max(float(depths.max()) * 1.01, 1e-6) + 1e-3 * float(np.ptp(depths) + 1.0)
        if cam.projection == "orthographic":
            near = 0.0
        else:
            ahead = depths[depths > 0]
            near = max(0.5 * float(ahead.min()) if ahead.size else 1e-3, far * 1e-6)
        uniforms = camera_uniforms(scene).ray
        projection = cam.view_projection(width / height, near, far)
        uniforms["u_view_projection"] = tuple(projection.T.astype(np.float32).ravel())
        uniforms["u_light_travel"] = tuple(scene.light_direction())
        ctx = self.ctx
        fbo = target["fbo"]
        fbo.use()
        fbo.viewport = (0, 0, width, height)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        target["s"].write(target["s_clear"])
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        for spec, geometry in used:
            model = np.asarray(spec.transform, dtype=np.float32)
            set_uniforms(compiled, {**uniforms, "u_model": tuple(model.T.ravel()), "u_mesh_rgb": spec.color,
                                    "u_mesh_shading": int(spec.shading)})
            geometry.vao.render(moderngl.TRIANGLES)
        ctx.disable(moderngl.DEPTH_TEST)

    def bind(self) -> None:
        from ..constants import MESH_COLOR_UNIT, MESH_S_UNIT

        self.target["color"].use(MESH_COLOR_UNIT)
        self.target["s"].use(MESH_S_UNIT)
