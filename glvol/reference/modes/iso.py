"""Twin of ``glsl/modes/iso.glsl``: surfaces where the field crosses an ``[[iso]]`` value.

Consecutive samples bracket a crossing; every bracketed crossing is
refined, shaded (``lib/shading``) and composited front to back, nearest
first; an opaque surface ends the ray.  The samples are every piece's
midpoint and, on a partial piece, its cut ends (the entry only while there
is no previous sample), as in ``mode_step`` of the GLSL.

By default each crossing is refined by bisection until the bracket is below
``CONVERGED_VOXELS`` (the converged answer); ``refine=N`` instead applies
the scene's ``refine_method`` for N steps exactly as the shader does.
Adaptive sampling is not mirrored: pass a fine ``step`` for the converged
surface.  See docs/iso.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ... import iso as params
from ...scene import Scene
from ..lib.gradient import volume_gradient
from ..lib.shading import shade, surface_normal
from ..march import Pieces, Rays, Sampler

CONVERGED_VOXELS = 1e-6   # reference bracket width after refinement, voxels


def secant_point(a: np.ndarray, fa: np.ndarray, b: np.ndarray, fb: np.ndarray) -> np.ndarray:
    """Where the chord through (a, fa), (b, fb) crosses zero, kept inside [a, b].

    Twin: glsl/modes/iso.glsl:secant_point.
    """
    d = fb - fa
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.clip(a - fa * (b - a) / np.where(d != 0, d, 1.0), np.minimum(a, b), np.maximum(a, b))
    return np.where(d != 0, x, 0.5 * (a + b))


def iso_refine(value_at: Callable[[np.ndarray], np.ndarray], a: np.ndarray, va: np.ndarray,
               b: np.ndarray, vb: np.ndarray, iso: np.ndarray, steps: int, method: str) -> np.ndarray:
    """The hit in each bracket [a, b] after ``steps`` of ``method``; ``value_at(s)`` samples the rays.

    Twin: glsl/modes/iso.glsl:iso_refine.
    """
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


@dataclass
class ModeState:
    scene: Scene
    sample: Sampler
    steps: int                 # refinement steps
    method: str                # refinement method
    color: np.ndarray          # (n, 3) premultiplied
    transmittance: np.ndarray
    depth: np.ndarray          # t of the first hit; inf where none
    normal: np.ndarray         # (n, 3) n at the first hit (0: degenerate)
    s_prev: np.ndarray         # the previous sample
    v_prev: np.ndarray
    has_prev: np.ndarray
    # this chunk's samples, in order (sample_position -> mode_step)
    sample_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    sample_piece: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    sample_s: np.ndarray = field(default_factory=lambda: np.zeros(0))


def mode_begin(scene: Scene, rays: Rays, sample: Sampler, refine: int | None = None) -> ModeState:
    """Twin: glsl/modes/iso.glsl:mode_begin; ``refine`` as in :func:`glvol.reference.render`."""
    spacing = np.asarray(scene.volume.spacing, dtype=np.float64)
    if refine is None:
        method = "bisection"
        steps = max(0, math.ceil(math.log2(rays.dt / (CONVERGED_VOXELS * float(spacing.min()))))) + 1
    else:
        method, steps = scene.render.refine_method, refine
    n = rays.count
    return ModeState(
        scene=scene, sample=sample, steps=steps, method=method, color=np.zeros((n, 3)),
        transmittance=np.ones(n), depth=np.full(n, np.inf), normal=np.zeros((n, 3)),
        s_prev=np.zeros(n), v_prev=np.zeros(n), has_prev=np.zeros(n, dtype=bool),
    )


def sample_position(state: ModeState, pieces: Pieces) -> np.ndarray:
    """The midpoint of every piece, on partial pieces also the cut ends, in ray order.

    Twin: glsl/modes/iso.glsl:mode_step (which samples it takes).
    """
    rays, valid, sa, sb = pieces.rays, pieces.valid, pieces.sa, pieces.sb
    partial = valid & pieces.partial
    no_prev_yet = ~state.has_prev[rays, None] & (np.cumsum(valid, axis=1) == 1)
    s3 = np.stack([sa, pieces.midpoint, sb], axis=2).reshape(len(rays), -1)
    ok3 = np.stack([partial & no_prev_yet, valid, partial], axis=2).reshape(len(rays), -1)
    k3 = np.repeat(pieces.k, 3, axis=1)
    # keep the samples that exist, in order (stable sort of ~ok)
    order = np.argsort(~ok3, axis=1, kind="stable")
    state.sample_s = np.take_along_axis(s3, order, axis=1)
    state.sample_ok = np.take_along_axis(ok3, order, axis=1)
    state.sample_piece = np.take_along_axis(k3, order, axis=1)
    return state.sample_s


def mode_step(state: ModeState, pieces: Pieces, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Find, refine, shade and composite the crossings between consecutive samples.

    Twin: glsl/modes/iso.glsl:mode_step (iso_next, iso_segment, iso_hit).
    """
    scene, sample = state.scene, state.sample
    volume = scene.volume
    spacing = np.asarray(volume.spacing, dtype=np.float64)
    iso_values = np.array([iso.value for iso in scene.isos])
    iso_colors = np.array([iso.color for iso in scene.isos])
    iso_opacity = np.array([iso.opacity for iso in scene.isos])
    epsilon = params.gradient_epsilon(volume) * volume.storage.scale
    lights = params.scene_lights(scene)
    termination = scene.render.termination < 1.0
    min_transmittance = 1.0 - scene.render.termination
    origin, direction, t_offset = pieces.source.origin, pieces.source.direction, pieces.source.t_offset
    rays, k, valid = pieces.rays, pieces.k, pieces.valid
    s3, ok3, k3 = state.sample_s, state.sample_ok, state.sample_piece
    v3 = np.where(ok3, values, 0.0)
    stopped = np.zeros(len(rays), dtype=bool)
    used = valid.copy()

    # pairs of consecutive samples: (previous, first), (first, second), ...
    seq_s = np.concatenate([state.s_prev[rays, None], s3], axis=1)
    seq_v = np.concatenate([state.v_prev[rays, None], v3], axis=1)
    seq_ok = np.concatenate([state.has_prev[rays, None], ok3], axis=1)
    pair_ok = seq_ok[:, :-1] & seq_ok[:, 1:]
    above = seq_v[..., None] >= iso_values  # (rays, samples + 1, isos)
    crossing = pair_ok[..., None] & (above[:, :-1] != above[:, 1:])
    ri, j, kk = np.nonzero(crossing)
    if len(ri):
        ray_ids = rays[ri]

        def value_at(s: np.ndarray) -> np.ndarray:
            return sample(origin[ray_ids] + s[:, None] * direction[ray_ids])

        s_hit = iso_refine(value_at, seq_s[ri, j], seq_v[ri, j], seq_s[ri, j + 1], seq_v[ri, j + 1],
                           iso_values[kk], state.steps, state.method)
        p = origin[ray_ids] + s_hit[:, None] * direction[ray_ids]
        view = -direction[ray_ids]
        g = volume_gradient(sample, volume.data, spacing, p)
        n = surface_normal(g, view, epsilon)
        rgb = shade(iso_colors[kk], n, view, lights)
        good_g = np.linalg.norm(g, axis=-1) > epsilon
        # composite each ray's hits nearest first (then by iso index)
        order = np.lexsort((kk, s_hit, ri))
        ri_sorted = ri[order]
        starts = np.r_[0, np.nonzero(np.diff(ri_sorted))[0] + 1]
        rank = np.arange(len(order)) - np.repeat(starts, np.diff(np.r_[starts, len(order)]))
        for r in range(int(rank.max()) + 1):
            e = order[rank == r]
            e = e[~stopped[ri[e]]]
            ids = ray_ids[e]
            first = ~np.isfinite(state.depth[ids])
            state.depth[ids[first]] = t_offset[ids[first]] + s_hit[e[first]]
            state.normal[ids[first]] = np.where(good_g[e[first], None], n[e[first]], 0.0)
            a = iso_opacity[kk[e]]
            w = state.transmittance[ids] * a
            state.color[ids] += w[:, None] * rgb[e]
            state.transmittance[ids] -= w
            stop = a >= 1.0
            if termination:
                stop |= state.transmittance[ids] <= min_transmittance
            rows = ri[e[stop]]
            stopped[rows] = True
            # the shader stops after this piece: the later ones are not marched
            stop_piece = k3[rows, j[e[stop]]]
            used[rows] &= ~(k[rows] > stop_piece[:, None])

    # the last sample of the chunk becomes the previous one
    count = ok3.sum(axis=1)
    idx = np.nonzero(count)[0]
    state.s_prev[rays[idx]] = s3[idx, count[idx] - 1]
    state.v_prev[rays[idx]] = v3[idx, count[idx] - 1]
    state.has_prev[rays[idx]] = True
    return stopped, used


def mode_end(state: ModeState) -> tuple[np.ndarray, np.ndarray]:
    """Twin: glsl/modes/iso.glsl:mode_end."""
    return np.concatenate([state.color, (1.0 - state.transmittance)[:, None]], axis=1), state.depth


def mode_normal(state: ModeState) -> np.ndarray:
    """AOV normal: n at the first hit, 0 where none.  Twin: glsl/modes/iso.glsl:mode_normal."""
    return state.normal
