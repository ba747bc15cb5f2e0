"""Tricubic B-spline reconstruction that interpolates: the prefilter and its exact twin.

A cubic B-spline through coefficients ``c`` smooths the data; it
*interpolates* (passes through every voxel value) once the coefficients
solve ``(c[i-1] + 4 c[i] + c[i+1]) / 6 = f[i]`` along each axis
(Unser 1999).  The boundary convention is **clamp to edge on the
coefficients**: ``c[-1] = c[0]`` and ``c[n] = c[n-1]``, which is exactly
what a GL texture with ``CLAMP_TO_EDGE`` returns, so the 8-fetch GPU
evaluation (``glsl/lib/cubic.glsl``, Sigg & Hadwiger, GPU Gems 2 ch. 20)
and :func:`sample_bspline` agree without special edge code.  The first
and last rows of the system are then ``(5 c[0] + c[1]) / 6 = f[0]`` and
``(c[n-2] + 5 c[n-1]) / 6 = f[n-1]``; it is solved exactly (Thomas
algorithm, float64), not by the usual truncated recursive filter.

Like trilinear (SPEC), the field is evaluated at index coordinates clamped
to the voxel centres ``[0, n-1]``: the outer half voxel repeats the edge
value.
"""

from __future__ import annotations

import weakref

import numpy as np

from .errors import UnsupportedError
from .volume import Volume

_CACHE: weakref.WeakKeyDictionary[Volume, np.ndarray] = weakref.WeakKeyDictionary()


def _solve_axis(f: np.ndarray, axis: int) -> np.ndarray:
    """Solve the clamped B-spline interpolation system along ``axis`` (float64)."""
    f = np.moveaxis(np.asarray(f, dtype=np.float64), axis, 0)
    n = f.shape[0]
    if n == 1:
        return np.moveaxis(f.copy(), 0, axis)
    # tridiagonal: sub = sup = 1/6, diag = 4/6 (5/6 in the first and last row)
    diag = np.full(n, 4.0 / 6.0)
    diag[0] = diag[-1] = 5.0 / 6.0
    off = 1.0 / 6.0
    c_prime = np.empty(n)
    d = np.empty_like(f)
    c_prime[0] = off / diag[0]
    d[0] = f[0] / diag[0]
    for i in range(1, n):
        m = diag[i] - off * c_prime[i - 1]
        c_prime[i] = off / m
        d[i] = (f[i] - off * d[i - 1]) / m
    for i in range(n - 2, -1, -1):
        d[i] -= c_prime[i] * d[i + 1]
    return np.moveaxis(d, 0, axis)


def bspline_coefficients(data: np.ndarray) -> np.ndarray:
    """Coefficients (float64, same shape) whose clamped cubic B-spline interpolates ``data``."""
    c = np.asarray(data, dtype=np.float64)
    for axis in range(c.ndim):
        c = _solve_axis(c, axis)
    return c


def texture_coefficients(volume: Volume) -> np.ndarray:
    """The float32 coefficient texture of ``volume``, in texel units, cached with the volume.

    Texel units (``data = texel * scale + offset``) keep the shader's TF
    mapping the same for every storage type; the prefilter is linear, so
    prefiltering texels or data is the same up to float32 rounding.  The prefilter needs the
    whole volume in memory: a lazily read one (:class:`glvol.stores.LazyVolume`) is refused.
    """
    from .stores import LazyVolume

    if isinstance(volume, LazyVolume):
        raise UnsupportedError(f"{volume.name}: filter \"cubic\" prefilters the whole volume in memory; "
                               "not available for a lazily read volume (use catmull-rom or linear)")
    coeffs = _CACHE.get(volume)
    if coeffs is None:
        storage = volume.storage
        texel = (volume.data.astype(np.float64) - storage.offset) / storage.scale
        coeffs = bspline_coefficients(texel).astype(np.float32)
        coeffs.setflags(write=False)
        _CACHE[volume] = coeffs
    return coeffs


def bspline_weights(f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Uniform cubic B-spline weights of the coefficients at offsets -1, 0, 1, 2."""
    g = 1.0 - f
    w0 = g * g * g / 6.0
    w1 = (4.0 - 6.0 * f * f + 3.0 * f * f * f) / 6.0
    w2 = (1.0 + 3.0 * f + 3.0 * f * f - 3.0 * f * f * f) / 6.0
    w3 = f * f * f / 6.0
    return w0, w1, w2, w3


def catmull_rom_weights(f: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Catmull-Rom weights of the samples at offsets -1, 0, 1, 2 (interpolating, no prefilter)."""
    w0 = f * (-0.5 + f * (1.0 - 0.5 * f))
    w1 = 1.0 + f * f * (-2.5 + 1.5 * f)
    w2 = f * (0.5 + f * (2.0 - 1.5 * f))
    w3 = f * f * (-0.5 + 0.5 * f)
    return w0, w1, w2, w3


def sample_bspline(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Exact (float64, 64-tap) B-spline at index coordinates ``x`` (..., 3) = (x, y, z).

    Twin: glsl/lib/cubic.glsl:sample_volume.  ``x`` is clamped to the voxel
    centres; coefficient indices are clamped to the array.
    """
    return sample_cubic(coeffs, x, bspline_weights)


def sample_cubic(coeffs: np.ndarray, x: np.ndarray, weight_function=bspline_weights) -> np.ndarray:
    """Separable cubic (64 taps, float64) with the given weights; see :func:`sample_bspline`."""
    nz, ny, nx = coeffs.shape
    size = np.array([nx, ny, nz], dtype=np.float64)
    x = np.clip(x, 0.0, size - 1.0)
    i = np.floor(x)
    f = x - i
    i = i.astype(np.int64)
    weights = [weight_function(f[..., a]) for a in range(3)]
    index = [[np.clip(i[..., a] + o, 0, int(size[a]) - 1) for o in (-1, 0, 1, 2)] for a in range(3)]
    out = np.zeros(x.shape[:-1])
    for c in range(4):
        for b in range(4):
            wyz = weights[1][b] * weights[2][c]
            for a in range(4):
                out += weights[0][a] * wyz * coeffs[index[2][c], index[1][b], index[0][a]]
    return out
