"""The split of a frame's brick grid into regions, one per sort-last worker (:mod:`glvol.sortlast`).

A k-d tree of convex boxes of bricks (:class:`Region`), balanced by voxels
(:func:`kd_split`); at each split the nearer child is in front
(:func:`near_first`), which gives the regions' visibility order and the
order in which their tiles combine (:func:`composite_tree`).  Pure numpy:
the driver, the workers and the compositing benchmark share it.
docs/farm.md ("Sort-last").
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import compose
from .bricks import BrickGrid
from .errors import GlvolError, UnsupportedError

# Core voxels per brick tried when the scene sets no [render] brick_size, largest
# first (2^k - 2 aprons: no texture padding); the first whose k-d split is balanced.
AUTO_BRICK_SIZES = (254, 126, 62, 30, 14, 6)
# Largest region's voxels over the mean region's that the automatic brick size accepts.
BALANCE = 1.25


@dataclass(frozen=True)
class Region:
    """A box of bricks ``lo <= (bx, by, bz) < hi`` of a brick grid: one worker's part of a frame.

    The seam :meth:`glvol.gpu.bricks.BrickPass.render` draws through:
    :meth:`mask` says which bricks, :meth:`value_ranges` reads only them.
    """

    lo: tuple[int, int, int]
    hi: tuple[int, int, int]

    @property
    def key(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        return self.lo, self.hi

    @property
    def bricks(self) -> int:
        return int(np.prod([h - lo for lo, h in zip(self.lo, self.hi, strict=True)]))

    def voxel_box(self, grid: BrickGrid) -> tuple[tuple[int, int], ...]:
        """Voxel ranges [lo, hi) per axis (x, y, z) of the region's brick cores."""
        return tuple((lo * grid.brick, min(hi * grid.brick, n))
                     for lo, hi, n in zip(self.lo, self.hi, grid.size_xyz, strict=True))

    def read_box(self, grid: BrickGrid) -> tuple[tuple[int, int], ...]:
        """Voxel ranges [lo, hi) per axis (x, y, z) the region's bricks read: cores and apron."""
        return tuple((max(0, lo - grid.apron), min(hi + grid.apron, n))
                     for (lo, hi), n in zip(self.voxel_box(grid), grid.size_xyz, strict=True))

    def voxels(self, grid: BrickGrid) -> int:
        return int(np.prod([hi - lo for lo, hi in self.voxel_box(grid)]))

    def mask(self, grid: BrickGrid) -> np.ndarray:
        """(nbz, nby, nbx) bool: True for the region's bricks."""
        nx, ny, nz = grid.count
        mask = np.zeros((nz, ny, nx), dtype=bool)
        (x0, y0, z0), (x1, y1, z1) = self.lo, self.hi
        mask[z0:z1, y0:y1, x0:x1] = True
        return mask

    def value_ranges(self, data: Any, grid: BrickGrid, scale: float, offset: float) -> tuple[np.ndarray, np.ndarray]:
        """:func:`glvol.bricks.brick_value_ranges` for the region's bricks only (core and apron; one
        read of each brick's block); other bricks get 0 (the mask leaves them out)."""
        nx, ny, nz = grid.count
        lo = np.zeros((nz, ny, nx), np.float64)
        hi = np.zeros((nz, ny, nx), np.float64)
        a, b = grid.apron, grid.brick
        sx, sy, sz = grid.size_xyz
        for bz in range(self.lo[2], self.hi[2]):
            for by in range(self.lo[1], self.hi[1]):
                for bx in range(self.lo[0], self.hi[0]):
                    block = np.asarray(data[max(0, bz * b - a):min(sz, (bz + 1) * b + a),
                                            max(0, by * b - a):min(sy, (by + 1) * b + a),
                                            max(0, bx * b - a):min(sx, (bx + 1) * b + a)])
                    lo[bz, by, bx] = block.min()
                    hi[bz, by, bx] = block.max()
        return (lo - offset) / scale, (hi - offset) / scale


@dataclass(frozen=True)
class KdNode:
    """A node of the k-d split: a leaf holds ``region`` (``leaf`` = its number); an inner node
    splits its box at brick ``split`` along ``axis`` (0 = x): ``low`` holds indices < split."""

    box: Region
    axis: int = -1
    split: int = 0
    low: KdNode | None = None
    high: KdNode | None = None
    leaf: int = -1

    def leaves(self) -> list[KdNode]:
        """Leaves left to right (their numbers are in this order)."""
        if self.low is None:
            return [self]
        return self.low.leaves() + self.high.leaves()  # type: ignore[union-attr]


