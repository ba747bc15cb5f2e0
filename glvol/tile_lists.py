"""The seeded march's per-tile brick lists (lib/skipping.glsl, VALUE_LISTS; docs/skipping.md,
"The seeded march by lists").

Per frame, for each tile of VALUE_TILE² pixels, the bricks with a bound (mip: the largest
value a sample in them can take, minip: minus the smallest; glvol.skipping.value_brick_bounds)
that a ray through one of its pixel centres may cross, in decreasing order of bound, each with
the bounds of its two halves along x, y and z (:func:`half_offsets`), by which the shader leaves out
the pieces of a half that cannot beat the ray's extreme.  View dependent, unlike the structures
of glvol.skipping; built on the CPU in numpy, read by the shader as one rgba32ui image.
"""

from __future__ import annotations

import numpy as np

from .constants import (
    HALF_OFFSET_BITS,
    HALF_OFFSET_SHIFT,
    VALUE_CELL_BITS,
    VALUE_LIST_ALL,
    VALUE_LIST_LIMIT,
    VALUE_TILE,
)
from .errors import GlvolError
from .skipping import BRICK


def bricks_by_bound(bounds: np.ndarray) -> np.ndarray:
    """Flat indices (into ``bounds``) of the bricks whose bound is above -inf, in decreasing
    order of bound (stable: ties in index order)."""
    order = np.argsort(-bounds, axis=None, kind="stable")
    return order[bounds.ravel()[order] > -np.inf]


def ordered_bits(values: np.ndarray) -> np.ndarray:
    """float32 ``values`` -> int64: their bits as int32, monotonic in the value (a negative
    float's magnitude bits flipped; -0 just below +0), as lib/skipping.glsl's ordered_bits."""
    bits = np.ascontiguousarray(values, np.float32).view(np.int32).astype(np.int64)
    return np.where(bits >= 0, bits, bits ^ 0x7FFFFFFF)


def half_offsets(halves: np.ndarray, bounds: np.ndarray, floor: float = -np.inf) -> np.ndarray:
    """(3, Z, Y, X, 2) float32 half bounds (glvol.skipping.value_half_bounds, none above its
    brick's) of the bricks of ``bounds`` (Z, Y, X), signed as they are, with the running
    extreme's signed ``floor`` (lib/skipping.glsl: value_floor_begin; -inf: none) -> (2, Z*Y*X)
    uint32: per half how far its bound lies below the brick's.  ``q`` = the difference of their
    :func:`ordered_bits` in units of 2^HALF_OFFSET_SHIFT, rounded down, at most
    2^HALF_OFFSET_BITS - 2, so ``ordered_bits(bound) - q *
    2^HALF_OFFSET_SHIFT`` is an upper bound of the half's; 2^HALF_OFFSET_BITS - 1 where the
    half is at most the floor, which a ray's extreme never is below where it marches anything.
    lib/skipping.glsl leaves out a half whose bound so read is <= the running extreme.  The
    resolution: 2^-7 of the bound's magnitude (2^-23 * 2^16); a half more than eight binades
    below and above the floor reads as eight binades below.  Words: x lower | x upper << 10 |
    y lower << 20, then y upper | z lower << 10 | z upper << 20."""
    kb = ordered_bits(bounds)[None, ..., None]
    q = (kb - ordered_bits(halves)) >> HALF_OFFSET_SHIFT
    floored = (1 << HALF_OFFSET_BITS) - 1
    q = np.clip(q, 0, floored - 1)
    q[halves <= floor] = floored
    q[np.isnan(halves) | np.isnan(bounds)[None, ..., None]] = 0
    q = q.reshape(3, -1, 2).astype(np.uint32)
    b = HALF_OFFSET_BITS
    return np.stack([q[0, :, 0] | (q[0, :, 1] << b) | (q[1, :, 0] << 2 * b),
                     q[1, :, 1] | (q[2, :, 0] << b) | (q[2, :, 1] << 2 * b)])


