"""What empty-space skipping does per ray, read back from the renderer or retraced by a twin.

The skipping figures (``proxy-geometry``, ``hierarchy-walk``,
``segment-list``, ``skipping``) draw from here:

- :func:`structures`: after a render with ``skipping = KIND``, the renderer's
  own :class:`~glvol.gpu.skipping.SkippingStructures` read back: the proxy
  faces' vertex buffer and the proxy pass's per-pixel crossings, the
  segment pass's per-pixel linked lists, the hierarchy's packed pyramid and
  its uniforms.
- :func:`walk_hierarchy`: a twin of ``march_skipping`` in
  ``glsl/lib/hierarchy.glsl`` (occupancy only: dvr and iso; mip and minip
  also skip by value, which it does not follow), vectorized over rays, on
  the pyramid read back from the GPU; it records the nodes each ray visits.
- :func:`sweep_segments`: a twin of the sweep in ``glsl/lib/segments.glsl``
  (sort, depth counter) on the lists read back from the GPU.
- :func:`marched_pieces`: a twin of ``run_add`` / ``march_pieces``
  (``glsl/lib/skipping.glsl``, ``glsl/raycast.frag``): the grid pieces the
  occupied intervals mark, counted up to the piece where the ray stopped
  without skipping (skipping is exact, so it stops at the same piece).  The
  count is what the ``steps`` AOV shows; tests compare the two.

Distances ``s`` are the ray parameter of ``lib/camera.glsl`` (world units
from the ray's start); ``t = t_offset + s`` is the distance from the eye.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .. import skipping as skip
from ..constants import BIG, PIECE_EPSILON, SEGMENT_END
from ..errors import SceneError
from ..gpu.bricks import brick_size_for
from ..gpu.targets import read_texture
from ..reference.march import Rays
from ..reference.raycast import camera_rays
from ..renderer import Renderer
from ..scene import Scene

NONE_MARK = 0.5 * BIG  # lib/skipping.glsl: a proxy channel at least this large holds no crossing


def check_scene(scene: Scene, figure: str, modes: tuple[str, ...]) -> Scene:
    """``scene`` with one jitter pass (the figures follow single rays); a one-line error for
    modes the figure does not trace."""
    if scene.render.mode not in modes:
        raise SceneError(f"teach {figure}: needs [render] mode = one of {', '.join(modes)}, "
                         f"the scene has {scene.render.mode!r}")
    return scene.with_render(samples=1)


def check_unbricked(renderer: Renderer, scene: Scene, figure: str) -> None:
    if brick_size_for(scene, renderer.max_3d_texture_size) is not None:
        raise SceneError(f"teach {figure}: the volume is rendered in bricks (larger than "
                         f"GL_MAX_3D_TEXTURE_SIZE = {renderer.max_3d_texture_size}), which skip per brick, not "
                         "with these structures")


@dataclass
class Traced:
    """A kind's render beside ``none``'s, with what the twins need (``traced``)."""
    scene: Scene              # the user's scene, checked
    variant: Scene            # with the figure's skipping kind
    shape: tuple[int, int]    # (height, width)
    steps_none: np.ndarray    # (H, W) the GPU's steps AOV without skipping
    render: Any               # the variant's RenderOutput (colour, steps)
    structures: Structures
    rays: Rays


def traced(renderer: Renderer, scene: Scene, figure: str, modes: tuple[str, ...], kind: str,
           pixel: tuple[int, int] | None) -> Traced:
    """Check ``scene`` and ``pixel`` for ``figure``, render it with skipping ``none`` and ``kind``
    (steps AOV each) and read back ``kind``'s structures."""
    scene = check_scene(scene, figure, modes)
    check_unbricked(renderer, scene, figure)
    r = scene.render
    if pixel is not None and not (0 <= pixel[0] < r.width and 0 <= pixel[1] < r.height):
        raise SceneError(f"teach {figure}: pixel ({pixel[0]}, {pixel[1]}) lies outside the {r.width}x{r.height} image")
    none = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",)).steps
    variant = scene.with_render(skipping=kind)
    out = renderer.render_outputs(variant, aov=("steps",))
    return Traced(scene, variant, (r.height, r.width), none, out, structures(renderer, variant), pixel_rays(scene))


