"""Sort-last rendering: one frame across the workers of a Dask cluster.

The volume's brick grid (:class:`glvol.bricks.BrickGrid`) is split by a k-d
tree into one convex box of bricks per worker (balanced by voxels).  Each
worker's long-lived renderer (:class:`glvol.farm.RendererPlugin`) draws only
its region's bricks with the bricked path's code (the sample grid is the
ray's, anchored at its entry into the whole box, and every sample belongs to
exactly one brick, hence to one region), and returns its rays' unresolved
state cropped to the pixels they reached (:class:`glvol.compose.Tile`).  The
driver combines the tiles in the visibility order the k-d tree gives (at
each split the nearer child first) and classifies the result once (:func:`glvol.compose.resolve`).  docs/farm.md
("Sort-last").

dvr with early termination is exact too: a region starts its rays at full
transmittance, so where a ray's threshold falls inside a region behind the
first that colours it, the driver pauses the ray there and has the region
re-render it seeded with the state in front (a second round, in parallel
over the regions; :class:`glvol.compose.TerminatingFold`); later tiles are
not combined into a ray that has ended.  docs/farm.md ("Early termination").

Opaque iso: the nearest region with a hit wins; a crossing whose samples
straddle a region face belongs to the region of its later sample, whose
rays take the sample in front as their previous one (docs/farm.md, "Opaque iso").
Translucent iso folds as dvr does (over, early termination's second round),
its depth the front-most first hit; adaptive sub-sampling is a function of
the pair of samples it refines, so it needs nothing more (docs/farm.md,
"Translucent and adaptive iso").  The depth of mip, minip and average (where
a running value first qualifies) pauses a ray with samples but no depth in
front at a region that could hold it, for a seeded re-render, the same way
(docs/farm.md, "Depth of mip, minip and average").
"""

from __future__ import annotations

import dataclasses
import os
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import compose
from .bricks import APRON, BrickGrid
from .errors import GlvolError, VolumeError
from .regions import KdNode, Region, choose_brick_size, kd_split, view_of, visibility_order
from .stores import LazyVolume

# --------------------------------------------------------------------------- the worker side


@dataclass(frozen=True)
class RegionJob:
    """One worker's part of a frame: ``region`` of the grid of the scene's ``[render] brick_size``."""

    leaf: int
    region: Region
    label: str
    scene_fields: dict[str, Any]
    volume_key: Any = None
    scattered: str | None = None  # the Dask key of the scattered volume (farm.FrameJob's)
    seed: compose.Seed | None = None  # the second round: the rays continued from the state in front
    depth: bool = False  # the depth output's too (one more channel; iso's tiles carry it always)
    # a lazily read volume whose render needs whole-volume statistics (iso and shaded dvr: the
    # value range; adaptive iso: the Lipschitz bounds), gathered from the regions
    # (:func:`region_statistics`); None: the worker computes them from the volume it holds
    value_range: tuple[float, float] | None = None
    lipschitz: tuple[float, float, float] | None = None


def _depth_plane(meta: np.ndarray) -> np.ndarray:
    """glsl/lib/bricks.glsl's depth (-1: none) as the depth output's (+inf: none)."""
    return np.where(meta[..., 2] >= 0.0, meta[..., 2], np.float32(np.inf)).astype(np.float32)


def _has_depth_plane(mode: str, channels: int) -> bool:
    """Whether a tile or seed of ``mode`` with ``channels`` carries the depth (iso's always does)."""
    return mode == "iso" or channels > compose.CHANNELS[mode]


