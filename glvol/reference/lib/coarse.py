"""Twin of ``glsl/lib/coarse.glsl``: the cells of the coarser rules of AOV ``error``.

A rule of period P (2 or 4) and phase r samples the pieces n with
n % P == r; each sample counts for itself, the pieces nearer to it than to
the rule's next sample, half of a piece halfway between, and every piece
beyond the rule's first (last) sample; a rule with no sample on a ray
counts each piece for itself.  Rules in order: 2h phases 0, 1; 4h phases 0..3
(the GPU marches the 4h ones only on the order tiles; here every pixel does).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .common import PIECE_EPSILON

if TYPE_CHECKING:
    from ..march import Pieces

RULES = ((2, 0), (2, 1), (4, 0), (4, 1), (4, 2), (4, 3))  # (period, phase)


def cut_length(pieces: Pieces, k: np.ndarray) -> np.ndarray:
    """Length of grid piece ``k`` of each row's ray cut to its interval.

    Twin: glsl/lib/coarse.glsl:coarse_cut_length.
    """
    rays, dt = pieces.source, pieces.source.dt
    a = rays.grid[pieces.rays, None] + k * dt
    return np.minimum(a + dt, rays.s_far[pieces.rays, None]) - np.maximum(a, rays.s_near[pieces.rays, None])


def coarse_bounds(pieces: Pieces) -> tuple[np.ndarray, np.ndarray]:
    """(n_first, n_last) of the rules, (rows, 1): the ray's, less an end piece march drops (PIECE_EPSILON).

    Twin: glsl/lib/coarse.glsl:coarse_begin.
    """
    rays, dt = pieces.source, pieces.source.dt
    n_first = rays.n_first[pieces.rays, None].copy()
    n_last = rays.n_last[pieces.rays, None].copy()
    n_first += (n_first < n_last) & (cut_length(pieces, n_first) <= PIECE_EPSILON * dt)
    n_last -= (n_first < n_last) & (cut_length(pieces, n_last) <= PIECE_EPSILON * dt)
    return n_first, n_last


def coarse_range(pieces: Pieces, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Total length of pieces a..b (within the rules' n_first..n_last) of each row's ray.

    Twin: glsl/lib/coarse.glsl:coarse_range.
    """
    dt = pieces.source.dt
    n_first, n_last = coarse_bounds(pieces)
    dt_first, dt_last = cut_length(pieces, n_first), cut_length(pieces, n_last)
    length = (b - a + 1) * dt - np.where(a == n_first, dt - dt_first, 0.0)
    length -= np.where((b == n_last) & (b != n_first), dt - dt_last, 0.0)
    return np.where(a > b, 0.0, length)


def coarse_cell(pieces: Pieces, period: int) -> np.ndarray:
    """Cell (world units) of the rule of ``period`` sampled at each piece.  Twin: glsl/lib/coarse.glsl:coarse_cell."""
    k = pieces.k
    n_first, n_last = coarse_bounds(pieces)
    half = period // 2
    cell = coarse_range(pieces, k, k)
    cell += np.where(k - period < n_first, coarse_range(pieces, np.broadcast_to(n_first, k.shape), k - 1),
                     coarse_range(pieces, k - half + 1, k - 1) + 0.5 * coarse_range(pieces, k - half, k - half))
    cell += np.where(k + period > n_last, coarse_range(pieces, k + 1, np.broadcast_to(n_last, k.shape)),
                     coarse_range(pieces, k + 1, k + half - 1) + 0.5 * coarse_range(pieces, k + half, k + half))
    return cell


def coarse_rules(pieces: Pieces) -> np.ndarray:
    """(6, rows, chunk): each piece's cell in steps dt in each rule of :data:`RULES`, 0 where not a sample
    (or outside the rules' n_first..n_last).

    Twin: glsl/lib/coarse.glsl:coarse_rules, coarse_member.
    """
    k = pieces.k
    dt = pieces.source.dt
    n_first, n_last = coarse_bounds(pieces)
    cells = {period: coarse_cell(pieces, period) / dt for period in (2, 4)}
    out = np.zeros((len(RULES), *k.shape))
    inside = (k >= n_first) & (k <= n_last)
    for index, (period, phase) in enumerate(RULES):
        first = n_first + ((phase - n_first) & (period - 1))
        member = np.where((k & (period - 1)) == phase, cells[period], 0.0)
        out[index] = np.where(inside, np.where(first > n_last, pieces.piece / dt, member), 0.0)
    return out