def kd_split(grid: BrickGrid, parts: int) -> KdNode:
    """Split the whole grid into ``parts`` boxes of bricks, balanced by voxels.

    Each node gives half its regions to each side (``n // 2`` low) and cuts
    its longest axis (in voxels) that allows it at the brick face that makes
    the voxels per region of the two sides most alike; where no cut leaves
    both halves bricks enough, the sides get the shares of the regions
    their voxels ask for (9 bricks into 8 regions: 3 and 5).
    """
    if parts < 1:
        raise GlvolError(f"sort-last: expected 1 or more regions, got {parts}")
    if parts > grid.total:
        raise UnsupportedError(f"sort-last: {parts} regions but the brick grid has only {grid.total} bricks "
                               f"(bricks of {grid.brick} voxels); lower [render] brick_size")
    counter = iter(range(parts))

    def build(region: Region, n: int) -> KdNode:
        if n == 1:
            return KdNode(box=region, leaf=next(counter))
        box = region.voxel_box(grid)
        axes = sorted((a for a in range(3) if region.hi[a] - region.lo[a] >= 2),
                      key=lambda a: -(box[a][1] - box[a][0]))
        total = region.voxels(grid)
        best = None
        # halves first (a balanced tree of compact boxes); other shares only where no cut
        # leaves both halves bricks enough
        for flexible in (False, True):
            for axis in axes:  # the longest axis with a cut that leaves bricks enough on both sides
                width = box[axis][1] - box[axis][0]
                for s in range(region.lo[axis] + 1, region.hi[axis]):
                    low = Region(region.lo, tuple(s if a == axis else region.hi[a] for a in range(3)))
                    high = Region(tuple(s if a == axis else region.lo[a] for a in range(3)), region.hi)
                    fraction = (min(s * grid.brick, grid.size_xyz[axis]) - box[axis][0]) / width
                    # flexible: the low side's share of the n regions is its share of the voxels,
                    # as near as the bricks allow
                    n_low = min(max(round(n * fraction), 1, n - high.bricks), n - 1, low.bricks) \
                        if flexible else n // 2
                    if n_low > low.bricks or n - n_low > high.bricks:
                        continue
                    error = abs(fraction * total / n_low - (1 - fraction) * total / (n - n_low))
                    if best is None or error < best[0]:
                        best = (error, axis, s, low, high, n_low)
                if best is not None:
                    break
            if best is not None:
                break
        if best is None:
            raise UnsupportedError(f"sort-last: cannot split {region.bricks} bricks into {n} boxes")
        _, axis, s, low, high, n_low = best
        return KdNode(box=region, axis=axis, split=s, low=build(low, n_low), high=build(high, n - n_low))

    return build(Region((0, 0, 0), grid.count), parts)


def near_first(node: KdNode, grid: BrickGrid, eye_voxel: np.ndarray | None, direction: np.ndarray) -> bool:
    """True if every ray meets ``node.low``'s samples before ``node.high``'s.

    Perspective (``eye_voxel``, the eye in voxel coordinates): the low side
    first when the eye is below the split face (a ray from an eye on the
    face meets one side only).  Orthographic: along the sign of the view
    direction, as :meth:`BrickGrid.visibility_order`.
    """
    if eye_voxel is not None:
        return bool(eye_voxel[node.axis] < node.split * grid.brick)
    return bool(direction[node.axis] >= 0)


def visibility_order(tree: KdNode, grid: BrickGrid, eye_voxel: np.ndarray | None,
                     direction: np.ndarray) -> list[int]:
    """Leaf numbers front to back."""
    if tree.low is None:
        return [tree.leaf]
    first, second = (tree.low, tree.high) if near_first(tree, grid, eye_voxel, direction) else (tree.high, tree.low)
    return visibility_order(first, grid, eye_voxel, direction) + \
        visibility_order(second, grid, eye_voxel, direction)  # type: ignore[arg-type]


def view_of(scene: Any) -> tuple[np.ndarray | None, np.ndarray]:
    """(the eye in voxel coordinates or None for orthographic, the view direction)."""
    cam = scene.camera
    volume = scene.volume
    direction = np.asarray(cam.basis()[0], dtype=np.float64)
    if cam.projection == "orthographic":
        return None, direction
    size = np.asarray(volume.size_xyz, dtype=np.float64)
    return np.asarray(cam.eye, dtype=np.float64) / np.asarray(volume.spacing, dtype=np.float64) + size / 2, direction


def composite_tree(mode: str, tree: KdNode, tiles: Sequence[compose.Tile], grid: BrickGrid,
                   eye_voxel: np.ndarray | None, direction: np.ndarray) -> compose.Tile:
    """The tiles (indexed by leaf number) combined along the k-d tree, nearer child first."""
    if tree.low is None:
        return tiles[tree.leaf]
    low = composite_tree(mode, tree.low, tiles, grid, eye_voxel, direction)
    high = composite_tree(mode, tree.high, tiles, grid, eye_voxel, direction)  # type: ignore[arg-type]
    if near_first(tree, grid, eye_voxel, direction):
        return compose.combine(mode, low, high)
    return compose.combine(mode, high, low)


def _split_error(grid: BrickGrid, parts: int) -> float:
    voxels = [leaf.box.voxels(grid) for leaf in kd_split(grid, parts).leaves()]
    return max(voxels) / (sum(voxels) / parts)


def choose_brick_size(scene: Any, parts: int) -> int:
    """``[render] brick_size`` if set, else the largest of :data:`AUTO_BRICK_SIZES` whose k-d split
    into ``parts`` is balanced within :data:`BALANCE` (the smallest if none is)."""
    if scene.render.brick_size is not None:
        return int(scene.render.brick_size)
    size = scene.volume.size_xyz
    for brick in AUTO_BRICK_SIZES:
        grid = BrickGrid(size, brick)
        with contextlib.suppress(UnsupportedError):
            if grid.total >= parts and _split_error(grid, parts) <= BALANCE:
                return brick
    return AUTO_BRICK_SIZES[-1]
