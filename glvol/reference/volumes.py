"""Twin of ``glsl/volumes.frag``: several volumes in one ray cast (``Scene.layers``).

The model (docs/volumes.md): each layer is sampled in its own index space
and counts only inside its own box, found by the same slab tests as one
volume's (in the layer's box coordinates, where the ray keeps its
parameter ``s``).  The ray is marched over the union of the boxes, cut by
the clip planes, with one global grid ``grid + n dt`` (``dt`` = ``step``
voxels of the finest world voxel edge of any layer, anchored at the union's
entry).  The boxes' entries and exits cut the ray into segments on which
the set of layers is constant; each segment is marched as one volume's
interval (its end pieces cut), so a piece never straddles a box face.

dvr, ``blend = "mix"``: extinctions add, emission is extinction-weighted,
``tau = sum tau_i``, ``c = sum tau_i c_i / tau``, opacity ``1 - exp(-tau)``
of the summed optical depth.  ``"additive"`` / ``"max"``: each layer's own
emission-absorption image, summed / component-wise maximum.  mip: each
layer's maximum, classified by its own TF, summed / maximum.  Label layers
are sampled nearest and classified by their label table; a ``mask`` keeps a
layer only where its label layer holds one of the chosen labels.  Float64;
TFs evaluated exactly (the GPU reads tables).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import layers as layer_model
from .. import limits
from ..camera import intersect_box
from ..features import features_for
from ..layers import VolumeLayer
from ..scene import Scene
from ..support import check_reference_supported
from ..transfer import OPTICAL_DEPTH_CAP
from .lib.clipping import clip_ray
from .lib.hash import pixel_jitter
from .lib.volume import sample_volume
from .march import Pieces, Rays, march

DEFAULT_CHUNK = 64


@dataclass
class LayerRays:
    """Every camera ray's interval in each layer's box: ``hit`` (n, N), ``near``/``far`` (n, N)."""

    hit: np.ndarray
    near: np.ndarray
    far: np.ndarray


def layer_intervals(scene: Scene, origin: np.ndarray, direction: np.ndarray, t_offset: np.ndarray) -> LayerRays:
    """The slab test of each layer in its box coordinates (the ray's parameter is kept), cut to the ray's start.

    Twin: glsl/volumes.frag:layer_interval.
    """
    hits, nears, fars = [], [], []
    for layer in scene.layers:
        inverse = layer.world_to_box()
        o = origin @ inverse[:3, :3].T + inverse[:3, 3]
        d = direction @ inverse[:3, :3].T
        hit, near, far = intersect_box(o, d, 0.5 * layer.volume.extent)
        near = np.maximum(near, -t_offset)
        hits.append(hit & (far > near))
        nears.append(near)
        fars.append(far)
    return LayerRays(np.stack(hits, axis=1), np.stack(nears, axis=1), np.stack(fars, axis=1))


def layer_points(layer: VolumeLayer, points: np.ndarray) -> np.ndarray:
    """World points (..., 3) in the layer's centred box."""
    inverse = layer.world_to_box()
    return points @ inverse[:3, :3].T + inverse[:3, 3]


@dataclass
class Classified:
    """Per layer: the exact TF (or label table) and what its extinction is scaled by."""

    ratio: np.ndarray        # (N,) dt / d_ref of each layer
    label_rgba: list         # per layer: (entries, 4) raw label colours/opacities, or None
    mask_rows: list          # per layer: (entries of its mask layer,) 0/1, or None
    smooth: list             # per layer (smooth labels): per-voxel full-step tau (nz, ny, nx) and tau * rgb (3, ...)


def classify_setup(scene: Scene, dt: float) -> Classified:
    ratio = np.array([layer_model.step_ratio(layer, dt) for layer in scene.layers])
    rgba = [layer.labels.rgba(layer_model.label_entries(layer)) if layer.is_labels else None
            for layer in scene.layers]
    masks = [layer_model.mask_row(layer.mask, scene.layers) if layer.mask is not None else None
             for layer in scene.layers]
    smooth = []
    for i, layer in enumerate(scene.layers):
        if not layer.is_smooth_labels:
            smooth.append(None)
            continue
        with np.errstate(divide="ignore"):
            tau = np.minimum(-ratio[i] * np.log1p(-np.minimum(rgba[i][:, 3], 1.0)), OPTICAL_DEPTH_CAP)
        labels = np.asarray(layer.volume.data, dtype=np.int64)
        smooth.append((tau[labels], np.stack([tau[labels] * rgba[i][labels, k] for k in range(3)])))
    return Classified(ratio, rgba, masks, smooth)


def classify(scene: Scene, setup: Classified, index: int, values: np.ndarray) -> np.ndarray:
    """(..., 4): a layer's straight colour and its raw opacity per reference step at ``values``."""
    layer = scene.layers[index]
    if layer.is_labels:
        table = setup.label_rgba[index]
        return table[np.clip(values.astype(np.int64), 0, len(table) - 1)]
    return layer.transfer.evaluate(values)


@dataclass
class VolumesState:
    """The march state of every ray: the mixture's colour and T, or one per layer (separate blends, mip)."""

    scene: Scene
    setup: Classified
    active: np.ndarray       # (n, N) layers present on the segment being marched
    color: np.ndarray        # (n, 3) mix; (n, N, 3) separate images
    transmittance: np.ndarray  # (n,) mix; (n, N) separate
    extreme: np.ndarray      # (n, N) mip: running maximum, -inf where none
    min_transmittance: float


def mode_begin(scene: Scene, count: int) -> VolumesState:
    n_layers = len(scene.layers)
    settings = scene.render
    mix = blend_of(scene) == "mix"
    return VolumesState(
        scene=scene, setup=None,  # type: ignore[arg-type]
        active=np.zeros((count, n_layers), dtype=bool),
        color=np.zeros((count, 3)) if mix else np.zeros((count, n_layers, 3)),
        transmittance=np.ones(count) if mix else np.ones((count, n_layers)),
        extreme=np.full((count, n_layers), -np.inf),
        min_transmittance=1.0 - settings.termination if settings.mode == "dvr" else -1.0,
    )


def blend_of(scene: Scene) -> str:
    """``[render] blend``, or its default: "mix" in dvr, "additive" in mip."""
    settings = scene.render
    return settings.blend or ("mix" if settings.mode == "dvr" else "additive")


def sample_position(state: VolumesState, pieces: Pieces) -> np.ndarray:
    return pieces.midpoint


def sample_layers(scene: Scene, points: np.ndarray) -> np.ndarray:
    """(..., N) values of every layer at world points (..., 3): scalar layers with the scene's filter,
    label layers nearest.  Twin: glsl/volumes.frag:layer_ray, layers_step."""
    out = []
    for layer in scene.layers:
        spacing = np.asarray(layer.volume.spacing, dtype=np.float64)
        method = "nearest" if layer.is_labels else scene.render.filter
        out.append(sample_volume(layer.volume.data, spacing, layer_points(layer, points), method))
    return np.stack(out, axis=-1)


def mode_step(state: VolumesState, pieces: Pieces, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Twin: glsl/volumes.frag:layers_step, counting_layers, classify, medium, smooth_label."""
    scene, setup = state.scene, state.setup
    rows = pieces.rays
    valid = pieces.valid
    active = state.active[rows][:, None, :] & valid[:, :, None]  # (r, m, N)
    n_layers = len(scene.layers)
    mode = scene.render.mode
    # a mask keeps its layer where the mask layer is present and holds a kept label
    keep = np.ones(active.shape)
    for i, layer in enumerate(scene.layers):
        if layer.mask is not None:
            labels = np.clip(values[..., layer.mask.layer].astype(np.int64), 0, len(setup.mask_rows[i]) - 1)
            keep[..., i] = setup.mask_rows[i][labels] * active[..., layer.mask.layer]
        if not layer.visible:
            keep[..., i] = 0.0
    present = active & (keep > 0)
    if mode == "mip":
        for i in range(n_layers):
            v = np.where(present[..., i], values[..., i], -np.inf)
            state.extreme[rows, i] = np.maximum(state.extreme[rows, i], v.max(axis=1))
        return np.zeros(len(rows), dtype=bool), valid
    # optical depth of each layer over each piece
    tau = np.zeros(active.shape)
    rgb = np.zeros(active.shape + (3,))
    for i in range(n_layers):
        if setup.smooth[i] is not None:  # each label's indicator interpolated: per-voxel tau and tau c, trilinear
            layer = scene.layers[i]
            points = layer_points(layer, pieces.points(pieces.midpoint))
            spacing = np.asarray(layer.volume.spacing, dtype=np.float64)
            voxel_tau, voxel_emitted = setup.smooth[i]
            full = sample_volume(voxel_tau, spacing, points, "linear")
            emitted = np.stack([sample_volume(e, spacing, points, "linear") for e in voxel_emitted], axis=-1)
            with np.errstate(invalid="ignore", divide="ignore"):
                c = np.where(full[..., None] > 0, emitted / np.where(full > 0, full, 1.0)[..., None], 0.0)
        else:
            c = classify(scene, setup, i, values[..., i])
            with np.errstate(divide="ignore"):  # opacity 1: the GPU table's stand-in for +inf
                full = np.minimum(-setup.ratio[i] * np.log1p(-np.minimum(c[..., 3], 1.0)), OPTICAL_DEPTH_CAP)
        tau[..., i] = np.where(present[..., i], full * pieces.piece / pieces.source.dt, 0.0)
        rgb[..., i, :] = c[..., :3]
    done = np.zeros(len(rows), dtype=bool)
    used = np.zeros(valid.shape, dtype=bool)
    mix = blend_of(scene) == "mix"
    color = state.color[rows]
    trans = state.transmittance[rows]
    for j in range(valid.shape[1]):
        live = valid[:, j] & ~done
        used[:, j] = live
        if mix:
            total = tau[:, j].sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                weights = np.where(total[:, None] > 0, tau[:, j] / np.where(total > 0, total, 1.0)[:, None], 0.0)
            emitted = (weights[..., None] * rgb[:, j]).sum(axis=1)
            alpha = -np.expm1(-total)
            color = np.where(live[:, None], color + (trans * alpha)[:, None] * emitted, color)
            trans = np.where(live, trans * (1.0 - alpha), trans)
            done |= live & (trans <= state.min_transmittance)
        else:
            alpha = -np.expm1(-tau[:, j])  # (r, N)
            going = live[:, None] & (trans > state.min_transmittance)
            color = np.where(going[..., None], color + (trans * alpha)[..., None] * rgb[:, j], color)
            trans = np.where(going, trans * (1.0 - alpha), trans)
            done |= live & np.all(trans <= state.min_transmittance, axis=1)
    state.color[rows] = color
    state.transmittance[rows] = trans
    return done, used


def mode_end(state: VolumesState) -> np.ndarray:
    """(n, 4) premultiplied RGBA.  Twin: glsl/volumes.frag:volumes_end, layer_rgba."""
    scene = state.scene
    blend = blend_of(scene)
    if scene.render.mode == "mip":
        parts = []
        for i in range(len(scene.layers)):
            m = state.extreme[:, i]
            c = classify(scene, state.setup, i, np.where(np.isfinite(m), m, 0.0))
            a = np.where(np.isfinite(m), c[:, 3], 0.0)
            parts.append(np.concatenate([c[:, :3] * a[:, None], a[:, None]], axis=1))
        stack = np.stack(parts, axis=1)
        return stack.sum(axis=1) if blend == "additive" else stack.max(axis=1)
    if blend == "mix":
        return np.concatenate([state.color, 1.0 - state.transmittance[:, None]], axis=1)
    alpha = 1.0 - state.transmittance
    if blend == "additive":
        return np.concatenate([state.color.sum(axis=1), 1.0 - np.prod(state.transmittance, axis=1)[:, None]], axis=1)
    return np.concatenate([state.color.max(axis=1), alpha.max(axis=1)[:, None]], axis=1)


def segments(near: np.ndarray, far: np.ndarray, hit: np.ndarray, s_begin: np.ndarray,
             s_end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, 2N) sorted event points (box entries and exits cut to [s_begin, s_end]) and
    (n, 2N - 1, N) which layers are present on each segment between consecutive events.

    Twin: glsl/volumes.frag:march_layers.
    """
    events = np.concatenate([np.where(hit, near, s_begin[:, None]), np.where(hit, far, s_begin[:, None])], axis=1)
    events = np.sort(np.clip(events, s_begin[:, None], s_end[:, None]), axis=1)
    mid = 0.5 * (events[:, :-1] + events[:, 1:])
    present = hit[:, None, :] & (near[:, None, :] <= mid[..., None]) & (mid[..., None] <= far[:, None, :])
    return events, present


def render_layers(scene: Scene, *, step: float | None = None,
                  chunk: int = DEFAULT_CHUNK) -> tuple[np.ndarray, np.ndarray]:
    """(n, 4) premultiplied colour (the mean of the jittered passes) and (n,) samples of a scene with layers.

    :func:`glvol.reference.render_outputs` hands it scenes with ``layers`` and
    finishes the image (background, shapes).  Twin: glsl/volumes.frag:main.
    """
    check_reference_supported(scene, features_for(scene))
    limits.check_layers_samples(scene, step, reference=True)
    settings = scene.render
    dt = (settings.step if step is None else step) * layer_model.step_unit(scene.layers)
    width, height = settings.width, settings.height
    origin, direction, t_offset = scene.camera.rays(width, height)
    origin, direction, t_offset = origin.reshape(-1, 3), direction.reshape(-1, 3), t_offset.reshape(-1)
    boxes = layer_intervals(scene, origin, direction, t_offset)
    any_hit = boxes.hit.any(axis=1)
    s_near = np.where(boxes.hit, boxes.near, np.inf).min(axis=1)
    s_far = np.where(boxes.hit, boxes.far, -np.inf).max(axis=1)
    s_near = np.where(any_hit, s_near, 0.0)
    s_far = np.where(any_hit, s_far, 0.0)
    clipped, c_near, c_far = clip_ray(origin, direction, s_near, s_far, scene.clip_plane_array())
    live = any_hit & clipped
    setup = classify_setup(scene, dt)
    total_rgba = total_samples = None
    for jitter_pass in range(settings.samples):
        jitter = pixel_jitter(width, height, jitter_pass).reshape(-1) if settings.jitter else np.ones(len(origin))
        grid = s_near - (1.0 - jitter) * dt
        state = mode_begin(scene, len(origin))
        state.setup = setup
        events, present = segments(boxes.near, boxes.far, boxes.hit, c_near, c_far)
        samples = np.zeros(len(origin), dtype=np.int64)
        done = ~live
        for k in range(present.shape[1]):
            a, b = events[:, k], events[:, k + 1]
            hit = ~done & (b > a) & present[:, k].any(axis=1)
            with np.errstate(invalid="ignore"):
                n_first = np.where(hit, np.floor((a - grid) / dt), 0).astype(np.int64)
                n_last = np.where(hit, np.ceil((b - grid) / dt) - 1, -1).astype(np.int64)
            state.active = present[:, k]
            rays = Rays(origin, direction, t_offset, hit, a, b, grid, n_first, n_last, dt)
            stopped = np.zeros(len(origin), dtype=bool)

            def observe(pieces: Pieces, values: np.ndarray, step_done: np.ndarray, used: np.ndarray,
                        stopped: np.ndarray = stopped) -> None:
                stopped[pieces.rays[step_done]] = True

            samples += march(rays, _Mode, state, lambda p: sample_layers(scene, p), chunk, observe)
            done |= stopped
        rgba = mode_end(state)
        if total_rgba is None:
            total_rgba, total_samples = rgba, samples
        else:
            total_rgba, total_samples = total_rgba + rgba, total_samples + samples
    return total_rgba / settings.samples, total_samples


class _Mode:
    """The hooks :func:`glvol.reference.march.march` calls."""

    sample_position = staticmethod(sample_position)
    mode_step = staticmethod(mode_step)