def _planes(mode: str, stacked: list[np.ndarray], crop: tuple[slice, ...], depth: bool) -> list[np.ndarray]:
    """:mod:`glvol.compose`'s channels of the state images ``stacked`` (per image, (passes, H, W, 4))
    over ``crop``; ``depth``: the depth too, last (iso: always)."""
    meta = stacked[0][crop]
    if mode in ("dvr", "iso"):  # colour, opacity (iso: of the hits)
        s1 = stacked[1][crop]
        planes = [s1[..., 0], s1[..., 1], s1[..., 2], np.float32(1.0) - s1[..., 3]]
    elif mode in ("mip", "minip"):
        planes = [meta[..., 3]]  # the extreme
    else:  # average: the weighted sum (state0.w) and the length (state1.x)
        planes = [meta[..., 3], stacked[1][crop][..., 0]]
    if depth or mode == "iso":
        planes.append(_depth_plane(meta))
    return planes


def state_tile(mode: str, passes: list[list[np.ndarray]], depth: bool = False) -> compose.Tile:
    """A region's state images (:meth:`glvol.renderer.Renderer.render_region_states`, per pass)
    reduced to :mod:`glvol.compose`'s channels (with ``depth``: one more, the depth, +inf for
    none; iso's carry it always), cropped to the pixels its rays reached."""
    stacked = [np.stack([p[i] for p in passes]) for i in range(len(passes[0]))]  # (passes, H, W, 4) each
    meta = stacked[0]
    reached = meta[..., 0] >= 1.0  # glsl/lib/bricks.glsl: flag 1 stored, 2 ended
    any_pass = reached.any(axis=0)
    rows, cols = np.flatnonzero(any_pass.any(axis=1)), np.flatnonzero(any_pass.any(axis=0))
    extra = depth and mode != "iso"  # iso's channels include the depth
    channels = compose.CHANNELS[mode] + (1 if extra else 0)
    if rows.size == 0:
        return compose.Tile(rect=(0, 0, 0, 0), data=np.zeros((len(passes), channels, 0, 0), np.float32))
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    crop = (slice(None), slice(y0, y1), slice(x0, x1))
    data = np.stack(_planes(mode, stacked, crop, extra), axis=1).astype(np.float32)  # (passes, channels, h, w)
    missed = ~reached[crop]
    for c, value in enumerate(compose.IDENTITY[mode] + ((np.inf,) if extra else ())):
        data[:, c][missed] = value
    return compose.Tile(rect=(x0, y0, x1, y1), data=data)


def seed_states(features: Any, seed: compose.Seed, width: int, height: int) -> list[list[np.ndarray]]:
    """Per pass, the state images (``glsl/lib/bricks.glsl``'s layout) a seeded region starts
    from: the rays of ``seed.mask`` hold the state in front (dvr, iso: colour and
    transmittance, no Kahan carry; mip, minip: the extreme; average: the sum and the length;
    the depth where the seed has it) and no sample count (iso: so the region still takes the
    sample in front); every other ray is marked ended, so its draws end at once
    (``brick_ray_done``)."""
    from .gpu.bricks import state_images

    mode = features.mode
    x0, y0, x1, y1 = seed.rect
    depth_at = compose.CHANNELS[mode] if mode != "iso" else 4
    has_depth = _has_depth_plane(mode, seed.data.shape[1])
    used = len(state_images(features))
    passes = []
    for p in range(seed.data.shape[0]):
        meta = np.zeros((height, width, 4), np.float32)
        meta[..., 0] = 2.0  # flag "ended": the rays outside the seed are not marched
        meta[..., 2] = -1.0  # no depth
        state1 = np.zeros((height, width, 4), np.float32)
        mask = seed.mask[p]
        front = seed.data[p]
        meta[y0:y1, x0:x1, 0][mask] = 1.0  # "stored": brick_state_load reads the state below
        if has_depth:
            found = front[depth_at]
            meta[y0:y1, x0:x1, 2][mask] = np.where(np.isfinite(found), found, np.float32(-1.0))[mask]
        window = state1[y0:y1, x0:x1]
        if mode in ("dvr", "iso"):
            for c in range(3):
                window[..., c][mask] = front[c][mask]
            window[..., 3][mask] = np.float32(1.0) - front[3][mask]
        else:  # mip, minip: the extreme; average: the weighted sum, and the length in state1.x
            meta[y0:y1, x0:x1, 3][mask] = front[0][mask]
            if mode == "average":
                window[..., 0][mask] = front[1][mask]
        images = [meta, state1][:used]
        images += [np.zeros((height, width, 4), np.float32) for _ in range(used - len(images))]
        passes.append(images)
    return passes


