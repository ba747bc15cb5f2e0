"""The numpy reference integrator: the readable twin of ``glsl/raycast.frag``.

Same contract, same names, same order of operations as the GLSL, in
float64 and vectorized over rays (and over chunks of steps along them).
What differs on purpose: the transfer function is evaluated exactly (no
table), and reconstruction is exact trilinear at the cell centres with
clamp-to-edge (no reduced-precision hardware weights), or the exact 64-tap
prefiltered B-spline for filter ``cubic`` (:mod:`glvol.cubic`).  ``step`` may
be set finer than the scene's to approach the continuous integral of the
SPEC; ``field`` replaces the sampled volume by an analytic function (ground
truth for reconstruction studies).

Pre-integration uses the same model as the GPU: the float64 table of
:mod:`glvol.preintegration` at the same resolution, looked up bilinearly in
float64 (with accumulation ``log`` the table holds optical depth, and the
lookup interpolates that, as on the GPU).  Otherwise ``[render]
accumulation`` changes nothing here: in float64 the plain and the
log-transmittance sums agree to ~1e-15.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import cubic, effects, limits, preintegration, reference_iso
from .camera import intersect_box
from .errors import UnsupportedError
from .scene import Scene
from .transfer import corrected_alpha

PIECE_EPSILON = 1.0e-5  # glsl/lib/common.glsl
DEFAULT_CHUNK = 64


@dataclass
class ReferenceOutput:
    """Mirror of :class:`glvol.renderer.RenderOutput`."""

    color: np.ndarray
    depth: np.ndarray
    steps: np.ndarray
    normal: np.ndarray | None = None  # mode iso: n at the first hit, 0 where none


# ---------------------------------------------------------------- lib/hash.glsl


def pcg_hash(v: np.ndarray) -> np.ndarray:
    """Twin of ``pcg_hash`` (uint32 arithmetic with wrap-around)."""
    mask = np.uint64(0xFFFFFFFF)
    v = np.asarray(v, dtype=np.uint64) & mask
    state = (v * np.uint64(747796405) + np.uint64(2891336453)) & mask
    shift = (state >> np.uint64(28)) + np.uint64(4)
    word = (((state >> shift) ^ state) * np.uint64(277803737)) & mask
    return ((word >> np.uint64(22)) ^ word) & mask


def pixel_jitter(width: int, height: int) -> np.ndarray:
    """Twin of ``pixel_jitter``: a fraction in (0, 1] per pixel, shape (H, W), row 0 on top."""
    py, px = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    h = pcg_hash(py.astype(np.uint64) * np.uint64(width) + px.astype(np.uint64))
    return ((h >> np.uint64(8)).astype(np.float64) + 1.0) / 16777216.0


# -------------------------------------------------------------- lib/volume.glsl


def sample_volume(
    data: np.ndarray, spacing: np.ndarray, p: np.ndarray, filter: str, coefficients: np.ndarray | None = None
) -> np.ndarray:
    """Twin of ``sample_volume``: the field at world points ``p`` (..., 3), data units.

    Voxel centres sit at integer index coordinates; beyond them the edge
    value repeats (clamp-to-edge).  Filter ``cubic`` evaluates the B-spline
    with ``coefficients`` (default: :func:`glvol.cubic.bspline_coefficients`
    of ``data``).
    """
    nz, ny, nx = data.shape
    size = np.array([nx, ny, nz], dtype=np.float64)
    extent = size * spacing
    x = (p + 0.5 * extent) / spacing - 0.5  # index coordinates (x, y, z)
    if filter == "cubic":
        if coefficients is None:
            coefficients = cubic.bspline_coefficients(data)
        return cubic.sample_bspline(coefficients, x)
    if filter == "catmull-rom":
        return cubic.sample_cubic(data.astype(np.float64), x, cubic.catmull_rom_weights)
    x = np.clip(x, 0.0, size - 1.0)
    if filter == "nearest":
        # GL nearest: texel floor(tc * n) = floor(x + 0.5), clamped
        i = np.minimum(np.floor(x + 0.5), size - 1).astype(np.int64)
        return data[i[..., 2], i[..., 1], i[..., 0]].astype(np.float64)
    if filter not in ("linear", "linear-exact"):
        raise UnsupportedError(f"reference: filter {filter!r} is not implemented")
    i0 = np.clip(np.floor(x), 0, np.maximum(size - 2, 0)).astype(np.int64)
    i1 = np.minimum(i0 + 1, (size - 1).astype(np.int64))
    f = x - i0
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    x0, y0, z0 = i0[..., 0], i0[..., 1], i0[..., 2]
    x1, y1, z1 = i1[..., 0], i1[..., 1], i1[..., 2]
    d = data

    def lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
        return a + (b - a) * w

    c00 = lerp(d[z0, y0, x0].astype(np.float64), d[z0, y0, x1], fx)
    c10 = lerp(d[z0, y1, x0].astype(np.float64), d[z0, y1, x1], fx)
    c01 = lerp(d[z1, y0, x0].astype(np.float64), d[z1, y0, x1], fx)
    c11 = lerp(d[z1, y1, x0].astype(np.float64), d[z1, y1, x1], fx)
    return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz)


# ------------------------------------------------------------- raycast.frag


Field = Callable[[np.ndarray], np.ndarray]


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


def render_outputs(
    scene: Scene,
    *,
    step: float | None = None,
    chunk: int = DEFAULT_CHUNK,
    refine: int | None = None,
    field: Field | None = None,
) -> ReferenceOutput:
    """Reference colour, depth, per-pixel sample counts (and iso normals); see :func:`render`."""
    limits.check_reference(scene, step)
    settings = scene.render
    mode = settings.mode
    if mode not in ("dvr", "mip", "minip", "average", "iso"):
        raise UnsupportedError(f"reference: mode {mode!r} is not implemented")
    if scene.meshes:
        raise UnsupportedError("reference: meshes are not implemented")
    if settings.shading and mode not in ("dvr", "iso"):
        raise UnsupportedError(f"reference: shading applies to mode dvr (iso is always shaded), not {mode!r}")
    if (settings.shadows or settings.occlusion) and mode != "dvr":
        raise UnsupportedError("reference: shadows and occlusion exist in mode dvr only")
    if settings.preintegrated and (settings.shading or settings.shadows or settings.occlusion):
        raise UnsupportedError("reference: shading, shadows and occlusion with pre-integration are not implemented")
    if settings.accumulation == "log" and (settings.shadows or settings.occlusion):
        raise UnsupportedError("reference: log accumulation with shadows or occlusion is not implemented")
    width, height = settings.width, settings.height
    volume = scene.volume
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    half = 0.5 * volume.extent
    data = volume.data
    dt = (settings.step if step is None else step) * float(spacing.min())
    d_ref = scene.reference_length
    tf = scene.transfer

    origin, direction, t_offset = scene.camera.rays(width, height)
    origin = origin.reshape(-1, 3)
    direction = direction.reshape(-1, 3)
    t_offset = t_offset.reshape(-1)
    n_rays = origin.shape[0]

    # camera.glsl: intersect_box, cut to start at the ray's start
    hit, s_near, s_far = intersect_box(origin, direction, half)
    s_near = np.maximum(s_near, -t_offset)
    hit &= s_far > s_near
    jitter = pixel_jitter(width, height).reshape(-1) if settings.jitter else np.ones(n_rays)
    grid = s_near - (1.0 - jitter) * dt
    # clipping.glsl: clip_ray cuts the interval (planes, crop box), not the grid
    medium = effects.Medium.of(scene, dt)
    clipped, s_near, s_far = effects.clip_segment(origin, direction, s_near, s_far, medium.planes)
    hit &= clipped
    shadows, occlusion = settings.shadows, settings.occlusion
    light = scene.light_direction()
    occlusion_radius = settings.occlusion_radius * float(spacing.min())
    light_volume = (
        effects.shadow_volume(medium, light) if shadows and settings.shadow_method == "volume" else None
    )

    # march(): the pieces n_first..n_last of the grid overlapping [s_near, s_far]
    with np.errstate(invalid="ignore"):
        n_first = np.where(hit, np.floor((s_near - grid) / dt), 0).astype(np.int64)
        n_last = np.where(hit, np.ceil((s_far - grid) / dt) - 1, -1).astype(np.int64)

    coefficients = cubic.bspline_coefficients(data) if settings.filter == "cubic" and field is None else None

    def sample(points: np.ndarray) -> np.ndarray:
        if field is not None:
            return np.asarray(field(points), dtype=np.float64)
        return sample_volume(data, spacing, points, settings.filter, coefficients)

    if mode == "iso":
        active = hit & (n_last >= n_first)
        rgba, depth, normal, samples = reference_iso.render_iso(
            scene, sample, origin, direction, t_offset, grid, n_first, n_last, s_near, s_far,
            active, dt, chunk, refine,
        )
        return _finish(scene, rgba, depth, samples, normal)

    color = np.zeros((n_rays, 3))
    transmittance = np.ones(n_rays)
    extreme = np.full(n_rays, -np.inf if mode == "mip" else np.inf)
    weighted_sum = np.zeros(n_rays)
    length = np.zeros(n_rays)
    samples = np.zeros(n_rays, dtype=np.int64)
    depth = np.full(n_rays, np.inf)
    active = hit & (n_last >= n_first)
    termination = mode == "dvr" and settings.termination < 1.0
    min_transmittance = 1.0 - settings.termination
    opacity_correction = settings.opacity_correction
    preintegrated = mode == "dvr" and settings.preintegrated
    if preintegrated:
        # dvr.glsl: the 2D table for a full step (d_ref if opacity correction is off)
        ratio = dt / d_ref if opacity_correction else 1.0
        log_table = settings.accumulation == "log"  # the table holds optical depth: lerp tau
        preint_table = preintegration.cached_table(
            tf, preintegration.resolution_for(settings.tf_resolution), ratio, optical_depth=log_table
        )

    offset = 0
    while np.any(active):
        rays = np.nonzero(active)[0]
        k = n_first[rays, None] + offset + np.arange(chunk)[None, :]  # piece indices
        in_range = k <= n_last[rays, None]
        sa = grid[rays, None] + k * dt
        sb = sa + dt
        sa = np.maximum(sa, s_near[rays, None])
        sb = np.minimum(sb, s_far[rays, None])
        piece = np.where(in_range, sb - sa, 0.0)
        valid = in_range & (piece > PIECE_EPSILON * dt)
        if preintegrated:
            # raycast.frag samples the back end; dvr.glsl's front is the value at sa
            at = sb
        else:
            at = 0.5 * (sa + sb)
        p = origin[rays, None, :] + at[..., None] * direction[rays, None, :]
        values = sample(p)

        if mode == "dvr":
            if preintegrated:
                front = sample(origin[rays, None, :] + sa[..., None] * direction[rays, None, :])
                segment = preintegration.lookup(preint_table, tf, front, values)
                if log_table:
                    segment[..., 3] = -np.expm1(-segment[..., 3])
                if opacity_correction:
                    segment = preintegration.partial_piece(segment, piece / dt)
                alpha = segment[..., 3]
                emitted = segment[..., :3]  # premultiplied: weight T only
            else:
                rgba = tf.evaluate(values)
                if settings.shading:
                    view = np.broadcast_to(-direction[rays, None, :], p.shape)
                    g = reference_iso.volume_gradient(sample, data, spacing, p)
                    rgba = np.concatenate(
                        [reference_iso.shade_dvr(rgba[..., :3], g, view, scene), rgba[..., 3:]], axis=-1)
                a = rgba[..., 3]
                alpha = corrected_alpha(a, piece / d_ref) if opacity_correction else a
            alpha = np.where(valid, alpha, 0.0)
            if shadows or occlusion:  # dvr.glsl: only samples with alpha > 0
                lit = alpha > 0.0
                points = origin[rays, None, :] + (sa + 0.5 * piece)[..., None] * direction[rays, None, :]
                factor = np.ones(alpha.shape)
                if shadows:
                    factor[lit] *= effects.light_transmittance(medium, points[lit], light, light_volume)
                if occlusion:
                    factor[lit] *= effects.ambient_occlusion(medium, points[lit], occlusion_radius)
                rgba[..., :3] *= factor[..., None]
            t_before = transmittance[rays, None] * np.cumprod(
                np.concatenate([np.ones((len(rays), 1)), 1.0 - alpha[:, :-1]], axis=1), axis=1
            )
            if termination:
                processed = valid & (t_before > min_transmittance)
            else:
                processed = valid
            if preintegrated:
                w = np.where(processed, t_before, 0.0)
                color[rays] += np.sum(w[..., None] * emitted, axis=1)
            else:
                w = np.where(processed, t_before * alpha, 0.0)
                color[rays] += np.sum(w[..., None] * rgba[..., :3], axis=1)
            t_after = t_before - t_before * alpha
            # depth: first processed piece where T falls to 0.5
            crossing = processed & (t_before > 0.5) & (t_after <= 0.5)
            first = np.argmax(crossing, axis=1)
            has = crossing[np.arange(len(rays)), first] & ~np.isfinite(depth[rays])
            if np.any(has):
                idx = np.arange(len(rays))[has]
                j = first[has]
                tb, dti = t_before[idx, j], piece[idx, j]
                # T falls as exp(-tau x / dt_i) in the piece; tau from a, not from
                # alpha, which rounds to 1.0 even in float64 for a ~ 1 (dvr.glsl);
                # pre-integrated tables give the piece's opacity only.
                with np.errstate(divide="ignore", invalid="ignore"):
                    if preintegrated:
                        tau = -np.log1p(-alpha[idx, j])
                    else:
                        tau = -np.log1p(-a[idx, j]) * (dti / d_ref if opacity_correction else 1.0)
                    x = np.where(tau > 0, dti * np.log(tb / 0.5) / tau, 0.0)
                depth[rays[idx]] = t_offset[rays[idx]] + sa[idx, j] + x
            last_processed = np.where(processed, t_after, np.inf).min(axis=1)
            transmittance[rays] = np.minimum(transmittance[rays], last_processed)
            samples[rays] += processed.sum(axis=1)
            done = ~in_range[:, -1]
            if termination:
                done |= transmittance[rays] <= min_transmittance
        elif mode in ("mip", "minip"):
            sign = 1.0 if mode == "mip" else -1.0
            masked = np.where(valid, sign * values, -np.inf)
            running = np.maximum.accumulate(
                np.concatenate([sign * extreme[rays, None], masked], axis=1), axis=1
            )
            better = valid & (masked > running[:, :-1])
            new_extreme = sign * running[:, -1]
            a = tf.evaluate(values)[..., 3]
            crossing = better & (a >= 0.5)
            first = np.argmax(crossing, axis=1)
            has = crossing[np.arange(len(rays)), first] & ~np.isfinite(depth[rays])
            if np.any(has):
                idx = np.arange(len(rays))[has]
                j = first[has]
                depth[rays[idx]] = t_offset[rays[idx]] + sa[idx, j] + 0.5 * piece[idx, j]
            extreme[rays] = new_extreme
            samples[rays] += valid.sum(axis=1)
            done = ~in_range[:, -1]
        else:  # average
            contribution = np.where(valid, values * piece, 0.0)
            lengths = np.where(valid, piece, 0.0)
            running_sum = weighted_sum[rays, None] + np.cumsum(contribution, axis=1)
            running_len = length[rays, None] + np.cumsum(lengths, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(running_len > 0, running_sum / running_len, 0.0)
            a = tf.evaluate(mean)[..., 3]
            crossing = valid & (a >= 0.5)
            first = np.argmax(crossing, axis=1)
            has = crossing[np.arange(len(rays)), first] & ~np.isfinite(depth[rays])
            if np.any(has):
                idx = np.arange(len(rays))[has]
                j = first[has]
                depth[rays[idx]] = t_offset[rays[idx]] + sa[idx, j] + 0.5 * piece[idx, j]
            weighted_sum[rays] = running_sum[:, -1]
            length[rays] = running_len[:, -1]
            samples[rays] += valid.sum(axis=1)
            done = ~in_range[:, -1]
        active[rays[done]] = False
        offset += chunk

    # mode_end()
    if mode == "dvr":
        rgba = np.concatenate([color, (1.0 - transmittance)[:, None]], axis=1)
    else:
        if mode == "average":
            with np.errstate(invalid="ignore", divide="ignore"):
                value = np.where(length > 0, weighted_sum / np.where(length > 0, length, 1), 0.0)
            empty = length <= 0
        else:
            value = np.where(np.isfinite(extreme), extreme, 0.0)
            empty = samples == 0
        c = tf.evaluate(value)
        rgba = np.concatenate([c[:, :3] * c[:, 3:4], c[:, 3:4]], axis=1)
        rgba[empty] = 0.0
    return _finish(scene, rgba, depth, samples)


def _finish(scene: Scene, rgba: np.ndarray, depth: np.ndarray, samples: np.ndarray,
            normal: np.ndarray | None = None) -> ReferenceOutput:
    """Background (composited last) and the (H, W) shapes of ``main()``'s outputs."""
    settings = scene.render
    width, height = settings.width, settings.height
    if settings.background is not None:
        rgba[:, :3] += (1.0 - rgba[:, 3:4]) * np.asarray(settings.background)
        rgba[:, 3] = 1.0
    return ReferenceOutput(
        color=rgba.reshape(height, width, 4).astype(np.float32),
        depth=depth.reshape(height, width).astype(np.float32),
        steps=samples.reshape(height, width).astype(np.float32),
        normal=None if normal is None else normal.reshape(height, width, 3).astype(np.float32),
    )
