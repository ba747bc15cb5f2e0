"""Sort-last compositing: tiles of unresolved ray state, their exact combiners,
and the resolve that classifies the composite once, as the single pass does.

Pure numpy (no GL).  :mod:`glvol.sortlast` renders the tiles on workers and
composites them in visibility order; docs/farm.md ("Sort-last").

A tile holds, per pixel and per ``[render] samples`` jitter pass, the state a
ray has after the samples of one region (``glsl/lib/bricks.glsl``'s, reduced
to what the combiners need), in these channels:

- ``dvr``: premultiplied RGBA (colour, 1 - transmittance); combined with
  *over* (front ``F``, back ``B``: ``F + (1 - F.a) B``), associative but not
  commutative, so tiles are combined in visibility order (a tree that keeps
  the order is fine);
- ``mip`` / ``minip``: the running max / min of the samples (-inf / +inf for
  none); combined with max / min;
- ``average``: the length-weighted sum of the samples and the length;
  combined by addition.

Pixels a region's rays do not reach hold the identity of the combiner.
Tiles are planar (one array per channel), so that every numpy loop runs
along image rows: an interleaved RGBA broadcast loops four values at a time.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import UnsupportedError

# Channels of a tile per mode, and the identity of its combiner.
# iso (opaque surfaces): the shaded first hit (premultiplied colour, opacity) and its depth (+inf: none).
CHANNELS = {"dvr": 4, "mip": 1, "minip": 1, "average": 2, "iso": 5}
IDENTITY = {"dvr": (0.0, 0.0, 0.0, 0.0), "mip": (-np.inf,), "minip": (np.inf,), "average": (0.0, 0.0),
            "iso": (0.0, 0.0, 0.0, 0.0, np.inf)}


def _check_mode(mode: str) -> None:
    if mode not in CHANNELS:
        raise UnsupportedError(f"sort-last compositing: mode {mode!r} has no combiner "
                               f"(only {', '.join(CHANNELS)})")


@dataclass
class Tile:
    """One region's ray state over the pixel rectangle ``rect = (x0, y0, x1, y1)``
    ([x0, x1) x [y0, y1), row 0 at the top of the image); ``data`` float32 of
    shape (passes, CHANNELS[mode], y1 - y0, x1 - x0), planar."""

    rect: tuple[int, int, int, int]
    data: np.ndarray

    @property
    def empty(self) -> bool:
        x0, y0, x1, y1 = self.rect
        return x1 <= x0 or y1 <= y0


def identity_tile(mode: str, passes: int, rect: tuple[int, int, int, int]) -> Tile:
    """A tile over ``rect`` that every pixel's combiner leaves as it is."""
    _check_mode(mode)
    x0, y0, x1, y1 = rect
    data = np.empty((passes, CHANNELS[mode], max(0, y1 - y0), max(0, x1 - x0)), np.float32)
    for c, value in enumerate(IDENTITY[mode]):
        data[:, c] = value
    return Tile(rect=rect, data=data)


def _combine_into(mode: str, front: np.ndarray, back: np.ndarray) -> None:
    """``front = front (+) back`` in place, front in front of back along the rays."""
    if mode == "dvr":  # one channel at a time through one scratch plane: few large temporaries
        transmittance = np.subtract(np.float32(1.0), front[:, 3])
        scratch = np.empty_like(transmittance)
        for c in range(4):
            np.multiply(transmittance, back[:, c], out=scratch)
            front[:, c] += scratch
    elif mode == "mip":
        np.maximum(front, back, out=front)
    elif mode == "minip":
        np.minimum(front, back, out=front)
    elif mode == "iso":  # the nearest hit: the front's where it has one (opaque surfaces end the ray)
        missed = ~np.isfinite(front[:, 4])
        for c in range(5):
            np.copyto(front[:, c], back[:, c], where=missed)
    else:
        front += back