def seeded_tile(mode: str, passes: list[list[np.ndarray]], seed: compose.Seed,
                min_transmittance: float | None) -> tuple[compose.Tile, np.ndarray]:
    """A seeded region's states over ``seed.rect``: the tile of the rays' whole state (the
    mode's channels, and the depth where the seed has it) and where each ray's loop ended at
    the early termination threshold (dvr, iso: ``min_transmittance``, the shader's float32
    ``1 - termination``; None: termination off, no ray ends)."""
    x0, y0, x1, y1 = seed.rect
    stacked = [np.stack([p[i] for p in passes]) for i in range(len(passes[0]))]
    crop = (slice(None), slice(y0, y1), slice(x0, x1))
    data = np.stack(_planes(mode, stacked, crop, _has_depth_plane(mode, seed.data.shape[1])), axis=1)
    shape = data.shape[:1] + data.shape[2:]
    stopped = np.zeros(shape, bool) if min_transmittance is None else \
        stacked[1][crop][..., 3] <= np.float32(min_transmittance)
    return compose.Tile(rect=seed.rect, data=data.astype(np.float32)), stopped


def region_statistics(data: Any, box: tuple[tuple[int, int], ...], name: str = "volume") -> dict[str, Any]:
    """Over ``box`` (voxel ranges per axis x, y, z): the voxels' min and max (data units), and per
    axis (x, y, z) the largest |difference| of neighbouring voxels over the pairs whose first
    voxel lies in the box (read with one more voxel on each high side).  Over a partition of the
    volume, their min, max and max are :attr:`LazyVolume.value_range` and
    :func:`glvol.iso.lipschitz_bounds` before its division (the same voxels and pairs; min and
    max are exact).  A non-finite voxel is the one-line error ``LazyVolume`` gives."""
    nz, ny, nx = data.shape
    (x0, x1), (y0, y1), (z0, z1) = box
    block = np.asarray(data[z0:min(nz, z1 + 1), y0:min(ny, y1 + 1), x0:min(nx, x1 + 1)])
    if not np.isfinite(block).all():
        first = np.argwhere(~np.isfinite(block))[0] + (z0, y0, x0)
        raise VolumeError(f"{name}: non-finite voxel (NaN or inf) at index [k, j, i] = "
                          f"{[int(x) for x in first]}; a lazily read volume must be finite")
    core = block[:z1 - z0, :y1 - y0, :x1 - x0]
    wide = block.astype(np.float64)
    differences = np.zeros(3)
    for axis_xyz, axis_array in ((0, 2), (1, 1), (2, 0)):
        if wide.shape[axis_array] >= 2:
            differences[axis_xyz] = float(np.abs(np.diff(wide, axis=axis_array)).max())
    return {"lo": float(core.min()), "hi": float(core.max()), "differences": differences}


def region_statistics_task(job: RegionJob, volume: Any = None) -> dict[str, Any]:
    """The task before a frame whose lazily read volume needs whole-volume statistics:
    :func:`region_statistics` of ``job.region`` on this worker (which then holds the volume)."""
    from . import farm

    plugin = farm._plugin()
    try:
        frame = farm.FrameJob(index=job.leaf, output="", label=job.label, scene_fields=job.scene_fields,
                              volume_key=job.volume_key, scattered=job.scattered)
        scene = farm._frame_scene(plugin, frame, volume)
        grid = BrickGrid(scene.volume.size_xyz, scene.render.brick_size, APRON)
        return region_statistics(scene.volume.data, job.region.voxel_box(grid), scene.volume.name)
    except GlvolError as exc:
        message = " | ".join(str(exc).splitlines())
        raise farm._remote_error(exc, message if message.startswith(job.label) else f"{job.label}: {message}") \
            from None
    except OSError as exc:
        raise GlvolError(f"{job.label}: {exc.filename or 'volume'}: {exc.strerror or exc}") from None


