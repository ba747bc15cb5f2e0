"""Twin of ``glsl/shadow_volume.comp``: the light-attenuation volume.

One shadow ray from every voxel centre toward the first light (its origin
moved out along the normal by the light volume's bias); with
``shadow_method = "volume"`` the samples read it by trilinear
interpolation (:func:`glvol.reference.lib.shadows.light_transmittance`).
"""

from __future__ import annotations

import numpy as np

from .. import iso as params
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
    bias = params.shadow_bias(medium.volume, medium.dt, light_volume=True)
    return shadow_transmittance(medium, centres, light, bias).reshape(nz, ny, nx)
