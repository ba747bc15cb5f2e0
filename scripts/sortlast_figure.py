"""The figure of docs/farm.md "Sort-last": the order of compositing, from a real k-d split.

    .venv/bin/python scripts/sortlast_figure.py [--parts 8] [--size 256] [--out docs/images]

Splits the blobs volume (96 x 96 x 144 voxels) into ``--parts`` regions with
glvol.regions.kd_split, renders each region in this process
(glvol.sortlast.render_local, what each worker computes), composites them
and checks the result against the single-pass render (<= 1e-5), then draws
(a) the regions in 3-D coloured by their place in the visibility order, with
the eye; (b) the composite with each region's tile (the pixels its rays
reached) outlined and numbered by that place; (c) the k-d tree as the
compositing tree: each inner node is one ``over``, nearer child on the left.
Writes OUT/sortlast_order.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import glvol
from glvol import io, regions, sortlast, synthetic
from glvol.bricks import BrickGrid

ROOT = Path(__file__).resolve().parent.parent
TF = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.05), (1.0, 1.0, 0.8, 0.3, 0.6)))


def up_is_z(p: np.ndarray) -> np.ndarray:
    """glvol's (x, y up, z) -> matplotlib's (x, z, y up)."""
    return np.asarray(p)[..., [0, 2, 1]]


def box_faces(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    c = up_is_z(np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]))
    quads = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [c[list(q)] for q in quads]


def draw_tree(ax, node, grid, eye_voxel, direction, rank, colours, x=0.5, y=1.0, width=0.5) -> None:
    axis_name = "xyz"
    if node.low is None:
        ax.text(x, y, f"R{node.leaf}\n#{rank[node.leaf]}", ha="center", va="center", fontsize=8,
                bbox=dict(boxstyle="round", fc=colours[rank[node.leaf]], alpha=0.9))
        return
    near_low = regions.near_first(node, grid, eye_voxel, direction)
    first, second = (node.low, node.high) if near_low else (node.high, node.low)
    ax.text(x, y, f"over\n{axis_name[node.axis]} = {node.split * grid.brick}", ha="center", va="center",
            fontsize=7, bbox=dict(boxstyle="round", fc="white"))
    for child, cx in ((first, x - width / 2), (second, x + width / 2)):
        ax.plot([x, cx], [y - 0.04, y - 0.2 + 0.04], color="0.5", lw=0.8)
        draw_tree(ax, child, grid, eye_voxel, direction, rank, colours, cx, y - 0.2, width / 2)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", type=int, default=8)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    volume = glvol.Volume(synthetic.blobs(96), spacing=(1.0, 1.0, 1.5))
    scene = glvol.Scene(volume=volume, transfer=TF,
                        camera=glvol.Camera(eye=(150, 110, 260), target=(0, 0, 0), fov=35.0),
                        render=glvol.RenderSettings(width=args.size, height=args.size, step=0.5, termination=1.0))
    with glvol.Renderer() as renderer:
        want = renderer.render(scene)
        result = sortlast.render_local(renderer, scene, args.parts)
    diff = float(np.abs(result.color - want).max())
    print(f"{args.parts} regions, bricks of {result.brick_size}: max |composite - single pass| = {diff:.2e}")
    assert diff <= 1e-5, diff
    grid = BrickGrid(volume.size_xyz, result.brick_size)
    eye_voxel, direction = regions.view_of(scene.with_render(brick_size=result.brick_size))
    rank = {leaf: i for i, leaf in enumerate(result.order)}
    colours = plt.cm.turbo(np.linspace(0.05, 0.95, args.parts))

    fig = plt.figure(figsize=(15, 5.2))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    spacing = np.asarray(volume.spacing)
    size = np.asarray(volume.size_xyz, float)
    for leaf in result.tree.leaves():
        box = np.asarray(leaf.box.voxel_box(grid), float)
        lo, hi = (box[:, 0] - size / 2) * spacing, (box[:, 1] - size / 2) * spacing
        shrink = 0.1 * (hi - lo)  # exploded: each box shrunk about its centre
        ax.add_collection3d(Poly3DCollection(box_faces(lo + shrink, hi - shrink), facecolor=colours[rank[leaf.leaf]],
                                             edgecolor="k", linewidths=0.4, alpha=0.35))
        ax.text(*up_is_z(0.5 * (lo + hi)), f"#{rank[leaf.leaf]}", ha="center", fontsize=10, weight="bold")
    lim = 0.6 * float(volume.extent.max())
    ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim), ax.set_zlim(-lim, lim)
    ax.set_xlabel("x"), ax.set_ylabel("z"), ax.set_zlabel("y (up)")
    eye = np.asarray(scene.camera.eye, float)
    # seen from the camera's side, turned 25 degrees so that the boxes behind show
    ax.view_init(elev=float(np.degrees(np.arctan2(eye[1], np.hypot(eye[0], eye[2])))),
                 azim=float(np.degrees(np.arctan2(eye[2], eye[0]))) - 25.0)
    ax.set_title(f"(a) k-d split into {args.parts} regions (exploded), eye at {tuple(int(v) for v in eye)}\n"
                 "#: place in the visibility order", fontsize=9)

    ax = fig.add_subplot(1, 3, 2)
    ax.imshow(io.to_png_pixels(result.color)[..., :3])  # premultiplied: over black
    for leaf in result.tree.leaves():
        x0, y0, x1, y1 = result.tasks[leaf.leaf]["tile"].rect
        c = colours[rank[leaf.leaf]]
        ax.add_patch(plt.Rectangle((x0 - 0.5, y0 - 0.5), x1 - x0, y1 - y0, fill=False, ec=c, lw=1.5))
        ax.text(x0 + 2, y0 + 10, f"#{rank[leaf.leaf]}", color="black", fontsize=8,
                bbox=dict(fc=c, ec="none", pad=1))
    ax.set_axis_off()
    ax.set_title(f"(b) the composite and each region's tile\n(max |composite - single pass| = {diff:.1e})",
                 fontsize=9)

    ax = fig.add_subplot(1, 3, 3)
    draw_tree(ax, result.tree, grid, eye_voxel, direction, rank, colours)
    ax.set_xlim(0, 1), ax.set_ylim(0.0, 1.08)
    ax.set_axis_off()
    ax.set_title("(c) the compositing tree: one over per split,\nnearer child first (left)", fontsize=9)
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "sortlast_order.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