def render_region(job: RegionJob, volume: Any = None) -> dict[str, Any]:
    """The task: this worker's renderer draws ``job.region``; returns its tile and statistics.

    Bad input comes back as the same glvol error class, one line, the frame's label first.
    """
    from . import farm

    plugin = farm._plugin()
    start = time.perf_counter()
    try:
        frame = farm.FrameJob(index=job.leaf, output="", label=job.label, scene_fields=job.scene_fields,
                              volume_key=job.volume_key, scattered=job.scattered)
        scene = farm._frame_scene(plugin, frame, volume)
        renderer = plugin.renderer()
        if job.value_range is not None and isinstance(scene.volume, LazyVolume):  # the whole volume's,
            scene.volume.set_value_range(*job.value_range)  # from the regions' reads
        if job.lipschitz is not None:  # (glvol/gpu/uniforms.py's cache of them)
            renderer._lipschitz.volume, renderer._lipschitz.bounds = scene.volume, tuple(job.lipschitz)
        stopped = None
        if job.seed is None:
            features, passes = renderer.render_region_states(scene, job.region, depth=job.depth)
            tile = state_tile(features.mode, passes, job.depth)
        else:
            features = renderer.features_for(scene, depth=job.depth)
            seeds = seed_states(features, job.seed, scene.render.width, scene.render.height)
            features, passes = renderer.render_region_states(scene, job.region, seeds, depth=job.depth,
                                                             rect=job.seed.rect)  # only the continued rays' pixels
            tile, stopped = seeded_tile(features.mode, passes, job.seed,
                                        1.0 - scene.render.termination if features.termination else None)
    except GlvolError as exc:
        message = " | ".join(str(exc).splitlines())
        if not message.startswith(job.label):
            message = f"{job.label}: {message}"
        raise farm._remote_error(exc, message) from None
    except OSError as exc:  # e.g. the store vanished between the driver's look and the worker's
        raise GlvolError(f"{job.label}: {exc.filename or 'volume'}: {exc.strerror or exc}") from None
    return {"leaf": job.leaf, "tile": tile, "stopped": stopped, "seconds": time.perf_counter() - start,
            "pid": os.getpid(),
            "bricks": dict(renderer.last_bricks), "uploads": plugin.uploads}


# --------------------------------------------------------------------------- the driver side


@dataclass
class SortLastResult:
    """A frame rendered across workers: ``color`` (H, W, 4) float32 premultiplied RGBA (row 0 at
    the top), the split, per-region task info, and where the driver's time and the bytes went."""

    color: np.ndarray
    brick_size: int
    tree: KdNode
    order: list[int]
    tasks: dict[int, dict[str, Any]] = field(default_factory=dict)
    seconds: float = 0.0
    composite_seconds: float = 0.0
    resolve_seconds: float = 0.0
    second: SecondRound = field(default_factory=lambda: SecondRound())
    depth: np.ndarray | None = None  # (H, W) float32 (depth=True), +inf for none

    @property
    def tile_bytes(self) -> int:
        """Bytes of the tiles the workers returned (the frame's payload to the driver)."""
        return sum(int(info["tile"].data.nbytes) for info in self.tasks.values())


def prepare(scene: Any, parts: int, *, depth: bool = False, aov: tuple[str, ...] = ()) -> tuple[
        Any, Any, BrickGrid, KdNode]:
    """Check ``scene`` (with the ``depth`` / ``aov`` outputs asked for) decomposes; return it with
    the chosen ``[render] brick_size``, its features, the brick grid and the k-d split into
    ``parts`` regions."""
    from .features import features_for
    from .support import check_sort_last_supported, check_supported

    brick = choose_brick_size(scene, parts)
    bricked = scene.with_render(brick_size=brick)
    features = features_for(bricked, depth=depth, aov=aov, occupied_fraction=lambda s, f: 1.0,
                            occupied_lower_bound=lambda s, f: 0.0)  # the driver reads no data
    check_supported(bricked, features)
    check_sort_last_supported(bricked, features)
    grid = BrickGrid(bricked.volume.size_xyz, brick, APRON)
    return bricked, features, grid, kd_split(grid, parts)


