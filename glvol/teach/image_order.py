"""Figure "image-order": the same image by ray casting (image order) and by view-aligned slicing (object order).

Both images come from the GPU on one context: :meth:`Renderer.render` and
:class:`glvol.slicer.SliceRenderer` (the same volume texture, TF table and
camera); the difference has a colour scale and its RMSE.  The 3-D panel
draws the slice polygons :func:`glvol.slicer.slice_polygons` cuts for a
coarse slice count (the same function the slicer draws from), coloured by
their distance from the eye.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import SceneError
from ..renderer import Renderer
from ..scene import Scene
from ..slicer import SliceRenderer, slice_polygons
from .common import display, pyplot, rmse

NAME = "image-order"
SUMMARY = "ray casting vs view-aligned slicing: both images, their difference and RMSE, the slices drawn in 3-D"
DEFAULT_SCENE = "blobs-whole"
COARSE_SLICES = 12


@dataclass
class ImageOrder:
    scene: Scene
    raycast: np.ndarray
    slices: np.ndarray
    slice_count: int
    coarse: Scene                  # the scene at the coarse step
    coarse_triangles: np.ndarray   # (n, 3, 3) world units, back to front
    coarse_count: int
    left_out: tuple[str, ...] = ()  # the scene's features neither image uses (the slicer has none of them)

    @property
    def rmse(self) -> float:
        return rmse(self.raycast, self.slices)

    @property
    def difference(self) -> np.ndarray:
        """(H, W) max over RGBA of |ray casting - slicing|."""
        return np.abs(self.raycast.astype(np.float64) - self.slices).max(axis=-1)

    def lines(self) -> list[str]:
        return [f"step {self.scene.render.step:g} voxels: {self.slice_count} slices; ray casting vs slicing "
                f"RMSE {self.rmse:.3g}, max |diff| {float(self.difference.max()):.3g}",
                f"3-D panel: {self.coarse_count} slices at step {self.coarse.render.step:.3g} voxels",
                *([f"left out of both images (the slicer has none of them): {', '.join(self.left_out)}"]
                  if self.left_out else [])]


def compute(renderer: Renderer, scene: Scene, coarse_slices: int = COARSE_SLICES) -> ImageOrder:
    if scene.render.mode != "dvr":
        raise SceneError(f"teach {NAME}: needs [render] mode = \"dvr\", the scene has {scene.render.mode!r}")
    if coarse_slices < 1:
        raise SceneError(f"teach {NAME}: coarse_slices: expected >= 1, got {coarse_slices}")
    # what the slicer does not do is left out of both (it composites every slice, classifies
    # each sample once, unshaded, and knows no clip planes or meshes)
    left_out = [name for name, on in (
        ("shading", scene.render.shading), ("shadows", scene.render.shadows),
        ("occlusion", scene.render.occlusion), ("preintegrated", scene.render.preintegrated),
        ("[[clip]]", bool(scene.clips)), ("[crop]", scene.crop is not None), ("[[mesh]]", bool(scene.meshes)),
    ) if on]
    scene = scene.with_render(termination=1.0, jitter=False, shading=False, shadows=False, occlusion=False,
                              preintegrated=False)
    scene = scene.replace(clips=(), crop=None, meshes=())
    with SliceRenderer(renderer) as slicer:
        slices = slicer.render(scene)
        count = slicer.slice_count
    raycast = renderer.render(scene)
    # a step that cuts the box's depth range into about coarse_slices slices
    f, _, _ = scene.camera.basis()
    half = 0.5 * np.asarray(scene.volume.extent)
    depth_range = 2.0 * float(np.abs(f) @ half)
    coarse = scene.with_render(step=depth_range / coarse_slices / float(min(scene.volume.spacing)))
    vertices, coarse_count = slice_polygons(coarse)
    return ImageOrder(scene, raycast, slices, count, coarse, vertices.reshape(-1, 3, 3).astype(np.float64),
                      coarse_count, tuple(left_out))


def draw(result: ImageOrder) -> Any:
    plt = pyplot()
    from matplotlib import cm
    from matplotlib.colors import Normalize
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    fig = plt.figure(figsize=(19, 5.4), layout="constrained")
    grid = fig.add_gridspec(1, 4, width_ratios=(1, 1, 1.2, 1.3))
    a, b, c = (fig.add_subplot(grid[0, i]) for i in range(3))
    a.imshow(display(result.raycast), interpolation="nearest")
    a.set_title("image order: ray casting\n(one ray per pixel, front to back)")
    b.imshow(display(result.slices), interpolation="nearest")
    b.set_title(f"object order: {result.slice_count} view-aligned slices\n(rasterized, blended back to front)")
    diff = result.difference
    im = c.imshow(diff, cmap="magma", vmin=0, vmax=max(1e-6, float(diff.max())), interpolation="nearest")
    fig.colorbar(im, ax=c, label="max |ray casting − slicing| over RGBA")
    c.set_title(f"difference: RMSE {result.rmse:.3g}, max {float(diff.max()):.3g}\n"
                "(samples on planes vs per-ray pieces)")
    for ax in (a, b, c):
        ax.set_xlabel("x (pixels)")
        ax.set_ylabel("y (pixels)")
    ax3 = fig.add_subplot(grid[0, 3], projection="3d")
    cam = result.scene.camera
    f, _, _ = cam.basis()
    eye = np.asarray(cam.eye, dtype=np.float64)
    tris = result.coarse_triangles
    depth = (tris.mean(axis=1) - eye) @ f
    norm = Normalize(float(depth.min()), float(depth.max())) if len(depth) else Normalize(0, 1)
    colours = cm.viridis(norm(depth)) if len(depth) else []
    ax3.add_collection3d(Poly3DCollection(tris, facecolors=colours, alpha=0.35, edgecolors="none"))
    half = 0.5 * np.asarray(result.scene.volume.extent)
    corners = np.array([[(i & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i >> 2 & 1) * 2 - 1] for i in range(8)]) * half
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    ax3.add_collection3d(Line3DCollection([corners[[i, j]] for i, j in edges], colors="k", linewidths=0.8))
    arrow = -f * 1.6 * float(np.max(half))
    ax3.quiver(*arrow, *(0.8 * -arrow), color="red", linewidth=1.5)
    ax3.text(*arrow, "view direction f", color="red", fontsize=8)
    lim = 1.6 * float(np.max(half))
    ax3.set_xlim(-lim, lim)
    ax3.set_ylim(-lim, lim)
    ax3.set_zlim(-lim, lim)
    ax3.set_box_aspect((1, 1, 1))
    ax3.set_xlabel("x (world)")
    ax3.set_ylabel("y (world)")
    ax3.set_zlabel("z (world)")
    # look from the side of the view direction: the slices show as a stack
    ax3.view_init(elev=20, azim=float(np.degrees(np.arctan2(f[1], f[0]))) + 70.0)
    bar = fig.colorbar(cm.ScalarMappable(norm=norm, cmap="viridis"), ax=ax3, shrink=0.7, pad=0.1)
    bar.set_label("distance from the eye along f (world units)")
    ax3.set_title(f"the slice polygons for {result.coarse_count} slices\n(perpendicular to f, cut by the box)")
    note = f" (left out of both: {', '.join(result.left_out)})" if result.left_out else ""
    fig.suptitle("Image order vs object order: the same emission-absorption integral, two loops" + note)
    return fig
