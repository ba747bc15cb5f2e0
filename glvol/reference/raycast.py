"""Twin of ``glsl/raycast.frag``'s ``main()``: camera rays, their interval, the march, the outputs.

Same contract, same names, same order of operations as the GLSL, in
float64 and vectorized over rays (and over chunks of pieces along them).
What differs on purpose: the transfer function is evaluated exactly (no
table), and reconstruction is exact (:mod:`.lib.volume`).  ``step`` may be
set finer than the scene's to approach the continuous integral; ``field``
replaces the sampled volume by an analytic function (ground truth for
reconstruction studies).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .. import cubic, limits
from ..bricks import DEFAULT_MEMORY_BUDGET
from ..camera import intersect_box
from ..error_estimate import pass_errors, phase_pairs
from ..errors import UnsupportedError
from ..features import error_extreme, features_for
from ..scene import Scene, parse_bytes
from ..stores import LazyVolume
from ..support import check_reference_supported
from . import volumes
from .lib.clipping import clip_ray
from .lib.error_extreme import ray_extreme
from .lib.hash import pixel_jitter
from .lib.volume import BlockReader, sample_volume
from .march import Rays, Sampler, march
from .modes import MODULES

DEFAULT_CHUNK = 64
# Voxels a side of the blocks a lazily read volume is read in (without [render] brick_size).
READ_BLOCK = 64

Field = Callable[[np.ndarray], np.ndarray]


@dataclass
class ReferenceOutput:
    """Mirror of :class:`glvol.renderer.RenderOutput`."""

    color: np.ndarray
    depth: np.ndarray
    steps: np.ndarray
    normal: np.ndarray | None = None  # mode iso: n at the first hit, 0 where none
    error: np.ndarray | None = None   # AOV error: (H, W) estimated abs error of color
    coarse: np.ndarray | None = None  # AOV error: (3, H, W, 4) its outputs (RenderOutput.coarse)
    error_order: float | None = None  # AOV error, mip and minip with the cubic filters: the observed order q


def render(
    scene: Scene,
    *,
    step: float | None = None,
    depth: bool = False,
    chunk: int = DEFAULT_CHUNK,
    refine: int | None = None,
    field: Field | None = None,
):
    """Reference image of ``scene`` (same output as :meth:`glvol.Renderer.render`).

    Parameters
    ----------
    step : float, optional
        Step in voxels of the smallest spacing; default the scene's.
    depth : bool
        Also return the depth image.
    refine : int, optional
        Mode iso: None (default) refines every crossing to 1e-6 voxel by
        bisection; an integer applies the scene's ``refine_method`` for that
        many steps, exactly as the shader does.
    field : callable, optional
        ``field(p)`` gives data values at world points ``p`` (..., 3); it
        replaces the volume's reconstruction (the box is still the volume's).
    """
    out = render_outputs(scene, step=step, chunk=chunk, refine=refine, field=field)
    return (out.color, out.depth) if depth else out.color


def camera_rays(scene: Scene, dt: float, jitter_pass: int = 0) -> Rays:
    """The rays of every pixel cut to the box and the clip planes, with their grid.

    Twin: glsl/raycast.frag:main (camera_ray, intersect_box, the grid, clip_ray).
    """
    settings = scene.render
    width, height = settings.width, settings.height
    origin, direction, t_offset = scene.camera.rays(width, height)
    origin = origin.reshape(-1, 3)
    direction = direction.reshape(-1, 3)
    t_offset = t_offset.reshape(-1)
    # camera.glsl: intersect_box, cut to start at the ray's start
    hit, s_near, s_far = intersect_box(origin, direction, 0.5 * scene.volume.extent)
    s_near = np.maximum(s_near, -t_offset)
    hit &= s_far > s_near
    jitter = pixel_jitter(width, height, jitter_pass).reshape(-1) if settings.jitter else np.ones(origin.shape[0])
    # the grid is anchored at the entry; jitter shifts it back by a fraction of a step
    grid = s_near - (1.0 - jitter) * dt
    # clip planes and the crop box cut the interval, not the grid
    clipped, s_near, s_far = clip_ray(origin, direction, s_near, s_far, scene.clip_plane_array())
    hit &= clipped
    # march_pieces: the pieces n_first..n_last of the grid overlapping [s_near, s_far]
    with np.errstate(invalid="ignore"):
        n_first = np.where(hit, np.floor((s_near - grid) / dt), 0).astype(np.int64)
        n_last = np.where(hit, np.ceil((s_far - grid) / dt) - 1, -1).astype(np.int64)
    return Rays(origin, direction, t_offset, hit, s_near, s_far, grid, n_first, n_last, dt)


def volume_sampler(scene: Scene, field: Field | None = None) -> Sampler:
    """The reconstruction ``march`` samples: ``field`` if given, else the volume with the scene's filter.

    A lazily read volume (:class:`glvol.stores.LazyVolume`) is read block by
    block (:class:`.lib.volume.BlockReader`), holding at most the scene's
    ``[render] memory_budget`` of blocks: the same values, bounded memory.
    """
    volume, settings = scene.volume, scene.render
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    if field is None and isinstance(volume, LazyVolume):
        if settings.shadows or settings.occlusion:
            raise UnsupportedError("reference: shadows and occlusion read the whole volume; not available for a "
                                   f"lazily read volume ({volume.name})")
        volume.check_finite()
        budget = settings.memory_budget
        return BlockReader(volume.data, spacing, settings.filter, block=settings.brick_size or READ_BLOCK,
                           max_bytes=DEFAULT_MEMORY_BUDGET if budget is None else
                           parse_bytes("[render] memory_budget", budget))
    coefficients = cubic.bspline_coefficients(volume.data) if settings.filter == "cubic" and field is None else None

    def sample(points: np.ndarray) -> np.ndarray:
        if field is not None:
            return np.asarray(field(points), dtype=np.float64)
        return sample_volume(volume.data, spacing, points, settings.filter, coefficients)

    return sample


def render_outputs(
    scene: Scene,
    *,
    step: float | None = None,
    chunk: int = DEFAULT_CHUNK,
    refine: int | None = None,
    field: Field | None = None,
    aov: tuple[str, ...] = (),
) -> ReferenceOutput:
    """Reference colour, depth, per-pixel sample counts (and iso normals); see :func:`render`.

    ``aov``: ``("error",)`` adds the error estimate (``[render] aov`` asks too).
    Twin: glsl/raycast.frag:main.
    """
    features = features_for(scene, aov=aov)
    check_reference_supported(scene, features)
    if scene.layers:  # several volumes: glvol/reference/volumes.py
        rgba, samples = volumes.render_layers(scene, step=step, chunk=chunk)
        return finish(scene, rgba, np.full(len(samples), np.inf), samples)
    limits.check_reference(scene, step)
    settings = scene.render
    mode = MODULES[settings.mode]
    volume = scene.volume
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    dt = (settings.step if step is None else step) * float(spacing.min())
    sample = volume_sampler(scene, field)

    # [render] samples: the mean of N passes with different jitter; depth and
    # normal are pass 0's, steps the total over the passes (as on the GPU)
    total_rgba = total_samples = total_coarse = None
    spreads = pass_errors(settings.mode, settings.filter)
    extreme = error_extreme(features)
    if extreme and (field is not None or isinstance(volume, LazyVolume)):
        raise UnsupportedError('reference: [render] aov "error" of mode mip / minip walks the voxels along each '
                               "ray; not available with an analytic field or a lazily read volume")
    for jitter_pass in range(settings.samples):
        rays = camera_rays(scene, dt, jitter_pass)
        if settings.mode == "iso":
            state = mode.mode_begin(scene, rays, sample, refine=refine)
        elif features.aov_error and settings.mode == "dvr":
            state = mode.mode_begin(scene, rays, sample, refine=True)
        elif features.aov_error and not extreme:
            state = mode.mode_begin(scene, rays, sample, coarse=True)
        else:
            state = mode.mode_begin(scene, rays, sample)
        samples = march(rays, mode, state, sample, chunk)
        rgba, pass_depth = mode.mode_end(state)
        if features.aov_error and settings.mode == "dvr":
            mode.mode_refine_end(state, rays)
        limit = exact_limit(scene, rays, state) if extreme else None
        coarse = error_outputs(scene, state, mode, rgba, limit) if features.aov_error else None
        if coarse is not None:
            spreads.add(coarse)
        if jitter_pass == 0:
            depth = pass_depth
            normal = mode.mode_normal(state) if hasattr(mode, "mode_normal") else None
            total_rgba, total_samples, total_coarse = rgba, samples, coarse
        else:
            total_rgba = total_rgba + rgba
            total_samples = total_samples + samples
            if coarse is not None:
                total_coarse = total_coarse + coarse
    out = finish(scene, total_rgba / settings.samples, depth, total_samples, normal)
    if total_coarse is not None:
        out.coarse = (total_coarse / settings.samples).astype(np.float32)
        out.error = spreads.estimate(settings.mode)
        out.error_order = spreads.order()
    return out


def exact_limit(scene: Scene, rays, state) -> np.ndarray:
    """mip, minip (glvol.error_estimate.exact_extreme): each ray's exact extreme over its interval, the
    sampled one where the ray misses.  Twin: glsl/raycast.frag:main (ERROR_EXTREME)."""
    limit = state.value.copy()
    ids = np.nonzero(rays.hit)[0]
    if len(ids):
        volume = scene.volume
        limit[ids] = ray_extreme(np.asarray(volume.data), np.asarray(volume.spacing, np.float64),
                                 scene.render.filter, rays.origin[ids], rays.direction[ids], rays.s_near[ids],
                                 rays.s_far[ids], state.value[ids], state.sign)
    return limit


def on_background(scene: Scene, rgba: np.ndarray) -> np.ndarray:
    """(n, 4) premultiplied ``rgba`` with the scene's background composited under it (a copy; ``rgba``
    itself without a background).  Twin: glsl/raycast.frag:main (BACKGROUND)."""
    background = scene.render.background
    if background is None:
        return rgba
    out = rgba.copy()
    out[:, :3] += (1.0 - out[:, 3:4]) * np.asarray(background)
    out[:, 3] = 1.0
    return out


def error_outputs(scene: Scene, state, mode, rgba: np.ndarray, limit: np.ndarray | None = None) -> np.ndarray:
    """(3, H, W, 4) float32 AOV error outputs of a pass, as the GPU writes them (``rgba``: the image before
    the background).  dvr: image - refined (the background on both), (margin, 0, 0, 0), 0; mip and minip
    with ``limit`` (:func:`exact_limit`): image - the TF of the limit (the background on both), 0, 0;
    else :func:`coarse_differences`.  Twin: glsl/raycast.frag:main (AOV_ERROR)."""
    settings = scene.render
    if settings.mode != "dvr" and limit is not None:
        image, exact = on_background(scene, rgba), on_background(scene, mode.extreme_color(state, limit))
        shape = (settings.height, settings.width, 4)
        zeros = np.zeros(shape)
        return np.stack([(image - exact).reshape(shape), zeros, zeros]).astype(np.float32)
    if settings.mode != "dvr":
        return coarse_differences(scene, mode.mode_end_coarse(state))
    image, refined = on_background(scene, rgba), on_background(scene, state.fine.refined())
    shape = (settings.height, settings.width, 4)
    margin = np.zeros(shape)
    margin[..., 0] = state.fine.margin.reshape(shape[:2])
    return np.stack([(image - refined).reshape(shape), margin, np.zeros(shape)]).astype(np.float32)


def coarse_differences(scene: Scene, rules: np.ndarray) -> np.ndarray:
    """(3, H, W, 4) float32 from the rules' (6, n, 4) colours: the background on each (as
    :func:`finish` puts it on the colour), then 2h phase 0 - 1 and 4h phases 0 - 2 and
    1 - 3, each on the pixels that march that pair (0 on the others).  Twin: glsl/raycast.frag:main (AOV_ERROR)."""
    settings = scene.render
    images = [on_background(scene, rgba).reshape(settings.height, settings.width, 4) for rgba in rules]
    pairs = phase_pairs(settings.height, settings.width)[..., None]
    return np.stack([images[0] - images[1], np.where(pairs == 0, images[2] - images[4], 0.0),
                     np.where(pairs == 1, images[3] - images[5], 0.0)]).astype(np.float32)


def finish(scene: Scene, rgba: np.ndarray, depth: np.ndarray, samples: np.ndarray,
           normal: np.ndarray | None = None) -> ReferenceOutput:
    """The background (composited last) and the (H, W) shapes of the outputs.

    Twin: glsl/raycast.frag:main (after mode_end).
    """
    settings = scene.render
    width, height = settings.width, settings.height
    rgba = on_background(scene, rgba)
    return ReferenceOutput(
        color=rgba.reshape(height, width, 4).astype(np.float32),
        depth=depth.reshape(height, width).astype(np.float32),
        steps=samples.reshape(height, width).astype(np.float32),
        normal=None if normal is None else normal.reshape(height, width, 3).astype(np.float32),
    )