# A region's re-render in the second round: (leaf, seed) -> the task's info (its "tile", "stopped").
Rerender = Callable[[list[tuple[int, compose.Seed]]], list[dict[str, Any]]]


@dataclass
class SecondRound:
    """What early termination cost beyond the first round: seeded re-renders of regions for the
    rays whose threshold falls inside them (:class:`glvol.compose.TerminatingFold`)."""

    rounds: int = 0
    regions: int = 0  # region re-renders, all rounds
    rays: int = 0  # rays continued (pixels x jitter passes), all rounds
    pixels: int = 0  # distinct pixels continued in any pass
    seconds: float = 0.0  # the rounds' wall time on the driver (tasks, transfers, folds)
    tasks: list[dict[str, Any]] = field(default_factory=list)


def _settle(fold: compose.PausingFold, ordered: list[compose.Tile], order: list[int], rerender: Any,
            second: SecondRound, needs: str, what: str, resume: Callable[[int, compose.Seed, dict], None]) -> None:
    """Sweep ``fold`` over the tiles, then re-render the rays paused at a region, seeded with the
    state in front, round after round until none pauses (``resume`` takes a region's answer);
    ``second`` counts the rounds.  ``needs``, ``what``: the errors' words."""
    height, width = fold.position.shape[1:]
    fold.sweep(ordered)
    continued = np.zeros((height, width), bool)
    while paused := fold.paused():
        if rerender is None:
            raise GlvolError(f"sort-last: {needs} needs the regions' re-render")
        if second.rounds >= len(order) + 1:  # each round moves every paused ray one region on
            raise GlvolError(f"sort-last: {what} did not settle (internal error)")
        began = time.perf_counter()
        seeds = [(k, fold.seed(mask)) for k, mask in paused.items()]
        infos = rerender([(order[k], seed) for k, seed in seeds])
        for (k, seed), info in zip(seeds, infos, strict=True):
            resume(k, seed, info)
            x0, y0, x1, y1 = seed.rect
            continued[y0:y1, x0:x1] |= seed.mask.any(axis=0)
            second.rays += seed.rays
            second.tasks.append({key: v for key, v in info.items() if key not in ("tile", "stopped")})
        fold.sweep(ordered)
        second.rounds += 1
        second.regions += len(seeds)
        second.seconds += time.perf_counter() - began
    second.pixels = int(continued.sum())


