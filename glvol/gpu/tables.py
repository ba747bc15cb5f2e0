"""Lookup tables on the GPU: the transfer function and the pre-integration table.

Both are read through image units (``imageLoad``, cheaper than a sampler on
llvmpipe; lib/transfer.glsl) and rebuilt only when their key changes.
"""

from __future__ import annotations

import time

import moderngl
import numpy as np

from .. import preintegration
from ..constants import PREINT_IMAGE_UNIT, TF_IMAGE_UNIT
from ..features import Features, tf_index_map, tf_table_rgba
from ..scene import Scene
from ..transfer import step_optical_depth_row, variation_sums
from .base import TableImage


class TransferTable(TableImage):
    """The TF table: row 0 r, g, b, alpha (or tau with log accumulation); row 1 the
    full step's optical depth in ``.r`` (lib/transfer.glsl, tf_step_optical_depth); row 2,
    with AOV ``error`` in dvr, the prefix sums of its variation (transfer.variation_sums), else 0."""

    UNIT = TF_IMAGE_UNIT

    def clear(self) -> None:
        super().clear()
        self.alpha: np.ndarray | None = None  # row 0's alpha: what skipping's occupancy reads
        self.tf_map: tuple[float, float] = (0.0, 0.0)

    def update(self, scene: Scene, features: Features) -> tuple[float, float]:
        """Rebuild if the TF, resolution, step ratio or accumulation changed; returns ``u_tf_map``."""
        if scene.transfer is None:  # mode iso without [transfer]: the shader never looks the TF up
            self.tf_map = (0.0, 0.0)
            return self.tf_map
        tf = scene.transfer
        resolution = scene.render.tf_resolution
        ratio = scene.world_step / scene.reference_length if features.opacity_correction else None
        log = features.accumulation == "log"
        variation = features.aov_error and features.mode == "dvr"  # lib/error_refine.glsl: tf_variation

        def build() -> np.ndarray:
            table = np.zeros((3, resolution, 4), np.float32)
            table[0] = tf_table_rgba(scene, features)
            table[1, :, 0] = step_optical_depth_row(tf, resolution, ratio)
            if variation:
                table[2] = variation_sums(tf, resolution, ratio)
            self.alpha = table[0, :, 3].copy()
            return table

        self.refresh((tf.points, tf.reference_step, resolution, ratio, log, variation), build)
        self.tf_map = tf_index_map(scene, resolution)
        return self.tf_map

    def bind(self) -> None:
        if self.texture is not None:  # none without [transfer] (iso)
            super().bind()


class PreintegrationTable(TableImage):
    """The 2D pre-integrated table for the scene's TF and step (``[render] preintegrated``)."""

    UNIT = PREINT_IMAGE_UNIT

    def __init__(self, ctx: moderngl.Context) -> None:
        super().__init__(ctx)
        self.last_build_ms: float | None = None  # time of the last rebuild

    def update(self, scene: Scene, features: Features) -> dict[str, object]:
        """Rebuild if the TF or step changed; returns the table's uniforms."""
        tf = scene.transfer
        n = preintegration.resolution_for(scene.render.tf_resolution)
        ratio = scene.world_step / scene.reference_length if features.opacity_correction else 1.0
        log = features.accumulation == "log"
        start = time.perf_counter()
        if self.refresh((tf.points, tf.reference_step, n, ratio, log),
                        lambda: preintegration.gpu_table(tf, n, ratio, optical_depth=log)):
            self.last_build_ms = (time.perf_counter() - start) * 1e3
        return {"u_preint_map": tf_index_map(scene, n), "u_preint_last": n - 1, "u_preint": PREINT_IMAGE_UNIT}
