"""Sample budgets: what a render will take, refused up front when too much.

A step so small that a frame would take unreasonably long (or that the GL
driver would silently cut short) is refused with one line saying how many
samples it would take and what the limit is, before anything is allocated.

Counts are upper bounds from the scene alone: every ray is taken to cross
the box's diagonal ``L``, so a camera ray has at most ``L / dt + 2`` pieces
(the grid's two cut ends).  Secondary rays count the same way: a shadow ray
per lit sample (``shadow_method = "rays"``), a shadow ray per voxel centre
(``"volume"``, once per frame), six short occlusion rays per sample.

The GPU has one more limit.  llvmpipe ends every loop of a shader
invocation once all of its loops together have run
:data:`DRIVER_LOOP_LIMIT` iterations, and returns whatever the ray had
accumulated (``glsl/lib/common.glsl``).  :func:`loop_iterations` bounds the
loop iterations of one pixel's invocation; programs whose plain loops could
reach the limit are compiled with ``LONG_RAYS`` (loops that run
:data:`LOOP_UNROLL` pieces per iteration), and what even those cannot
march is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .constants import OCCLUSION_PIECES, OCCLUSION_RAYS
from .errors import SceneError

if TYPE_CHECKING:
    from .features import Features
    from .scene import Scene

# Samples of one camera ray, its secondary rays included (GPU).  At
# LOOP_UNROLL pieces per loop iteration this is 32 768 iterations: half the
# driver's limit, the rest for the skipping walks and secondary rays.
MAX_SAMPLES_PER_RAY = 2**18
# Samples of one GPU frame: about a minute on llvmpipe (2 cores, ~5e8
# samples/s in glvol bench render), a few seconds on a GPU.
MAX_SAMPLES_PER_FRAME = 2**35
# The reference integrator (numpy, float64): about five minutes at the
# ~8e5 samples/s it reaches on this machine.  Per ray only what float64
# indexes exactly.
REFERENCE_MAX_SAMPLES_PER_FRAME = 2**28
REFERENCE_MAX_SAMPLES_PER_RAY = 2**50

# llvmpipe's loop counter (Mesa LP_MAX_TGSI_LOOP_ITERATIONS), shared by all
# loops of one shader invocation.
DRIVER_LOOP_LIMIT = 65535
# Pieces per loop iteration of a LONG_RAYS program (glsl/lib/common.glsl).
LOOP_UNROLL = 8
# Iterations kept free for loops not counted below (clip planes, lights,
# cubic taps: constant counts the compiler unrolls, or a few each).
LOOP_MARGIN = 1024
# Per march_pieces() call: the partial first and last piece and the whole
# block each take an outer iteration, the block's loop one more to exit.
RUN_ITERATIONS = 4
# lib/segments.glsl: SEGMENT_MAX list nodes, insertion sort, sweep, intervals.
SEGMENT_MAX = 64


@dataclass(frozen=True)
class SampleCount:
    """Upper bounds for one frame: samples per ray, per frame, GPU loop iterations per pixel."""

    per_ray: float
    per_frame: float
    loop_iterations: float


def _camera_pieces(scene: Scene, world_step: float) -> float:
    return math.hypot(*scene.volume.extent) / world_step + 2.0


def _secondary_per_sample(scene: Scene, shadow_rays: bool, occlusion: bool, pieces: float) -> float:
    """Samples of the secondary rays of one camera sample."""
    out = 0.0
    if shadow_rays:
        out += pieces
    if occlusion:
        out += OCCLUSION_RAYS * (OCCLUSION_PIECES + 1)
    return out


def _value_march_iterations(scene: Scene) -> float:
    """lib/skipping.glsl: value_march's two brick walks (a ray crosses at most the bricks
    per axis summed, plus one), the seed's run and the flat loop's range switches."""
    from .skipping import BRICK

    walk = sum(math.ceil(n / BRICK) for n in scene.volume.size_xyz) + 2
    return 2 * walk + RUN_ITERATIONS + 4 + 2


def _value_lists_iterations() -> float:
    """lib/skipping.glsl: value_march by per-tile lists (VALUE_LISTS): each entry of the
    longest list once, a round per VALUE_RANGES entries and one for the two end pieces, the
    flat loops' range switches."""
    from .constants import VALUE_LIST_LIMIT

    rounds = VALUE_LIST_LIMIT // 4 + 2
    return VALUE_LIST_LIMIT + rounds * (1 + 4)


