"""Whether empty-space skipping pays on the first frame of a volume (issue 21; docs/first-image.md).

Skipping needs the brick ranges, a pass over every voxel, before its first
frame; it then saves the samples of the empty bricks on every frame.  For
``skipping = "auto"`` the renderer asks, before a volume's first frame,
whether that frame alone earns the pass back:

- cost: ``RANGES_NS_PER_VOXEL`` (by bytes per voxel) x voxels, plus
  ``STRUCTURE_NS_PER_BRICK`` x bricks (occupancy, proxy faces or boxes);
- saving: ``MARCH_NS_PER_SAMPLE`` x the samples skipping would not take
  (less its own overhead), estimated by :func:`march_samples` on a coarse
  grid of the frame's rays through an estimate of the occupancy (the
  sampled ranges': ``features.sampled_ranges``, a subset of the true
  occupied bricks, so the saving is if anything overestimated).

The constants are wall time on llvmpipe, 2 cores (numpy's ranges take one
core, the frame both; scripts/bench_brick_ranges.py and
scripts/calibrate_first_frame.py measure them).  A GPU marches far faster
per sample: there the model overestimates the saving and builds the
structures for a first frame more often than it should.  Later frames of
the same volume build them whatever this says (``Renderer.structures_wanted``).

Mip and MinIP by value (the seeded march) have their own estimate,
:func:`value_march_estimate`: occupancy does not say what they skip, so
where the rules above take "none" it decides, on first and later frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .camera import intersect_box
from .skipping import BRICK, BrickRanges

if TYPE_CHECKING:
    from .scene import Scene

# skipping.brick_ranges per voxel, by bytes per voxel (512³, one core, CPU = wall;
# scripts/bench_brick_ranges.py).
RANGES_NS_PER_VOXEL = {1: 0.35, 2: 0.55, 4: 1.15}
# occupancy, proxy faces or boxes and their upload, per brick (glvol bench first: occupancy_s, structure_s)
STRUCTURE_NS_PER_BRICK = 200.0
# The ray-casting pass per sample of the march without skipping, wall time: a dense volume's
# later frames with skipping "none" (glvol bench first, quiet machine) over the samples they
# take (the steps AOV, scripts/calibrate_first_frame.py; early termination ends some rays).
MARCH_NS_PER_SAMPLE = 4.0
# What skipping costs beside its samples, as a fraction of the frame without it (the proxy
# pass and the per-ray lookups: the proxy renders dense data at 0.95x the speed of "none",
# docs/skipping.md), and the cost of a segment list's sample against a plain one's (its
# per-box work; scripts/calibrate_first_frame.py).
SKIPPING_OVERHEAD = 0.05
SAMPLE_COST = {"proxy": 1.0, "segments": 2.2}
# Rays per image axis that march_samples traces.
RAYS_PER_AXIS = 16


@dataclass(frozen=True)
class FirstFrameEstimate:
    """Seconds: what building the structures costs before the first frame, and what they save on it."""

    cost_s: float
    saving_s: float
    samples: float  # the march without skipping
    samples_skipping: float  # with the kind's skipping

    @property
    def pays(self) -> bool:
        return self.saving_s > self.cost_s


def _coarse_rays(scene: Scene, counts_xyz: tuple[int, int, int]) -> tuple[Any, ...] | None:
    """The coarse rays of :func:`march_samples`, sampled every half brick: (brick index per
    point (rays, n), inside mask, the point spacing, the rays' lengths, their directions,
    the weight of a ray in pixels), or None where no ray meets the box."""
    settings = scene.render
    volume = scene.volume
    nx = min(settings.width, RAYS_PER_AXIS)
    ny = min(settings.height, RAYS_PER_AXIS)
    # the rays of a coarse image of the same field of view: each stands for this many pixels
    weight = settings.width * settings.height / (nx * ny)
    origin, direction, t_offset = scene.camera.rays(nx, ny)
    origin, direction, t_offset = origin.reshape(-1, 3), direction.reshape(-1, 3), t_offset.reshape(-1)
    half = 0.5 * volume.extent
    hit, s_near, s_far = intersect_box(origin, direction, half)
    s_near = np.maximum(s_near, -t_offset)
    hit &= s_far > s_near
    if not hit.any():
        return None
    origin, direction, s_near, s_far = origin[hit], direction[hit], s_near[hit], s_far[hit]
    brick_world = np.asarray(volume.spacing, dtype=np.float64) * BRICK
    dt = 0.5 * float(brick_world.min())  # half a brick: a ray meets few bricks between two points
    n = int(np.ceil(float((s_far - s_near).max()) / dt))
    s = (s_near[:, None] + dt * (np.arange(n) + 0.5)[None, :]).astype(np.float32)
    inside = s < s_far[:, None]
    flat = np.zeros(s.shape, dtype=np.int64)
    for axis, stride in ((2, counts_xyz[0] * counts_xyz[1]), (1, counts_xyz[0]), (0, 1)):
        coordinate = (origin[:, axis, None] + half[axis]).astype(np.float32) + s * np.float32(direction[:, axis, None])
        index = np.clip((coordinate / np.float32(brick_world[axis])).astype(np.int64), 0, counts_xyz[axis] - 1)
        flat += index * stride
    return flat, inside, dt, s_far - s_near, direction / brick_world, weight


def march_samples(scene: Scene, occupied: np.ndarray, kind: str) -> tuple[float, float]:
    """Estimated samples of one frame's march, without skipping and with ``kind``
    (``"proxy"``: from the first occupied brick to the last along each ray;
    ``"segments"``: only in occupied bricks), from ``RAYS_PER_AXIS``² rays.

    ``occupied``: (nbz, nby, nbx) bricks of ``BRICK`` voxels.  Clip planes,
    termination and jitter are left out (they shorten both alike or are
    noise at this resolution).
    """
    rays = _coarse_rays(scene, occupied.shape[::-1])
    if rays is None:
        return 0.0, 0.0
    flat, inside, dt, lengths, _, weight = rays
    n = flat.shape[1]
    occ = occupied.reshape(-1)[flat] & inside
    step = scene.world_step
    without = float(lengths.sum()) / step
    if kind == "segments":
        with_kind = float(occ.sum()) * dt / step
    else:
        any_occ = occ.any(axis=1)
        first = np.argmax(occ, axis=1)
        last = n - 1 - np.argmax(occ[:, ::-1], axis=1)
        with_kind = float(np.where(any_occ, (last - first + 1) * dt, 0.0).sum()) / step
    return without * weight, min(with_kind, without) * weight


def _structure_cost_s(scene: Scene, bricks: int, itemsize: int) -> float:
    """Seconds to build the brick ranges and a kind's structure (``itemsize``: bytes per voxel)."""
    voxels = float(np.prod(scene.volume.shape))
    per_voxel = RANGES_NS_PER_VOXEL.get(itemsize, RANGES_NS_PER_VOXEL[4] * itemsize / 4)
    return (per_voxel * voxels + STRUCTURE_NS_PER_BRICK * bricks) * 1e-9