def combine(mode: str, front: Tile, back: Tile) -> Tile:
    """The tile of ``front`` then ``back`` (``front`` nearer the eye), over the union of their rects."""
    _check_mode(mode)
    if back.empty:
        return front
    if front.empty:
        return back
    fx0, fy0, fx1, fy1 = front.rect
    bx0, by0, bx1, by1 = back.rect
    rect = (min(fx0, bx0), min(fy0, by0), max(fx1, bx1), max(fy1, by1))
    if rect == front.rect:
        out = Tile(rect=rect, data=front.data.copy())
    else:
        out = identity_tile(mode, front.data.shape[0], rect)
        out.data[:, :, fy0 - rect[1]:fy1 - rect[1], fx0 - rect[0]:fx1 - rect[0]] = front.data
    _combine_into(mode, out.data[:, :, by0 - rect[1]:by1 - rect[1], bx0 - rect[0]:bx1 - rect[0]], back.data)
    return out


def fold(mode: str, tiles: Sequence[Tile], width: int, height: int) -> Tile:
    """The tiles, front first, folded one by one into a full frame: each pixel of a tile is
    combined once, in place (what the driver does; no tile-sized copies)."""
    _check_mode(mode)
    passes = next((t.data.shape[0] for t in tiles if not t.empty), 1)
    frame = identity_tile(mode, passes, (0, 0, width, height))
    for tile in tiles:
        if not tile.empty:
            x0, y0, x1, y1 = tile.rect
            _combine_into(mode, frame.data[:, :, y0:y1, x0:x1], tile.data)
    return frame


def composite(mode: str, tiles: Sequence[Tile]) -> Tile:
    """The tiles combined in the given order (front first) by a pairwise tree that keeps the order."""
    if not tiles:
        raise ValueError("composite: no tiles")
    level = list(tiles)
    while len(level) > 1:
        level = [combine(mode, level[i], level[i + 1]) if i + 1 < len(level) else level[i]
                 for i in range(0, len(level), 2)]
    return level[0]


def tf_lookup(table: np.ndarray, tf_map: tuple[float, float], value: np.ndarray) -> list[np.ndarray]:
    """``glsl/lib/transfer.glsl:tf_lookup`` in float32: two entries of ``table`` (N, 4) and a lerp;
    the four channels as arrays of ``value``'s shape."""
    last = table.shape[0] - 1
    x = value.astype(np.float32) * np.float32(tf_map[0])
    x += np.float32(tf_map[1])
    np.clip(x, np.float32(0.0), np.float32(last), out=x)
    i = x.astype(np.int32)
    np.minimum(i, last - 1, out=i)
    f = x - i.astype(np.float32)
    g = np.float32(1.0) - f
    columns = np.ascontiguousarray(table.T, dtype=np.float32)  # (4, N)
    return [columns[c][i] * g + columns[c][i + 1] * f for c in range(4)]


def resolve(mode: str, state: Tile, *, width: int, height: int, table: np.ndarray | None,
            tf_map: tuple[float, float], background: tuple[float, float, float] | None) -> np.ndarray:
    """The (H, W, 4) float32 premultiplied RGBA image of a composited ``state``: each pass's
    ``mode_end`` (the TF applied once, to the combined extreme or mean), the background, then
    the mean over the jitter passes in float64 (``Renderer._draw_passes``'s)."""
    _check_mode(mode)
    if mode not in ("dvr", "iso") and table is None:
        raise ValueError(f"resolve: mode {mode!r} needs the TF table")
    passes = state.data.shape[0]
    whole = identity_tile(mode, passes, (0, 0, width, height))
    if not state.empty:
        x0, y0, x1, y1 = state.rect
        whole.data[:, :, y0:y1, x0:x1] = state.data
    total = None
    for p in range(passes):
        data = whole.data[p]  # (channels, H, W)
        if mode in ("dvr", "iso"):
            planes = list(data[:4])
        else:
            if mode == "average":
                seen = data[1] > 0.0
                value = np.divide(data[0], data[1], out=np.zeros((height, width), np.float32), where=seen)
            else:
                seen = np.isfinite(data[0])
                value = np.where(seen, data[0], np.float32(0.0))
            r, g, b, a = tf_lookup(table, tf_map, value)
            a *= seen  # mode_end of a ray without samples: transparent black
            planes = [r * a, g * a, b * a, a]
        if background is not None:
            clear = np.float32(1.0) - planes[3]
            planes = [planes[c] + clear * np.float32(background[c]) for c in range(3)] + \
                [np.ones((height, width), np.float32)]
        color = np.stack(planes, axis=-1).astype(np.float32, copy=False)
        if passes == 1:
            return color
        total = color.astype(np.float64) if total is None else total + color
    return (total / passes).astype(np.float32)


