"""Figure "ray-setup": the box's front and back faces coloured by texture coordinates, the
ray directions, and the exit faces the slab test by sign finds.

A small GL pass (``glsl/teach/box_faces.vert/.frag``, on the renderer's
context under ``with renderer.current():``) rasterizes the exact box twice
(back faces culled, then front faces) and writes, per pixel, the
interpolated face point, the pixel's ray from ``lib/camera.glsl``'s
``camera_ray`` and the entry and exit its ``intersect_box`` finds, with the
ray casting pass's own camera uniforms (:func:`glvol.gpu.uniforms.camera_uniforms`).
The figure compares them with :func:`glvol.camera.intersect_box` on the
camera's rays (:meth:`glvol.camera.Camera.rays`), the reference's ray setup.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import moderngl
import numpy as np

from ..camera import intersect_box
from ..features import Features
from ..gpu.base import compile_program, gl_pass, release_objects, set_uniforms
from ..gpu.raycast import box_geometry
from ..gpu.targets import read_texture
from ..gpu.uniforms import camera_uniforms
from ..renderer import Renderer
from ..scene import Scene
from ..shaders import assemble
from .common import pyplot

NAME = "ray-setup"
SUMMARY = "front/back faces coloured by texture coordinate, ray directions, exit faces by the sign tests"
DEFAULT_SCENE = "blobs-whole"
FILES = ("teach/box_faces.vert", "teach/box_faces.frag")
FACE_NAMES = ("−x", "+x", "−y", "+y", "−z", "+z")


@dataclass
class RaySetup:
    scene: Scene
    front: np.ndarray       # (H, W, 4) front faces: rgb texture coordinate, a 1 where drawn
    back: np.ndarray        # (H, W, 4) back faces
    direction: np.ndarray   # (H, W, 3) GPU ray direction (over the back faces: every ray meeting the box)
    entry: np.ndarray       # (H, W, 4) GPU slab-test entry (texture coordinate), a 1 where the ray meets the box
    exit: np.ndarray        # (H, W, 4) GPU slab-test exit; a = 1 + exit face
    ref_hit: np.ndarray     # (H, W) intersect_box on Camera.rays
    ref_entry: np.ndarray   # (H, W, 3) texture coordinates
    ref_exit: np.ndarray
    ref_direction: np.ndarray
    ref_length: np.ndarray  # (H, W) s_far - s_near, world units (0 where no hit)

    @property
    def exit_face(self) -> np.ndarray:
        """(H, W) the exit face index 0..5 (−x +x −y +y −z +z) the GPU's sign test found; -1 where none."""
        return np.where(self.exit[..., 3] > 0, np.rint(self.exit[..., 3]) - 1, -1).astype(int)

    def _both(self, layer: np.ndarray) -> np.ndarray:
        return (layer[..., 3] > 0) & self.ref_hit

    @property
    def front_error(self) -> float:
        """max |front-face colour - reference entry| (texture units) where both exist."""
        m = self._both(self.front) & (self.entry[..., 3] > 0)
        return float(np.abs(self.front[m, :3] - self.ref_entry[m]).max(initial=0.0))

    @property
    def back_error(self) -> float:
        m = self._both(self.back) & (self.exit[..., 3] > 0)
        return float(np.abs(self.back[m, :3] - self.ref_exit[m]).max(initial=0.0))

    @property
    def exit_error(self) -> float:
        """max |GPU slab-test exit - reference exit| (texture units)."""
        m = self._both(self.exit)
        return float(np.abs(self.exit[m, :3] - self.ref_exit[m]).max(initial=0.0))

    @property
    def direction_error(self) -> float:
        m = self._both(self.back)
        return float(np.abs(self.direction[m] - self.ref_direction[m]).max(initial=0.0))

    def lines(self) -> list[str]:
        faces = self.exit_face
        counts = ", ".join(f"{FACE_NAMES[i]} {int(np.sum(faces == i))}" for i in range(6))
        return [
            f"max |diff| against intersect_box on Camera.rays (texture coordinates): front faces vs entry "
            f"{self.front_error:.2g}, back faces vs exit {self.back_error:.2g}, slab-test exit {self.exit_error:.2g}; "
            f"ray direction {self.direction_error:.2g}",
            f"exit faces by the sign tests (pixels): {counts}",
        ]


