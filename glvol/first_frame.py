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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .camera import intersect_box
from .skipping import BRICK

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


def march_samples(scene: Scene, occupied: np.ndarray, kind: str) -> tuple[float, float]:
    """Estimated samples of one frame's march, without skipping and with ``kind``
    (``"proxy"``: from the first occupied brick to the last along each ray;
    ``"segments"``: only in occupied bricks), from ``RAYS_PER_AXIS``² rays.

    ``occupied``: (nbz, nby, nbx) bricks of ``BRICK`` voxels.  Clip planes,
    termination and jitter are left out (they shorten both alike or are
    noise at this resolution).
    """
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
        return 0.0, 0.0
    origin, direction, s_near, s_far = origin[hit], direction[hit], s_near[hit], s_far[hit]
    brick_world = np.asarray(volume.spacing, dtype=np.float64) * BRICK
    dt = 0.5 * float(brick_world.min())  # half a brick: a ray meets few bricks between two points
    n = int(np.ceil(float((s_far - s_near).max()) / dt))
    s = (s_near[:, None] + dt * (np.arange(n) + 0.5)[None, :]).astype(np.float32)
    inside = s < s_far[:, None]
    counts = occupied.shape[::-1]  # x, y, z
    flat = np.zeros(s.shape, dtype=np.int64)
    for axis, stride in ((2, counts[0] * counts[1]), (1, counts[0]), (0, 1)):
        coordinate = (origin[:, axis, None] + half[axis]).astype(np.float32) + s * np.float32(direction[:, axis, None])
        index = np.clip((coordinate / np.float32(brick_world[axis])).astype(np.int64), 0, counts[axis] - 1)
        flat += index * stride
    occ = occupied.reshape(-1)[flat] & inside
    step = scene.world_step
    without = float((s_far - s_near).sum()) / step
    if kind == "segments":
        with_kind = float(occ.sum()) * dt / step
    else:
        any_occ = occ.any(axis=1)
        first = np.argmax(occ, axis=1)
        last = n - 1 - np.argmax(occ[:, ::-1], axis=1)
        with_kind = float(np.where(any_occ, (last - first + 1) * dt, 0.0).sum()) / step
    return without * weight, min(with_kind, without) * weight


def first_frame_estimate(scene: Scene, occupied: np.ndarray, kind: str, itemsize: int) -> FirstFrameEstimate:
    """The cost model above for ``kind`` (``"proxy"`` or ``"segments"``) on ``scene``'s first frame."""
    voxels = float(np.prod(scene.volume.shape))
    per_voxel = RANGES_NS_PER_VOXEL.get(itemsize, RANGES_NS_PER_VOXEL[4] * itemsize / 4)
    cost = (per_voxel * voxels + STRUCTURE_NS_PER_BRICK * occupied.size) * 1e-9
    without, with_kind = march_samples(scene, occupied, kind)
    skipping_frame = SAMPLE_COST[kind] * with_kind + SKIPPING_OVERHEAD * without
    return FirstFrameEstimate(cost_s=cost, saving_s=MARCH_NS_PER_SAMPLE * (without - skipping_frame) * 1e-9,
                              samples=without, samples_skipping=with_kind)