# --------------------------------------------------------------------------- dvr with early termination

# Status of a ray (one pixel of one jitter pass) in a :class:`TerminatingFold`.
ACTIVE, PAUSED, DONE = 0, 1, 2
# A ray that already holds colour pauses at a tile whose composite transmittance is within this
# of the threshold (float32 re-association moves the fold's T by some ulps from the single pass's):
# the seeded re-render decides such a tie exactly, as the single pass does.
TIE_MARGIN = 1e-5


@dataclass
class Seed:
    """The rays one region continues in sort-last's second round: over ``rect`` (x0, y0, x1, y1),
    ``data`` (passes, 4 or 5, h, w) float32, the dvr state in front of the region (premultiplied
    colour, 1 - transmittance, and the depth, +inf for none, where the depth is asked for), and
    ``mask`` (passes, h, w) bool, the rays to continue."""

    rect: tuple[int, int, int, int]
    data: np.ndarray
    mask: np.ndarray

    @property
    def rays(self) -> int:
        return int(self.mask.sum())


@dataclass
class PausingFold:
    """What the sort-last folds that pause rays share (:class:`TerminatingFold`,
    :class:`RunningDepthFold`): the state so far, each ray's next tile and its status.

    ``frame``: (passes, channels, H, W) the state so far; ``position``: (passes, H, W) the
    index, in visibility order, of the next tile a ray takes; ``status``: ACTIVE, PAUSED (at
    tile ``position``) or DONE.
    """

    frame: Tile
    position: np.ndarray
    status: np.ndarray

    def _windows(self, tiles: Sequence[Tile]) -> Iterator[tuple[int, Tile, np.ndarray, np.ndarray, np.ndarray,
                                                                  np.ndarray]]:
        """Per non-empty tile k with a ray to take: (k, tile, and over its rect the state in
        front, the status, the position, and which rays take it: active, at tile k or before)."""
        for k, tile in enumerate(tiles):
            if tile.empty:
                continue
            x0, y0, x1, y1 = tile.rect
            front = self.frame.data[:, :, y0:y1, x0:x1]
            status = self.status[:, y0:y1, x0:x1]
            position = self.position[:, y0:y1, x0:x1]
            take = (status == ACTIVE) & (position <= k)
            if take.any():
                yield k, tile, front, status, position, take

    def paused(self) -> dict[int, np.ndarray]:
        """{tile index: (passes, H, W) mask of the rays paused there}."""
        where = self.status == PAUSED
        return {int(k): where & (self.position == k) for k in np.unique(self.position[where])}

    def seed(self, mask: np.ndarray) -> Seed:
        """The seed (the state in front) of the rays of ``mask`` (passes, H, W), cropped to
        their bounding rect."""
        any_pass = mask.any(axis=0)
        rows, cols = np.flatnonzero(any_pass.any(axis=1)), np.flatnonzero(any_pass.any(axis=0))
        y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        return Seed(rect=(x0, y0, x1, y1), data=self.frame.data[:, :, y0:y1, x0:x1].copy(),
                    mask=mask[:, y0:y1, x0:x1].copy())

    def _take_resumed(self, k: int, seed: Seed, state: np.ndarray, status: np.ndarray | int) -> None:
        """The re-rendered ``state`` (passes, channels, h, w over ``seed.rect``) of the rays of
        ``seed``, paused at tile ``k``: they go on at tile k + 1 with ``status`` (per ray, or one)."""
        x0, y0, x1, y1 = seed.rect
        mask = seed.mask
        np.copyto(self.frame.data[:, :, y0:y1, x0:x1], state, where=mask[:, None])
        self.position[:, y0:y1, x0:x1][mask] = k + 1
        self.status[:, y0:y1, x0:x1][mask] = status