def gpu_faces(renderer: Renderer, scene: Scene) -> dict[str, np.ndarray]:
    """Run the box-faces pass twice (front faces, back faces); every GL object made here is released here."""
    width, height = scene.render.width, scene.render.height
    camera = camera_uniforms(scene)
    features = Features()
    out: dict[str, np.ndarray] = {}
    with renderer.current() as ctx, gl_pass("teach box faces"):
        sources = {"vertex": assemble(FILES[0], features), "fragment": assemble(FILES[1], features)}
        compiled = compile_program(ctx, sources, features, " + ".join(FILES))
        corners, triangles = box_geometry()
        objects: list[Any] = [compiled.program]
        try:
            vbo = ctx.buffer(corners.tobytes())
            ibo = ctx.buffer(triangles.tobytes())
            objects += [vbo, ibo]
            vao = ctx.vertex_array(compiled.program, [(vbo, "3f", "in_corner")], index_buffer=ibo)
            objects.append(vao)
            textures = [ctx.texture((width, height), 4, dtype="f4") for _ in range(4)]
            objects += textures
            fbo = ctx.framebuffer(color_attachments=textures)
            objects.append(fbo)
            set_uniforms(compiled, {**camera.ray, "u_view_projection": camera.view_projection})
            ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
            ctx.enable(moderngl.CULL_FACE)
            ctx.front_face = "ccw"
            for faces, culled in (("front", "back"), ("back", "front")):
                fbo.use()
                fbo.viewport = (0, 0, width, height)
                fbo.clear(0.0, 0.0, 0.0, 0.0)
                ctx.cull_face = culled
                vao.render(moderngl.TRIANGLES)
                out[faces] = read_texture(textures[0], 4)
                if faces == "back":  # every ray that meets the box has a back-face fragment
                    out["direction"] = read_texture(textures[1], 4)[..., :3]
                    out["entry"] = read_texture(textures[2], 4)
                    out["exit"] = read_texture(textures[3], 4)
            ctx.disable(moderngl.CULL_FACE)
            ctx.detect_framebuffer(0).use()
        finally:
            release_objects(objects[::-1])
    return out


def compute(renderer: Renderer, scene: Scene) -> RaySetup:
    gpu = gpu_faces(renderer, scene)
    width, height = scene.render.width, scene.render.height
    origin, direction, t_offset = scene.camera.rays(width, height)
    extent = np.asarray(scene.volume.extent, dtype=np.float64)
    hit, s_near, s_far = intersect_box(origin, direction, 0.5 * extent)
    s_near = np.maximum(s_near, -t_offset)
    hit &= s_far > s_near
    with np.errstate(invalid="ignore"):
        entry = (origin + s_near[..., None] * direction) / extent + 0.5
        exit_ = (origin + s_far[..., None] * direction) / extent + 0.5
    return RaySetup(scene, gpu["front"], gpu["back"], gpu["direction"], gpu["entry"], gpu["exit"], hit,
                    np.where(hit[..., None], entry, 0.0), np.where(hit[..., None], exit_, 0.0), direction,
                    np.where(hit, s_far - s_near, 0.0))


def draw(result: RaySetup) -> Any:
    plt = pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap, LogNorm

    fig, axes = plt.subplots(2, 3, figsize=(15, 9.4), layout="constrained")
    (a, b, c), (d, e, f) = axes
    a.imshow(np.clip(result.front[..., :3], 0, 1), interpolation="nearest")
    a.set_title("front faces: colour = texture coordinate\np / E + ½ = where each ray enters")
    b.imshow(np.clip(result.back[..., :3], 0, 1), interpolation="nearest")
    b.set_title("back faces: texture coordinate\n= where each ray leaves")
    covered = result.back[..., 3:4] > 0
    view = np.asarray(result.scene.camera.rays(1, 1)[1]).reshape(3)  # the centre ray's direction
    spread = result.direction - view
    scale = max(float(np.abs(np.where(covered, spread, 0.0)).max()), 1e-12)
    c.imshow(np.where(covered, np.clip(0.5 + 0.5 * spread / scale, 0, 1), 0.0), interpolation="nearest")
    c.set_title("ray direction d (lib/camera.glsl camera_ray):\n"
                f"colour = ½ + ½ (d − d_centre) / {scale:.3f}, world x y z")
    faces = result.exit_face.astype(float)
    palette = ListedColormap(["black", "#d62728", "#ff9896", "#2ca02c", "#98df8a", "#1f77b4", "#aec7e8"])
    im = d.imshow(faces, cmap=palette, norm=BoundaryNorm(np.arange(-1.5, 6.5), palette.N), interpolation="nearest")
    bar = fig.colorbar(im, ax=d, ticks=np.arange(-1, 6))
    bar.ax.set_yticklabels(["none", *FACE_NAMES])
    bar.set_label("exit face")
    d.set_title("exit face by the sign tests: sign(d) per axis\npicks a plane; the nearest one is the exit")
    diff = np.abs(result.back[..., :3] - result.ref_exit).max(axis=-1)
    diff = np.where((result.back[..., 3] > 0) & result.ref_hit, diff, np.nan)
    floor = 1e-9
    im = e.imshow(np.maximum(diff, floor), norm=LogNorm(vmin=floor, vmax=1e-3), cmap="magma",
                  interpolation="nearest")
    fig.colorbar(im, ax=e, label="max |difference| (texture units, log)")
    e.set_title(f"back faces vs exit by intersect_box (numpy)\nmax {result.back_error:.2g}; "
                f"front faces vs entry {result.front_error:.2g}")
    length = np.where(result.ref_hit, result.ref_length, np.nan)
    im = f.imshow(length, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=f, label="exit − entry (world units)")
    f.set_title("ray length in the box (numpy slab test);\n"
                f"the march takes length / {result.scene.world_step:g} pieces")
    for ax in axes.flat:
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    fig.suptitle("Ray setup: the box's faces, the rays, and where the slab test finds entry and exit")
    return fig
