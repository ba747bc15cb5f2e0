"""The numpy twin of ``glsl/modes/iso.glsl``, ``lib/gradient.glsl`` and
``lib/shading.glsl`` (float64, vectorized over rays and chunks of steps).

Called from :func:`glvol.reference.render_outputs`.  By default each
bracketed crossing is refined by bisection until the bracket is below
1e-6 voxel (the converged answer); ``refine=N`` instead applies the scene's
``refine_method`` for N steps exactly as the shader does.  Adaptive
sampling is not mirrored: pass a fine ``step`` for the converged surface.
"""

from __future__ import annotations

import math

import numpy as np

from . import iso as params
from .scene import Scene

CONVERGED_VOXELS = 1e-6   # reference bracket width after refinement, voxels


# ------------------------------------------------------------ lib/gradient.glsl


def volume_gradient(sample, data: np.ndarray, spacing: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Twin of ``volume_gradient``: central differences one voxel apart, one-sided
    at the border (probes clamped to the outer voxel centres), data units per
    world unit, shape (..., 3).  ``sample(p)`` is the reconstruction."""
    nz, ny, nx = data.shape
    size = np.array([nx, ny, nz], dtype=np.float64)
    extent = size * spacing
    x = np.clip((p + 0.5 * extent) / spacing - 0.5, 0.0, size - 1.0)
    g = np.zeros(p.shape)
    for axis in range(3):
        xb = np.maximum(x[..., axis] - 1.0, 0.0)
        xf = np.minimum(x[..., axis] + 1.0, size[axis] - 1.0)
        span = xf - xb
        pb = p.copy()
        pf = p.copy()
        pb[..., axis] = -0.5 * extent[axis] + (xb + 0.5) * spacing[axis]
        pf[..., axis] = -0.5 * extent[axis] + (xf + 0.5) * spacing[axis]
        with np.errstate(invalid="ignore", divide="ignore"):
            g[..., axis] = np.where(span > 0, (sample(pf) - sample(pb)) / (span * spacing[axis]), 0.0)
    return g


# ------------------------------------------------------------- lib/shading.glsl


def surface_normal(g: np.ndarray, view: np.ndarray, epsilon: float) -> np.ndarray:
    """Twin of ``surface_normal``: -normalize(g), or ``view`` where |g| <= epsilon."""
    length = np.linalg.norm(g, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(length > epsilon, -g / np.where(length > 0, length, 1.0), view)


def shade(base: np.ndarray, n: np.ndarray, view: np.ndarray, lights: params.Lights) -> np.ndarray:
    """Twin of ``shade``: two-sided Blinn-Phong, head light when there are no lights."""
    facing = np.sum(n * view, axis=-1, keepdims=True)
    nf = np.where(facing < 0, -n, n)
    c = params.K_AMBIENT * base
    if len(lights.direction) == 0:
        pairs = [(view, np.ones(3))]
    else:
        pairs = [(np.broadcast_to(-d, view.shape), col) for d, col in zip(lights.direction, lights.color, strict=True)]
    for to_light, light in pairs:
        ndl = np.sum(nf * to_light, axis=-1, keepdims=True)
        h = to_light + view
        with np.errstate(invalid="ignore", divide="ignore"):
            h = h / np.linalg.norm(h, axis=-1, keepdims=True)
            ndh = np.maximum(np.sum(nf * h, axis=-1, keepdims=True), 0.0)
            term = light * (params.K_DIFFUSE * ndl * base + params.K_SPECULAR * ndh**params.SHININESS)
        c = c + np.where(ndl > 0, term, 0.0)
    return c


def shade_dvr(rgb: np.ndarray, g: np.ndarray, view: np.ndarray, scene: Scene) -> np.ndarray:
    """Twin of the SHADING block in ``modes/dvr.glsl`` (g in data units)."""
    scale = scene.volume.storage.scale
    epsilon = params.gradient_epsilon(scene.volume) * scale
    strength = np.linalg.norm(g, axis=-1, keepdims=True)
    weight = np.minimum(1.0, strength / (params.shading_gradient(scene.volume) * scale))
    shaded = shade(rgb, surface_normal(g, view, epsilon), view, params.scene_lights(scene))
    return rgb + (shaded - rgb) * weight


# ------------------------------------------------------------- modes/iso.glsl


def secant_point(a, fa, b, fb):
    """Twin of ``secant_point``."""
    d = fb - fa
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.clip(a - fa * (b - a) / np.where(d != 0, d, 1.0), np.minimum(a, b), np.maximum(a, b))
    return np.where(d != 0, x, 0.5 * (a + b))


def iso_refine(value_at, a, va, b, vb, iso, steps: int, method: str):
    """Twin of ``iso_refine`` for arrays of brackets; ``value_at(s)`` samples the rays."""
    if method == "bisection":
        above_a = va >= iso
        for _ in range(steps):
            m = 0.5 * (a + b)
            same = (value_at(m) >= iso) == above_a
            a = np.where(same, m, a)
            b = np.where(same, b, m)
        return 0.5 * (a + b)
    fa, fb = va - iso, vb - iso
    above_a = fa >= 0
    side = np.zeros(a.shape, dtype=np.int64)
    for _ in range(steps):
        m = secant_point(a, fa, b, fb)
        fm = value_at(m) - iso
        keep_a = (fm >= 0) == above_a
        fb = np.where(keep_a & (side == -1), 0.5 * fb, fb)
        fa = np.where(~keep_a & (side == 1), 0.5 * fa, fa)
        a = np.where(keep_a, m, a)
        fa = np.where(keep_a, fm, fa)
        b = np.where(keep_a, b, m)
        fb = np.where(keep_a, fb, fm)
        side = np.where(keep_a, -1, 1)
    return secant_point(a, fa, b, fb)


def render_iso(scene: Scene, sample, origin, direction, t_offset, grid, n_first, n_last, s_near, s_far,
               active, dt: float, chunk: int, refine: int | None):
    """The iso loop of ``march`` + ``modes/iso.glsl``; returns rgba, depth, normal, samples."""
    settings = scene.render
    volume = scene.volume
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    data = volume.data
    piece_epsilon = 1.0e-5  # glsl/lib/common.glsl
    iso_values = np.array([iso.value for iso in scene.isos])
    iso_colors = np.array([iso.color for iso in scene.isos])
    iso_opacity = np.array([iso.opacity for iso in scene.isos])
    epsilon = params.gradient_epsilon(volume) * volume.storage.scale
    lights = params.scene_lights(scene)
    if refine is None:
        method = "bisection"
        steps = max(0, math.ceil(math.log2(dt / (CONVERGED_VOXELS * float(spacing.min()))))) + 1
    else:
        method, steps = settings.refine_method, refine
    termination = settings.termination < 1.0
    min_transmittance = 1.0 - settings.termination

    n_rays = origin.shape[0]
    color = np.zeros((n_rays, 3))
    transmittance = np.ones(n_rays)
    depth = np.full(n_rays, np.inf)
    normal = np.zeros((n_rays, 3))
    samples = np.zeros(n_rays, dtype=np.int64)
    s_prev = np.zeros(n_rays)
    v_prev = np.zeros(n_rays)
    has_prev = np.zeros(n_rays, dtype=bool)
    active = active.copy()

    offset = 0
    while np.any(active):
        rays = np.nonzero(active)[0]
        k = n_first[rays, None] + offset + np.arange(chunk)[None, :]
        in_range = k <= n_last[rays, None]
        sa = np.maximum(grid[rays, None] + k * dt, s_near[rays, None])
        sb = np.minimum(grid[rays, None] + (k + 1) * dt, s_far[rays, None])
        piece = np.where(in_range, sb - sa, 0.0)
        valid = in_range & (piece > piece_epsilon * dt)
        mid = 0.5 * (sa + sb)
        samples[rays] += valid.sum(axis=1)
        # mode_step: the midpoint, and on partial pieces also the cut ends (the
        # entry only while there is no previous sample)
        partial = valid & ((k == n_first[rays, None]) | (k == n_last[rays, None]))
        no_prev_yet = ~has_prev[rays, None] & (np.cumsum(valid, axis=1) == 1)
        s3 = np.stack([sa, mid, sb], axis=2).reshape(len(rays), -1)
        ok3 = np.stack([partial & no_prev_yet, valid, partial], axis=2).reshape(len(rays), -1)
        k3 = np.repeat(k, 3, axis=1)
        # keep the samples that exist, in order (stable sort of ~ok)
        order = np.argsort(~ok3, axis=1, kind="stable")
        s3 = np.take_along_axis(s3, order, axis=1)
        ok3 = np.take_along_axis(ok3, order, axis=1)
        k3 = np.take_along_axis(k3, order, axis=1)
        points = origin[rays, None, :] + s3[..., None] * direction[rays, None, :]
        v3 = np.where(ok3, sample(points), 0.0)

        # pairs of consecutive samples: (previous, first), (first, second), ...
        seq_s = np.concatenate([s_prev[rays, None], s3], axis=1)
        seq_v = np.concatenate([v_prev[rays, None], v3], axis=1)
        seq_ok = np.concatenate([has_prev[rays, None], ok3], axis=1)
        pair_ok = seq_ok[:, :-1] & seq_ok[:, 1:]
        above = seq_v[..., None] >= iso_values  # (rays, chunk + 1, isos)
        crossing = pair_ok[..., None] & (above[:, :-1] != above[:, 1:])
        ri, j, kk = np.nonzero(crossing)
        if len(ri):
            ray_ids = rays[ri]

            def value_at(s, ray_ids=ray_ids):
                return sample(origin[ray_ids] + s[:, None] * direction[ray_ids])

            s_hit = iso_refine(value_at, seq_s[ri, j], seq_v[ri, j], seq_s[ri, j + 1], seq_v[ri, j + 1],
                               iso_values[kk], steps, method)
            p = origin[ray_ids] + s_hit[:, None] * direction[ray_ids]
            view = -direction[ray_ids]
            g = volume_gradient(sample, data, spacing, p)
            n = surface_normal(g, view, epsilon)
            rgb = shade(iso_colors[kk], n, view, lights)
            good_g = np.linalg.norm(g, axis=-1) > epsilon
            order = np.lexsort((kk, s_hit, ri))
            ri_sorted = ri[order]
            starts = np.r_[0, np.nonzero(np.diff(ri_sorted))[0] + 1]
            rank = np.arange(len(order)) - np.repeat(starts, np.diff(np.r_[starts, len(order)]))
            for r in range(int(rank.max()) + 1):
                e = order[rank == r]
                ids = ray_ids[e]
                live = active[ids]
                e, ids = e[live], ids[live]
                first = ~np.isfinite(depth[ids])
                depth[ids[first]] = t_offset[ids[first]] + s_hit[e[first]]
                normal[ids[first]] = np.where(good_g[e[first], None], n[e[first]], 0.0)
                a = iso_opacity[kk[e]]
                w = transmittance[ids] * a
                color[ids] += w[:, None] * rgb[e]
                transmittance[ids] -= w
                stop = a >= 1.0
                if termination:
                    stop |= transmittance[ids] <= min_transmittance
                active[ids[stop]] = False
                # the shader stops after this piece: uncount the later ones
                rows, stop_piece = ri[e[stop]], k3[ri[e[stop]], j[e[stop]]]
                later = valid[rows] & (k[rows] > stop_piece[:, None])
                samples[rays[rows]] -= later.sum(axis=1)

        # the last sample of the chunk becomes the previous one
        count = ok3.sum(axis=1)
        idx = np.nonzero(count)[0]
        s_prev[rays[idx]] = s3[idx, count[idx] - 1]
        v_prev[rays[idx]] = v3[idx, count[idx] - 1]
        has_prev[rays[idx]] = True
        active[rays[~in_range[:, -1]]] = False
        offset += chunk

    rgba = np.concatenate([color, (1.0 - transmittance)[:, None]], axis=1)
    return rgba, depth, normal, samples