def tile_lists(bounds: np.ndarray, ray: dict, size_xyz: tuple[int, int, int],
               extent_xyz: tuple[float, float, float], width: int, height: int,
               order: np.ndarray | None = None, tile: int = VALUE_TILE,
               limit: int = VALUE_LIST_LIMIT, halves: np.ndarray | None = None) -> np.ndarray:
    """The seeded march's lists (lib/skipping.glsl, VALUE_LISTS): per tile of ``tile``² pixels
    (row-major from the bottom-left, as gl_FragCoord), the bricks of ``bounds`` (Z, Y, X;
    :func:`glvol.skipping.value_brick_bounds`) above -inf that a ray
    through one of its pixel centres may cross, in decreasing order of bound.

    ``ray``: the camera's ray uniforms (glvol.gpu.uniforms: lib/camera.glsl's).  A brick
    goes to the tiles its box's projection, grown by a pixel, meets; a box reaching behind
    the eye's plane, to every tile (so "auto" takes the lists only with the volume in front
    of the eye: features.takes_value_lists); a box wholly behind where the rays start, to
    none.  A tile whose list would be longer than ``limit`` gets one entry,
    :data:`VALUE_LIST_ALL` (every piece of the ray) under its largest bound.

    ``halves``: the bricks' :func:`half_offsets`, (2, Z*Y*X) uint32; None: zeros, each half
    its brick's bound (nothing is cut).

    Returns (tiles + entries, 4) uint32, the texels of lib/skipping.glsl's list image: per
    tile its first and end texel of entries (then two zeros), then per entry the cell
    ``x | y << 10 | z << 20`` (VALUE_CELL_BITS), the bound's float32 bits and the brick's two
    words of half offsets.
    """
    gz, gy, gx = bounds.shape
    if max(gx, gy, gz) > 1 << VALUE_CELL_BITS:
        raise GlvolError(f"skipping: a {gx}x{gy}x{gz} brick grid exceeds the lists' {1 << VALUE_CELL_BITS} "
                         "bricks per axis")
    if order is None:
        order = bricks_by_bound(bounds)
    n = np.asarray(size_xyz, np.float64)
    extent = np.asarray(extent_xyz, np.float64)
    # the brick lattice's planes in world units, x y z (a brick's box may reach past the volume)
    planes = [(np.arange(g + 1) * (BRICK / n[a]) - 0.5) * extent[a] for a, g in enumerate((gx, gy, gz))]
    f, r, t = (np.asarray(ray[k], np.float64) for k in ("u_cam_f", "u_cam_r", "u_cam_t"))
    cam_q = np.asarray(ray["u_cam_q"], np.float64)
    orthographic = bool(ray["u_orthographic"])
    origin = cam_q if orthographic else cam_q - float(ray["u_cam_z0"]) * f  # the image plane's centre, the eye

    def along(v: np.ndarray) -> np.ndarray:
        """dot(lattice point - origin, v) on the (gz+1, gy+1, gx+1) lattice."""
        return (((planes[2] - origin[2]) * v[2])[:, None, None] + ((planes[1] - origin[1]) * v[1])[None, :, None]
                + ((planes[0] - origin[0]) * v[0])[None, None, :])

    aspect = float(ray["u_aspect"])
    depth = along(f)  # from the eye; orthographic: from the centre plane, the rays start z0 before it
    ahead = depth + (float(ray["u_cam_z0"]) if orthographic else 0.0)  # >= 0 where a ray can reach
    if orthographic:
        half = float(ray["u_ortho_half_height"])
        u, v = along(r) / (half * aspect), along(t) / half
        behind = np.zeros(u.shape, bool)
    else:
        tan = float(ray["u_tan_half_fov"])
        behind = depth <= 1e-6 * float(np.linalg.norm(extent))
        depth = np.where(behind, 1.0, depth)
        u, v = along(r) / (depth * aspect * tan), along(t) / (depth * tan)
    # pixel coordinates (gl_FragCoord: pixel centres at +0.5), as lib/camera.glsl:camera_ray
    px, py = 0.5 * width * (1.0 + u), 0.5 * height * (1.0 + v)

    def over_corners(a: np.ndarray, reduce: np.ufunc) -> np.ndarray:
        """``reduce`` over each brick's eight corners: (gz, gy, gx), flat, in ``order``."""
        a = reduce(a[:, :, :-1], a[:, :, 1:])
        a = reduce(a[:, :-1], a[:, 1:])
        return reduce(a[:-1], a[1:]).ravel()[order]

    tiles_x, tiles_y = -(-width // tile), -(-height // tile)
    everywhere = over_corners(behind, np.logical_or)
    margin = 1.0  # pixels: rounding of the projection against the shader's rays

    def tile_range(p: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
        """First and last tile along one image axis of each brick's projection (empty: last < first)."""
        first = np.where(everywhere, 0, np.floor((over_corners(p, np.minimum) - margin) / tile)).clip(0, count)
        last = np.where(everywhere, count - 1, np.floor((over_corners(p, np.maximum) + margin) / tile))
        return first, last.clip(-1, count - 1)

    (x0, x1), (y0, y1) = tile_range(px, tiles_x), tile_range(py, tiles_y)
    x0, x1, y0, y1 = (a.astype(np.int32) for a in (x0, x1, y0, y1))
    behind_start = over_corners(ahead < 0.0, np.logical_and)  # wholly behind where the rays start
    seen = (x1 >= x0) & (y1 >= y0) & ~behind_start
    order, x0, x1, y0, y1 = order[seen], x0[seen], x1[seen], y0[seen], y1[seen]
    wide = x1 - x0 + 1
    counts = wide * (y1 - y0 + 1)
    brick = np.repeat(np.arange(len(order), dtype=np.int32), counts)  # one per (brick, tile)
    k = np.arange(len(brick), dtype=np.int32) - np.repeat((np.cumsum(counts) - counts).astype(np.int32), counts)
    row = k // wide[brick]
    tiles = (y0[brick] + row) * tiles_x + x0[brick] + (k - row * wide[brick])
    if tiles_x * tiles_y <= 1 << 16:
        tiles = tiles.astype(np.uint16)  # numpy's stable sort of 16-bit keys is a radix sort
    by_tile = np.argsort(tiles, kind="stable")  # a stable sort keeps the bricks' decreasing bounds
    tiles, entries = tiles[by_tile], order[brick[by_tile]]
    lengths = np.bincount(tiles, minlength=tiles_x * tiles_y)
    whole = None
    if lengths.max(initial=0) > limit:  # such a tile's one entry: the first (largest bound), as every piece
        position = np.arange(len(tiles)) - (np.cumsum(lengths) - lengths)[tiles]
        long = lengths[tiles] > limit
        keep = ~long | (position == 0)
        tiles, entries, whole = tiles[keep], entries[keep], long[keep]
        lengths = np.where(lengths > limit, 1, lengths)
    tiles_n = tiles_x * tiles_y
    out = np.zeros((tiles_n + len(entries), 4), np.uint32)
    ends = tiles_n + np.cumsum(lengths)
    out[:tiles_n, 0] = ends - lengths
    out[:tiles_n, 1] = ends
    z, y, x = np.unravel_index(entries, bounds.shape)
    cells = (x | (y << VALUE_CELL_BITS) | (z << 2 * VALUE_CELL_BITS)).astype(np.uint32)
    if whole is not None:
        cells[whole] = VALUE_LIST_ALL
    out[tiles_n:, 0] = cells
    out[tiles_n:, 1] = bounds.ravel()[entries].astype(np.float32).view(np.uint32)
    if halves is not None:
        out[tiles_n:, 2:] = halves[:, entries].T
    return out