@dataclass
class TerminatingFold(PausingFold):
    """The front-to-back fold of dvr tiles that ends each ray where the single pass's early
    termination does, and finds its depth where the single pass does (docs/farm.md, "Early
    termination and depth").

    A tile is its region's state started at full transmittance, so it is exact
    for a ray only while the region does not reach a threshold from the ray's
    true state: a ray that already holds colour (T < 1 in front) and whose
    composite transmittance reaches ``min_transmittance`` (early termination;
    None: off) or, without a depth yet, 0.5 (``depth``: the depth output's
    crossing), within :data:`TIE_MARGIN`, at tile k *pauses* there; its region
    is re-rendered seeded with the state in front (:meth:`seed`,
    :meth:`resume`), so its loop stops, and its depth is found, at the single
    pass's sample.  A ray that reaches the termination threshold is *done*:
    later tiles are not combined into it (the single pass never reaches them).

    Translucent iso (``depth_at_half`` False) folds the same way: its state
    is dvr's (the hits composited front to back) and its depth is the first
    hit, which the front-most tile with a hit holds, so no ray pauses for it.

    ``frame``: (passes, 4 or 5, H, W) the state so far (colour, 1 - T, and
    with ``depth`` the depth, +inf for none); the rest: :class:`PausingFold`.
    """

    min_transmittance: np.float32 | None
    depth: bool = False
    depth_at_half: bool = True  # dvr's depth (opacity reaches 0.5); False: iso's first hit

    @classmethod
    def start(cls, passes: int, width: int, height: int, min_transmittance: float | None,
              depth: bool = False, depth_at_half: bool = True) -> TerminatingFold:
        frame = identity_tile("dvr", passes, (0, 0, width, height))
        if depth:
            frame.data = np.concatenate([frame.data, np.full((passes, 1, height, width), np.inf, np.float32)],
                                        axis=1)
        return cls(frame=frame, position=np.zeros((passes, height, width), np.int32),
                   status=np.full((passes, height, width), ACTIVE, np.uint8),
                   min_transmittance=None if min_transmittance is None else np.float32(min_transmittance),
                   depth=depth, depth_at_half=depth_at_half)

    def sweep(self, tiles: Sequence[Tile]) -> None:
        """Fold every active ray's tiles from its position on (``tiles`` front first, with a depth
        plane after the four dvr channels where ``depth``) until it pauses or ends."""
        margin = np.float32(TIE_MARGIN)
        for k, tile, front, status, position, take in self._windows(tiles):
            new = front[:, :4].copy()
            _combine_into("dvr", new, tile.data[:, :4])
            t_front = np.float32(1.0) - front[:, 3]
            t_new = np.float32(1.0) - new[:, 3]
            crossing = np.zeros(take.shape, bool)
            if self.min_transmittance is not None:
                crossing |= t_new <= self.min_transmittance + margin
            if self.depth and self.depth_at_half:
                crossing |= ~np.isfinite(front[:, 4]) & (t_new <= np.float32(0.5) + margin)
            # only a tile that lowers T can hold the crossing (a resumed ray just above a threshold
            # would otherwise pause at every tile behind)
            pause = take & (t_front < 1.0) & crossing & (tile.data[:, 3] > 0.0)
            apply = take & ~pause
            np.copyto(front[:, :4], new, where=apply[:, None])
            if self.depth:  # T in front was 1 or no crossing here (iso: no hit in front): the tile's depth
                np.copyto(front[:, 4], tile.data[:, 4], where=apply & ~np.isfinite(front[:, 4]))
            position[apply] = k + 1
            status[pause] = PAUSED
            position[pause] = k
            if self.min_transmittance is not None:  # T in front was 1: the tile's own stop
                status[apply & (t_new <= self.min_transmittance)] = DONE

    def resume(self, k: int, seed: Seed, state: np.ndarray, stopped: np.ndarray) -> None:
        """Take the re-rendered state of the rays of ``seed`` (paused at tile ``k``): ``state``
        (passes, channels, h, w) over ``seed.rect``, ``stopped`` (passes, h, w) where their loop
        ended at the termination threshold."""
        self._take_resumed(k, seed, state, np.where(stopped[seed.mask], DONE, ACTIVE))


