"""Twin of ``glsl/lib/coarse.glsl``: the cells of the coarser rules of AOV ``error``.

A rule of period P (2 or 4) and phase r samples the pieces n with
n % P == r; each sample counts for itself, the pieces nearer to it than to
the rule's next sample, half of a piece halfway between, and every piece
beyond the rule's first (last) sample; a rule with no sample on a ray
counts each piece for itself.  Rules in order: 2h phases 0, 1; 4h phases 0..3
(the GPU marches two of the 4h ones on a pixel, a pair alternating from
pixel to pixel: glvol.error_estimate.phase_pairs; here every pixel marches
all four).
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


def coarse_cells(pieces: Pieces, period: int, phase: int) -> np.ndarray:
    """(rows, chunk) the cell in steps dt of each piece in the rule of ``period`` and ``phase``, 0 where
    the piece is no sample of it: itself, P/2 - 1/2 pieces to either side or, within P pieces of an
    end, every piece up to that end (the end piece cut to the interval); each piece for itself where
    the rule has no sample on the ray.

    Twin: glsl/lib/coarse.glsl:coarse_cells, coarse_members.
    """
    k = pieces.k
    dt = pieces.source.dt
    n_first, n_last = coarse_bounds(pieces)
    f_first, f_last = cut_length(pieces, n_first) / dt, cut_length(pieces, n_last) / dt
    half_reach = 0.5 * period - 0.5
    before, after = k - n_first, n_last - k
    left = np.where(before < period, np.maximum(before - 1.0 + f_first, 0.0), half_reach)
    right = np.where(after < period, np.maximum(after - 1.0 + f_last, 0.0), half_reach)
    own = pieces.piece / dt
    cells = np.where((k & (period - 1)) == phase, left + own + right, 0.0)
    first = n_first + ((phase - n_first) & (period - 1))
    return np.where(first > n_last, own, cells)


def coarse_rules(pieces: Pieces) -> np.ndarray:
    """(6, rows, chunk): each piece's cell in steps dt in each rule of :data:`RULES`, 0 where not a sample
    (or outside the rules' n_first..n_last); the GPU marches four of them on a pixel (both step-2h
    rules and the step-4h pair of :func:`glvol.error_estimate.phase_pairs`).

    Twin: glsl/lib/coarse.glsl:coarse_cells.
    """
    k = pieces.k
    n_first, n_last = coarse_bounds(pieces)
    inside = (k >= n_first) & (k <= n_last)
    return np.stack([np.where(inside, coarse_cells(pieces, period, phase), 0.0) for period, phase in RULES])
