"""Figure "segment-list": one pixel's list of box-face crossings with ``skipping = "segments"``, and the
intervals its ray marches.

After a GPU render with ``skipping = "segments"`` the per-pixel linked lists
that ``glsl/segments.frag`` wrote (heads and nodes, shader storage buffers)
are read back (:func:`.skip_trace.structures`).  One pixel's list is drawn
as written (the order the rasterizer appended it), then sorted and swept
with a depth counter into intervals (:func:`.skip_trace.sweep_segments`, the
twin of ``glsl/lib/segments.glsl``), and the grid pieces those intervals
mark (:func:`.skip_trace.marched_pieces`) against the samples of
``skipping = none``.  The 3-D panel draws the occupancy boxes
(:func:`glvol.skipping.occupancy_boxes`, whose faces the pass rasterizes)
that the ray meets.  Every pixel's twin count is compared with the GPU's
``steps`` AOV; the figure prints how many agree.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import skipping as skip
from ..gpu.uniforms import camera_uniforms
from ..reference.march import Rays
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from . import skip_trace
from .common import display, pyplot, samples_taken_panel, volume_box_axes

NAME = "segment-list"
SUMMARY = "one pixel's segment list read back from the GPU: the crossings as written, sorted and swept " \
          "into intervals, and the samples marched in them"
DEFAULT_SCENE = "layers"
MODES = ("dvr", "mip", "minip", "iso")


@dataclass
class SegmentList(skip_trace.OnePixelTrace):
    scene: Scene
    render: RenderOutput               # skipping = segments, with steps
    steps_none: np.ndarray             # (H, W)
    twin: np.ndarray                   # (H, W) steps from the read-back lists, swept and marched by the twins
    lengths: np.ndarray                # (H, W) list lengths
    rays: Rays
    pixel: tuple[int, int]
    keys: np.ndarray                   # the pixel's crossings s, in list order (as the GPU wrote them)
    entries: np.ndarray                # entry (True) or exit
    intervals: list[tuple[float, float]]
    marched: np.ndarray                # (n,) pieces n_first + j marched
    valid: np.ndarray                  # (n,) pieces none marches
    sample_t: np.ndarray               # (n,) their positions, t from the eye
    boxes: np.ndarray                  # (m, 6) the occupancy boxes (bricks) the ray meets
    box_count: int                     # all occupancy boxes
    brick_planes: list[np.ndarray]     # world coordinate of every brick boundary per axis

    @property
    def offset(self) -> float:
        return float(self.rays.t_offset[self.index])

    def lines(self) -> list[str]:
        px, py = self.pixel
        hit = self.rays.hit.reshape(self.twin.shape)
        pixels, differ, worst = self.disagreement
        spans = ", ".join(f"[{self.offset + a:.2f}, {self.offset + b:.2f}]" for a, b in self.intervals)
        return [
            f"pixel ({px}, {py}): {len(self.keys)} crossings in its list ({int(self.entries.sum())} entries, "
            f"{int((~self.entries).sum())} exits) of {len(self.boxes)} of the {self.box_count} occupancy boxes",
            f"intervals marched (t, world units): {spans or 'none'}",
            f"samples: without skipping {int(self.steps_none[py, px])}, segments {int(self.marched.sum())} (twin) / "
            f"{int(self.render.steps[py, px])} (GPU steps AOV)",
            f"twin vs GPU steps AOV over the image: differ at {differ} of {pixels} pixels (by at most {worst}), "
            f"{int(self.twin[hit].sum())} vs {int(self.render.steps[hit].sum())} samples in all; "
            f"{int(self.lengths.sum())} list entries",
        ]


def compute(renderer: Renderer, scene: Scene, pixel: tuple[int, int] | None = None) -> SegmentList:
    t = skip_trace.traced(renderer, scene, NAME, MODES, "segments", pixel)
    scene, variant, shape, none, out, structures, rays = (t.scene, t.variant, t.shape, t.steps_none, t.render,
                                                          t.structures, t.rays)
    lengths = skip_trace.list_lengths(structures)
    per_pixel: dict[int, list[tuple[float, float]]] = {}
    ray, a, b = [], [], []
    for index in np.flatnonzero(rays.hit & (lengths.reshape(-1) > 0)):
        keys, entries = skip_trace.segment_list(structures, index % shape[1], index // shape[1])
        per_pixel[index] = skip_trace.sweep_segments(keys, entries, rays.s_near[index], rays.s_far[index])
        for lo, hi in per_pixel[index]:
            ray.append(index)
            a.append(lo)
            b.append(hi)
    pad = skip_trace.pad_for(scene)
    twin = skip_trace.twin_steps(rays, np.array(ray, np.int64), np.array(a), np.array(b), pad, none).reshape(shape)
    if pixel is None:
        runs = np.zeros(rays.count)
        for index, spans in per_pixel.items():
            runs[index] = len(spans)
        saved = (none - out.steps).reshape(-1)
        score = np.where((twin == out.steps).reshape(-1) & (lengths.reshape(-1) <= skip_trace.SEGMENT_MAX),
                         runs * 1e6 + saved, -1.0)
        py, px = np.unravel_index(int(np.argmax(score)), shape)
        pixel = (int(px), int(py))
    index = pixel[1] * shape[1] + pixel[0]
    keys, entries = skip_trace.segment_list(structures, *pixel)
    intervals = per_pixel.get(index, [])
    one = skip_trace.pixel_rays(scene, [index])
    marched, _ = skip_trace.marched_pieces(one, np.zeros(len(intervals), np.int64),
                                           np.array([i[0] for i in intervals]), np.array([i[1] for i in intervals]),
                                           pad, none.reshape(-1)[[index]])
    n = marched.shape[1]
    valid_all = skip_trace.piece_valid(one, n)[0]
    valid = valid_all & (np.cumsum(valid_all) <= none.reshape(-1)[index])
    s = skip_trace.piece_midpoints(one, 0, n)
    boxes = skip.occupancy_boxes(structures.occupancy)
    planes = skip.brick_planes(structures.ranges.size_xyz, structures.ranges.brick, scene.volume.spacing)
    met = _boxes_met(boxes, planes, one, camera_uniforms(scene).face_margin)
    return SegmentList(variant, out, none, twin, lengths, rays, pixel, keys, entries, intervals, marched[0], valid,
                       one.t_offset[0] + s, boxes[met], len(boxes), planes)


def _boxes_met(boxes: np.ndarray, planes: list[np.ndarray], one: Rays, margin: float) -> np.ndarray:
    """Which boxes, grown by ``margin`` as faces.vert grows their faces, the ray meets inside its
    interval (slab test on each box, world units)."""
    if len(boxes) == 0 or not one.hit[0]:
        return np.zeros(len(boxes), bool)
    lo = np.stack([planes[a][boxes[:, a]] for a in range(3)], axis=1) - margin
    hi = np.stack([planes[a][boxes[:, 3 + a]] for a in range(3)], axis=1) + margin
    o, d = one.origin[0], one.direction[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - o) / d, (hi - o) / d
    inside = (o >= lo) & (o <= hi)  # an axis the ray runs parallel to: inside the slab or never
    near = np.where(d != 0, np.minimum(a, b), np.where(inside, -np.inf, np.inf)).max(axis=1)
    far = np.where(d != 0, np.maximum(a, b), np.where(inside, np.inf, -np.inf)).min(axis=1)
    return (near <= far) & (far >= one.s_near[0]) & (near <= one.s_far[0])


def draw(result: SegmentList) -> Any:
    plt = pyplot()
    from matplotlib.lines import Line2D
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    scene = result.scene
    fig = plt.figure(figsize=(17, 8.0), layout="constrained")
    grid = fig.add_gridspec(3, 3, width_ratios=(1, 1.2, 2.4), height_ratios=(1.2, 1.0, 0.8))
    image = fig.add_subplot(grid[:2, 0])
    image.imshow(display(result.render.color), interpolation="nearest")
    px, py = result.pixel
    image.plot([px], [py], marker="+", color="red", markersize=18, markeredgewidth=2)
    image.set_title(f"GPU render (skipping = segments)\npixel ({px}, {py})")
    image.set_xlabel("x (pixels)")
    image.set_ylabel("y (pixels)")
    note = fig.add_subplot(grid[2, :2])
    note.axis("off")
    note.text(0, 1, "\n".join("\n".join(textwrap.wrap(line, 100)) for line in result.lines()), va="top",
              family="monospace", fontsize=8, transform=note.transAxes)

    ax3 = fig.add_subplot(grid[:2, 1], projection="3d")
    planes = result.brick_planes
    cubes = []
    for box in result.boxes:
        lo = np.array([planes[a][box[a]] for a in range(3)])
        hi = np.array([planes[a][box[3 + a]] for a in range(3)])
        c = np.array([[(i & 1), (i >> 1 & 1), (i >> 2 & 1)] for i in range(8)]) * (hi - lo) + lo
        for quad in ((0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)):
            cubes.append(c[list(quad)])
    if cubes:
        ax3.add_collection3d(Poly3DCollection(cubes, facecolors=(1.0, 0.55, 0.1, 0.25), edgecolors=(0, 0, 0, 0.4),
                                              linewidths=0.3))
    volume_box_axes(ax3, scene)
    i = result.index
    if result.rays.hit[i]:
        o, d = result.rays.origin[i], result.rays.direction[i]
        ends = np.array([o + result.rays.s_near[i] * d, o + result.rays.s_far[i] * d])
        ax3.plot(*ends.T, color="red", lw=1.5)
    f = scene.camera.basis()[0]
    ax3.view_init(elev=25, azim=float(np.degrees(np.arctan2(f[1], f[0]))) + 75.0)  # from the side: the ray shows
    ax3.set_title(f"the {len(result.boxes)} occupancy boxes the ray (red) meets\n"
                  f"(of {result.box_count}: occupied bricks merged)")

    offset = result.offset
    written = fig.add_subplot(grid[0, 2])
    order = np.arange(len(result.keys))
    for mask, marker, colour, label in ((result.entries, ">", "tab:green", "entry face"),
                                        (~result.entries, "<", "tab:red", "exit face")):
        written.scatter(offset + result.keys[mask], order[mask], marker=marker, color=colour, s=36, label=label)
    written.set_ylabel("position in the\nlinked list")
    written.invert_yaxis()
    written.set_title("the pixel's list as segments.frag wrote it (read back from the GPU): one node per box "
                      "face crossed, in raster order")
    written.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    depth_ax = fig.add_subplot(grid[1, 2], sharex=written)
    order_sorted = np.argsort(result.keys, kind="stable")
    keys, entries = result.keys[order_sorted], result.entries[order_sorted]
    inside = int(np.sum(~entries) - np.sum(entries))
    depth = [max(inside, 0)]
    for e in entries:
        depth.append(depth[-1] + 1 if e else max(depth[-1] - 1, 0))
    if result.rays.hit[i]:
        xs = np.concatenate([[result.rays.s_near[i]], keys, [result.rays.s_far[i]]]) + offset
        depth_ax.step(xs, depth + [depth[-1]], where="post", color="k", lw=1.2)
    for a, b in result.intervals:
        depth_ax.axvspan(offset + a, offset + b, color="tab:orange", alpha=0.3)
    depth_ax.set_ylabel("boxes the ray\nis inside")
    depth_ax.set_title("sorted and swept with a depth counter (lib/segments.glsl): shaded, the intervals marched")
    samples_ax = fig.add_subplot(grid[2, 2], sharex=written)
    t = result.sample_t
    samples_taken_panel(samples_ax, t, result.valid, result.marched, "segments")
    samples_ax.set_xlabel("t: distance along the ray from the eye (world units)")
    for ax in (written, depth_ax, samples_ax):
        ax.grid(alpha=0.3)
        if result.rays.hit[i]:
            ax.axvline(offset + result.rays.s_near[i], color="0.4", ls="--", lw=1)
            ax.axvline(offset + result.rays.s_far[i], color="0.4", lw=1)
    samples_ax.legend(handles=[Line2D([], [], color="0.4", ls="--", label="box entry"),
                               Line2D([], [], color="0.4", label="box exit")],
                      loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    fig.suptitle("Empty-space skipping with segment lists (SparseLeap): one pixel's list of box-face crossings "
                 "and the intervals it marches")
    return fig
