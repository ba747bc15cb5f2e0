"""Twin of ``glsl/shadow_volume.comp``: the light-attenuation volume.

One shadow ray from every voxel centre toward the first light; with
``shadow_method = "volume"`` the samples read it by trilinear
interpolation (:func:`glvol.reference.lib.shadows.light_transmittance`).
"""

from __future__ import annotations

import numpy as np

from .lib.light_path import Medium
from .lib.shadows import shadow_transmittance


def shadow_volume(medium: Medium, light: np.ndarray) -> np.ndarray:
    """``shadow_transmittance`` at every voxel centre, shape (nz, ny, nx).

    Twin: glsl/shadow_volume.comp:main.
    """
    nz, ny, nx = medium.data.shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    index = np.stack([i, j, k], axis=-1).reshape(-1, 3).astype(np.float64)
    centres = -medium.half + (index + 0.5) * medium.spacing
    return shadow_transmittance(medium, centres, light).reshape(nz, ny, nx)
