"""Twin of ``glsl/lib/volume.glsl``: reconstruction of the scalar field.

The reference reconstructs exactly (float64 trilinear at the cell centres
with clamp-to-edge, no reduced-precision hardware weights), or with the
exact prefiltered B-spline and Catmull-Rom of :mod:`glvol.cubic`
(twins of ``glsl/lib/cubic.glsl``).
"""

from __future__ import annotations

import numpy as np

from ... import cubic
from ...errors import UnsupportedError


def sample_volume(
    data: np.ndarray, spacing: np.ndarray, p: np.ndarray, filter: str, coefficients: np.ndarray | None = None
) -> np.ndarray:
    """The field at world points ``p`` (..., 3), data units.

    Voxel centres sit at integer index coordinates; beyond them the edge
    value repeats (clamp-to-edge).  Filter ``cubic`` evaluates the B-spline
    with ``coefficients`` (default: :func:`glvol.cubic.bspline_coefficients`
    of ``data``).  Twin: glsl/lib/volume.glsl:sample_volume.
    """
    nz, ny, nx = data.shape
    size = np.array([nx, ny, nz], dtype=np.float64)
    extent = size * spacing
    x = (p + 0.5 * extent) / spacing - 0.5  # index coordinates (x, y, z)
    if filter == "cubic":
        if coefficients is None:
            coefficients = cubic.bspline_coefficients(data)
        return cubic.sample_bspline(coefficients, x)
    if filter == "catmull-rom":
        return cubic.sample_cubic(data.astype(np.float64), x, cubic.catmull_rom_weights)
    if filter == "bspline":  # the B-spline on the raw voxels: it smooths them
        return cubic.sample_bspline(data.astype(np.float64), x)
    x = np.clip(x, 0.0, size - 1.0)
    if filter == "nearest":
        # GL nearest: texel floor(tc * n) = floor(x + 0.5), clamped
        i = np.minimum(np.floor(x + 0.5), size - 1).astype(np.int64)
        return data[i[..., 2], i[..., 1], i[..., 0]].astype(np.float64)
    if filter not in ("linear", "linear-exact"):
        raise UnsupportedError(f"reference: filter {filter!r} is not implemented")
    i0 = np.clip(np.floor(x), 0, np.maximum(size - 2, 0)).astype(np.int64)
    i1 = np.minimum(i0 + 1, (size - 1).astype(np.int64))
    f = x - i0
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    x0, y0, z0 = i0[..., 0], i0[..., 1], i0[..., 2]
    x1, y1, z1 = i1[..., 0], i1[..., 1], i1[..., 2]
    d = data

    def lerp(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> np.ndarray:
        return a + (b - a) * w

    c00 = lerp(d[z0, y0, x0].astype(np.float64), d[z0, y0, x1], fx)
    c10 = lerp(d[z0, y1, x0].astype(np.float64), d[z0, y1, x1], fx)
    c01 = lerp(d[z1, y0, x0].astype(np.float64), d[z1, y0, x1], fx)
    c11 = lerp(d[z1, y1, x0].astype(np.float64), d[z1, y1, x1], fx)
    return lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz)
