"""The seeded march's per-tile brick lists (lib/skipping.glsl, VALUE_LISTS; docs/skipping.md,
"The seeded march by lists").

Per frame, for each tile of VALUE_TILE² pixels, the bricks with a bound (mip: the largest
value a sample in them can take, minip: minus the smallest; glvol.skipping.value_brick_bounds)
that a ray through one of its pixel centres may cross, in decreasing order of bound, each with
the bounds of its two halves along the camera's two split axes (glvol.skipping.value_half_bounds,
:func:`split_axes`), by which the shader leaves out the pieces of a half that cannot beat the
ray's extreme.  View dependent, unlike the structures of glvol.skipping; built on the CPU in numpy.
"""

from __future__ import annotations

import numpy as np

from .constants import VALUE_CELL_BITS, VALUE_LIST_ALL, VALUE_LIST_LIMIT, VALUE_TILE
from .errors import GlvolError
from .skipping import BRICK


def bricks_by_bound(bounds: np.ndarray) -> np.ndarray:
    """Flat indices (into ``bounds``) of the bricks whose bound is above -inf, in decreasing
    order of bound (stable: ties in index order)."""
    order = np.argsort(-bounds, axis=None, kind="stable")
    return order[bounds.ravel()[order] > -np.inf]


def split_axes(ray: dict, size_xyz: tuple[int, int, int], extent_xyz: tuple[float, float, float]) -> tuple[int, int]:
    """The two axes (0 x, 1 y, 2 z) whose mid-planes cut the lists' bricks for this camera:
    those the view direction crosses the most bricks along per unit length (``|f_a| n_a / E_a``),
    the largest first (the mid-plane across the axis a ray advances fastest along halves its
    part of a brick)."""
    f = np.abs(np.asarray(ray["u_cam_f"], np.float64)) * np.asarray(size_xyz, np.float64) / np.asarray(extent_xyz,
                                                                                                   np.float64)
    first, second = np.argsort(-f, kind="stable")[:2]
    return int(first), int(second)


def half_words(halves: np.ndarray) -> np.ndarray:
    """(3, Z, Y, X, 2) float32 half bounds (glvol.skipping.value_half_bounds) -> (3, Z*Y*X)
    uint32, each pair as two float16 rounded up, lower half | upper half << 16 (what
    lib/skipping.glsl reads with unpackHalf2x16): a bound beyond float16's range becomes +inf,
    one below -65504 becomes -65504, -inf stays -inf."""
    with np.errstate(over="ignore"):  # beyond float16: +inf, which is above it
        h = halves.astype(np.float16)
    low = h.astype(np.float32) < halves
    h[low] = np.nextafter(h[low], np.float16(np.inf))
    bits = h.view(np.uint16).astype(np.uint32)
    return (bits[..., 0] | (bits[..., 1] << 16)).reshape(3, -1)


NO_CUT = np.uint32(0x7C007C00)  # two float16 +inf: neither half is ever cut


def tile_lists(bounds: np.ndarray, ray: dict, size_xyz: tuple[int, int, int],
                     extent_xyz: tuple[float, float, float], width: int, height: int,
                     order: np.ndarray | None = None, tile: int = VALUE_TILE,
                     limit: int = VALUE_LIST_LIMIT, halves: np.ndarray | None = None) -> np.ndarray:
    """The seeded march's lists (lib/skipping.glsl, VALUE_LISTS): per tile of ``tile``² pixels
    (row-major from the bottom-left, as gl_FragCoord), the bricks of ``bounds`` (Z, Y, X;
    :func:`glvol.skipping.value_brick_bounds`) above -inf that a ray through one of its pixel centres may
    cross, in decreasing order of bound.

    ``ray``: the camera's ray uniforms (glvol.gpu.uniforms: lib/camera.glsl's).  A brick
    goes to the tiles its box's projection, grown by a pixel, meets; a box reaching behind
    the eye's plane, to every tile (so "auto" takes the lists only with the volume in front
    of the eye: features.takes_value_lists); a box wholly behind where the rays start, to
    none.  A tile whose list would be longer than ``limit`` gets one entry,
    :data:`VALUE_LIST_ALL` (every piece of the ray) under its largest bound.

    ``halves``: the bricks' half words for the two :func:`split_axes` of this camera, (2,
    Z*Y*X) uint32 (:func:`half_words`); None: :data:`NO_CUT`.

    Returns uint32: the tiles' offsets into the entries (tiles + 1, padded to a multiple of
    4), then per entry four words: the cell ``x | y << 10 | z << 20`` (VALUE_CELL_BITS), the
    bound's float32 bits, and the brick's half bounds along the first and the second split axis.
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
    count = len(entries)
    heads = -(-(tiles_x * tiles_y + 1) // 4) * 4
    out = np.zeros(heads + 4 * count, np.uint32)
    out[1:tiles_x * tiles_y + 1] = np.cumsum(lengths)
    z, y, x = np.unravel_index(entries, bounds.shape)
    cells = (x | (y << VALUE_CELL_BITS) | (z << 2 * VALUE_CELL_BITS)).astype(np.uint32)
    if whole is not None:
        cells[whole] = VALUE_LIST_ALL
    out[heads::4] = cells
    out[heads + 1::4] = bounds.ravel()[entries].astype(np.float32).view(np.uint32)
    if halves is None:
        out[heads + 2::4] = out[heads + 3::4] = NO_CUT
    else:
        out[heads + 2::4] = halves[0][entries]
        out[heads + 3::4] = halves[1][entries]
    return out
