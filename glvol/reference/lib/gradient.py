"""Twin of ``glsl/lib/gradient.glsl``: the gradient of the reconstructed field."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def volume_gradient(
    sample: Callable[[np.ndarray], np.ndarray], data: np.ndarray, spacing: np.ndarray, p: np.ndarray
) -> np.ndarray:
    """Central differences one voxel apart, one-sided at the border.

    Probes are clamped to the outer voxel centres; the result is in data
    units per world unit, shape (..., 3).  ``sample(p)`` is the
    reconstruction.  Twin: glsl/lib/gradient.glsl:volume_gradient.
    """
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
