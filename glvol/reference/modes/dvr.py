"""Twin of ``glsl/modes/dvr.glsl``: emission-absorption, front to back.

A piece of length ``dti`` gets the opacity ``1 - (1 - a)^(dti / d_ref)``
(with opacity correction; plain ``a`` without).  With pre-integration the
piece's premultiplied colour and opacity come from the float64 table of
:mod:`glvol.preintegration`, looked up bilinearly (with accumulation
``log`` the table holds optical depth and the lookup interpolates that, as
on the GPU).  Otherwise ``[render] accumulation`` changes nothing here: in
float64 the plain and the log-transmittance sums agree to rounding.
Shading, shadows and ambient occlusion scale a sample's colour
(``lib/shading``, ``lib/shadows``, ``lib/occlusion``) at the piece's
midpoint; a pre-integrated piece's premultiplied colour likewise
(:func:`shade_premultiplied`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ... import iso as params
from ... import preintegration
from ...scene import Scene
from ...transfer import corrected_alpha, variation_sums
from ..lib.error_refine import (
    REFINE_SUBSAMPLES,
    REFINE_THRESHOLD,
    FineMarch,
    largest_channel,
    refine_positions,
    tf_variation,
)
from ..lib.gradient import volume_gradient
from ..lib.light_path import Medium
from ..lib.occlusion import ambient_occlusion
from ..lib.shading import shade, surface_normal
from ..lib.shadows import light_transmittance
from ..lib.transfer2d import tf2d_lookup
from ..march import Pieces, Rays, Sampler, record_first_crossing
from ..shadow_volume import shadow_volume


@dataclass
class ModeState:
    scene: Scene
    sample: Sampler
    color: np.ndarray          # (n, 3) premultiplied
    transmittance: np.ndarray  # T = 1 - A
    depth: np.ndarray          # t where A first reaches 0.5; inf where none
    medium: Medium
    light: np.ndarray
    light_volume: np.ndarray | None
    occlusion_radius: float    # world units
    preint_table: np.ndarray | None
    fine: FineMarch | None = None  # AOV error: the refined march (lib.error_refine)
    variation: np.ndarray | None = None  # and the TF's variation sums (the TF table's row 2)


def mode_begin(scene: Scene, rays: Rays, sample: Sampler, *, refine: bool = False) -> ModeState:
    """Twin: glsl/modes/dvr.glsl:mode_begin (and the tables the renderer uploads)."""
    settings = scene.render
    spacing = np.asarray(scene.volume.spacing, dtype=np.float64)
    medium = Medium.of(scene, rays.dt)
    light = scene.light_direction()
    light_volume = (
        shadow_volume(medium, light) if settings.shadows and settings.shadow_method == "volume" else None
    )
    table = None
    if settings.preintegrated:
        # the 2D table for a full step (d_ref if opacity correction is off)
        ratio = rays.dt / scene.reference_length if settings.opacity_correction else 1.0
        table = preintegration.cached_table(
            scene.transfer, preintegration.resolution_for(settings.tf_resolution), ratio,
            optical_depth=settings.accumulation == "log",
        )
    n = rays.count
    return ModeState(
        scene=scene, sample=sample, color=np.zeros((n, 3)), transmittance=np.ones(n),
        depth=np.full(n, np.inf), medium=medium, light=light, light_volume=light_volume,
        occlusion_radius=settings.occlusion_radius * float(spacing.min()), preint_table=table,
        fine=FineMarch.begin(n) if refine else None,
        variation=variation_sums(scene.transfer, settings.tf_resolution, rays.dt / scene.reference_length)
        if refine else None,
    )


def sample_position(state: ModeState, pieces: Pieces) -> np.ndarray:
    """The midpoint; with pre-integration the back end (the front is the value at sa).

    Twin: glsl/raycast.frag:march_piece.
    """
    return pieces.sb if state.preint_table is not None else pieces.midpoint


def shade_sample(rgb: np.ndarray, g: np.ndarray, view: np.ndarray, scene: Scene) -> np.ndarray:
    """The TF colour shaded, blended in by ``min(1, |g| / shading_gradient)`` (g in data units).

    Twin: glsl/modes/dvr.glsl:mode_step (the SHADING block).
    """
    scale = scene.volume.storage.scale
    epsilon = params.gradient_epsilon(scene.volume) * scale
    strength = np.linalg.norm(g, axis=-1, keepdims=True)
    weight = np.minimum(1.0, strength / (params.shading_gradient(scene.volume) * scale))
    shaded = shade(rgb, surface_normal(g, view, epsilon), view, params.scene_lights(scene))
    return rgb + (shaded - rgb) * weight


def shade_premultiplied(
    rgb: np.ndarray, opacity: np.ndarray, state: ModeState, p: np.ndarray, direction: np.ndarray, rays: np.ndarray
) -> np.ndarray:
    """A pre-integrated piece's premultiplied colour shaded with the gradient at its midpoint ``p``.

    :func:`shade_sample` is affine in the colour, ``A base + S``; the piece's
    ``opacity * base`` shades to ``A (opacity base) + opacity S``, i.e.
    ``shade_sample(rgb) - (1 - opacity) shade_sample(0)``.
    Twin: glsl/modes/dvr.glsl:mode_step (the SHADING block, PREINTEGRATED).
    """
    scene = state.scene
    view = np.broadcast_to(-direction[rays, None, :], p.shape)
    g = volume_gradient(state.sample, scene.volume.data, state.medium.spacing, p)
    return shade_sample(rgb, g, view, scene) - (1.0 - opacity) * shade_sample(np.zeros_like(rgb), g, view, scene)


def mode_step(state: ModeState, pieces: Pieces, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Composite the pieces front to back; stop at the termination opacity.

    Twin: glsl/modes/dvr.glsl:mode_step.
    """
    scene, sample = state.scene, state.sample
    settings = scene.render
    d_ref = scene.reference_length
    tf = scene.transfer
    rays, sa, piece, valid = pieces.rays, pieces.sa, pieces.piece, pieces.valid
    dt = pieces.source.dt
    direction = pieces.source.direction
    opacity_correction = settings.opacity_correction
    preintegrated = state.preint_table is not None
    termination = settings.termination < 1.0
    min_transmittance = 1.0 - settings.termination

    if settings.shading or settings.shadows or settings.occlusion or scene.transfer2d is not None:
        midpoints = pieces.points(pieces.midpoint)
    if preintegrated:
        front = sample(pieces.points(sa))
        segment = preintegration.lookup(state.preint_table, tf, front, values)
        if settings.accumulation == "log":
            segment[..., 3] = -np.expm1(-segment[..., 3])
        if settings.shading:
            segment[..., :3] = shade_premultiplied(segment[..., :3], segment[..., 3:], state, midpoints,
                                                   direction, rays)
        if opacity_correction:
            segment = preintegration.partial_piece(segment, piece / dt)
        alpha = segment[..., 3]
        emitted = segment[..., :3]  # premultiplied: weight T only
    else:
        g = None
        if scene.transfer2d is not None:  # [transfer2d]: RGBA from value and |grad v| (lib/transfer2d)
            g = volume_gradient(sample, scene.volume.data, state.medium.spacing, midpoints)
            rgba = tf2d_lookup(scene.transfer2d, values, g)
        else:
            rgba = tf.evaluate(values)
        if settings.shading:
            view = np.broadcast_to(-direction[rays, None, :], midpoints.shape)
            if g is None:
                g = volume_gradient(sample, scene.volume.data, state.medium.spacing, midpoints)
            rgba = np.concatenate([shade_sample(rgba[..., :3], g, view, scene), rgba[..., 3:]], axis=-1)
        a = rgba[..., 3]
        alpha = corrected_alpha(a, piece / d_ref) if opacity_correction else a
        emitted = rgba[..., :3]  # not premultiplied: weight T alpha
    alpha = np.where(valid, alpha, 0.0)
    if settings.shadows or settings.occlusion:  # only samples with alpha > 0
        lit = alpha > 0.0
        factor = np.ones(alpha.shape)
        if settings.shadows:
            factor[lit] *= light_transmittance(state.medium, midpoints[lit], state.light, state.light_volume)
        if settings.occlusion:
            factor[lit] *= ambient_occlusion(state.medium, midpoints[lit], state.occlusion_radius)
        emitted = emitted * factor[..., None]
    t_before = state.transmittance[rays, None] * np.cumprod(
        np.concatenate([np.ones((len(rays), 1)), 1.0 - alpha[:, :-1]], axis=1), axis=1
    )
    processed = valid & (t_before > min_transmittance) if termination else valid
    if preintegrated:
        w = np.where(processed, t_before, 0.0)
        state.color[rays] += np.sum(w[..., None] * emitted, axis=1)
    else:
        w = np.where(processed, t_before * alpha, 0.0)
        state.color[rays] += np.sum(w[..., None] * emitted, axis=1)
    t_after = t_before - t_before * alpha
    if state.fine is not None:  # (not pre-integrated: refused) emitted is the shaded, shadowed colour
        for j in range(pieces.k.shape[1]):
            refine_step(state, pieces, j, values[:, j], a[:, j], emitted[:, j], processed[:, j])

    def within(i: np.ndarray, j: np.ndarray) -> np.ndarray:
        # T falls as exp(-tau x / dti) in the piece: solve T(x) = 0.5.  tau
        # from a, not from alpha, which rounds to 1.0 even in float64 for
        # a ~ 1; pre-integrated tables give the piece's opacity only.
        tb, dti = t_before[i, j], piece[i, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            if preintegrated:
                tau = -np.log1p(-alpha[i, j])
            else:
                tau = -np.log1p(-a[i, j]) * (dti / d_ref if opacity_correction else 1.0)
            return np.where(tau > 0, dti * np.log(tb / 0.5) / tau, 0.0)

    record_first_crossing(state.depth, pieces, processed & (t_before > 0.5) & (t_after <= 0.5), within)
    last_processed = np.where(processed, t_after, np.inf).min(axis=1)
    state.transmittance[rays] = np.minimum(state.transmittance[rays], last_processed)
    done = state.transmittance[rays] <= min_transmittance if termination else np.zeros(len(rays), dtype=bool)
    return done, processed


def _full_step_tau(state: ModeState, a: np.ndarray, dt: float) -> np.ndarray:
    """Optical depth over a full step dt of TF opacity ``a`` (per reference length)."""
    with np.errstate(divide="ignore"):
        return -np.log1p(-a) * (dt / state.scene.reference_length)


def fine_refine(state: ModeState, rows: np.ndarray, s_from: np.ndarray, s_to: np.ndarray, rgb: np.ndarray,
                rays: Rays) -> None:
    """The pieces [s_from, s_to] of rays ``rows`` from REFINE_SUBSAMPLES sub-samples into the refined march,
    and the margin (1/4 of a part's steps times the largest change between consecutive sub-samples, the
    first against the refined march's last, less the smallest).

    Twin: glsl/modes/dvr.glsl:fine_refine.
    """
    settings = state.scene.render
    fine, dt = state.fine, rays.dt
    steps = (s_to - s_from) / dt / REFINE_SUBSAMPLES
    t_from = fine.transmittance[rows].copy()
    s = refine_positions(s_from, s_to)
    points = rays.origin[rows, None, :] + s[..., None] * rays.direction[rows, None, :]
    rgba = state.scene.transfer.evaluate(state.sample(points))
    tau = _full_step_tau(state, rgba[..., 3], dt)
    if settings.shading or settings.shadows or settings.occlusion:
        colour = np.broadcast_to(rgb[:, None, :], rgba[..., :3].shape)
    else:
        colour = rgba[..., :3]
    for i in range(REFINE_SUBSAMPLES):
        fine.add(rows, colour[:, i], -np.expm1(-tau[:, i] * steps))
    full = -np.expm1(-tau)
    premultiplied = np.concatenate([colour * full[..., None], full[..., None]], axis=-1)
    changes = largest_channel(np.diff(np.concatenate([fine.last[rows, None], premultiplied], axis=1), axis=1))
    jump = changes.max(axis=1) - changes.min(axis=1)
    fine.margin[rows] += t_from * jump * steps * 0.25
    fine.last[rows] = premultiplied[:, -1]


def refine_previous(state: ModeState, rows: np.ndarray, jump: np.ndarray, rays: Rays) -> None:
    """The previous piece of rays ``rows`` into the refined march (re-sampled where it or ``jump`` says).

    Twin: glsl/modes/dvr.glsl:refine_previous.
    """
    fine = state.fine
    refine = jump | fine.prev_jump[rows]
    r = rows[refine]
    if len(r):
        fine_refine(state, r, fine.prev_sa[r], fine.prev_sa[r] + fine.prev_dt[r], fine.prev_rgb[r], rays)
    r = rows[~refine]
    fine.add(r, fine.prev_rgb[r], fine.prev_alpha[r])
    fine.last[r] = fine.prev_premultiplied[r]


def refine_trigger(state: ModeState, rows: np.ndarray, premultiplied: np.ndarray, value: np.ndarray,
                   between: np.ndarray) -> np.ndarray:
    """Whether the pieces beside each ray's previous sample and this one are re-sampled (rays ``rows``;
    ``between``: the value at this piece's start).  Twin: glsl/modes/dvr.glsl:refine_trigger."""
    fine = state.fine
    lo = np.minimum(np.minimum(fine.prev_value[rows], value), between)
    hi = np.maximum(np.maximum(fine.prev_value[rows], value), between)
    return (largest_channel(premultiplied - fine.prev_premultiplied[rows]) > REFINE_THRESHOLD) | \
        (tf_variation(state.variation, state.scene.transfer.value_range, lo, hi) > REFINE_THRESHOLD)


def refine_step(state: ModeState, pieces: Pieces, j: int, values: np.ndarray, a: np.ndarray, rgb: np.ndarray,
                processed: np.ndarray) -> None:
    """Column ``j`` of ``pieces`` (sample values ``values``, TF opacity ``a``, shaded colour ``rgb``): the
    previous piece of its rays into the refined march, this one kept.  Twin: glsl/modes/dvr.glsl:mode_refine.
    """
    fine, source = state.fine, pieces.source
    rows = pieces.rays[processed]
    if len(rows) == 0:
        return
    values, a, rgb = values[processed], a[processed], rgb[processed]
    sa, piece = pieces.sa[processed, j], pieces.piece[processed, j]
    tau = _full_step_tau(state, a, source.dt)
    full = -np.expm1(-tau)
    premultiplied = np.concatenate([rgb * full[:, None], full[:, None]], axis=1)
    has_prev = fine.has_prev[rows]
    jump = np.zeros(len(rows), bool)
    if has_prev.any():
        r = rows[has_prev]
        between = state.sample(source.origin[r] + sa[has_prev, None] * source.direction[r])
        jump[has_prev] = refine_trigger(state, r, premultiplied[has_prev], values[has_prev], between)
    refine_previous(state, rows[has_prev], jump[has_prev], source)
    fine.has_prev[rows] = True
    fine.prev_jump[rows] = jump
    fine.prev_value[rows] = values
    fine.prev_premultiplied[rows] = premultiplied
    fine.prev_rgb[rows] = rgb
    fine.prev_alpha[rows] = -np.expm1(-tau * piece / source.dt)
    fine.prev_sa[rows] = sa
    fine.prev_dt[rows] = piece


def mode_refine_end(state: ModeState, rays: Rays) -> None:
    """The last piece into the refined march.  Twin: glsl/modes/dvr.glsl:mode_refine_end."""
    fine = state.fine
    rows = np.nonzero(fine.has_prev)[0]
    refine_previous(state, rows, np.zeros(len(rows), bool), rays)
    fine.has_prev[:] = False


def mode_end(state: ModeState) -> tuple[np.ndarray, np.ndarray]:
    """Premultiplied colour and A = 1 - T.  Twin: glsl/modes/dvr.glsl:mode_end."""
    return np.concatenate([state.color, (1.0 - state.transmittance)[:, None]], axis=1), state.depth
