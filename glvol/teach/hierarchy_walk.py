"""Figure "hierarchy-walk": the pyramid nodes one pixel's ray visits with ``skipping = "hierarchy"``.

After a GPU render with ``skipping = "hierarchy"`` the packed pyramid the
renderer uploaded (:func:`glvol.skipping.pyramid`, one 3-D texture) and its
uniforms are read back (:func:`.skip_trace.structures`), and
:func:`.skip_trace.walk_hierarchy`, a twin of ``march_skipping`` in
``glsl/lib/hierarchy.glsl``, walks every pixel's ray through it: at each
position it descends from one level above the last node to the first node
that is empty (leap over it) or full (march it).  The grid pieces its
occupied nodes mark (:func:`.skip_trace.marched_pieces`, the twin of
``run_add``) are counted like the GPU's ``steps`` AOV; the figure prints how
many pixels agree, and the tests require all but float-rounding cases.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..reference.march import Rays
from ..reference.raycast import volume_sampler
from ..renderer import Renderer, RenderOutput
from ..scene import Scene
from ..skipping import BRICK
from . import skip_trace
from .common import display, pyplot, samples_taken_panel

NAME = "hierarchy-walk"
SUMMARY = "one pixel's walk through the skipping pyramid: the nodes (level, t interval) it leaps or marches, " \
          "and the samples it takes"
DEFAULT_SCENE = "layers"
MODES = ("dvr", "iso")  # mip and minip walks also skip by value (not traced)


@dataclass
class HierarchyWalk(skip_trace.OnePixelTrace):
    scene: Scene
    render: RenderOutput               # skipping = hierarchy, with steps
    steps_none: np.ndarray             # (H, W) steps AOV without skipping
    twin: np.ndarray                   # (H, W) the twin's steps
    walk: skip_trace.Walk              # every pixel's visits
    rays: Rays
    levels: int
    pixel: tuple[int, int]
    marched: np.ndarray                # (n,) the pixel's pieces n_first + j the hierarchy marches
    valid: np.ndarray                  # (n,) the pieces none marches (up to its stop)
    sample_t: np.ndarray               # (n,) their sample positions, t from the eye
    value: np.ndarray                  # (n,) the volume's value there (reference sampler)

    def visits(self) -> dict[str, np.ndarray]:
        return self.walk.of(self.index)

    def lines(self) -> list[str]:
        px, py = self.pixel
        v = self.visits()
        per_level = ", ".join(f"{level}: {int(np.sum(~v['occupied'] & (v['level'] == level)))} leapt / "
                              f"{int(np.sum(v['occupied'] & (v['level'] == level)))} marched"
                              for level in range(self.levels))
        hit = self.rays.hit.reshape(self.twin.shape)
        pixels, differ, worst = self.disagreement
        return [
            f"pixel ({px}, {py}): {len(v['s'])} nodes visited (level {per_level})",
            f"samples: without skipping {int(self.steps_none[py, px])}, hierarchy {int(self.marched.sum())} "
            f"(twin) / {int(self.render.steps[py, px])} (GPU steps AOV)",
            f"twin vs GPU steps AOV over the image: differ at {differ} of {pixels} pixels (by at most {worst}), "
            f"{int(self.twin[hit].sum())} vs {int(self.render.steps[hit].sum())} samples in all",
        ]


def default_pixel(result_twin: np.ndarray, gpu: np.ndarray, none: np.ndarray, walk: skip_trace.Walk,
                  shape: tuple[int, int]) -> tuple[int, int]:
    """The pixel whose walk alternates most between leaping and marching (then: saves most samples),
    among those where the twin and the GPU agree."""
    count = shape[0] * shape[1]
    switches = np.zeros(count, np.int64)
    same_ray = walk.ray[1:] == walk.ray[:-1]
    change = same_ray & (walk.occupied[1:] != walk.occupied[:-1])
    np.add.at(switches, walk.ray[1:][change], 1)
    saved = (none - gpu).reshape(-1)
    score = np.where((result_twin == gpu).reshape(-1) & (gpu.reshape(-1) > 0), switches * 1e6 + saved, -1.0)
    if score.max(initial=-1.0) < 0:  # no ray marches anything: the centre pixel's walk is all leaps
        return shape[1] // 2, shape[0] // 2
    py, px = np.unravel_index(int(np.argmax(score)), shape)
    return int(px), int(py)


def compute(renderer: Renderer, scene: Scene, pixel: tuple[int, int] | None = None) -> HierarchyWalk:
    t = skip_trace.traced(renderer, scene, NAME, MODES, "hierarchy", pixel)
    scene, variant, shape, none, out, structures, rays = (t.scene, t.variant, t.shape, t.steps_none, t.render,
                                                          t.structures, t.rays)
    walk = skip_trace.walk_hierarchy(variant, rays, structures.pyramid, structures.uniforms)
    occ = walk.occupied
    pad = skip_trace.pad_for(scene)
    twin = skip_trace.twin_steps(rays, walk.ray[occ], walk.s[occ], walk.s_exit[occ], pad, none).reshape(shape)
    if pixel is None:
        pixel = default_pixel(twin, out.steps, none, walk, shape)
    index = pixel[1] * shape[1] + pixel[0]
    one = skip_trace.pixel_rays(scene, [index])
    mine = walk.ray == index
    pick = mine & occ
    marched, _ = skip_trace.marched_pieces(one, np.zeros(int(pick.sum()), np.int64), walk.s[pick],
                                           walk.s_exit[pick], pad, none.reshape(-1)[[index]])
    n = marched.shape[1]
    valid = skip_trace.piece_valid(one, n)[0] & (np.cumsum(skip_trace.piece_valid(one, n)[0])
                                                 <= none.reshape(-1)[index])
    s = skip_trace.piece_midpoints(one, 0, n)
    points = one.origin[0] + s[:, None] * one.direction[0]
    value = volume_sampler(scene)(points) if n else np.zeros(0)
    return HierarchyWalk(variant, out, none, twin, walk, rays, int(structures.uniforms["u_levels"]), pixel,
                         marched[0], valid, one.t_offset[0] + s, value)


def draw(result: HierarchyWalk) -> Any:
    plt = pyplot()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    scene = result.scene
    fig = plt.figure(figsize=(16, 8.2), layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(1, 2.4), height_ratios=(2.2, 0.8, 1.3))
    image = fig.add_subplot(grid[:2, 0])
    image.imshow(display(result.render.color), interpolation="nearest")
    px, py = result.pixel
    image.plot([px], [py], marker="+", color="red", markersize=18, markeredgewidth=2)
    image.set_title(f"GPU render (skipping = hierarchy)\npixel ({px}, {py})")
    image.set_xlabel("x (pixels)")
    image.set_ylabel("y (pixels)")
    note = fig.add_subplot(grid[2, 0])
    note.axis("off")
    import textwrap

    note.text(0, 1, "\n".join("\n".join(textwrap.wrap(line, 60)) for line in result.lines()), va="top",
              family="monospace", fontsize=8, transform=note.transAxes)

    v = result.visits()
    offset = float(result.rays.t_offset[result.index])
    walk_ax = fig.add_subplot(grid[0, 1])
    for s0, s1, level, start, occupied in zip(v["s"], v["s_exit"], v["level"], v["start"], v["occupied"],
                                              strict=True):
        t0, t1 = offset + s0, offset + s1
        walk_ax.barh(level, t1 - t0, left=t0, height=0.6, color="tab:orange" if occupied else "0.75",
                     edgecolor="k", linewidth=0.5)
        if start > level:  # the descent: the nodes tested above the one taken
            walk_ax.plot([t0, t0], [start, level], color="tab:blue", lw=0.8, marker="o", markersize=2.5)
    walk_ax.set_yticks(range(result.levels))
    walk_ax.set_yticklabels([f"0: one brick ({BRICK}³ voxels)"]
                            + [f"{level}: {2 ** level}³ bricks" for level in range(1, result.levels)])
    walk_ax.set_ylim(-0.6, result.levels - 0.4)
    walk_ax.set_ylabel("pyramid level (node size)")
    walk_ax.set_title("the walk: each bar is one node visited, its t interval along the ray")
    walk_ax.legend(handles=[Patch(color="0.75", label="empty node: leapt over"),
                            Patch(color="tab:orange", label="occupied node (full or a brick): marched"),
                            Line2D([], [], color="tab:blue", marker="o", markersize=3,
                                   label="descent: mixed nodes tested")],
                   loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)
    samples_ax = fig.add_subplot(grid[1, 1], sharex=walk_ax)
    t = result.sample_t
    samples_taken_panel(samples_ax, t, result.valid, result.marched, "hierarchy")
    value_ax = fig.add_subplot(grid[2, 1], sharex=walk_ax)
    value_ax.plot(t[result.valid], result.value[result.valid], ".", color="0.65", markersize=3,
                  label="sample skipped")
    value_ax.plot(t[result.marched], result.value[result.marched], ".", color="k", markersize=3,
                  label="sample marched")
    if scene.render.mode == "iso":
        for iso in scene.isos:
            value_ax.axhline(iso.value, color="tab:red", lw=0.8, ls="--", label=f"iso {iso.value:g}")
    if scene.render.mode == "dvr" and len(t):
        alpha_ax = value_ax.twinx()
        alpha_ax.plot(t[result.valid], scene.transfer.evaluate(result.value[result.valid])[:, 3], color="tab:orange",
                      lw=0.9, alpha=0.8)
        alpha_ax.set_ylabel("TF opacity a(value)", color="tab:orange")
        alpha_ax.set_ylim(bottom=0)
    value_ax.set_ylabel("value at the sample\n(data units)")
    value_ax.set_xlabel("t: distance along the ray from the eye (world units)")
    value_ax.set_title("the volume there: every skipped sample lies in an empty brick")
    value_ax.legend(loc="center left", fontsize=8)
    for ax in (walk_ax, samples_ax, value_ax):
        ax.grid(alpha=0.3)
        hit = result.rays.hit[result.index]
        if hit:
            for s, style in ((result.rays.s_near[result.index], "--"), (result.rays.s_far[result.index], "-")):
                ax.axvline(offset + s, color="0.4", ls=style, lw=1)
    fig.suptitle("Empty-space skipping with a hierarchy: the min-max pyramid walked along one ray "
                 "(twin of lib/hierarchy.glsl on the pyramid the GPU reads)")
    return fig
