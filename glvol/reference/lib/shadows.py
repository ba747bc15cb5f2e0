"""Twin of ``glsl/lib/shadows.glsl``: the transmittance from a sample toward the first light.

The light is :meth:`glvol.scene.Scene.light_direction` (the first
``[[light]]``'s direction of travel, or the head light).  The shadow ray
starts at the point moved out along the normal (:func:`shadow_origin`, by
:func:`glvol.iso.shadow_bias`) and is marched with the camera ray's step on
a grid anchored there; with ``shadow_method = "volume"`` the light volume
(:mod:`..shadow_volume`) is read by trilinear interpolation instead.
"""

from __future__ import annotations

import numpy as np

from ... import iso as params
from .gradient import volume_gradient
from .light_path import POINT_CHUNK, Medium, light_path_transmittance
from .volume import sample_volume


def shadow_origin(medium: Medium, points: np.ndarray, bias: float) -> np.ndarray:
    """``p - bias * g / max(|g|, full)``: each point (M, 3) moved out of its own surface.

    ``g`` is the field's gradient there (data units per world unit), ``full``
    :func:`glvol.iso.shadow_gradient` in data units: no move in homogeneous matter.
    Twin: glsl/lib/shadows.glsl:shadow_origin.
    """
    def sample(p: np.ndarray) -> np.ndarray:
        return sample_volume(medium.data, medium.spacing, p, medium.filter)

    g = volume_gradient(sample, medium.data, medium.spacing, points)
    full = params.shadow_gradient(medium.volume) * medium.volume.storage.scale
    return points - (bias / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), full)) * g


def shadow_transmittance(medium: Medium, points: np.ndarray, light: np.ndarray, bias: float) -> np.ndarray:
    """Transmittance from each point (M, 3) toward the light, the ray starting at
    :func:`shadow_origin`.  Twin: glsl/lib/shadows.glsl:shadow_transmittance."""
    out = np.ones(points.shape[0])
    toward = -np.asarray(light, dtype=np.float64)
    for start in range(0, points.shape[0], POINT_CHUNK):
        p = shadow_origin(medium, points[start : start + POINT_CHUNK], bias)
        ok, s0, s1 = medium.interval(p, toward)
        out[start : start + POINT_CHUNK] = light_path_transmittance(medium, p, toward, ok, s0, s1, medium.dt)
    return out


def light_transmittance(
    medium: Medium, points: np.ndarray, light: np.ndarray, volume: np.ndarray | None
) -> np.ndarray:
    """The shadow ray, or the light volume interpolated trilinearly between voxel
    centres (clamp to edge) when ``volume`` is given.

    Twin: glsl/lib/shadows.glsl:light_transmittance.
    """
    if volume is None:
        bias = params.shadow_bias(medium.volume, medium.dt, light_volume=False)
        return shadow_transmittance(medium, points, light, bias)
    return sample_volume(volume, medium.spacing, points, "linear")
