"""Twin of ``glsl/lib/transfer2d.glsl``: the 2-D transfer function's lookup."""

from __future__ import annotations

import numpy as np

from ...transfer2d import TransferFunction2D


def tf2d_lookup(tf: TransferFunction2D, values: np.ndarray, gradient: np.ndarray) -> np.ndarray:
    """r, g, b, a (raw opacity per reference step) at ``values`` (data units) and gradient vectors
    ``gradient`` (..., 3) in data units per world unit: the nodes interpolated bilinearly in float64.

    Twin: glsl/lib/transfer2d.glsl:tf2d_lookup.
    """
    return tf.evaluate(values, np.linalg.norm(gradient, axis=-1))
