"""Twin of ``glsl/lib/shading.glsl``: two-sided Blinn-Phong with directional lights.

The coefficients are :mod:`glvol.iso`'s (a GPU-free test compares them with
the GLSL); the model is documented in ``docs/iso.md``.
"""

from __future__ import annotations

import numpy as np

from ... import iso as params


def surface_normal(g: np.ndarray, view: np.ndarray, epsilon: float) -> np.ndarray:
    """-normalize(g), or ``view`` where |g| <= epsilon.  Twin: glsl/lib/shading.glsl:surface_normal."""
    length = np.linalg.norm(g, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(length > epsilon, -g / np.where(length > 0, length, 1.0), view)


def shade(base: np.ndarray, n: np.ndarray, view: np.ndarray, lights: params.Lights) -> np.ndarray:
    """Two-sided Blinn-Phong, the head light when there are no lights.

    Twin: glsl/lib/shading.glsl:shade (with blinn_phong inlined).
    """
    facing = np.sum(n * view, axis=-1, keepdims=True)
    nf = np.where(facing < 0, -n, n)
    c = params.K_AMBIENT * base
    if len(lights.direction) == 0:
        pairs = [(view, np.ones(3))]
    else:
        pairs = [(np.broadcast_to(-d, view.shape), col) for d, col in zip(lights.direction, lights.color, strict=True)]
    for to_light, light in pairs:
        ndl = np.sum(nf * to_light, axis=-1, keepdims=True)
        h = to_light + view
        with np.errstate(invalid="ignore", divide="ignore"):
            h = h / np.linalg.norm(h, axis=-1, keepdims=True)
            ndh = np.maximum(np.sum(nf * h, axis=-1, keepdims=True), 0.0)
            term = light * (params.K_DIFFUSE * ndl * base + params.K_SPECULAR * ndh**params.SHININESS)
        c = c + np.where(ndl > 0, term, 0.0)
    return c
