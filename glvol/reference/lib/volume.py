"""Twin of ``glsl/lib/volume.glsl``: reconstruction of the scalar field.

The reference reconstructs exactly (float64 trilinear at the cell centres
with clamp-to-edge, no reduced-precision hardware weights), or with the
exact prefiltered B-spline and Catmull-Rom of :mod:`glvol.cubic`
(twins of ``glsl/lib/cubic.glsl``).
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

from ... import cubic
from ...errors import UnsupportedError


def sample_volume(
    data: np.ndarray, spacing: np.ndarray, p: np.ndarray, filter: str, coefficients: np.ndarray | None = None
) -> np.ndarray:
    """The field at world points ``p`` (..., 3), data units.

    Voxel centres sit at integer index coordinates; beyond them the edge
    value repeats (clamp-to-edge).  Filter ``cubic`` evaluates the B-spline
    with ``coefficients`` (default: :func:`glvol.cubic.bspline_coefficients`
    of ``data``).  Twin: glsl/lib/volume.glsl:sample_volume.
    """
    nz, ny, nx = data.shape
    size = np.array([nx, ny, nz], dtype=np.float64)
    extent = size * spacing
    x = (p + 0.5 * extent) / spacing - 0.5  # index coordinates (x, y, z)
    if filter == "cubic":
        if coefficients is None:
            coefficients = cubic.bspline_coefficients(data)
        return cubic.sample_bspline(coefficients, x)
    return sample_index(data, x, filter)


def sample_index(data: np.ndarray, x: np.ndarray, filter: str) -> np.ndarray:
    """:func:`sample_volume` at index coordinates ``x`` (..., 3) for the filters on the voxels."""
    nz, ny, nx = data.shape
    size = np.array([nx, ny, nz], dtype=np.float64)
    if filter == "catmull-rom":
        return cubic.sample_cubic(data.astype(np.float64), x, cubic.catmull_rom_weights)
    if filter == "bspline":  # the B-spline on the raw voxels: it smooths them
        return cubic.sample_bspline(data.astype(np.float64), x)
    x = np.clip(x, 0.0, size - 1.0)
    if filter == "nearest":
        # GL nearest: texel floor(tc * n) = floor(x + 0.5), clamped
        i = np.minimum(np.floor(x + 0.5), size - 1).astype(np.int64)
        return data[i[..., 2], i[..., 1], i[..., 0]].astype(np.float64)
    if filter not in ("linear", "linear-exact"):
        raise UnsupportedError(f"reference: filter {filter!r} is not implemented")
    i0 = np.clip(np.floor(x), 0, np.maximum(size - 2, 0)).astype(np.int64)
    i1 = np.minimum(i0 + 1, (size - 1).astype(np.int64))
    f = x - i0
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    x0, y0, z0 = i0[..., 0], i0[..., 1], i0[..., 2]
    x1, y1, z1 = i1[..., 0], i1[..., 1], i1[..., 2]
    d = data

    def lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
        return a + (b - a) * w

    c00 = lerp(d[z0, y0, x0].astype(np.float64), d[z0, y0, x1], fx)
    c10 = lerp(d[z0, y1, x0].astype(np.float64), d[z0, y1, x1], fx)
    c01 = lerp(d[z1, y0, x0].astype(np.float64), d[z1, y0, x1], fx)
    c11 = lerp(d[z1, y1, x0].astype(np.float64), d[z1, y1, x1], fx)
    return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz)


# Voxels of a block beyond its core that sample_index reads at a point in the
# core: trilinear one, Catmull-Rom two.
BLOCK_APRON = 2


class BlockReader:
    """:func:`sample_volume` on a lazily sliced array, read in blocks of ``block`` voxels a side.

    Each point is evaluated on the block whose core holds it (with an apron
    of :data:`BLOCK_APRON`, clamped to the volume), so the values are
    :func:`sample_volume`'s to the last bit (integer shifts of the index
    coordinates are exact).  Blocks stay in an LRU cache of at most
    ``max_bytes`` (at least one block); ``bytes_read`` and ``peak_bytes``
    count what was read and held.  Not for filter ``cubic`` (its prefilter
    needs the whole volume).
    """

    def __init__(self, data: Any, spacing: np.ndarray, filter: str, *, block: int = 64,
                 max_bytes: int = 256 << 20) -> None:
        if filter == "cubic":
            raise UnsupportedError("reference: filter \"cubic\" prefilters the whole volume; not available for a "
                                   "lazily read volume (use catmull-rom or linear)")
        self.data, self.filter, self.block = data, filter, int(block)
        nz, ny, nx = data.shape
        self.size = np.array([nx, ny, nz], dtype=np.float64)
        self.extent = self.size * spacing
        self.spacing = spacing
        self.count = np.ceil(self.size / self.block).astype(np.int64)
        self.max_bytes = int(max_bytes)
        self.blocks: OrderedDict[tuple[int, int, int], tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self.held = self.bytes_read = self.peak_bytes = 0

    def _get(self, key: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        entry = self.blocks.get(key)
        if entry is not None:
            self.blocks.move_to_end(key)
            return entry
        lo = np.maximum(np.asarray(key) * self.block - BLOCK_APRON, 0)
        hi = np.minimum((np.asarray(key) + 1) * self.block + BLOCK_APRON, self.size.astype(np.int64))
        values = np.asarray(self.data[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]])
        while self.blocks and self.held + values.nbytes > self.max_bytes:
            _, (_, old) = self.blocks.popitem(last=False)
            self.held -= old.nbytes
        entry = (lo.astype(np.float64), values)
        self.blocks[key] = entry
        self.held += values.nbytes
        self.bytes_read += values.nbytes
        self.peak_bytes = max(self.peak_bytes, self.held)
        return entry

    def __call__(self, p: np.ndarray) -> np.ndarray:
        """The field at world points ``p`` (..., 3), data units."""
        x = (p + 0.5 * self.extent) / self.spacing - 0.5
        flat = x.reshape(-1, 3)
        # the points' blocks: by the clamped coordinate sample_index reads around
        owner = np.clip(np.floor(np.clip(flat, 0.0, self.size - 1.0) / self.block), 0, self.count - 1).astype(np.int64)
        key = (owner[:, 2] * self.count[1] + owner[:, 1]) * self.count[0] + owner[:, 0]
        out = np.empty(flat.shape[0], dtype=np.float64)
        order = np.argsort(key, kind="stable")
        keys, starts = np.unique(key[order], return_index=True)
        ends = np.append(starts[1:], order.size)
        for k, a, b in zip(keys, starts, ends, strict=True):
            rows = order[a:b]
            bz, rem = divmod(int(k), int(self.count[0] * self.count[1]))
            by, bx = divmod(rem, int(self.count[0]))
            lo, values = self._get((bx, by, bz))
            local = np.clip(flat[rows], 0.0, self.size - 1.0) - lo
            out[rows] = sample_index(values, local, self.filter)
        return out.reshape(x.shape[:-1])