@dataclass
class Structures:
    """One kind's structures as the renderer built and used them for the last render of ``scene``."""

    kind: str
    occupancy: np.ndarray                   # (nbz, nby, nbx) bool, the renderer's
    ranges: skip.BrickRanges
    faces: np.ndarray | None = None         # proxy / segments: (faces*6, FACE_COLUMNS) float32, the vertex buffer
    proxy: np.ndarray | None = None         # proxy: (H, W, 4) (first entry, first exit, -last exit, -), row 0 on top
    heads: np.ndarray | None = None         # segments: (H, W) uint32 list heads, row 0 on top
    nodes: np.ndarray | None = None         # segments: (used, 4) uint32 (float bits of s, entry, next, 0)
    pyramid: np.ndarray | None = None       # hierarchy: the packed (Z, Y, X, 2) uint8 texture
    uniforms: dict[str, Any] = field(default_factory=dict)
    stats: dict[str, Any] = field(default_factory=dict)


def structures(renderer: Renderer, scene: Scene) -> Structures:
    """Read back the structures of ``scene.render.skipping`` (a render of ``scene`` just done)."""
    kind = renderer.last_features.skipping
    sk = renderer.skipping
    out = Structures(kind, sk.occupancy.copy(), sk.ranges, stats=dict(sk.last))
    width, height = scene.render.width, scene.render.height
    with renderer.current():
        if kind in ("proxy", "segments"):
            entry = sk.faces.get(kind, {})
            count = entry.get("count", 0)
            data = entry["vbo"].read(size=4 * skip.FACE_COLUMNS * count) if count else b""
            out.faces = np.frombuffer(data, np.float32).reshape(-1, skip.FACE_COLUMNS).copy()
        if kind == "proxy":
            out.proxy = read_texture(sk.targets["proxy"][1]["tex"], 4)
        elif kind == "segments":
            target = sk.targets["segments"][1]
            heads = np.frombuffer(target["heads"].read(size=4 * width * height), np.uint32)
            out.heads = heads.reshape(height, width)[::-1].copy()
            used = int(sk.last.get("segment_nodes", 0))
            data = sk.segment_nodes.read(size=16 * used) if used else b""
            out.nodes = np.frombuffer(data, np.uint32).reshape(-1, 4).copy()
        elif kind == "hierarchy":
            tex = sk.hierarchy_texture
            x, y, z = tex.size
            out.pyramid = np.frombuffer(tex.read(), np.uint8).reshape(z, y, x, 2).copy()
            out.uniforms = dict(sk.hierarchy_uniforms)
    return out


def pixel_rays(scene: Scene, ids: np.ndarray | None = None) -> Rays:
    """The camera rays of every pixel (or of pixels ``ids``), row-major with row 0 on top (the
    reference's twin of raycast.frag:main: box, jitter pass 0, clip planes, the grid)."""
    rays = camera_rays(scene, scene.world_step)
    return rays if ids is None else subset(rays, np.asarray(ids, np.int64))


# --------------------------------------------------------------------------- proxy

def proxy_interval(proxy: np.ndarray, rays: Rays) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """lib/skipping.glsl (proxy): per pixel the one interval [a, b] marched and whether there is one.

    ``proxy``: (H, W, 4) as read back; returns flat (H*W,) arrays.
    Twin: glsl/lib/skipping.glsl:march_skipping
    """
    c = proxy.reshape(-1, 4).astype(np.float64)
    some = ~((c[:, 0] >= NONE_MARK) & (c[:, 1] >= NONE_MARK)) & rays.hit
    a = np.where(c[:, 1] < c[:, 0], rays.s_near, c[:, 0])
    b = np.where(c[:, 2] >= NONE_MARK, rays.s_far, -c[:, 2])
    return some, np.where(some, a, np.nan), np.where(some, b, np.nan)


# --------------------------------------------------------------------------- segments