def finish(scene: Any, features: Any, grid: BrickGrid, tree: KdNode, tiles: Sequence[compose.Tile],
           rerender: Rerender | None = None) -> tuple[np.ndarray, np.ndarray | None, float, float, SecondRound]:
    """Composite the tiles (by leaf number) in visibility order and resolve: (colour, depth or
    None, s, s, the second round).

    The driver folds them front to back into one frame (:func:`glvol.compose.fold`);
    :func:`composite_tree` combines the same order pairwise along the k-d tree (what a
    reduction on the workers would do): the same image up to float32 re-association.
    dvr with early termination or the depth output, and translucent iso, fold with
    :class:`glvol.compose.TerminatingFold`, mip / minip / average with the depth output with
    :class:`glvol.compose.RunningDepthFold`:
    ``rerender`` continues the rays paused at a region, round after round, until every
    ray has ended where the single pass's does."""
    from .features import tf_index_map, tf_table_rgba

    eye_voxel, direction = view_of(scene)
    settings = scene.render
    start = time.perf_counter()
    order = visibility_order(tree, grid, eye_voxel, direction)
    ordered = [tiles[i] for i in order]
    second = SecondRound()
    depth = None
    translucent_iso = features.mode == "iso" and not features.iso_opaque  # over, like dvr; depth: first hit
    if translucent_iso or (features.mode == "dvr" and (features.termination or features.depth_output)):
        if rerender is None and features.termination:
            raise GlvolError("sort-last: early termination needs the regions' re-render")
        passes = next((t.data.shape[0] for t in ordered if not t.empty), settings.samples)
        fold = compose.TerminatingFold.start(passes, settings.width, settings.height,
                                             1.0 - settings.termination if features.termination else None,
                                             depth=features.depth_output or translucent_iso,
                                             depth_at_half=not translucent_iso)
        _settle(fold, ordered, order, rerender, second, "dvr's depth output", "early termination",
                lambda k, seed, info: fold.resume(k, seed, info["tile"].data, info["stopped"]))
        state = compose.Tile(rect=fold.frame.rect, data=fold.frame.data[:, :4])
        if features.depth_output:  # pass 0's, as Renderer._draw_passes
            depth = fold.frame.data[0, 4].copy()
    elif features.depth_output and features.mode in ("mip", "minip", "average"):
        passes = next((t.data.shape[0] for t in ordered if not t.empty), settings.samples)
        depth_fold = compose.RunningDepthFold.start(features.mode, passes, settings.width, settings.height)
        _settle(depth_fold, ordered, order, rerender, second, f"{features.mode}'s depth output",
                "the depth rounds", lambda k, seed, info: depth_fold.resume(k, seed, info["tile"].data))
        channels = compose.CHANNELS[features.mode]
        state = compose.Tile(rect=depth_fold.frame.rect, data=depth_fold.frame.data[:, :channels])
        depth = depth_fold.frame.data[0, channels].copy()  # pass 0's, as Renderer._draw_passes
    else:
        state = compose.fold(features.mode, ordered, settings.width, settings.height)
        if features.mode == "iso" and features.depth_output:  # pass 0's, as Renderer._draw_passes
            depth = state.data[0, 4].copy()
    composited = time.perf_counter()
    classified = features.mode in ("dvr", "iso")  # on the workers; iso scenes may have no TF
    table = None if classified else tf_table_rgba(scene, features)
    tf_map = (0.0, 0.0) if classified else tf_index_map(scene, settings.tf_resolution)
    color = compose.resolve("dvr" if translucent_iso else features.mode, state, width=settings.width,
                            height=settings.height, table=table,
                            tf_map=tf_map, background=settings.background)
    return color, depth, composited - start - second.seconds, time.perf_counter() - composited, second


# Volumes built in code, scattered to a client's workers: {volume: {id(client): (client, future)}}.
# Kept while the volume lives, so that frame after frame of one volume sends it once.
_SCATTERED: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _scattered(client: Any, volume: Any) -> Any:
    """The future of ``volume`` on every worker of ``client`` (scattered on first use)."""
    per_client = _SCATTERED.setdefault(volume, {})
    held = per_client.get(id(client))
    if held is None or held[0] is not client or held[1].status != "finished":
        held = (client, client.scatter(volume, hash=False, broadcast=True))
        per_client[id(client)] = held
    return held[1]


def _worker_addresses(client: Any) -> list[str]:
    return sorted(client.scheduler_info(n_workers=-1)["workers"])


