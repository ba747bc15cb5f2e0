"""Empty-space skipping: min-max bricks, occupancy, and the structures built from it.

Pure numpy (no GL); the renderer uploads what these functions return.
Twins: ``glsl/lib/skipping.glsl``, ``lib/hierarchy.glsl``, ``lib/segments.glsl``.

Bricks and their apron
    The volume is cut into bricks of ``BRICK`` voxels per axis.  A brick's
    region is the part of the box whose texture coordinate ``tc`` satisfies
    ``b*B <= tc*n < (b+1)*B`` (voxel coordinate ``x = tc*n - 0.5`` in
    ``[b*B - 0.5, (b+1)*B - 0.5)``).  Trilinear (and nearest) reconstruction
    anywhere in that region reads voxels ``b*B - 1 .. (b+1)*B`` only: the
    brick's own voxels plus a one-voxel apron, so the brick's
    ``[min, max]`` over those voxels bounds every value sampled in it, also
    half a voxel past its faces (room for float error in positions).

Occupancy (which bricks can change the image)
    The shader looks values up in the TF *table* with linear filtering; a
    value touches two neighbouring entries.  A brick is empty when every
    table entry its ``[min, max]`` range can touch (plus one entry of margin
    on each side for float32 error) has alpha exactly 0; a prefix sum over
    ``alpha > 0`` answers that for all bricks at once, so a TF edit costs
    a few array operations, not a pass over the volume.

    - ``dvr``: a sample with alpha 0 adds ``T*0*rgb = 0`` and leaves T alone:
      exact for colour, depth and early termination.
    - ``mip``: the output is ``tf(max)``.  A brick is skipped only if every
      entry from the table's start up to its max has alpha 0 (a zero
      *prefix*).  If the ray's max lay in a skipped brick, every sample is
      in that zero prefix and the output is 0 with or without skipping;
      otherwise the max is unchanged.  The depth rule (first new maximum
      with alpha >= 0.5) sees the same samples: such values lie above every
      skipped one.  ``minip`` is the mirror (zero *suffix*).
    - ``average``: every sample is part of the mean: no skipping is exact.
    - ``iso``: a brick is empty iff no iso value lies in its range
      (:func:`iso_occupancy`); the field along a ray through empty bricks
      stays on one side of every iso value.

Structures
    - proxy: the faces between occupied and empty bricks (and the box), for
      per-pixel entry and exit depths (:func:`boundary_faces`).
    - hierarchy: a min-max pyramid with three states per node, empty /
      full / mixed (:func:`pyramid`), packed into one 3-D texture.
    - segments: the occupied bricks merged into disjoint boxes
      (:func:`occupancy_boxes`), rasterized into per-pixel lists.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

BRICK = 8
# Margin, in table entries, around the entries a value range can touch.
TABLE_MARGIN = 1
RULES = ("range", "prefix", "suffix")
RULE_FOR_MODE = {"dvr": "range", "mip": "prefix", "minip": "suffix"}


@dataclass(frozen=True)
class BrickRanges:
    """Per-brick ``[lo, hi]`` of the voxels a sample in the brick can read.

    ``lo``, ``hi``: arrays of shape ``(nbz, nby, nbx)`` in *texel* units
    (what the shader reads); ``brick``: voxels per brick along each axis;
    ``size_xyz``: the volume's voxel counts.  ``unread``: None, or a bool array of the same
    shape: bricks whose voxels were not read (outside a sort-last region's box,
    :func:`lazy_brick_ranges`); their ``lo``, ``hi`` mean nothing and they count as occupied.
    """

    lo: np.ndarray
    hi: np.ndarray
    brick: int
    size_xyz: tuple[int, int, int]
    unread: np.ndarray | None = None

    @property
    def counts_xyz(self) -> tuple[int, int, int]:
        nbz, nby, nbx = self.lo.shape
        return nbx, nby, nbz


def _reduce_axis(arr: np.ndarray, axis: int, brick: int, fn: np.ufunc, apron: int = 1) -> np.ndarray:
    """``fn``-reduce ``arr`` along ``axis`` over each brick's voxels plus an ``apron`` of voxels."""
    n = arr.shape[axis]
    nb = -(-n // brick)
    pad = nb * brick - n
    if pad:
        widths = [(0, 0)] * arr.ndim
        widths[axis] = (0, pad)
        arr = np.pad(arr, widths, mode="edge")
    shape = arr.shape[:axis] + (nb, brick) + arr.shape[axis + 1 :]
    core = fn.reduce(arr.reshape(shape), axis=axis + 1)
    starts = np.arange(nb) * brick
    for k in range(1, apron + 1):
        below = np.take(arr, np.maximum(starts - k, 0), axis=axis)
        above = np.take(arr, np.minimum(starts + brick - 1 + k, n - 1), axis=axis)
        core = fn(core, fn(below, above))
    return core


# Bytes of a slab that brick_ranges reduces at a time (fits in L2: min and max
# then read it from cache; docs/first-image.md).
RANGES_CHUNK_BYTES = 256 << 10


def _slab_ranges(texels: np.ndarray, brick: int, apron: int) -> tuple[np.ndarray, np.ndarray]:
    """Per brick, the min and max over its voxels plus ``apron`` voxels each side: two
    ``(nbz, nby, nbx)`` arrays in the input's dtype.

    One z-layer of bricks at a time: its slices plus the apron are reduced
    along z into one plane (an elementwise pass over whole slices that numpy
    vectorizes, a cache-sized chunk of rows at a time), and that plane, still
    in cache, along y; x last, on the whole ``brick²`` times smaller result.
    No intermediate as large as the volume: the data is read once.
    """
    nz, ny, nx = texels.shape
    nbz, nby = -(-nz // brick), -(-ny // brick)
    lo = np.empty((nbz, nby, nx), dtype=texels.dtype)  # reduced along z and y; x at the end
    hi = np.empty_like(lo)
    plane_lo = np.empty((ny, nx), dtype=texels.dtype)
    plane_hi = np.empty_like(plane_lo)
    # rows of the slab reduced at a time: min and max read them from cache
    rows = max(1, RANGES_CHUNK_BYTES // (texels.itemsize * nx * (brick + 2 * apron)))
    for bz in range(nbz):
        slab = texels[max(0, bz * brick - apron) : min(nz, (bz + 1) * brick + apron)]
        for y0 in range(0, ny, rows):
            np.minimum.reduce(slab[:, y0 : y0 + rows], axis=0, out=plane_lo[y0 : y0 + rows])
            np.maximum.reduce(slab[:, y0 : y0 + rows], axis=0, out=plane_hi[y0 : y0 + rows])
        lo[bz] = _reduce_axis(plane_lo, 0, brick, np.minimum, apron)
        hi[bz] = _reduce_axis(plane_hi, 0, brick, np.maximum, apron)
    return _reduce_axis(lo, 2, brick, np.minimum, apron), _reduce_axis(hi, 2, brick, np.maximum, apron)


def brick_ranges(
    texels: np.ndarray, brick: int = BRICK, scale: float = 1.0, apron: int = 1, offset: float = 0.0
) -> BrickRanges:
    """Min and max of every brick with its apron (vectorized, separable, one pass over the data).

    Parameters
    ----------
    texels : (nz, ny, nx) array
        The data as uploaded (``Volume.texture_data()``), or the data itself
        with ``offset`` (see below).
    scale, offset : float
        The shader reads ``(texels - offset) / scale`` (``scale`` 255 for
        uint8, 65535 for 16-bit storage, 1 for float32; ``offset`` -32768
        for int16 data given as it is, 0 otherwise).
    apron : int
        Voxels beyond the brick that its reconstruction reads: 1 for
        nearest and trilinear, 2 for the cubic kernels.
    """
    lo, hi = _slab_ranges(np.ascontiguousarray(texels), brick, apron)
    nz, ny, nx = texels.shape
    return BrickRanges(
        lo=(lo.astype(np.float64) - offset) / scale, hi=(hi.astype(np.float64) - offset) / scale,
        brick=brick, size_xyz=(nx, ny, nz),
    )


def sampled_ranges(texels: np.ndarray, brick: int = BRICK, scale: float = 1.0, offset: float = 0.0) -> BrickRanges:
    """Per-brick min and max of a few of its voxels: a sub-range of :func:`brick_ranges`.

    Two voxels per axis per brick (offsets ``brick/4`` and ``3 brick/4``, so
    8 of 512 at ``brick = 8``): ``lo`` and ``hi`` lie inside the brick's true
    range, so any occupancy rule that is monotone in the range (all of them:
    a wider range touches more table entries and holds more iso values)
    occupies a subset of the true occupancy.  ``features_for`` uses it to
    see that a volume is dense without a pass over every voxel.  A partial
    last brick takes its last voxel instead where it is too short.
    """
    nz, ny, nx = texels.shape
    if nz % brick == 0 and ny % brick == 0 and nx % brick == 0:
        step = brick // 2
        sub = texels[brick // 4 :: step, brick // 4 :: step, brick // 4 :: step]  # a strided view
    else:
        picks = [np.minimum(np.arange(-(-n // brick))[:, None] * brick + [brick // 4, 3 * brick // 4], n - 1).ravel()
                 for n in (nz, ny, nx)]
        sub = texels[np.ix_(*picks)]
    lo, hi = sub, sub
    for axis in range(3):  # sample j lies in brick j // 2: reduce the pairs
        even = (slice(None),) * axis + (slice(0, None, 2),)
        odd = (slice(None),) * axis + (slice(1, None, 2),)
        lo, hi = np.minimum(lo[even], lo[odd]), np.maximum(hi[even], hi[odd])
    return BrickRanges(
        lo=(lo.astype(np.float64) - offset) / scale, hi=(hi.astype(np.float64) - offset) / scale,
        brick=brick, size_xyz=(nx, ny, nz),
    )


# Filters with the same brick ranges share them (renderer caches by this).
RANGE_KIND = {"nearest": "trilinear", "linear": "trilinear", "linear-exact": "trilinear",
              "cubic": "cubic", "catmull-rom": "catmull-rom", "bspline": "bspline"}

# Catmull-Rom weights sum to 1 but go negative: per axis sum |w| <= 1.25
# (at t = 1/2), so in 3-D sum |w| <= 1.25**3, and a sample lies within
# [lo - k (hi - lo), hi + k (hi - lo)] of its 4^3 voxels, k = (1.25**3 - 1) / 2.
CATMULL_ROM_OVERSHOOT = (1.25**3 - 1.0) / 2.0


def reconstruction_ranges(volume, filter: str, brick: int = BRICK,
                          box: tuple[tuple[int, int], ...] | None = None) -> BrickRanges:
    """Brick ranges that bound every value the shader's ``filter`` can return in a brick.

    - nearest, linear, linear-exact: convex weights on the voxels within
      one voxel of the brick (apron 1).
    - cubic: the prefiltered B-spline's weights are convex too, but on the
      *coefficients* (``cubic.texture_coefficients``, texel units) within two
      voxels (apron 2).
    - catmull-rom: the voxels within two voxels, widened by the kernel's
      overshoot (``CATMULL_ROM_OVERSHOOT``).
    - bspline: convex weights on the voxels within two voxels (apron 2).

    A lazily read volume (:class:`glvol.stores.LazyVolume`) is reduced slab by slab, a sparse
    zarr store from its stored chunks only (:func:`lazy_brick_ranges`); cubic prefilters the
    whole volume and refuses it (:func:`glvol.cubic.texture_coefficients`).  ``box``: a lazily
    read volume's voxels to read, no others (:func:`lazy_brick_ranges`); an in-memory volume's
    ranges are the whole volume's.
    """
    from .stores import LazyVolume

    storage = volume.storage
    if isinstance(volume, LazyVolume) and filter != "cubic":  # cubic: refused (cubic.texture_coefficients)
        ranges = lazy_brick_ranges(volume, brick, apron=2 if filter in ("catmull-rom", "bspline") else 1, box=box)
    elif filter == "cubic":
        from . import cubic

        return brick_ranges(cubic.texture_coefficients(volume), brick, 1.0, apron=2)
    else:
        apron = 2 if filter in ("catmull-rom", "bspline") else 1
        ranges = brick_ranges(volume.data, brick, storage.scale, apron=apron, offset=storage.offset)
    if filter == "catmull-rom":
        spread = CATMULL_ROM_OVERSHOOT * (ranges.hi - ranges.lo)
        return dataclasses.replace(ranges, lo=ranges.lo - spread, hi=ranges.hi + spread)
    return ranges


def lazy_brick_ranges(volume, brick: int = BRICK, apron: int = 1,
                      box: tuple[tuple[int, int], ...] | None = None) -> BrickRanges:
    """:func:`brick_ranges` of a lazily read volume: one pass over its slabs within bounded
    memory (:func:`glvol.bricks.brick_value_ranges`), a sparse zarr store's stored chunks only
    (each read once; absent ones are the fill value, unread).

    ``box`` ((x0, x1), (y0, y1), (z0, z1) voxels, [lo, hi)): read only the voxels in it (a
    sort-last region's bricks with their apron; :class:`glvol.stores.BoxReads`), a sparse
    store's stored chunks that meet it.  A brick whose voxels meet the box gets a range that
    holds those voxels (every sample the region's rays take in it reads only them), the
    others are ``unread``.
    """
    from .bricks import BrickGrid, brick_value_ranges
    from .stores import BoxReads, ChunkPresence, StoredChunks, chunk_presence, counted_reads

    presence = chunk_presence(volume.data)
    sparse = presence is not None and presence.present.mean() < 0.5
    grid = BrickGrid(volume.size_xyz, brick, apron)
    unread = None
    if box is not None:
        reach = [((np.arange(count) * brick - apron < hi) & (lo < (np.arange(count) + 1) * brick + apron))
                 for count, (lo, hi) in zip(grid.count, box, strict=True)]  # x, y, z
        unread = ~(reach[2][:, None, None] & reach[1][None, :, None] & reach[0][None, None, :])
        if sparse:  # the stored chunks that meet the box, the others taken as absent
            size = presence.chunks
            meets = [((np.arange(n) * c < hi) & (lo < (np.arange(n) + 1) * c))
                     for n, c, (lo, hi) in zip(presence.present.shape, size, box[::-1], strict=True)]
            present = presence.present & meets[0][:, None, None] & meets[1][None, :, None] & meets[2][None, None, :]
            presence = ChunkPresence(size, present, presence.fill)
    if sparse:
        reader = StoredChunks(volume.data, presence)
    else:
        reader = counted_reads(volume.data) if box is None else BoxReads(counted_reads(volume.data), box)
    storage = volume.storage
    lo, hi = brick_value_ranges(reader, grid, storage.scale, storage.offset,
                                presence=presence if sparse else None,
                                read_chunk=reader.read_chunk if sparse else None)
    return BrickRanges(lo=lo, hi=hi, brick=brick, size_xyz=tuple(volume.size_xyz), unread=unread)


def table_entries(values: np.ndarray, tf_map: tuple[float, float], resolution: int) -> np.ndarray:
    """Index of the lower table entry a texel value's linear lookup reads (unclamped).

    Twin of ``tf_lookup`` (lib/transfer.glsl): table index ``x = v*a + b``;
    the lookup blends entries ``floor(x)`` and the next one.
    """
    a, b = tf_map
    return np.floor(np.asarray(values, dtype=np.float64) * a + b).astype(np.int64)


def tf_occupancy(
    ranges: BrickRanges, alpha: np.ndarray, tf_map: tuple[float, float], rule: str = "range"
) -> np.ndarray:
    """Bricks whose samples can have non-zero table alpha, as a bool array (nbz, nby, nbx).

    ``alpha``: the alpha column of the TF table the shader uses; ``rule``:
    ``"range"`` (dvr: entries the brick's range touches), ``"prefix"`` (mip:
    every entry up to its max), ``"suffix"`` (minip: every entry from its min).
    """
    if rule not in RULES:
        raise ValueError(f"tf_occupancy: rule must be one of {RULES}, got {rule!r}")
    n = len(alpha)
    counts = np.concatenate([[0], np.cumsum(np.asarray(alpha) > 0)])  # counts[m] = #nonzero in [0, m)
    first = np.clip(table_entries(ranges.lo, tf_map, n) - TABLE_MARGIN, 0, n - 1)
    last = np.clip(table_entries(ranges.hi, tf_map, n) + 1 + TABLE_MARGIN, 0, n - 1)
    if rule == "prefix":
        first = np.zeros_like(first)
    elif rule == "suffix":
        last = np.full_like(last, n - 1)
    occupied = counts[last + 1] - counts[first] > 0
    return occupied if ranges.unread is None else occupied | ranges.unread


def iso_occupancy(ranges: BrickRanges, values: tuple[float, ...], scale: float, offset: float) -> np.ndarray:
    """Bricks whose range (data units) holds at least one iso value (closed interval)."""
    lo = ranges.lo * scale + offset
    hi = ranges.hi * scale + offset
    occupied = np.zeros(lo.shape, dtype=bool)
    for v in values:
        occupied |= (lo <= v) & (v <= hi)
    return occupied if ranges.unread is None else occupied | ranges.unread


# ----------------------------------------------------------------- hierarchy


def _next_pow2(n: int) -> int:
    return 1 << max(0, (int(n) - 1).bit_length())


@dataclass(frozen=True)
class Pyramid:
    """Per level ``l`` (node = ``2^l`` bricks per axis), ``any`` and ``all`` occupied.

    Level 0 is the brick grid padded with empty bricks to a power of two per
    axis; a node is empty (``not any``), full (``all``) or mixed.  Padding
    bricks count as full for ``all`` (they lie outside the box, where no ray
    samples), so a full node is full wherever it meets the box.
    """

    any: tuple[np.ndarray, ...]
    all: tuple[np.ndarray, ...]
    counts_xyz: tuple[int, int, int]

    @property
    def levels(self) -> int:
        return len(self.any)

    def packed(self) -> tuple[np.ndarray, list[int]]:
        """All levels side by side along x in one (Z, Y, X, 2) uint8 array, and each level's x offset.

        Channel 0: 255 if any brick occupied; channel 1: 255 if all.
        """
        widths = [a.shape[2] for a in self.any]
        offsets = list(np.concatenate([[0], np.cumsum(widths)[:-1]]).astype(int))
        z, y = self.any[0].shape[:2]
        out = np.zeros((z, y, sum(widths), 2), dtype=np.uint8)
        for level, (a, f) in enumerate(zip(self.any, self.all, strict=True)):
            lz, ly, lx = a.shape
            x0 = offsets[level]
            out[:lz, :ly, x0 : x0 + lx, 0] = a * 255
            out[:lz, :ly, x0 : x0 + lx, 1] = f * 255
        return out, offsets


def _halve(arr: np.ndarray, fn: np.ufunc) -> np.ndarray:
    """Combine 2x2x2 children (an axis already of size 1 stays 1)."""
    for axis in range(3):
        if arr.shape[axis] > 1:
            shape = arr.shape[:axis] + (arr.shape[axis] // 2, 2) + arr.shape[axis + 1 :]
            arr = fn.reduce(arr.reshape(shape), axis=axis + 1)
    return arr


def pyramid(occupied: np.ndarray) -> Pyramid:
    """The empty / full / mixed pyramid of a brick occupancy array (nbz, nby, nbx)."""
    nbz, nby, nbx = occupied.shape
    shape = tuple(_next_pow2(n) for n in occupied.shape)
    any0 = np.zeros(shape, dtype=bool)
    all0 = np.ones(shape, dtype=bool)
    any0[:nbz, :nby, :nbx] = occupied
    all0[:nbz, :nby, :nbx] = occupied
    anys, alls = [any0], [all0]
    while max(anys[-1].shape) > 1:
        anys.append(_halve(anys[-1], np.logical_or))
        alls.append(_halve(alls[-1], np.logical_and))
    return Pyramid(any=tuple(anys), all=tuple(alls), counts_xyz=(nbx, nby, nbz))


# Modes whose hierarchy walk also skips by value (lib/hierarchy.glsl), and
# the sign that turns "cannot lower the running minimum" into the MIP test.
VALUE_SIGN = {"mip": 1.0, "minip": -1.0}
# Relative slack on a node's bound for the float error of the shader's
# reconstruction (a few float32 ulps of the largest value it blends).
VALUE_SLACK = 2.0**-16
# Filters whose sample of equal voxels is that value exactly (the texture
# unit's filter: nearest, or a lerp a + t (b - a)); the others blend in
# shader arithmetic (mix, cubic weights), where equal inputs may round.
EXACT_TIE_FILTERS = ("nearest", "linear")
# Bound of the padding nodes outside the box (no ray samples there).
NO_VALUE = -3.0e38


def brick_value_bounds(ranges: BrickRanges, mode: str, exact_ties: bool = False) -> np.ndarray:
    """Per brick, the signed bound of :func:`value_pyramid` (float32, rounded up): for ``mip``
    the largest value a sample in the brick can take, for ``minip`` minus the smallest."""
    sign = VALUE_SIGN[mode]
    lo, hi = (ranges.lo, ranges.hi) if sign > 0 else (-ranges.hi, -ranges.lo)
    slack = VALUE_SLACK * np.maximum(np.abs(lo), np.abs(hi))  # 0 where all voxels are 0: samples are exactly 0
    if exact_ties:
        slack = np.where(hi > lo, slack, 0.0)
    bound = (hi + slack).astype(np.float32)
    bound = np.where(bound < hi, np.nextafter(bound, np.float32(np.inf)), bound)  # rounding up, never down
    return bound if ranges.unread is None else np.where(ranges.unread, np.float32(np.inf), bound)


def value_pyramid(ranges: BrickRanges, mode: str, exact_ties: bool = False) -> np.ndarray:
    """Per pyramid node, the signed value bounds of lib/hierarchy.glsl, packed like
    :meth:`Pyramid.packed` (same levels, same x offsets) into (Z, Y, X, 2) float32.

    A brick's signed bound is, for ``mip``, the largest value any sample in
    it can take (its ``hi``, with the apron) raised by ``VALUE_SLACK``; for
    ``minip`` minus the smallest (``-lo``, likewise).  Channel 0: the largest
    bound of the bricks under the node; channel 1: the smallest (the walk
    descends a full node only if some brick in it could be skipped).  A node
    whose channel 0 is ``<=`` the ray's signed running extreme holds no
    sample that could replace it: a tie does not replace (``mode_step``
    takes strictly greater values), so the value and the depth of the first
    maximum are those without skipping.  ``exact_ties``: a brick of equal
    values gets no slack (its samples are that value exactly:
    ``EXACT_TIE_FILTERS``), so a constant background ties and is skipped;
    all-zero bricks never get any.  Padding nodes: ``NO_VALUE`` / ``-NO_VALUE``.
    """
    bound = brick_value_bounds(ranges, mode, exact_ties)
    shape = tuple(_next_pow2(n) for n in bound.shape)
    nz, ny, nx = bound.shape
    largest = np.full(shape, NO_VALUE, dtype=np.float32)
    smallest = np.full(shape, -NO_VALUE, dtype=np.float32)
    largest[:nz, :ny, :nx] = bound
    smallest[:nz, :ny, :nx] = bound
    levels = [(largest, smallest)]
    while max(levels[-1][0].shape) > 1:
        levels.append((_halve(levels[-1][0], np.maximum), _halve(levels[-1][1], np.minimum)))
    widths = [a.shape[2] for a, _ in levels]
    out = np.zeros((shape[0], shape[1], sum(widths), 2), dtype=np.float32)
    out[..., 0], out[..., 1] = NO_VALUE, -NO_VALUE
    x0 = 0
    for a, b in levels:
        lz, ly, lx = a.shape
        out[:lz, :ly, x0 : x0 + lx, 0] = a
        out[:lz, :ly, x0 : x0 + lx, 1] = b
        x0 += lx
    return out


# Filters whose every sample of non-negative data is non-negative, whatever
# the rounding (non-negative weights; Catmull-Rom's go negative).
NON_NEGATIVE_FILTERS = ("nearest", "linear", "linear-exact", "cubic")


def value_floor(ranges: BrickRanges, mode: str, filter: str) -> float | None:
    """The value every sample of the volume is ``>=`` (mip), exactly, or None.

    Only 0 qualifies, where the data has no negative value and the filter
    keeps it so (``NON_NEGATIVE_FILTERS``): a weighted sum of non-negative
    values with non-negative weights rounds to a non-negative number, while
    a positive minimum may be undershot by a rounding.  MinIP would need a
    ceiling no sample exceeds, which rounding cannot promise: None.
    """
    lo = ranges.lo if ranges.unread is None else ranges.lo[~ranges.unread]  # the voxels a region reads
    if mode != "mip" or filter not in NON_NEGATIVE_FILTERS or lo.size == 0:
        return None
    return 0.0 if float(lo.min()) == 0.0 else None


def value_occupancy(ranges: BrickRanges, mode: str, filter: str) -> np.ndarray:
    """Bricks that can hold a sample above the value floor (mip): the others are exactly 0.

    With the floor, a ray's running maximum starts at 0 (lib/skipping.glsl,
    where the ray has a sample), so a brick whose every sample is 0 cannot
    raise it: skipped, exactly.  All occupied without a floor.
    """
    floor = value_floor(ranges, mode, filter)
    if floor is None:
        return np.ones(ranges.lo.shape, dtype=bool)
    return brick_value_bounds(ranges, mode) > floor


def value_brick_bounds(ranges: BrickRanges, occupancy: np.ndarray, mode: str, exact_ties: bool = False) -> np.ndarray:
    """Per brick (Z, Y, X) float32, the seeded march's bound (lib/skipping.glsl: value_march):
    :func:`brick_value_bounds` where ``occupancy`` holds the brick, ``-inf`` where it does not.

    A brick left out by the TF's prefix (suffix) rule holds only values whose
    table entries have alpha 0, so a ray whose extreme lies there shows 0 with
    or without it; one left out by :func:`value_occupancy` holds only the
    floor, where every ray that skips starts its extreme.  ``-inf`` is below
    every running extreme: such a brick is never the seed and never marched.
    """
    bound = brick_value_bounds(ranges, mode, exact_ties)
    return np.where(occupancy, bound, np.float32(-np.inf)).astype(np.float32)


def half_bounds(half_ranges: BrickRanges, mode: str, exact_ties: bool = False) -> np.ndarray:
    """Per brick (of ``BRICK`` voxels) and axis x, y, z, the signed bound of its lower and its
    upper half along that axis: (3, Z, Y, X, 2) float32, once per volume, kernel and mode (the
    seeded march by lists cuts a brick's pieces at its mid-planes by them: tile_lists.tile_lists).

    ``half_ranges``: :func:`reconstruction_ranges` at ``BRICK // 2`` voxels (the same kernel's
    apron, so a half's bound holds every sample in it, and one a rounding puts across its
    mid-plane); a half is four of them, its bound their largest.  A half wholly past the
    volume takes its neighbour's (a sample on the last face may round into it).
    """
    if half_ranges.brick * 2 != BRICK:
        raise ValueError(f"half_bounds: ranges of {half_ranges.brick}-voxel bricks, not {BRICK // 2}")
    quarter = brick_value_bounds(half_ranges, mode, exact_ties)
    gz, gy, gx = (-(-n // BRICK) for n in half_ranges.size_xyz[::-1])
    pad = [(0, 2 * g - n) for g, n in zip((gz, gy, gx), quarter.shape, strict=True)]
    quarter = np.pad(quarter, pad, mode="edge").reshape(gz, 2, gy, 2, gx, 2)  # Z, z half, Y, y half, X, x half
    out = np.empty((3, gz, gy, gx, 2), np.float32)
    for axis, half_axis in enumerate((5, 3, 1)):  # x y z
        others = tuple(a for a in (1, 3, 5) if a != half_axis)
        out[axis] = np.moveaxis(quarter.max(axis=others, keepdims=True), half_axis, -1).reshape(gz, gy, gx, 2)
    return out


def value_half_bounds(bounds: np.ndarray, halves: np.ndarray | None) -> np.ndarray:
    """:func:`half_bounds` ``halves`` for the bricks of ``bounds`` (:func:`value_brick_bounds`):
    where a brick's bound is -inf (not occupied) or +inf (not read), both its halves are too;
    ``halves`` None (no half ranges: a lazily read volume): both halves take the brick's own
    bound, so nothing is cut; no half above its brick's bound.  (3, Z, Y, X, 2) float32."""
    whole = np.broadcast_to(bounds[None, ..., None], (3, *bounds.shape, 2))
    if halves is None:
        return whole.astype(np.float32)
    if halves.shape != whole.shape:
        raise ValueError(f"value_half_bounds: halves of shape {halves.shape} for bricks of shape {bounds.shape}")
    return np.minimum(np.where(np.isinf(whole), whole, halves), whole).astype(np.float32)


def _run_starts(keys: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """First row of each run of rows with equal ``keys`` and consecutive ``pos``
    (rows sorted by keys, then pos)."""
    same = np.all(keys[1:] == keys[:-1], axis=1) & (pos[1:] == pos[:-1] + 1)
    return np.flatnonzero(np.concatenate([[True], ~same]))


def occupancy_boxes(occupancy: np.ndarray) -> np.ndarray:
    """Disjoint brick boxes ``(m, 6)``, ``x0 y0 z0 x1 y1 z1``, whose union is
    exactly the occupied bricks of ``occupancy`` (nz, ny, nx).

    Runs of occupied bricks along x; runs with the same extent in
    consecutive rows merge into rectangles, and rectangles with the same
    extent in consecutive slices into boxes (vectorized).  Segment lists pay
    per box a ray crosses, so fewer boxes is faster: against the maximal full
    nodes of the pyramid (the earlier boxes) this gives 2.7x fewer boxes and
    a 1.3x faster frame on `bench ess`'s sparse scene, 5.8x fewer on a
    spherical shell.
    """
    occ = np.asarray(occupancy, dtype=bool)
    nz, ny, nx = occ.shape
    padded = np.zeros((nz, ny, nx + 2), dtype=np.int8)
    padded[:, :, 1:-1] = occ
    step = np.diff(padded, axis=2)
    z, y, x0 = np.nonzero(step == 1)
    x1 = np.nonzero(step == -1)[2]  # same row-major order: each run's end
    if len(z) == 0:
        return np.zeros((0, 6), dtype=np.int64)
    runs = np.stack([z, y, x0, x1], axis=1)
    runs = runs[np.lexsort((runs[:, 1], runs[:, 3], runs[:, 2], runs[:, 0]))]  # by z, x0, x1, y
    first = _run_starts(runs[:, [0, 2, 3]], runs[:, 1])
    last = np.concatenate([first[1:], [len(runs)]]) - 1
    rects = np.stack([runs[first, 0], runs[first, 1], runs[last, 1] + 1, runs[first, 2], runs[first, 3]], axis=1)
    rects = rects[np.lexsort((rects[:, 0], rects[:, 4], rects[:, 3], rects[:, 2], rects[:, 1]))]  # by y0, y1, x0, x1, z
    first = _run_starts(rects[:, 1:], rects[:, 0])
    last = np.concatenate([first[1:], [len(rects)]]) - 1
    return np.stack([rects[first, 3], rects[first, 1], rects[first, 0],
                     rects[first, 4], rects[first, 2], rects[last, 0] + 1], axis=1).astype(np.int64)


# ---------------------------------------------------------------- geometry

# A face vertex: world position (3 floats), (axis, outward sign) and the
# corner's side (-1/+1) along the face's two in-plane axes, which faces.vert
# uses to grow the face by a pixel's footprint.
FACE_FORMAT = "3f 2f 2f"
FACE_ATTRIBUTES = ("in_position", "in_face", "in_corner_side")
FACE_COLUMNS = 7


def brick_planes(size_xyz: tuple[int, int, int], brick: int, spacing: tuple[float, float, float]) -> list[np.ndarray]:
    """World coordinate of every brick boundary along x, y, z (cut to the box)."""
    planes = []
    for n, s in zip(size_xyz, spacing, strict=True):
        nb = -(-n // brick)
        voxels = np.minimum(np.arange(nb + 1) * brick, n).astype(np.float64)
        planes.append(-0.5 * n * s + voxels * s)
    return planes


def _quads(axis: int, sign: np.ndarray, c: np.ndarray, u0, u1, v0, v1) -> np.ndarray:
    """Two triangles per axis-aligned quad: ``(m*6, FACE_COLUMNS)`` float32 face vertices."""
    m = len(c)
    ua, va = [(1, 2), (0, 2), (0, 1)][axis]
    corners = [(u0, v0), (u1, v0), (u1, v1), (u0, v0), (u1, v1), (u0, v1)]
    sides = [(-1, -1), (1, -1), (1, 1), (-1, -1), (1, 1), (-1, 1)]
    out = np.zeros((m, 6, FACE_COLUMNS), dtype=np.float64)
    for n, ((u, v), (su, sv)) in enumerate(zip(corners, sides, strict=True)):
        out[:, n, axis] = c
        out[:, n, ua] = u
        out[:, n, va] = v
        out[:, n, 3] = axis
        out[:, n, 4] = sign
        out[:, n, 5] = su
        out[:, n, 6] = sv
    return out.reshape(-1, FACE_COLUMNS).astype(np.float32)


def boundary_faces(occupied: np.ndarray, ranges: BrickRanges, spacing: tuple[float, float, float]) -> np.ndarray:
    """Faces between occupied and empty bricks (or the box outside), as face vertices.

    Only the surface of the occupied set: a face shared by two occupied
    bricks is not emitted.  Returns ``(faces*6, FACE_COLUMNS)`` float32.
    """
    planes = brick_planes(ranges.size_xyz, ranges.brick, spacing)
    occ = occupied.transpose(2, 1, 0)  # (x, y, z)
    out = [np.zeros((0, FACE_COLUMNS), dtype=np.float32)]
    for axis in range(3):
        widths = [(0, 0)] * 3
        widths[axis] = (1, 1)
        padded = np.pad(occ, widths)
        before = np.take(padded, np.arange(occ.shape[axis] + 1), axis=axis)
        after = np.take(padded, np.arange(1, occ.shape[axis] + 2), axis=axis)
        change = before != after  # face at boundary index b between brick b-1 and b
        idx = np.nonzero(change)
        sign = np.where(after[idx], -1.0, 1.0)  # occupied after: outward normal points to -axis
        c = planes[axis][idx[axis]]
        others = [a for a in range(3) if a != axis]
        (ua, va) = others
        u0 = planes[ua][idx[ua]]
        u1 = planes[ua][idx[ua] + 1]
        v0 = planes[va][idx[va]]
        v1 = planes[va][idx[va] + 1]
        out.append(_quads(axis, sign, c, u0, u1, v0, v1))
    return np.concatenate(out)


def box_faces(boxes: np.ndarray, ranges: BrickRanges, spacing: tuple[float, float, float]) -> np.ndarray:
    """The six faces of every brick box, as face vertices ``(boxes*36, FACE_COLUMNS)`` float32."""
    planes = brick_planes(ranges.size_xyz, ranges.brick, spacing)
    out = [np.zeros((0, FACE_COLUMNS), dtype=np.float32)]
    if len(boxes) == 0:
        return out[0]
    lo = [planes[a][boxes[:, a]] for a in range(3)]
    hi = [planes[a][boxes[:, 3 + a]] for a in range(3)]
    for axis in range(3):
        ua, va = [a for a in range(3) if a != axis]
        for side, c in ((-1.0, lo[axis]), (1.0, hi[axis])):
            sign = np.full(len(boxes), side)
            out.append(_quads(axis, sign, c, lo[ua], hi[ua], lo[va], hi[va]))
    return np.concatenate(out)


def sample_values_bound_check(ranges: BrickRanges, values: np.ndarray, tc: np.ndarray) -> bool:
    """True if every texel value sampled at texture coordinates ``tc`` lies in its brick's range (tests)."""
    size = np.array(ranges.size_xyz, dtype=np.float64)
    counts = np.array(ranges.counts_xyz)
    b = np.clip(np.floor(tc * size / ranges.brick).astype(np.int64), 0, counts - 1)
    lo = ranges.lo[b[..., 2], b[..., 1], b[..., 0]]
    hi = ranges.hi[b[..., 2], b[..., 1], b[..., 0]]
    return bool(np.all((values >= lo - 1e-12) & (values <= hi + 1e-12)))