def _skipping_iterations(scene: Scene, kind: str, by_value: bool = False, lists: bool = False) -> float:
    """Loop iterations of the skipping walk of one pixel, march runs included (``by_value``:
    mip / minip by value, features.value_skipping; ``lists``: by per-tile lists)."""
    if by_value and lists:  # the proxy's or the lists' own runs (hierarchy: the short rays' march), then the lists
        own = RUN_ITERATIONS if kind == "hierarchy" else _skipping_iterations(scene, kind)
        return own + _value_lists_iterations()
    if kind == "none":
        return RUN_ITERATIONS
    if kind == "proxy":
        return 2 * RUN_ITERATIONS + (_value_march_iterations(scene) if by_value else 0)
    if kind == "segments":
        runs = SEGMENT_MAX // 2 + 1
        return (SEGMENT_MAX + 1 + SEGMENT_MAX * (SEGMENT_MAX - 1) / 2 + 2 * SEGMENT_MAX + runs * (RUN_ITERATIONS + 1)
                + (_value_march_iterations(scene) if by_value else 0))
    if by_value:  # hierarchy: the seeded march instead of the pyramid walk
        return RUN_ITERATIONS + _value_march_iterations(scene)
    from .skipping import BRICK  # hierarchy: u_skip_budget steps (renderer.py), a descent each

    grid = [2 ** math.ceil(math.log2(max(1, math.ceil(n / BRICK)))) for n in scene.volume.size_xyz]
    levels = int(math.log2(max(grid))) + 1
    steps = 4 * sum(grid) + 4 * levels + 16
    return steps * (levels + 2 + RUN_ITERATIONS)


def count_gpu(scene: Scene, features: Features) -> SampleCount:
    """Upper bounds of what ``features``' program takes for ``scene``."""
    settings = scene.render
    pieces = _camera_pieces(scene, scene.world_step)
    shadows = features.shadows and (settings.shadows or not features.uber)
    occlusion = features.occlusion and (settings.occlusion or not features.uber)
    shadow_rays = shadows and not features.shadow_volume
    secondary = _secondary_per_sample(scene, shadow_rays, occlusion, pieces)
    per_ray = pieces * (1.0 + secondary)
    unroll = LOOP_UNROLL if features.long_rays else 1
    # features.value_skipping (features imports this module)
    by_value = (features.mode in ("mip", "minip") and features.skipping in ("proxy", "segments", "hierarchy")
                and not features.depth_output and features.bricks == "none")
    iterations = math.ceil(pieces / unroll) + _skipping_iterations(scene, features.skipping, by_value,
                                                                   features.value_lists)
    if shadow_rays:
        iterations += pieces * (math.ceil(pieces / unroll) + 1)
    if occlusion:  # six rays, each one loop of <= 5 pieces: 2 iterations per ray
        iterations += pieces * 2 * OCCLUSION_RAYS
    if features.mode == "iso":
        count = max(features.iso_count, 1)
        per_piece = 3 * count if count > 1 else 0  # iso_segment's loops over the iso values
        crossings = pieces * count if any(iso.opacity < 1.0 for iso in scene.isos) else count
        iterations += pieces * per_piece + crossings * settings.refine
        if features.adaptive:
            from .iso import ADAPTIVE_MIN_STEP

            min_step = min(ADAPTIVE_MIN_STEP * min(scene.volume.spacing), scene.world_step)
            sub = math.hypot(*scene.volume.extent) / min_step
            iterations += pieces + sub
            per_ray += sub
    per_frame = per_ray * settings.width * settings.height * settings.samples  # every jittered pass
    if shadows and features.shadow_volume:
        per_frame += math.prod(scene.volume.size_xyz) * pieces
    return SampleCount(per_ray, per_frame, iterations)


def needs_long_rays(scene: Scene, features: Features) -> bool:
    """Whether ``features``' plain loops could reach the driver's loop limit on ``scene``."""
    import dataclasses

    plain = count_gpu(scene, dataclasses.replace(features, long_rays=False))
    return plain.loop_iterations > DRIVER_LOOP_LIMIT - LOOP_MARGIN


def _refuse(where: str, what: str, count: float, limit: float, name: str) -> None:
    raise SceneError(
        f"{where}: {what} would take {count:.3g} samples, more than the limit of {limit:.3g} "
        f"(glvol.limits.{name}); use a larger step or a smaller image"
    )


def check_gpu(
    scene: Scene,
    features: Features,
    *,
    max_per_ray: float | None = None,
    max_per_frame: float | None = None,
) -> SampleCount:
    """Refuse (:class:`SceneError`) a GPU render over budget; return its counts.

    The limits default to this module's constants, read at the call (a
    program may raise them: ``glvol.limits.MAX_SAMPLES_PER_FRAME = ...``).
    """
    max_per_ray = MAX_SAMPLES_PER_RAY if max_per_ray is None else max_per_ray
    max_per_frame = MAX_SAMPLES_PER_FRAME if max_per_frame is None else max_per_frame
    count = count_gpu(scene, features)
    where = f"[render] step = {scene.render.step:g}"
    if count.per_ray > max_per_ray:
        _refuse(where, "a ray", count.per_ray, max_per_ray, "MAX_SAMPLES_PER_RAY")
    if count.per_frame > max_per_frame:
        _refuse(where, "a frame", count.per_frame, max_per_frame, "MAX_SAMPLES_PER_FRAME")
    if count.loop_iterations > DRIVER_LOOP_LIMIT - LOOP_MARGIN:
        raise SceneError(
            f"{where}: a ray would take {count.per_ray:.3g} samples in "
            f"{count.loop_iterations:.3g} shader loop iterations; the GL driver stops a shader after "
            f"{DRIVER_LOOP_LIMIT} (glvol.limits.DRIVER_LOOP_LIMIT); use a larger step"
        )
    return count


