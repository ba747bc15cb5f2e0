"""Twin of ``glsl/lib/error_extreme.glsl``: the exact extreme of mip / minip along each ray (AOV ``error``).

For the filters on the voxels' own values (nearest, linear, linear-exact:
glvol.error_estimate.EXACT_EXTREME_FILTERS) the limit of the sampled
extreme as the step goes to 0 is the extreme of the reconstruction over
the ray's interval.  The walk crosses the planes x = j + offset (index
coordinates, voxel centres at integers; j in 0..size - 1 - 2 offset; offset
0 for the trilinear cells, 1/2 for nearest's); between two crossings the
field along the ray is one cell's trilinear interpolant, a cubic in the ray
parameter (nearest: one voxel), whose extreme is at an end or at a root of
its derivative.  Extremes are maxima of ``sign * value``; float64,
vectorized over rays.
"""

from __future__ import annotations

import numpy as np


def _voxels(data: np.ndarray, i: np.ndarray, sign: float) -> np.ndarray:
    """sign * the voxels at integer index coordinates ``i`` (n, 3) as (x, y, z)."""
    return sign * data[i[:, 2], i[:, 1], i[:, 0]].astype(np.float64)


def cell_value(coefficients: tuple[np.ndarray, ...], f: np.ndarray) -> np.ndarray:
    """The trilinear interpolant c000 + A fx + B fy + C fz + D fx fy + E fx fz + F fy fz + G fx fy fz at ``f``
    (n, 3).  Twin: glsl/lib/error_extreme.glsl:cell_value."""
    c000, linear, bilinear, trilinear = coefficients
    fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
    return (c000 + (linear * f).sum(axis=1) + bilinear[:, 0] * fx * fy + bilinear[:, 1] * fx * fz
            + bilinear[:, 2] * fy * fz + trilinear * fx * fy * fz)