# --------------------------------------------------------------------------- mip, minip, average with depth


@dataclass
class RunningDepthFold(PausingFold):
    """The front-to-back fold of ``mip`` / ``minip`` / ``average`` tiles with the depth output,
    which is where a *running* value first has TF opacity >= 0.5 (the running extreme; the
    running mean), as the single pass finds it (docs/farm.md, "Depth of mip, minip, average").

    A tile is its region's state started with no samples, so its depth (the last channel,
    +inf for none) is the ray's only while nothing in front has a sample.  A ray
    that has samples in front but no depth yet *pauses* at a tile that could hold its depth:
    mip / minip, a tile with a depth of its own (the samples where the ray's running extreme
    qualifies are among those where the region's own does, since a running extreme that beats
    the front's is the region's own; the converse fails for a TF whose opacity is not monotone);
    average, any tile with samples (the running mean mixes the front's).  The region is
    re-rendered seeded with the state in front (:meth:`seed`, :meth:`resume`), so its loop
    finds the depth where the single pass does.  Once a ray has its depth, the values combine
    with max / min / sum.

    ``frame``: (passes, CHANNELS[mode] + 1, H, W); ``status``: ACTIVE or PAUSED; the rest:
    :class:`PausingFold`.
    """

    mode: str

    @classmethod
    def start(cls, mode: str, passes: int, width: int, height: int) -> RunningDepthFold:
        if mode not in ("mip", "minip", "average"):
            raise ValueError(f"RunningDepthFold: mode {mode!r} (only mip, minip, average)")
        frame = identity_tile(mode, passes, (0, 0, width, height))
        frame.data = np.concatenate([frame.data, np.full((passes, 1, height, width), np.inf, np.float32)], axis=1)
        return cls(mode=mode, frame=frame, position=np.zeros((passes, height, width), np.int32),
                   status=np.full((passes, height, width), ACTIVE, np.uint8))

    def _samples(self, data: np.ndarray) -> np.ndarray:
        """(passes, h, w) whether a state (planar, this mode's channels) holds any sample."""
        return data[:, 1] > 0.0 if self.mode == "average" else np.isfinite(data[:, 0])

    def sweep(self, tiles: Sequence[Tile]) -> None:
        """Fold every active ray's tiles (front first, the depth as the last channel) from its
        position on until it pauses or the tiles end."""
        c = CHANNELS[self.mode]
        for k, tile, front, status, position, take in self._windows(tiles):
            open_front = self._samples(front) & ~np.isfinite(front[:, c])  # samples, no depth yet
            if self.mode == "average":
                could = self._samples(tile.data)
            else:
                could = np.isfinite(tile.data[:, c])
            pause = take & open_front & could
            apply = take & ~pause
            new = front[:, :c].copy()
            _combine_into(self.mode, new, tile.data[:, :c])
            np.copyto(front[:, :c], new, where=apply[:, None])
            # nothing in front, or the tile cannot hold the ray's depth: the tile's own depth
            np.copyto(front[:, c], tile.data[:, c], where=apply & ~np.isfinite(front[:, c]) & ~open_front)
            position[apply] = k + 1
            status[pause] = PAUSED
            position[pause] = k

    def resume(self, k: int, seed: Seed, state: np.ndarray) -> None:
        """Take the re-rendered state (passes, channels, h, w over ``seed.rect``: this mode's
        state and the depth) of the rays of ``seed``, paused at tile ``k``; they go on at tile k + 1."""
        self._take_resumed(k, seed, state, ACTIVE)