def check_reference(
    scene: Scene,
    step: float | None = None,
    *,
    max_per_ray: float | None = None,
    max_per_frame: float | None = None,
) -> SampleCount:
    """Refuse (:class:`SceneError`) a reference render over budget; ``step`` in voxels as in reference.render."""
    max_per_ray = REFERENCE_MAX_SAMPLES_PER_RAY if max_per_ray is None else max_per_ray
    max_per_frame = REFERENCE_MAX_SAMPLES_PER_FRAME if max_per_frame is None else max_per_frame
    settings = scene.render
    world_step = (settings.step if step is None else step) * min(scene.volume.spacing)
    if not (math.isfinite(world_step) and world_step > 0):
        raise SceneError(f"reference: step must be a finite number > 0, got {step!r}")
    pieces = _camera_pieces(scene, world_step)
    shadow_rays = settings.mode == "dvr" and settings.shadows and settings.shadow_method == "rays"
    occlusion = settings.mode == "dvr" and settings.occlusion
    per_ray = pieces * (1.0 + _secondary_per_sample(scene, shadow_rays, occlusion, pieces))
    per_frame = per_ray * settings.width * settings.height * settings.samples  # every jittered pass
    if settings.mode == "dvr" and settings.shadows and settings.shadow_method == "volume":
        per_frame += math.prod(scene.volume.size_xyz) * pieces
    where = f"reference: step = {settings.step if step is None else step:g}"
    if per_ray > max_per_ray:
        _refuse(where, "a ray", per_ray, max_per_ray, "REFERENCE_MAX_SAMPLES_PER_RAY")
    if per_frame > max_per_frame:
        _refuse(where, "a frame", per_frame, max_per_frame, "REFERENCE_MAX_SAMPLES_PER_FRAME")
    return SampleCount(per_ray, per_frame, 0.0)


# --------------------------------------------------------------------------- several volumes


def layers_loop_iterations(scene: Scene) -> float:
    """Loop iterations of one pixel of glsl/volumes.frag: per piece the piece loop and three loops
    over the layers; per ray the interval, event-sort and segment loops."""
    count = len(scene.layers)
    diagonal = math.hypot(*scene.box_extent)
    pieces = diagonal / scene.world_step + 2 * (2 * count - 1)
    return pieces * (1 + 3 * count) + count * (4 + 4 * count)


def check_layers_gpu(scene: Scene) -> None:
    """Refuse (:class:`SceneError`) a render of several volumes whose loops could reach the driver's limit."""
    check_layers_samples(scene)
    iterations = layers_loop_iterations(scene)
    if iterations > DRIVER_LOOP_LIMIT - LOOP_MARGIN:
        raise SceneError(
            f"[render] step: {len(scene.layers)} volumes at step {scene.render.step:g} would take "
            f"{iterations:.3g} loop iterations per pixel, more than the driver's {DRIVER_LOOP_LIMIT - LOOP_MARGIN} "
            "(glvol.limits.DRIVER_LOOP_LIMIT); use a larger step"
        )


def check_layers_samples(scene: Scene, step: float | None = None, *, reference: bool = False) -> SampleCount:
    """Refuse (:class:`SceneError`) a render of several volumes over the sample budget (every layer's
    sample counts); ``step`` in voxels as in reference.render."""
    settings = scene.render
    unit = scene.world_step / settings.step
    world_step = (settings.step if step is None else step) * unit
    if not (math.isfinite(world_step) and world_step > 0):
        raise SceneError(f"reference: step must be a finite number > 0, got {step!r}")
    count = len(scene.layers)
    per_ray = (math.hypot(*scene.box_extent) / world_step + 2 * (2 * count - 1)) * count
    per_frame = per_ray * settings.width * settings.height * settings.samples
    where = f"{'reference: ' if reference else ''}[[volume]] ({count} volumes), step = " \
            f"{settings.step if step is None else step:g}"
    limit_ray = REFERENCE_MAX_SAMPLES_PER_RAY if reference else MAX_SAMPLES_PER_RAY
    limit_frame = REFERENCE_MAX_SAMPLES_PER_FRAME if reference else MAX_SAMPLES_PER_FRAME
    if per_ray > limit_ray:
        _refuse(where, "a ray", per_ray, limit_ray, "REFERENCE_MAX_SAMPLES_PER_RAY" if reference
                else "MAX_SAMPLES_PER_RAY")
    if per_frame > limit_frame:
        _refuse(where, "a frame", per_frame, limit_frame, "REFERENCE_MAX_SAMPLES_PER_FRAME" if reference
                else "MAX_SAMPLES_PER_FRAME")
    return SampleCount(per_ray, per_frame, 0.0)