def segment_extreme(data: np.ndarray, filter: str, xa: np.ndarray, xb: np.ndarray, best: np.ndarray,
                    sign: float) -> np.ndarray:
    """The largest signed value on each segment [xa, xb] (n, 3 index coordinates, each in one cell), or
    ``best`` where that is larger.  Twin: glsl/lib/error_extreme.glsl:segment_extreme."""
    size = np.array(data.shape[::-1], dtype=np.int64)
    hi = (size - 1).astype(np.float64)
    xm = np.clip(0.5 * (xa + xb), 0.0, hi)
    if filter == "nearest":
        return np.maximum(best, _voxels(data, np.minimum(np.floor(xm + 0.5).astype(np.int64), size - 1), sign))
    i0 = np.clip(np.floor(xm).astype(np.int64), 0, np.maximum(size - 2, 0))
    i1 = np.minimum(i0 + 1, size - 1)

    def corner(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        return _voxels(data, np.stack([x[:, 0], y[:, 1], z[:, 2]], axis=1), sign)

    c000, c100, c010, c110 = corner(i0, i0, i0), corner(i1, i0, i0), corner(i0, i1, i0), corner(i1, i1, i0)
    c001, c101, c011, c111 = corner(i0, i0, i1), corner(i1, i0, i1), corner(i0, i1, i1), corner(i1, i1, i1)
    linear = np.stack([c100 - c000, c010 - c000, c001 - c000], axis=1)
    d = np.stack([c110 - c100 - c010 + c000, c101 - c100 - c001 + c000, c011 - c010 - c001 + c000], axis=1)
    g = c111 - c110 - c101 - c011 + c100 + c010 + c001 - c000
    cell = (c000, linear, d, g)
    p = np.clip(np.clip(xa, 0.0, hi) - i0, 0.0, 1.0)
    q = np.clip(np.clip(xb, 0.0, hi) - i0, 0.0, 1.0) - p
    px, py, pz, qx, qy, qz = p[:, 0], p[:, 1], p[:, 2], q[:, 0], q[:, 1], q[:, 2]
    a3 = g * qx * qy * qz
    a2 = d[:, 0] * qx * qy + d[:, 1] * qx * qz + d[:, 2] * qy * qz + g * (px * qy * qz + qx * py * qz + qx * qy * pz)
    a1 = ((linear * q).sum(axis=1) + d[:, 0] * (px * qy + qx * py) + d[:, 1] * (px * qz + qx * pz)
          + d[:, 2] * (py * qz + qy * pz) + g * (qx * py * pz + px * qy * pz + px * py * qz))
    best = np.maximum(best, np.maximum(cell_value(cell, p), cell_value(cell, p + q)))
    # the roots of 3 a3 u^2 + 2 a2 u + a1 in (0, 1), by the quadratic formula that does not cancel
    qa, qb = 3.0 * a3, 2.0 * a2
    disc = qb * qb - 4.0 * qa * a1
    with np.errstate(divide="ignore", invalid="ignore"):
        r = -0.5 * (qb + np.where(qb >= 0.0, 1.0, -1.0) * np.sqrt(np.maximum(disc, 0.0)))
        quadratic = (qa != 0.0) & (disc >= 0.0)
        first = np.where(quadratic, r / np.where(qa != 0.0, qa, 1.0),
                         np.where((qa == 0.0) & (qb != 0.0), -a1 / np.where(qb != 0.0, qb, 1.0), -1.0))
        second = np.where(quadratic & (r != 0.0), a1 / np.where(r != 0.0, r, 1.0), -1.0)
    for u in (first, second):
        inside = (u > 0.0) & (u < 1.0)
        value = cell_value(cell, p + np.where(inside, u, 0.0)[:, None] * q)
        best = np.where(inside, np.maximum(best, value), best)
    return best


def ray_extreme(data: np.ndarray, spacing: np.ndarray, filter: str, origin: np.ndarray, direction: np.ndarray,
                s_begin: np.ndarray, s_end: np.ndarray, sampled: np.ndarray, sign: float) -> np.ndarray:
    """The exact extreme (data units) of the reconstruction over [s_begin, s_end] of each ray (n,), at least
    as extreme as ``sampled`` (the march's); ``sign`` +1 mip, -1 minip.  ``data`` (z, y, x) voxels,
    ``origin``/``direction`` (n, 3) world.  Twin: glsl/lib/error_extreme.glsl:ray_extreme."""
    size = np.array(data.shape[::-1], dtype=np.float64)
    extent = size * np.asarray(spacing, np.float64)
    offset = 0.5 if filter == "nearest" else 0.0
    x_begin = (origin + s_begin[:, None] * direction + 0.5 * extent) / extent * size - 0.5
    dx = direction / extent * size
    plane_last = size - 1.0 - 2.0 * offset
    y = x_begin - offset
    toward = np.sign(dx)
    nxt = np.where(dx > 0.0, np.maximum(np.floor(y) + 1.0, 0.0), np.minimum(np.ceil(y) - 1.0, plane_last))
    none = dx == 0.0
    inv_dx = 1.0 / np.where(none, 1.0, dx)

    def crossing(planes: np.ndarray) -> np.ndarray:
        return np.where(none | (planes < 0.0) | (planes > plane_last), np.inf, (planes - y) * inv_dx)

    t_next = crossing(nxt)
    span = s_end - s_begin
    best = sign * np.asarray(sampled, np.float64).copy()
    t = np.zeros_like(span)
    budget = int(size.sum()) + 1
    for _ in range(budget):
        live = t < span
        if not live.any():
            break
        t_b = np.minimum(t_next.min(axis=1), span)
        segment = live & (t_b > t)
        if segment.any():
            ids = np.nonzero(segment)[0]
            best[ids] = segment_extreme(data, filter, x_begin[ids] + t[ids, None] * dx[ids],
                                        x_begin[ids] + t_b[ids, None] * dx[ids], best[ids], sign)
        crossed = live[:, None] & (t_next <= t_b[:, None])
        nxt = np.where(crossed, nxt + toward, nxt)
        t_next = np.where(crossed, crossing(nxt), t_next)
        t = np.where(live, t_b, t)
    return sign * best
