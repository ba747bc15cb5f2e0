"""Twin of the march in ``glsl/raycast.frag`` (``march``, ``march_pieces``, ``march_piece``).

The one loop over ray segments that every mode shares.  Each camera ray's
interval ``[s_near, s_far]`` (box, then clip planes) is cut into the pieces
of a global grid ``grid + n * dt``; a piece counts for its true length and
is sampled at its midpoint (the back end with pre-integration).  The GLSL
walks one piece at a time; here the march takes ``chunk`` pieces of every
live ray at once and hands them to the mode's hooks (``glsl/modes/*.glsl``,
:mod:`glvol.reference.modes`):

- ``mode_begin(scene, rays, sample) -> state``
- ``sample_position(state, pieces) -> s``: where each piece is sampled
- ``mode_step(state, pieces, values) -> (done, used)``: ``done`` per ray
  (the mode asked to stop), ``used`` per piece (what the GPU's step counter
  counts: pieces marched before the ray stopped)
- ``mode_end(state) -> (rgba, depth)``; mode iso also ``mode_normal(state)``.

Empty-space skipping is not mirrored: it marches the same pieces.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from .lib.common import PIECE_EPSILON

Sampler = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Rays:
    """The camera rays as ``main()`` hands them to ``march``, flattened to (n,).

    ``s_near``/``s_far`` is the interval after the box and the clip planes,
    ``grid`` the grid's anchor (the box entry, shifted back by jitter),
    ``n_first..n_last`` the grid pieces that overlap the interval (empty
    where ``hit`` is false); ``dt`` the step in world units.
    """

    origin: np.ndarray
    direction: np.ndarray
    t_offset: np.ndarray
    hit: np.ndarray
    s_near: np.ndarray
    s_far: np.ndarray
    grid: np.ndarray
    n_first: np.ndarray
    n_last: np.ndarray
    dt: float

    @property
    def count(self) -> int:
        return self.origin.shape[0]


@dataclass(frozen=True)
class Pieces:
    """Up to ``chunk`` consecutive grid pieces of each live ray (rows: ``rays``).

    ``k`` are piece numbers, ``sa``/``sb`` the piece cut to the interval,
    ``piece`` its length (0 past the interval), ``valid`` where the GPU
    would march it (in range and longer than PIECE_EPSILON * dt).
    """

    source: Rays
    rays: np.ndarray
    k: np.ndarray
    in_range: np.ndarray
    sa: np.ndarray
    sb: np.ndarray
    piece: np.ndarray
    valid: np.ndarray

    @property
    def partial(self) -> np.ndarray:
        """The first and the last piece of an interval (cut by it)."""
        return (self.k == self.source.n_first[self.rays, None]) | (self.k == self.source.n_last[self.rays, None])

    @property
    def midpoint(self) -> np.ndarray:
        return 0.5 * (self.sa + self.sb)

    def points(self, s: np.ndarray) -> np.ndarray:
        """World points at ray parameters ``s`` (rows, m) of these rows' rays."""
        return self.source.origin[self.rays, None, :] + s[..., None] * self.source.direction[self.rays, None, :]


def grid_pieces(rays: Rays, ids: np.ndarray, offset: int, chunk: int) -> Pieces:
    """Pieces ``n_first + offset ...`` (``chunk`` of them) of rays ``ids``.

    Twin: glsl/raycast.frag:march_piece (the piece cut to the interval).
    """
    dt = rays.dt
    k = rays.n_first[ids, None] + offset + np.arange(chunk)[None, :]
    in_range = k <= rays.n_last[ids, None]
    sa = rays.grid[ids, None] + k * dt
    sb = sa + dt
    sa = np.maximum(sa, rays.s_near[ids, None])
    sb = np.minimum(sb, rays.s_far[ids, None])
    piece = np.where(in_range, sb - sa, 0.0)
    valid = in_range & (piece > PIECE_EPSILON * dt)
    return Pieces(rays, ids, k, in_range, sa, sb, piece, valid)


Observer = Callable[[Pieces, np.ndarray, np.ndarray, np.ndarray], None]


def march(rays: Rays, mode: ModuleType, state: Any, sample: Sampler, chunk: int,
          observe: Observer | None = None) -> np.ndarray:
    """March every ray's pieces through ``mode``'s hooks; returns the samples per ray.

    ``observe(pieces, values, done, used)``, if given, is called after each
    ``mode_step`` (with ``state`` updated): the seam :mod:`.trace` records a
    ray's march through, sample by sample, with ``chunk = 1``.

    Twin: glsl/raycast.frag:march_pieces.
    """
    samples = np.zeros(rays.count, dtype=np.int64)
    active = rays.hit & (rays.n_last >= rays.n_first)
    offset = 0
    while np.any(active):
        ids = np.nonzero(active)[0]
        pieces = grid_pieces(rays, ids, offset, chunk)
        values = sample(pieces.points(mode.sample_position(state, pieces)))
        done, used = mode.mode_step(state, pieces, values)
        if observe is not None:
            observe(pieces, values, done, used)
        samples[ids] += used.sum(axis=1)
        active[ids[done | ~pieces.in_range[:, -1]]] = False
        offset += chunk
    return samples


def record_first_crossing(
    depth: np.ndarray, pieces: Pieces, crossing: np.ndarray,
    within: Callable[[np.ndarray, np.ndarray], np.ndarray],
) -> None:
    """Depth where a ray without one first crosses: ``t_offset + sa + within(row, j)``.

    ``crossing`` (rows, chunk) marks the pieces in which the mode's depth
    criterion is met; ``within(row, j)`` is the distance into piece ``j`` of
    ``row``.  The ``state.has_depth`` block of each ``glsl/modes/*.glsl``.
    """
    rays = pieces.rays
    first = np.argmax(crossing, axis=1)
    has = crossing[np.arange(len(rays)), first] & ~np.isfinite(depth[rays])
    if np.any(has):
        idx = np.arange(len(rays))[has]
        j = first[has]
        depth[rays[idx]] = pieces.source.t_offset[rays[idx]] + pieces.sa[idx, j] + within(idx, j)
