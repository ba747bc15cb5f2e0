"""Twin of ``glsl/lib/clipping.glsl``: clip planes and the crop box cut a ray's interval.

A plane keeps the half-space ``dot(p, normal) <= offset`` (``[[clip]]``);
``[crop]`` adds six (:meth:`glvol.scene.Scene.clip_plane_array`).  The
interval is cut, not the sample grid.  Meshes (the other cut of
``clip_ray``) are not in the reference.
"""

from __future__ import annotations

import numpy as np


def clip_segment(
    origin: np.ndarray, direction: np.ndarray, s0: np.ndarray, s1: np.ndarray, planes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut ``[s0, s1]`` of ``origin + s * direction`` to the kept side of every plane.

    Returns ``(ok, s0, s1)``; ``ok`` is false where nothing is left.
    Twin: glsl/lib/clipping.glsl:clip_segment.
    """
    s0 = np.array(s0, dtype=np.float64)
    s1 = np.array(s1, dtype=np.float64)
    empty = np.zeros(s0.shape, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for n_x, n_y, n_z, offset in planes:
            n = np.array([n_x, n_y, n_z])
            room = offset - origin @ n
            rate = direction @ n
            cut = room / np.where(rate != 0.0, rate, 1.0)
            s1 = np.where(rate > 0.0, np.minimum(s1, cut), s1)
            s0 = np.where(rate < 0.0, np.maximum(s0, cut), s0)
            empty |= (rate == 0.0) & (room < 0.0)
    return ~empty & (s1 > s0), s0, s1


def clip_ray(
    origin: np.ndarray, direction: np.ndarray, s_begin: np.ndarray, s_end: np.ndarray, planes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera ray's interval cut by the clip planes (no meshes in the reference).

    Twin: glsl/lib/clipping.glsl:clip_ray.
    """
    return clip_segment(origin, direction, s_begin, s_end, planes)
