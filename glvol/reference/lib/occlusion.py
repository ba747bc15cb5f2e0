"""Twin of ``glsl/lib/occlusion.glsl``: local ambient occlusion.

The mean transmittance over the six axis directions within a short radius,
each cut into ``OCCLUSION_PIECES`` pieces (and at the box or a clip plane).
"""

from __future__ import annotations

import numpy as np

from ...constants import OCCLUSION_PIECES, OCCLUSION_RAYS
from .light_path import Medium, light_path_transmittance

OCCLUSION_DIRS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)  # glsl/lib/occlusion.glsl
assert len(OCCLUSION_DIRS) == OCCLUSION_RAYS


def ambient_occlusion(medium: Medium, points: np.ndarray, radius: float) -> np.ndarray:
    """Mean transmittance over the six axes within ``radius`` (world units) of each point.

    Twin: glsl/lib/occlusion.glsl:ambient_occlusion.
    """
    piece = radius / OCCLUSION_PIECES
    total = np.zeros(points.shape[0])
    for direction in OCCLUSION_DIRS:
        ok, s0, s1 = medium.interval(points, direction)
        s1 = np.minimum(s1, radius)
        total += light_path_transmittance(medium, points, direction, ok, s0, s1, piece)
    return total / len(OCCLUSION_DIRS)
