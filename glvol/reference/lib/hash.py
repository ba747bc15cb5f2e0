"""Twin of ``glsl/lib/hash.glsl``: deterministic per-pixel jitter."""

from __future__ import annotations

import numpy as np


def pcg_hash(v: np.ndarray) -> np.ndarray:
    """uint32 PCG hash with wrap-around.  Twin: glsl/lib/hash.glsl:pcg_hash."""
    mask = np.uint64(0xFFFFFFFF)
    v = np.asarray(v, dtype=np.uint64) & mask
    state = (v * np.uint64(747796405) + np.uint64(2891336453)) & mask
    shift = (state >> np.uint64(28)) + np.uint64(4)
    word = (((state >> shift) ^ state) * np.uint64(277803737)) & mask
    return ((word >> np.uint64(22)) ^ word) & mask


def pixel_jitter(width: int, height: int, pass_index: int = 0) -> np.ndarray:
    """A fraction in (0, 1] per pixel, shape (H, W), row 0 on top, in pass ``pass_index``
    of ``[render] samples`` (pass 0 is the single-pass jitter).

    Twin: glsl/lib/hash.glsl:pixel_jitter.
    """
    py, px = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    offset = np.uint64(pass_index) * np.uint64(width * height)  # uint32 wrap-around in pcg_hash, as in GLSL
    h = pcg_hash(py.astype(np.uint64) * np.uint64(width) + px.astype(np.uint64) + offset)
    return ((h >> np.uint64(8)).astype(np.float64) + 1.0) / 16777216.0
