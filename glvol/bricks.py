"""Bricks on the CPU side: the brick grid, each brick's texels with their apron,
the visibility order, per-brick value ranges and the LRU cache of resident bricks.

Pure numpy (no GL); :mod:`glvol.gpu.bricks` uploads and draws what this
module describes.  See docs/bricks.md for the design.

Brick grid
    Brick ``b`` (per axis) owns the voxels ``b*B .. min((b+1)*B, n) - 1`` and
    the part of the box whose sample points have voxel coordinate
    ``u = tc*n`` with ``floor(u / B) == b`` (clamped to the grid), exactly the
    test ``in_brick`` of ``glsl/lib/bricks.glsl``.  Its texture holds the
    core plus an apron of ``APRON`` voxels on each side (clamped to the
    volume's edge, which is what the single texture's clamp-to-edge
    returns), padded to a power of two per axis so that the shader's mapping
    from volume to brick texture coordinates is exact in float32.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import UnsupportedError

# Voxels beyond a brick's core that nearest and trilinear reconstruction
# read at a sample the brick owns (apron_for adds what other features read).
APRON = 1
# Voxels read beyond a point by each filter: trilinear one, the cubic kernels two.
FILTER_REACH = {"nearest": 1, "linear": 1, "linear-exact": 1, "cubic": 2, "catmull-rom": 2, "bspline": 2}
# Core voxels per axis when bricking is chosen automatically (an axis over
# the texture limit, no [render] brick_size): 2^k - 2 APRON so the texture is
# exactly 2^k; docs/bricks.md measures the choice.
AUTO_BRICK_TEXTURE = 256
# [render] memory_budget when the scene does not set one.
DEFAULT_MEMORY_BUDGET = 1 << 30


def apron_for(filter_: str, *, gradient: bool, sample_reach: float) -> int:
    """Voxels of apron a brick needs: what ``filter_`` reads around a point,
    one more for central-difference gradients (shading, iso normals), and
    ``sample_reach``: how far (voxels, any axis) beyond the brick's core the
    points it samples may lie (iso's refinement and padding pieces,
    pre-integration's front values: 1.5 steps, glsl/lib/bricks.glsl)."""
    reach = int(np.ceil(sample_reach - 1e-9)) if sample_reach > 0 else 0
    return FILTER_REACH[filter_] + (1 if gradient else 0) + reach


def _next_pow2(n: int) -> int:
    return 1 << max(0, int(n) - 1).bit_length()


def auto_brick_size(max_texture_size: int, apron: int = APRON) -> int:
    """Core voxels of an automatic brick: the texture ``min(AUTO_BRICK_TEXTURE, limit)``
    (a power of two) minus aprons."""
    texture = min(AUTO_BRICK_TEXTURE, 1 << (int(max_texture_size).bit_length() - 1))
    return max(1, texture - 2 * apron)


@dataclass(frozen=True)
class BrickGrid:
    """The bricks of a volume of ``size_xyz`` voxels with ``brick`` core voxels per axis.

    ``count``: bricks per axis (x, y, z); ``texture``: the brick texture's
    size per axis (x, y, z), a power of two >= core + 2 aprons.
    """

    size_xyz: tuple[int, int, int]
    brick: int
    apron: int = APRON

    @property
    def count(self) -> tuple[int, int, int]:
        return tuple(-(-n // self.brick) for n in self.size_xyz)  # type: ignore[return-value]

    @property
    def texture(self) -> tuple[int, int, int]:
        return tuple(_next_pow2(min(self.brick, n) + 2 * self.apron) for n in self.size_xyz)  # type: ignore[return-value]

    @property
    def total(self) -> int:
        nx, ny, nz = self.count
        return nx * ny * nz

    def indices(self) -> Iterator[tuple[int, int, int]]:
        """Every brick index (bx, by, bz)."""
        nx, ny, nz = self.count
        for bz in range(nz):
            for by in range(ny):
                for bx in range(nx):
                    yield bx, by, bz

    def core(self, index: tuple[int, int, int]) -> tuple[tuple[int, int], ...]:
        """Voxel ranges [lo, hi) of the brick's core per axis (x, y, z)."""
        return tuple((b * self.brick, min((b + 1) * self.brick, n)) for b, n in zip(index, self.size_xyz, strict=True))

    def texel_origin(self, index: tuple[int, int, int]) -> tuple[float, float, float]:
        """Voxel coordinate (x, y, z) of the brick texture's first texel: core origin - apron."""
        return tuple(float(b * self.brick - self.apron) for b in index)  # type: ignore[return-value]

    def world_box(self, index: tuple[int, int, int],
                  spacing: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """The brick core's world box (lo, hi): the volume box is centred on the origin."""
        size = np.asarray(self.size_xyz, dtype=np.float64)
        sp = np.asarray(spacing, dtype=np.float64)
        core = np.asarray(self.core(index), dtype=np.float64)
        return (core[:, 0] - size / 2) * sp, (core[:, 1] - size / 2) * sp

    def texels(self, data: Any, index: tuple[int, int, int], convert: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """The brick texture's texels, shape (tz, ty, tx), C order: the core, the apron
        (edge voxels repeated beyond the volume), zeros in the power-of-two padding.

        ``data`` is sliced once per brick (a lazy array reads only that
        block); ``convert`` maps data to texels (``glvol.volume._texels``).
        """
        lo = [b * self.brick - self.apron for b in index]
        hi = [min((b + 1) * self.brick, n) + self.apron for b, n in zip(index, self.size_xyz, strict=True)]
        clo = [max(0, v) for v in lo]
        chi = [min(n, v) for v, n in zip(hi, self.size_xyz, strict=True)]
        block = convert(np.asarray(data[clo[2]:chi[2], clo[1]:chi[1], clo[0]:chi[0]]))
        pad = [(clo[a] - lo[a], hi[a] - chi[a]) for a in (2, 1, 0)]
        block = np.pad(block, pad, mode="edge")
        tx, ty, tz = self.texture
        out = np.zeros((tz, ty, tx), dtype=block.dtype)
        out[: block.shape[0], : block.shape[1], : block.shape[2]] = block
        return out

    def visibility_order(self, eye: np.ndarray | None, direction: np.ndarray,
                         spacing: tuple[float, float, float]) -> list[tuple[int, int, int]]:
        """Brick indices so that every ray meets its bricks in this order (the groups of
        :meth:`visibility_groups`, one after the other)."""
        return [index for group in self.visibility_groups(eye, direction, spacing) for index in group]

    def visibility_groups(self, eye: np.ndarray | None, direction: np.ndarray,
                          spacing: tuple[float, float, float]) -> list[list[tuple[int, int, int]]]:
        """Brick indices in groups: every ray meets its bricks group after group, and
        no ray meets two bricks of one group.

        Perspective (``eye`` given): along a ray from the eye each coordinate
        moves monotonically away from the eye's, so the per-axis distance in
        bricks from the eye's brick (clamped to the grid) never decreases and
        grows at every brick face: its sum over the axes grows by one at every
        face a ray crosses.  Orthographic (``eye`` None): the same with the
        index counted along the sign of ``direction``.  A group is one value of
        that sum, so the draws of a group touch disjoint pixels' states
        (glvol/gpu/bricks.py needs no barrier between them).
        """
        count = np.asarray(self.count)
        idx = np.stack(np.meshgrid(*[np.arange(c) for c in count], indexing="ij"), axis=-1).reshape(-1, 3)
        if eye is not None:
            size = np.asarray(self.size_xyz, dtype=np.float64)
            voxel = np.asarray(eye, dtype=np.float64) / np.asarray(spacing) + size / 2
            eye_brick = np.clip(np.floor(voxel / self.brick), 0, count - 1)
            key = np.abs(idx - eye_brick).sum(axis=1)
        else:
            d = np.asarray(direction, dtype=np.float64)
            key = np.where(d >= 0, idx, count - 1 - idx).sum(axis=1)
        order = np.argsort(key, kind="stable")
        groups: list[list[tuple[int, int, int]]] = []
        last = None
        for i in order:
            if key[i] != last:
                groups.append([])
                last = key[i]
            groups[-1].append(tuple(int(v) for v in idx[i]))
        return groups


# Bytes of voxels the range pass holds per slab (two slabs and their apron at once).
RANGE_SLAB_BYTES = 64 << 20


def brick_value_ranges(data: Any, grid: BrickGrid, scale: float, offset: float,
                       slab_bytes: int = RANGE_SLAB_BYTES, presence: Any = None,
                       read_chunk: Callable[[tuple[int, ...]], np.ndarray] | None = None,
                       on_brick: Callable[[tuple[int, int, int], float, float], None] | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Per-brick (lo, hi) in texel units over the core and apron, shape (nbz, nby, nbx):
    :func:`brick_value_ranges_steps` run to the end."""
    steps = brick_value_ranges_steps(data, grid, scale, offset, slab_bytes, presence, read_chunk, on_brick)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


RangeSteps = Generator[float, None, tuple[np.ndarray, np.ndarray]]


def brick_value_ranges_steps(data: Any, grid: BrickGrid, scale: float, offset: float,
                             slab_bytes: int = RANGE_SLAB_BYTES, presence: Any = None,
                             read_chunk: Callable[[tuple[int, ...]], np.ndarray] | None = None,
                             on_brick: Callable[[tuple[int, int, int], float, float], None] | None = None
                             ) -> RangeSteps:
    """The range pass one read at a time: yields the fraction of the volume done (after each
    slab, or each brick with stored chunks) and returns per-brick (lo, hi) in texel units over
    the core and apron, shape (nbz, nby, nbx).  The viewer runs it between frames.

    One pass over the data in z slabs of one brick layer each, every voxel
    read once (a chunked store whose chunks align with the bricks reads
    each chunk once): a slab is finished when the next one has been read,
    with the planes of its neighbours as the z apron, so at most two slabs
    are held and none is kept.  A slab of more than ``slab_bytes`` is cut
    into columns of whole bricks in y and x (each read with its apron), so
    host memory stays bounded whatever the volume's size.

    ``presence`` (:class:`glvol.stores.ChunkPresence`, a sparse zarr store):
    a brick whose core and apron touch only absent chunks has the fill
    value as its range, unread; the others from their parts of the stored
    chunks, each chunk read once (``read_chunk(coords)`` reads one; default:
    from ``data``, cached here), and ``on_brick((bx, by, bz), lo, hi)`` is called
    as soon as a brick with stored chunks has its range (texel units), while
    those chunks are the last read.
    """
    if presence is not None and presence.present.mean() < 0.5:
        return (yield from _sparse_value_ranges(data, grid, presence, scale, offset, read_chunk, on_brick))
    nbx, nby, nbz = grid.count
    nx, ny, nz = grid.size_xyz
    lo = np.empty((nbz, nby, nbx), np.float64)
    hi = np.empty((nbz, nby, nbx), np.float64)
    a, b = grid.apron, grid.brick
    itemsize = np.dtype(data.dtype).itemsize
    # columns of cy x cx bricks whose slab (b planes, with the apron) fits slab_bytes
    cx, cy = nbx, nby
    while cx > 1 and b * (min(ny, cy * b) + 2 * a) * (min(nx, cx * b) + 2 * a) * itemsize > slab_bytes:
        cx = (cx + 1) // 2
    while cy > 1 and b * (min(ny, cy * b) + 2 * a) * (min(nx, cx * b) + 2 * a) * itemsize > slab_bytes:
        cy = (cy + 1) // 2
    def finish(bz: int, ext: np.ndarray, bys: range, bxs: range, ya: int, xa: int) -> None:
        for by in bys:
            y0, y1 = max(0, by * b - a) - ya, min(ny, (by + 1) * b + a) - ya
            rows = ext[:, y0:y1]
            for bx in bxs:
                x0, x1 = max(0, bx * b - a) - xa, min(nx, (bx + 1) * b + a) - xa
                block = rows[:, :, x0:x1]
                lo[bz, by, bx] = block.min()
                hi[bz, by, bx] = block.max()

    slabs, slabs_done = nbz * -(-nby // cy) * -(-nbx // cx), 0
    for by0 in range(0, nby, cy):
        for bx0 in range(0, nbx, cx):
            bys, bxs = range(by0, min(nby, by0 + cy)), range(bx0, min(nbx, bx0 + cx))
            ya, yb = max(0, by0 * b - a), min(ny, bys[-1] * b + b + a)
            xa, xb = max(0, bx0 * b - a), min(nx, bxs[-1] * b + b + a)
            before: np.ndarray | None = None  # the last `a` planes of the slab before the current one
            current: np.ndarray | None = None
            for bz in range(nbz + 1):
                following = np.asarray(data[bz * b:min(nz, (bz + 1) * b), ya:yb, xa:xb]) if bz < nbz else None
                if current is not None:
                    parts = [p for p in (before, current, None if following is None else following[:a])
                             if p is not None]
                    finish(bz - 1, np.concatenate(parts, axis=0) if len(parts) > 1 else current, bys, bxs, ya, xa)
                    before = current[-a:]
                    slabs_done += 1
                    yield slabs_done / slabs
                current = following
    return (lo - offset) / scale, (hi - offset) / scale


def _sparse_value_ranges(data: Any, grid: BrickGrid, presence: Any, scale: float, offset: float,
                         read_chunk: Callable[[tuple[int, ...]], np.ndarray] | None,
                         on_brick: Callable[[tuple[int, int, int], float, float], None] | None = None
                         ) -> RangeSteps:
    """Brick ranges from the stored chunks only, each read once (LRU within RANGE_SLAB_BYTES):
    a brick's range is that of its parts of stored chunks, and the fill value if it
    touches an absent one."""
    nbx, nby, nbz = grid.count
    lo = np.full((nbz, nby, nbx), presence.fill, np.float64)
    hi = np.full((nbz, nby, nbx), presence.fill, np.float64)
    a, b = grid.apron, grid.brick
    shape = grid.size_xyz[::-1]
    size = np.asarray(presence.chunks)
    held: OrderedDict[tuple[int, ...], np.ndarray] = OrderedDict()

    def stored_here(coords: tuple[int, ...]) -> np.ndarray:
        block = held.get(coords)
        if block is None:
            c0 = np.asarray(coords) * size
            c1 = np.minimum(c0 + size, shape)
            block = np.asarray(data[c0[0]:c1[0], c0[1]:c1[1], c0[2]:c1[2]])
            while held and sum(v.nbytes for v in held.values()) + block.nbytes > RANGE_SLAB_BYTES:
                held.popitem(last=False)
            held[coords] = block
        held.move_to_end(coords)
        return block

    for by, bx, bz in np.ndindex(nby, nbx, nbz):  # z innermost: a column's bricks share chunks
        v0 = np.array([max(0, i * b - a) for i in (bz, by, bx)])
        v1 = np.array([min(n, (i + 1) * b + a) for i, n in zip((bz, by, bx), shape, strict=True)])
        c0, c1 = v0 // size, (v1 - 1) // size + 1
        touched = presence.present[c0[0]:c1[0], c0[1]:c1[1], c0[2]:c1[2]]
        if not touched.any():
            continue
        values_lo = [] if touched.all() else [presence.fill]
        values_hi = list(values_lo)
        for rel in zip(*np.nonzero(touched), strict=True):
            coords = tuple(int(c) for c in c0 + np.asarray(rel))
            origin = np.asarray(coords) * size
            s0, s1 = np.maximum(v0, origin) - origin, np.minimum(v1, origin + size) - origin
            part = (read_chunk or stored_here)(coords)[s0[0]:s1[0], s0[1]:s1[1], s0[2]:s1[2]]
            values_lo.append(part.min())
            values_hi.append(part.max())
        lo[bz, by, bx] = min(values_lo)
        hi[bz, by, bx] = max(values_hi)
        if on_brick is not None:
            on_brick((int(bx), int(by), int(bz)), (lo[bz, by, bx] - offset) / scale, (hi[bz, by, bx] - offset) / scale)
        yield (((by * nbx) + bx) * nbz + bz + 1) / (nbx * nby * nbz)
    return (lo - offset) / scale, (hi - offset) / scale


class BrickCache:
    """Resident bricks, least recently used evicted first, within ``capacity`` slots.

    ``make()`` creates a slot object, ``fill(slot, key)`` writes a brick
    into it, ``release(slot)`` frees it.  Evicted slots are re-filled, not
    re-created.  ``uploaded`` and ``evicted`` count since :meth:`reset_stats`.
    """

    def __init__(self, capacity: int, make: Callable[[], Any], fill: Callable[[Any, Any], None],
                 release: Callable[[Any], None]) -> None:
        if capacity < 1:
            raise UnsupportedError("bricks: the memory budget holds no brick")
        self.capacity = capacity
        self._make, self._fill, self._release = make, fill, release
        self.slots: OrderedDict[Any, Any] = OrderedDict()
        self.reset_stats()

    def reset_stats(self) -> None:
        self.uploaded = 0
        self.evicted = 0

    def get(self, key: Any) -> Any:
        """The slot holding brick ``key``, uploading it (and evicting the LRU brick) if needed."""
        slot = self.slots.get(key)
        if slot is not None:
            self.slots.move_to_end(key)
            return slot
        if len(self.slots) >= self.capacity:
            _, slot = self.slots.popitem(last=False)
            self.evicted += 1
        else:
            slot = self._make()
        try:
            self._fill(slot, key)
        except BaseException:
            self._release(slot)
            raise
        self.uploaded += 1
        self.slots[key] = slot
        return slot

    def __len__(self) -> int:
        return len(self.slots)

    def release(self) -> None:
        for slot in self.slots.values():
            self._release(slot)
        self.slots = OrderedDict()