def first_frame_estimate(scene: Scene, occupied: np.ndarray, kind: str, itemsize: int) -> FirstFrameEstimate:
    """The cost model above for ``kind`` (``"proxy"`` or ``"segments"``) on ``scene``'s first frame."""
    cost = _structure_cost_s(scene, occupied.size, itemsize)
    without, with_kind = march_samples(scene, occupied, kind)
    skipping_frame = SAMPLE_COST[kind] * with_kind + SKIPPING_OVERHEAD * without
    return FirstFrameEstimate(cost_s=cost, saving_s=MARCH_NS_PER_SAMPLE * (without - skipping_frame) * 1e-9,
                              samples=without, samples_skipping=with_kind)


# The seeded march of mip / minip by value (lib/skipping.glsl: value_march), its frame in
# samples of the march without skipping: a fixed part, a cost per brick its two walks cross,
# and one per sample it takes, fitted to the CPU times of bench ess's sparse-grey (256² and
# 512²) and dense mip scenes against value_march_samples' estimate from the sampled ranges
# (llvmpipe; docs/skipping.md, "Which kind auto takes for mip").  The estimate is taken only
# where it beats none by VALUE_MARGIN: on the small dense volumes it is off by up to 0.12.
VALUE_FIXED = 0.185
VALUE_WALK_COST = 1.2
VALUE_SAMPLE_COST = 1.5
VALUE_MARGIN = 0.85


def value_march_samples(scene: Scene, ranges: BrickRanges, occupied: np.ndarray, mode: str,
                        floor: float | None) -> tuple[float, float, float]:
    """Estimated (samples without skipping, bricks the seeded march's walks cross, samples it
    takes) of one frame, from ``RAYS_PER_AXIS``² rays.

    A ray's extreme is at least the signed minimum of every brick it passes (and the value
    floor); the march takes the bricks of ``occupied`` whose signed bound beats that.  With
    the sampled ranges (``features.sampled_ranges``: sub-ranges) the minima are if anything
    too high, so the samples are if anything too few.
    """
    rays = _coarse_rays(scene, occupied.shape[::-1])
    if rays is None:
        return 0.0, 0.0, 0.0
    flat, inside, dt, lengths, direction_bricks, weight = rays
    if mode == "mip":
        bound, least = ranges.hi.reshape(-1), ranges.lo.reshape(-1)
    else:  # minip: signed, minus the range
        bound, least = -ranges.lo.reshape(-1), -ranges.hi.reshape(-1)
    start = -np.inf if floor is None else (floor if mode == "mip" else -floor)
    extreme = np.maximum(np.where(inside, least[flat], -np.inf).max(axis=1), start)
    taken = inside & occupied.reshape(-1)[flat] & (bound[flat] > extreme[:, None])
    step = scene.world_step
    without = float(lengths.sum()) / step
    bricks = float((lengths * np.abs(direction_bricks).sum(axis=1) + 1.0).sum())
    seeded = min(float(taken.sum()) * dt / step, without)
    return without * weight, bricks * weight, seeded * weight


def value_march_estimate(scene: Scene, ranges: BrickRanges, occupied: np.ndarray, mode: str,
                         floor: float | None, itemsize: int) -> FirstFrameEstimate:
    """The cost model above for the seeded march: ``cost_s`` builds its structures (the brick
    ranges, the bounds), ``saving_s`` what it saves on a frame against VALUE_MARGIN of the
    march without skipping (negative where it may not pay; a later frame takes it where
    positive)."""
    without, bricks, seeded = value_march_samples(scene, ranges, occupied, mode, floor)
    frame = VALUE_FIXED * without + VALUE_WALK_COST * bricks + VALUE_SAMPLE_COST * seeded
    return FirstFrameEstimate(cost_s=_structure_cost_s(scene, occupied.size, itemsize),
                              saving_s=MARCH_NS_PER_SAMPLE * (VALUE_MARGIN * without - frame) * 1e-9,
                              samples=without, samples_skipping=seeded)