def render_on(client: Any, scene: Any, *, parts: int | None = None, depth: bool = False) -> SortLastResult:
    """Render ``scene`` across ``client``'s workers (``parts`` regions, default one per worker;
    ``depth``: also the depth output)."""
    from . import farm
    from .scene import Scene

    start = time.perf_counter()
    addresses = _worker_addresses(client)
    parts = len(addresses) if parts is None else parts
    bricked, features, grid, tree = prepare(scene, parts, depth=depth)
    key = farm.volume_key(bricked)
    fields = {f.name: getattr(bricked, f.name) for f in dataclasses.fields(Scene) if f.name != "volume"}
    label = str(scene.path) if scene.path is not None else "sort-last frame"
    extra: tuple[Any, ...] = ()
    scattered = None
    if key is None:  # a volume built in code: every worker gets a copy, once per client
        extra = (_scattered(client, bricked.volume),)
        scattered = str(extra[0].key)
    token = f"{os.getpid()}-{time.monotonic_ns()}"
    regions = {leaf.leaf: leaf.box for leaf in tree.leaves()}
    rounds = iter(range(1 << 30))

    value_range = lipschitz = None

    def run(work: list[tuple[int, compose.Seed | None]], task: Callable[..., Any] = None) -> list[Any]:
        """One round of region tasks (``task``, default :func:`render_region`), each on the worker
        that rendered its region first (its bricks are resident there)."""
        from distributed.scheduler import KilledWorker

        n = next(rounds)
        futures = []
        for leaf, seed in work:
            job = RegionJob(leaf=leaf, region=regions[leaf], label=label, scene_fields=fields, volume_key=key,
                            scattered=scattered, seed=seed, depth=depth, value_range=value_range, lipschitz=lipschitz)
            futures.append(client.submit(task or render_region, job, *extra, key=f"glvol-region-{leaf}-{n}-{token}",
                                         pure=False, workers=[addresses[leaf % len(addresses)]],
                                         allow_other_workers=True))
        try:
            return client.gather(futures)
        except GlvolError as exc:
            raise exc.with_traceback(None) from None
        except KilledWorker:
            raise GlvolError(f"{label}: the workers rendering a region of this frame died repeatedly") from None
        finally:
            client.cancel([f for f in futures if not f.done()])

    shaded = features.mode == "iso" or (features.mode == "dvr" and features.shading)  # the value range
    if isinstance(bricked.volume, LazyVolume) and (shaded or features.adaptive):  # from the regions' reads
        stats = run([(leaf, None) for leaf in range(parts)], region_statistics_task)
        value_range = (min(s["lo"] for s in stats), max(s["hi"] for s in stats))
        if features.adaptive:  # glvol.iso.lipschitz_bounds's division
            volume = bricked.volume
            worst = np.max([s["differences"] for s in stats], axis=0)
            lipschitz = tuple(float(v) for v in worst / volume.storage.scale / np.asarray(volume.spacing, np.float64))
    infos = run([(leaf, None) for leaf in range(parts)])
    tasks = {info["leaf"]: info for info in infos}
    tiles = [tasks[i]["tile"] for i in range(parts)]
    color, depth_image, composite_s, resolve_s, second = finish(bricked, features, grid, tree, tiles, run)
    eye_voxel, direction = view_of(bricked)
    return SortLastResult(color=color, brick_size=grid.brick, tree=tree,
                          order=visibility_order(tree, grid, eye_voxel, direction), tasks=tasks,
                          seconds=time.perf_counter() - start, composite_seconds=composite_s,
                          resolve_seconds=resolve_s, second=second, depth=depth_image)


def render(scene: Any, *, workers: int | None = None, scheduler: str | None = None, client: Any = None,
           parts: int | None = None, backend: str = "egl",
           devices: Sequence[int] | str | None = "auto", depth: bool = False) -> SortLastResult:
    """Render one frame of ``scene`` across workers (sort-last; docs/farm.md).

    ``workers``: local worker processes (default 1); ``scheduler``: an
    existing cluster; ``client``: an existing client whose workers carry
    :class:`glvol.farm.RendererPlugin` (:func:`glvol.farm.client_for`).
    ``parts``: regions (default one per worker).  ``depth``: also the depth
    output (``SortLastResult.depth``).  Refuses what does not
    decompose (:func:`glvol.support.check_sort_last_supported`) before any
    cluster starts.
    """
    from . import farm

    if client is None:
        prepare(scene, parts or workers or 1, depth=depth)  # bad input fails before a cluster starts
    with farm._client_or(client, workers, scheduler, backend, devices) as active:
        return render_on(active, scene, parts=parts, depth=depth)


