"""Figure "proxy-geometry": the faces the ``proxy`` kind of empty-space skipping rasterizes, and what
they give each pixel.

After a GPU render with ``skipping = "proxy"`` the renderer's own
structures are read back (:func:`.skip_trace.structures`): the vertex buffer
of the boundary faces between occupied and empty bricks
(:func:`glvol.skipping.boundary_faces`, drawn by ``glsl/faces.vert`` and
``glsl/proxy.frag``) and the proxy pass's per-pixel texture (first entry,
first exit, −last exit, MIN-blended).  The faces are drawn over the render
(projected with the camera's rasterization matrix) and in 3-D; the
texture's first entry and last exit are shown as distances from the eye,
the one interval per pixel that the ray caster marches (``lib/skipping.glsl``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..reference.march import Rays
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from . import skip_trace
from .common import display, pyplot, volume_box_axes

NAME = "proxy-geometry"
SUMMARY = "the proxy's occupied-brick boundary faces (read back from the GPU) over the render and in 3-D, " \
          "and each pixel's first entry and last exit"
DEFAULT_SCENE = "sparse"
MODES = ("dvr", "mip", "minip", "iso")
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


@dataclass
class ProxyGeometry:
    scene: Scene
    render: RenderOutput
    structures: skip_trace.Structures
    rays: Rays
    some: np.ndarray    # (H, W) the pixel's ray crosses a face
    entry: np.ndarray   # (H, W) t of the interval's start (distance from the eye), NaN where none
    exit: np.ndarray    # (H, W) t of its end

    @property
    def quads(self) -> np.ndarray:
        """(faces, 4, 3) world corners of each face (the vertex buffer's two triangles per face)."""
        v = self.structures.faces.reshape(-1, 6, self.structures.faces.shape[1])
        return v[:, [0, 1, 2, 5], :3].astype(np.float64)

    @property
    def normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Per face its axis (0, 1, 2) and outward sign (-1, +1)."""
        v = self.structures.faces.reshape(-1, 6, self.structures.faces.shape[1])
        return v[:, 0, 3].astype(int), v[:, 0, 4].astype(int)

    def lines(self) -> list[str]:
        s = self.structures
        hit = self.rays.hit.reshape(self.some.shape)
        length = (self.rays.s_far - self.rays.s_near).reshape(self.some.shape)
        marched = np.where(self.some, self.exit - self.entry, 0.0)
        return [
            f"{int(s.occupancy.sum())} of {s.occupancy.size} bricks occupied ({s.ranges.brick}^3 voxels each); "
            f"{len(self.quads)} boundary faces in the proxy's vertex buffer",
            f"pixels whose ray meets the box: {int(hit.sum())}, crossing a face: {int(self.some.sum())}; "
            f"proxy interval {marched[hit].sum():.6g} of {length[hit].sum():.6g} world units of box interval "
            f"({100 * marched[hit].sum() / max(length[hit].sum(), 1e-30):.1f} %)",
        ]


def compute(renderer: Renderer, scene: Scene) -> ProxyGeometry:
    scene = skip_trace.check_scene(scene, NAME, MODES)
    skip_trace.check_unbricked(renderer, scene, NAME)
    variant = scene.with_render(skipping="proxy")
    out = renderer.render_outputs(variant, aov=("steps",))
    structures = skip_trace.structures(renderer, variant)
    rays = skip_trace.pixel_rays(scene)
    some, a, b = skip_trace.proxy_interval(structures.proxy, rays)
    shape = (scene.render.height, scene.render.width)
    a = np.maximum(a, rays.s_near)
    b = np.minimum(b, rays.s_far)
    some &= b >= a
    return ProxyGeometry(variant, out, structures, rays, some.reshape(shape),
                         np.where(some, rays.t_offset + a, np.nan).reshape(shape),
                         np.where(some, rays.t_offset + b, np.nan).reshape(shape))


def project(scene: Scene, points: np.ndarray) -> np.ndarray:
    """World points (..., 3) to pixel coordinates (..., 2), x right, y down (the image's rows)."""
    r = scene.render
    m = scene.camera.view_projection(r.width / r.height, 1e-3, 1e6)
    h = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1) @ m.T
    ndc = h[..., :2] / h[..., 3:4]
    return np.stack([(ndc[..., 0] + 1) * 0.5 * r.width - 0.5, (1 - ndc[..., 1]) * 0.5 * r.height - 0.5], axis=-1)


def draw(result: ProxyGeometry) -> Any:
    plt = pyplot()
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Patch
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    scene = result.scene
    fig = plt.figure(figsize=(22, 6.2), layout="constrained")
    grid = fig.add_gridspec(1, 4, width_ratios=(1, 1.4, 1.05, 1.05))
    over = fig.add_subplot(grid[0, 0])
    over.imshow(display(result.render.color), interpolation="nearest")
    quads = result.quads
    axis, sign = result.normals
    edges = project(scene, quads[:, [0, 1, 2, 3, 0]])
    segments = np.concatenate([edges[:, :-1, None], edges[:, 1:, None]], axis=2).reshape(-1, 2, 2)
    colours = np.repeat(np.array(AXIS_COLOURS)[axis], 4)
    over.add_collection(LineCollection(segments, colors=colours, linewidths=0.4, alpha=0.5))
    r = scene.render
    over.set_xlim(-0.5, r.width - 0.5)
    over.set_ylim(r.height - 0.5, -0.5)
    over.set_title("GPU render (skipping = proxy) with the proxy faces\nprojected over it (edge colour: face axis)")
    over.set_xlabel("x (pixels)")
    over.set_ylabel("y (pixels)")

    ax3 = fig.add_subplot(grid[0, 1], projection="3d")
    shade = np.array([[0.85], [1.0]])[(sign > 0).astype(int)]
    face_colours = np.array([plt.matplotlib.colors.to_rgba(c, 0.55) for c in AXIS_COLOURS])[axis]
    face_colours[:, :3] *= shade
    ax3.add_collection3d(Poly3DCollection(quads, facecolors=face_colours, edgecolors=(0, 0, 0, 0.25),
                                          linewidths=0.2))
    volume_box_axes(ax3, scene)
    f = -scene.camera.basis()[0]  # from the target toward the eye
    ax3.view_init(elev=float(np.degrees(np.arcsin(np.clip(f[2], -1, 1)))),
                  azim=float(np.degrees(np.arctan2(f[1], f[0]))))
    ax3.legend(handles=[Patch(color=c, label=f"face normal along {'xyz'[k]}") for k, c in enumerate(AXIS_COLOURS)],
               loc="lower left", fontsize=8)
    ax3.set_title(f"{len(quads)} boundary faces of {int(result.structures.occupancy.sum())} occupied bricks\n"
                  "(the proxy pass's vertex buffer, read back)")

    lo = float(np.nanmin(result.entry)) if result.some.any() else 0.0
    hi = float(np.nanmax(result.exit)) if result.some.any() else 1.0
    for k, (image, label) in enumerate(((result.entry, "first entry into an occupied brick"),
                                        (result.exit, "last exit from an occupied brick"))):
        ax = fig.add_subplot(grid[0, 2 + k])
        im = ax.imshow(image, cmap="viridis", vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_facecolor("0.85")
        fig.colorbar(im, ax=ax, shrink=0.8, label="t: distance from the eye (world units)")
        ax.set_title(f"proxy texture: {label}\n(grey: no face, the ray marches nothing)")
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    fig.suptitle("Empty-space skipping with a proxy: the faces between occupied and empty bricks are rasterized; "
                 "per pixel, the ray marches [first entry, last exit] only")
    return fig
