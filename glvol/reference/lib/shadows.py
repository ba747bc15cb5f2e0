"""Twin of ``glsl/lib/shadows.glsl``: the transmittance from a sample toward the first light.

The light is :meth:`glvol.scene.Scene.light_direction` (the first
``[[light]]``'s direction of travel, or the head light).  The shadow ray is
marched with the camera ray's step on a grid anchored at the point; with
``shadow_method = "volume"`` the light volume (:mod:`..shadow_volume`) is
read by trilinear interpolation instead.
"""

from __future__ import annotations

import numpy as np

from .light_path import POINT_CHUNK, Medium, light_path_transmittance
from .volume import sample_volume


def shadow_transmittance(medium: Medium, points: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Transmittance from each point (M, 3) toward the light.  Twin: glsl/lib/shadows.glsl:shadow_transmittance."""
    out = np.ones(points.shape[0])
    toward = -np.asarray(light, dtype=np.float64)
    for start in range(0, points.shape[0], POINT_CHUNK):
        p = points[start : start + POINT_CHUNK]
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
        return shadow_transmittance(medium, points, light)
    return sample_volume(volume, medium.spacing, points, "linear")