def footprint(scene: Any, grid: BrickGrid, region: Region) -> tuple[int, int, int, int]:
    """The pixel rect (x0, y0, x1, y1), row 0 at the top, that the region's box (its brick cores,
    grown by one voxel) projects to, clamped to the frame; the whole frame if the box reaches
    behind the eye.  An upper bound of the tile a worker returns (it crops to the pixels its
    rays reached); the compositing benchmark uses it."""
    settings, cam, volume = scene.render, scene.camera, scene.volume
    width, height = settings.width, settings.height
    box = np.asarray(region.voxel_box(grid), dtype=np.float64)
    size, spacing = np.asarray(grid.size_xyz, np.float64), np.asarray(volume.spacing, np.float64)
    lo, hi = (box[:, 0] - 1 - size / 2) * spacing, (box[:, 1] + 1 - size / 2) * spacing
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    f, r, t = cam.basis()
    d = corners - np.asarray(cam.eye, dtype=np.float64)
    aspect = width / height
    if cam.projection == "orthographic":
        half = 0.5 * cam.ortho_height
        x, y = (d @ r) / (half * aspect), (d @ t) / half
    else:
        z = d @ f
        if np.any(z <= 0.0):
            return 0, 0, width, height
        tan_half = np.tan(np.radians(cam.fov) / 2.0)
        x, y = (d @ r) / (z * tan_half * aspect), (d @ t) / (z * tan_half)
    px, py = (x + 1.0) / 2.0 * width, (1.0 - y) / 2.0 * height
    x0, x1 = int(np.clip(np.floor(px.min()), 0, width)), int(np.clip(np.ceil(px.max()), 0, width))
    y0, y1 = int(np.clip(np.floor(py.min()), 0, height)), int(np.clip(np.ceil(py.max()), 0, height))
    return x0, y0, x1, y1


def render_local(renderer: Any, scene: Any, parts: int, depth: bool = False) -> SortLastResult:
    """Sort-last in one process: every region drawn on ``renderer`` in turn, then composited as
    the driver does (the figure script; what a worker computes, without Dask)."""
    start = time.perf_counter()
    bricked, features, grid, tree = prepare(scene, parts, depth=depth)
    tasks = {}
    regions = {leaf.leaf: leaf.box for leaf in tree.leaves()}
    for leaf, region in regions.items():
        began = time.perf_counter()
        _, passes = renderer.render_region_states(bricked, region, depth=depth)
        tasks[leaf] = {"leaf": leaf, "tile": state_tile(features.mode, passes, depth),
                       "seconds": time.perf_counter() - began, "pid": os.getpid()}

    def rerender(work: list[tuple[int, compose.Seed]]) -> list[dict[str, Any]]:
        infos = []
        for leaf, seed in work:
            began = time.perf_counter()
            seeds = seed_states(features, seed, bricked.render.width, bricked.render.height)
            _, passes = renderer.render_region_states(bricked, regions[leaf], seeds, depth=depth, rect=seed.rect)
            tile, stopped = seeded_tile(features.mode, passes, seed,
                                        1.0 - bricked.render.termination if features.termination else None)
            infos.append({"leaf": leaf, "tile": tile, "stopped": stopped, "seconds": time.perf_counter() - began,
                          "pid": os.getpid()})
        return infos

    color, depth_image, composite_s, resolve_s, second = finish(bricked, features, grid, tree,
                                                                [tasks[i]["tile"] for i in range(parts)], rerender)
    eye_voxel, direction = view_of(bricked)
    return SortLastResult(color=color, brick_size=grid.brick, tree=tree,
                          order=visibility_order(tree, grid, eye_voxel, direction), tasks=tasks,
                          seconds=time.perf_counter() - start, composite_seconds=composite_s,
                          resolve_seconds=resolve_s, second=second, depth=depth_image)
