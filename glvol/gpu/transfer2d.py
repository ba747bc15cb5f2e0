"""The 2-D transfer function's table on the GPU (``[transfer2d]``; lib/transfer2d.glsl)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..constants import TF2D_IMAGE_UNIT
from ..features import Features
from ..scene import Scene
from .base import TableImage


def tf2d_map(scene: Scene) -> tuple[float, float, float, float]:
    """``u_tf2d_map``: (texel value, |gradient| in texel units per world unit) -> node coordinates,
    as ``(value scale, value offset, gradient scale, gradient offset)``."""
    tf = scene.transfer2d
    storage = scene.volume.storage
    ng, nv, _ = tf.nodes.shape
    v0, v1 = tf.value_range
    g0, g1 = tf.gradient_range
    kv = (nv - 1) / (v1 - v0)
    kg = (ng - 1) / (g1 - g0)
    # data = texel * scale + offset, so |grad data| = scale * |grad texel|
    return storage.scale * kv, (storage.offset - v0) * kv, storage.scale * kg, -g0 * kg


class Transfer2DTable(TableImage):
    """The raw node table, uploaded only when the TF changes (the step's correction is a uniform)."""

    UNIT = TF2D_IMAGE_UNIT

    def update(self, scene: Scene, features: Features) -> dict[str, Any]:
        """Upload if changed; returns the table's uniforms (and ``u_spacing``, lib/gradient.glsl's)."""
        tf = scene.transfer2d
        ratio = scene.world_step / scene.reference_length if features.opacity_correction else None
        ng, nv, _ = tf.nodes.shape

        def build() -> np.ndarray:
            table = np.empty((ng + 1, nv, 4), np.float32)  # row ng: each value's largest opacity
            table[:ng] = tf.nodes
            table[ng] = tf.nodes[..., 3].max(axis=0)[:, None]
            return table

        self.refresh(tf.key, build)
        return {"u_tf2d": TF2D_IMAGE_UNIT, "u_tf2d_map": tf2d_map(scene), "u_tf2d_last": (nv - 1, ng - 1),
                "u_tf2d_step_ratio": 1.0 if ratio is None else ratio,
                "u_spacing": tuple(scene.volume.spacing)}
