"""Twin of ``glsl/lib/error_refine.glsl``: what the refined march of AOV ``error`` shares.

Beside the image the march computes a better answer where the image depends
on where its samples fall, from REFINE_SUBSAMPLES sub-samples of those
stretches of the ray, and reports image - refined (docs/accuracy.md).  The
mode holds the refined march (:mod:`..modes.dvr`: ``refine_step``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...constants import REFINE_SUBSAMPLES, REFINE_THRESHOLD

__all__ = ["REFINE_SUBSAMPLES", "REFINE_THRESHOLD", "FineMarch", "largest_channel", "refine_positions",
           "tf_variation"]


def largest_channel(x: np.ndarray) -> np.ndarray:
    """The largest of the four channels of ``|x|`` (last axis).  Twin: glsl/lib/error_refine.glsl:largest_channel."""
    return np.abs(x).max(axis=-1)


def refine_positions(s_from: np.ndarray, s_to: np.ndarray) -> np.ndarray:
    """(n, REFINE_SUBSAMPLES) ray parameters of the sub-samples of [s_from, s_to] (the midpoints of its parts).

    Twin: glsl/lib/error_refine.glsl:refine_position.
    """
    frac = (np.arange(REFINE_SUBSAMPLES) + 0.5) / REFINE_SUBSAMPLES
    return s_from[:, None] + (s_to - s_from)[:, None] * frac[None, :]


def tf_variation(sums: np.ndarray, value_range: tuple[float, float], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """How much the TF can change between data values ``lo <= hi``: the total variation over the table
    entries their lookups read, from ``sums`` (glvol.transfer.variation_sums, the TF's value range
    ``value_range``).  Twin: glsl/lib/error_refine.glsl:tf_variation."""
    n = len(sums)
    v0, v1 = value_range
    scale = (n - 1) / (v1 - v0)
    first = np.clip((lo - v0) * scale, 0.0, n - 1).astype(np.int64)
    last = np.minimum(np.clip((hi - v0) * scale, 0.0, n - 1).astype(np.int64) + 1, n - 1)
    return largest_channel(sums[last].astype(np.float64) - sums[first])


@dataclass
class FineMarch:
    """The refined march of every ray (dvr), one piece behind the image (Twin: glsl/modes/dvr.glsl's ModeState)."""

    color: np.ndarray          # (n, 3) premultiplied
    transmittance: np.ndarray  # (n,)
    margin: np.ndarray         # (n,) what its sub-samples leave (largest channel)
    last: np.ndarray           # (n, 4) its last sample or sub-sample: premultiplied rgba over a full step
    has_prev: np.ndarray       # (n,) bool: the previous piece of the ray ...
    prev_jump: np.ndarray      # (n,) bool: it is re-sampled (refine_trigger with the one before)
    prev_value: np.ndarray     # (n,) its sample's value
    prev_premultiplied: np.ndarray  # (n, 4) its premultiplied rgba over a full step
    prev_rgb: np.ndarray       # (n, 3)
    prev_alpha: np.ndarray     # (n,) the piece's opacity
    prev_sa: np.ndarray        # (n,) the piece [sa, sa + dt]
    prev_dt: np.ndarray        # (n,)

    @classmethod
    def begin(cls, n: int) -> FineMarch:
        return cls(np.zeros((n, 3)), np.ones(n), np.zeros(n), np.zeros((n, 4)), np.zeros(n, bool), np.zeros(n, bool),
                   np.zeros(n), np.zeros((n, 4)), np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n))

    def add(self, rays: np.ndarray, rgb: np.ndarray, alpha: np.ndarray) -> None:
        """Colour ``rgb`` at opacity ``alpha`` on rays ``rays``.  Twin: glsl/modes/dvr.glsl:fine_add."""
        w = self.transmittance[rays] * alpha
        self.color[rays] += w[:, None] * rgb
        self.transmittance[rays] -= w

    def refined(self) -> np.ndarray:
        """(n, 4) premultiplied rgb and opacity.  Twin: glsl/modes/dvr.glsl:mode_refined."""
        return np.concatenate([self.color, (1.0 - self.transmittance)[:, None]], axis=1)