def segment_list(out: Structures, px: int, py: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel (px, py)'s list as the GPU wrote it (unsorted): crossings s (float32) and entry flags."""
    node = int(out.heads[py, px])
    keys, entries = [], []
    while node != int(SEGMENT_END):
        e = out.nodes[node]
        keys.append(e[0])
        entries.append(bool(e[1]))
        node = int(e[2])
    return np.array(keys, np.uint32).view(np.float32).astype(np.float64), np.array(entries, bool)


def list_lengths(out: Structures) -> np.ndarray:
    """(H, W) the length of every pixel's list."""
    heads = out.heads.reshape(-1).astype(np.int64)
    lengths = np.zeros(heads.shape, np.int64)
    node = heads.copy()
    end = int(SEGMENT_END)
    nexts = out.nodes[:, 2].astype(np.int64)
    while True:
        live = node != end
        if not live.any():
            break
        lengths[live] += 1
        node[live] = nexts[node[live]]
    return lengths.reshape(out.heads.shape)


SEGMENT_MAX = 64  # lib/segments.glsl: a longer list marches the whole ray


def sweep_segments(keys: np.ndarray, entries: np.ndarray, s_begin: float, s_end: float) -> list[tuple[float, float]]:
    """lib/segments.glsl: the sorted crossings swept with a depth counter into intervals [a, b].

    Twin: glsl/lib/segments.glsl:march_skipping
    """
    if len(keys) > SEGMENT_MAX:
        return [(s_begin, s_end)]
    order = np.argsort(keys, kind="stable")  # the shader's insertion sort is stable too
    inside = int(np.sum(~entries) - np.sum(entries))
    depth, open_at, out = max(inside, 0), s_begin, []
    for s, entry in zip(keys[order], entries[order], strict=True):
        if entry:
            if depth == 0:
                open_at = float(s)
            depth += 1
        elif depth > 0:
            depth -= 1
            if depth == 0:
                out.append((open_at, float(s)))
    if depth > 0:
        out.append((open_at, s_end))
    return out


# --------------------------------------------------------------------------- hierarchy

@dataclass
class Walk:
    """The hierarchy walk of some rays: every node visited, in order, as flat arrays.

    ``ray`` (index into the walked rays), ``s``/``s_exit`` the node's interval
    along the ray, ``level`` (0 = bricks), ``start`` the level the descent
    began at, ``cell`` (m, 3) the node's x, y, z at its level, ``occupied``
    (marched) or not (leapt over); ``budget_out`` rays whose budget ran out
    (they march the rest: still exact).
    """

    ray: np.ndarray
    s: np.ndarray
    s_exit: np.ndarray
    level: np.ndarray
    start: np.ndarray
    cell: np.ndarray
    occupied: np.ndarray
    budget_out: np.ndarray

    def of(self, ray: int) -> dict[str, np.ndarray]:
        pick = self.ray == ray
        return {name: getattr(self, name)[pick] for name in ("s", "s_exit", "level", "start", "cell", "occupied")}

    def visits(self, count: int) -> np.ndarray:
        """Nodes visited per ray (count rays)."""
        return np.bincount(self.ray, minlength=count)


def pyramid_levels(packed: np.ndarray, uniforms: dict[str, Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The packed pyramid (as uploaded) split into per-level (any, all) bool arrays (z, y, x)."""
    levels = int(uniforms["u_levels"])
    offsets = list(uniforms["u_level_offset"])[:levels]
    gx, gy, gz = uniforms["u_grid_size"]
    out = []
    for level in range(levels):
        dx, dy, dz = (max(g >> level, 1) for g in (gx, gy, gz))
        block = packed[:dz, :dy, offsets[level]:offsets[level] + dx]
        out.append((block[..., 0] > 0, block[..., 1] > 0))
    return out


def walk_hierarchy(scene: Scene, rays: Rays, packed: np.ndarray, uniforms: dict[str, Any],
                   ids: np.ndarray | None = None) -> Walk:
    """lib/hierarchy.glsl's ``march_skipping`` (no value skipping) for rays ``ids`` (default all hit),
    float64: the nodes each visits and whether it marches or leaps over them.

    Twin: glsl/lib/hierarchy.glsl:march_skipping
    """
    ids = np.flatnonzero(rays.hit) if ids is None else np.asarray(ids)
    ids = ids[rays.hit[ids]]
    levels = pyramid_levels(packed, uniforms)
    top = int(uniforms["u_levels"]) - 1
    grid_size = np.array(uniforms["u_grid_size"], np.int64)
    volume = scene.volume
    inv_extent = 1.0 / np.asarray(volume.extent, np.float64)
    brick_scale = np.asarray(volume.size_xyz, np.float64) / skip.BRICK
    epsilon = 1e-3 * min(volume.spacing)  # gpu/skipping.py: u_skip_epsilon
    q0 = (rays.origin[ids] * inv_extent + 0.5) * brick_scale
    qd = rays.direction[ids] * inv_extent * brick_scale
    with np.errstate(divide="ignore"):
        inv_qd = np.where(qd != 0.0, 1.0 / np.where(qd != 0.0, qd, 1.0), BIG)
    upper = (qd >= 0.0).astype(np.float64)
    s = rays.s_near[ids].copy()
    s_end = rays.s_far[ids]
    start = np.full(len(ids), top, np.int64)
    budget = np.full(len(ids), int(uniforms["u_skip_budget"]), np.int64)
    budget_out = np.zeros(len(ids), bool)
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("ray", "s", "s_exit", "level", "start", "cell", "occupied")}
    live = np.arange(len(ids))
    while True:
        live = live[s[live] < s_end[live]]
        if len(live) == 0:
            break
        budget[live] -= 1
        spent = live[budget[live] < 0]
        if len(spent):
            budget_out[spent] = True
            # the budget ran out: the rest of the ray is one occupied interval
            _record(rec, ids[spent], s[spent], s_end[spent], np.zeros(len(spent), np.int64), start[spent],
                    np.zeros((len(spent), 3), np.int64), np.ones(len(spent), bool))
            s[spent] = s_end[spent]
            live = live[budget[live] >= 0]
            if len(live) == 0:
                break
        q = q0[live] + (s[live] + epsilon)[:, None] * qd[live]
        level = start[live].copy()
        cell = np.zeros((len(live), 3), np.int64)
        occupied = np.zeros(len(live), bool)
        pending = np.ones(len(live), bool)
        for lv in range(top, -1, -1):
            at = pending & (level == lv)
            if not at.any():
                continue
            dims = np.maximum(grid_size >> lv, 1)
            c = np.clip(np.floor(q[at] / 2.0**lv).astype(np.int64), 0, dims - 1)
            cell[at] = c
            any_, all_ = levels[lv]
            a = any_[c[:, 2], c[:, 1], c[:, 0]]
            f = all_[c[:, 2], c[:, 1], c[:, 0]]
            idx = np.flatnonzero(at)
            empty = ~a
            full = a & (f | (lv == 0))
            occupied[idx[full]] = True
            pending[idx[empty | full]] = False
            level[idx[~(empty | full)]] = lv - 1
        w = 2.0 ** level.astype(np.float64)
        t = ((cell + upper[live]) * w[:, None] - q0[live]) * inv_qd[live]
        s_exit = np.maximum(t.min(axis=1), s[live] + epsilon)
        _record(rec, ids[live], s[live], s_exit, level, start[live], cell, occupied)
        start[live] = np.minimum(level + 1, top)
        s[live] = s_exit
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in rec.items()}
    if len(cat["cell"]) == 0:
        cat["cell"] = np.zeros((0, 3), np.int64)
    order = np.lexsort((np.arange(len(cat["ray"])), cat["ray"]))  # by ray, in visiting order
    return Walk(ray=cat["ray"][order].astype(np.int64), s=cat["s"][order], s_exit=cat["s_exit"][order],
                level=cat["level"][order].astype(np.int64), start=cat["start"][order].astype(np.int64),
                cell=cat["cell"][order].astype(np.int64), occupied=cat["occupied"][order].astype(bool),
                budget_out=np.isin(np.arange(rays.count), ids[budget_out]))


def _record(rec: dict[str, list[np.ndarray]], ray, s, s_exit, level, start, cell, occupied) -> None:
    for name, value in (("ray", ray), ("s", s), ("s_exit", s_exit), ("level", level), ("start", start),
                        ("cell", cell), ("occupied", occupied)):
        rec[name].append(np.asarray(value))


# --------------------------------------------------------------------------- pieces

def pad_for(scene: Scene) -> int:
    """lib/skipping.glsl: SKIP_PAD (iso keeps a piece either side of an interval)."""
    return 1 if scene.render.mode == "iso" else 0


def piece_ranges(rays: Rays, ray: np.ndarray, a: np.ndarray, b: np.ndarray, pad: int) -> tuple[np.ndarray, ...]:
    """run_add: the piece-number range lo..hi each occupied interval [a, b] of ray ``ray`` marks
    (cut to the ray's interval; rows with b < a dropped).

    Twin: glsl/lib/skipping.glsl:run_add
    """
    a = np.maximum(a, rays.s_near[ray])
    b = np.minimum(b, rays.s_far[ray])
    keep = b >= a
    ray, a, b = ray[keep], a[keep], b[keep]
    grid, dt = rays.grid[ray], rays.dt
    lo = np.floor((a - grid) / dt).astype(np.int64) - pad
    hi = np.maximum(np.ceil((b - grid) / dt).astype(np.int64) - 1, lo + pad) + pad
    return ray, lo, hi


def marched_pieces(rays: Rays, ray: np.ndarray, a: np.ndarray, b: np.ndarray, pad: int,
                   steps_none: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pieces the occupied intervals mark (union of run_add's ranges, cut to n_first..n_last,
    pieces shorter than PIECE_EPSILON dropped as march_piece does) and counted up to the piece
    where the ray stopped without skipping.

    ``steps_none``: (rays,) the ``steps`` AOV without skipping, which fixes that piece.
    Returns ``marched`` (rays, n) bool over pieces n_first + j, and ``steps`` (rays,).
    """
    n = int(np.max(np.where(rays.hit, rays.n_last - rays.n_first + 1, 0), initial=0))
    ray, lo, hi = piece_ranges(rays, np.asarray(ray, np.int64), np.asarray(a, np.float64),
                               np.asarray(b, np.float64), pad)
    first = rays.n_first[ray]
    j0 = np.clip(lo - first, 0, n)
    j1 = np.clip(hi - first + 1, 0, n)
    keep = j1 > j0
    marks = np.zeros((rays.count, n + 1), np.int64)
    np.add.at(marks, (ray[keep], j0[keep]), 1)
    np.add.at(marks, (ray[keep], j1[keep]), -1)
    covered = np.cumsum(marks, axis=1)[:, :n] > 0
    valid = piece_valid(rays, n)
    # the ray stops at its steps_none-th valid piece (none marches them all, in order)
    order = np.cumsum(valid, axis=1)
    reached = order <= np.asarray(steps_none, np.int64).reshape(-1)[:, None]
    marched = covered & valid & reached
    return marched, marched.sum(axis=1)


def piece_valid(rays: Rays, n: int) -> np.ndarray:
    """(rays, n): piece n_first + j exists and is longer than PIECE_EPSILON of a step (march_piece)."""
    k = rays.n_first[:, None] + np.arange(n)[None, :]
    sa = np.maximum(rays.grid[:, None] + k * rays.dt, rays.s_near[:, None])
    sb = np.minimum(rays.grid[:, None] + (k + 1) * rays.dt, rays.s_far[:, None])
    return rays.hit[:, None] & (k <= rays.n_last[:, None]) & (sb - sa > PIECE_EPSILON * rays.dt)


def piece_midpoints(rays: Rays, ray: int, n: int) -> np.ndarray:
    """Sample positions s of ray ``ray``'s pieces n_first + j (the cut piece's midpoint)."""
    k = rays.n_first[ray] + np.arange(n)
    sa = np.maximum(rays.grid[ray] + k * rays.dt, rays.s_near[ray])
    sb = np.minimum(rays.grid[ray] + (k + 1) * rays.dt, rays.s_far[ray])
    return 0.5 * (sa + sb)


def subset(rays: Rays, ids: np.ndarray) -> Rays:
    """Rays ``ids`` of ``rays``."""
    return Rays(*(getattr(rays, f.name)[ids] for f in fields(Rays) if f.name != "dt"), dt=rays.dt)


def twin_steps(rays: Rays, ray: np.ndarray, a: np.ndarray, b: np.ndarray, pad: int, steps_none: np.ndarray,
               block: int = 2048) -> np.ndarray:
    """:func:`marched_pieces`'s steps for every ray, ``block`` rays at a time (bounded memory)."""
    ray = np.asarray(ray, np.int64)
    steps_none = np.asarray(steps_none).reshape(-1)
    out = np.zeros(rays.count, np.int64)
    order = np.argsort(ray, kind="stable")
    ray, a, b = ray[order], np.asarray(a)[order], np.asarray(b)[order]
    for start in range(0, rays.count, block):
        ids = np.arange(start, min(rays.count, start + block))
        lo, hi = np.searchsorted(ray, [ids[0], ids[-1] + 1])
        part = subset(rays, ids)
        _, steps = marched_pieces(part, ray[lo:hi] - start, a[lo:hi], b[lo:hi], pad, steps_none[ids])
        out[ids] = steps
    return out


class OnePixelTrace:
    """What the one-pixel skipping figures share (hierarchy_walk, segment_list): they hold
    ``scene``, ``pixel`` (column, row from the top), ``rays`` (the reference's, one per pixel),
    ``twin`` (the numpy twin's steps per pixel) and ``render`` (the GPU's, with its steps AOV)."""

    @property
    def index(self) -> int:
        return self.pixel[1] * self.scene.render.width + self.pixel[0]

    @property
    def disagreement(self) -> tuple[int, int, int]:
        """Over the pixels whose ray meets the box: (pixels, those where the twin's steps differ from
        the GPU's, the largest difference)."""
        hit = self.rays.hit.reshape(self.twin.shape)
        diff = np.abs(self.twin[hit] - self.render.steps[hit])
        return int(hit.sum()), int(np.sum(diff > 0)), int(diff.max(initial=0))
