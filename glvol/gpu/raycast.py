"""The ray-casting pass: the proxy box (or a screen-filling triangle) drawn with the program of a feature set."""

from __future__ import annotations

from typing import Any

import moderngl
import numpy as np

from ..features import Features
from .base import CompiledProgram, Resource, collect_gl_objects, release_objects, set_uniforms
from .programs import Programs

RAYCAST_FILES = ("raycast.vert", "raycast.frag")


def box_geometry() -> tuple[np.ndarray, np.ndarray]:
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


class RaycastPass(Resource):
    """The box buffers and one vertex array per compiled ray-casting program."""

    def __init__(self, ctx: moderngl.Context, programs: Programs) -> None:
        super().__init__(ctx)
        self._programs = programs  # shared, not owned
        corners, triangles = box_geometry()
        self.box_vbo = ctx.buffer(corners.tobytes())
        self.box_ibo = ctx.buffer(triangles.tobytes())
        self.vaos: dict[int, tuple[CompiledProgram, moderngl.VertexArray]] = {}

    def clear(self) -> None:
        self.vaos = {}

    def gl_objects(self) -> list[Any]:
        return collect_gl_objects([self.box_vbo, self.box_ibo, [vao for _, vao in self.vaos.values()]])

    def release(self) -> None:
        release_objects(self.gl_objects())
        self.box_vbo = self.box_ibo = None
        self.clear()

    def program(self, features: Features, files: tuple[str, str] = RAYCAST_FILES) -> CompiledProgram:
        """The program of ``features`` (``files``: the vertex and fragment stage, e.g. glvol.gpu.layers')."""
        return self._programs.graphics(*files, features)

    def vertex_array(self, compiled: CompiledProgram) -> moderngl.VertexArray:
        """``compiled``'s vertex array over the box buffers (cached per program), or an empty one
        for the programs that draw a screen-filling triangle from vertex ids alone: the single
        pass with meshes, and the bricks' resolve pass (glvol.gpu.bricks draws through these too)."""
        key = id(compiled.program)
        cached = self.vaos.get(key)
        if cached is None or cached[0] is not compiled:
            if cached is not None:
                cached[1].release()
            features = compiled.features
            if features.bricks == "resolve" or (features.mesh and features.bricks == "none"):
                vao = self.ctx.vertex_array(compiled.program, [])
            else:
                vao = self.ctx.vertex_array(compiled.program, [(self.box_vbo, "3f", "in_corner")],
                                            index_buffer=self.box_ibo)
            self.vaos[key] = (compiled, vao)
        return self.vaos[key][1]

    def forget(self, compiled: CompiledProgram) -> None:
        """Release the vertex array of ``compiled`` (before the program itself is released)."""
        cached = self.vaos.pop(id(compiled.program), None)
        if cached is not None:
            cached[1].release()

    def draw(self, features: Features, uniforms: dict[str, Any], back_faces: bool,
             files: tuple[str, str] = RAYCAST_FILES) -> None:
        """Set ``uniforms`` on the program of ``features`` and draw into the bound framebuffer."""
        compiled = self.program(features, files)
        vao = self.vertex_array(compiled)
        set_uniforms(compiled, uniforms)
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
