"""Twin of ``glsl/modes/average.glsl``: the length-weighted mean of the sampled values.

Mapped through the TF as rgb = c * a, alpha = a.  Depth: where the running
mean's opacity first reaches 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...scene import Scene
from ...transfer import TransferFunction
from ..march import Pieces, Rays, Sampler, record_first_crossing


@dataclass
class ModeState:
    transfer: TransferFunction
    weighted_sum: np.ndarray  # sum of value * piece length
    length: np.ndarray        # sum of piece lengths
    depth: np.ndarray         # inf where none


def mode_begin(scene: Scene, rays: Rays, sample: Sampler) -> ModeState:
    """Twin: glsl/modes/average.glsl:mode_begin."""
    n = rays.count
    return ModeState(scene.transfer, np.zeros(n), np.zeros(n), np.full(n, np.inf))


def sample_position(state: ModeState, pieces: Pieces) -> np.ndarray:
    """Each piece's midpoint.  Twin: glsl/raycast.frag:march_piece."""
    return pieces.midpoint


def mode_step(state: ModeState, pieces: Pieces, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Add value * length; depth where the running mean first has opacity >= 0.5.

    Twin: glsl/modes/average.glsl:mode_step.
    """
    rays, valid, piece = pieces.rays, pieces.valid, pieces.piece
    contribution = np.where(valid, values * piece, 0.0)
    lengths = np.where(valid, piece, 0.0)
    running_sum = state.weighted_sum[rays, None] + np.cumsum(contribution, axis=1)
    running_len = state.length[rays, None] + np.cumsum(lengths, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(running_len > 0, running_sum / running_len, 0.0)
    a = state.transfer.evaluate(mean)[..., 3]
    record_first_crossing(state.depth, pieces, valid & (a >= 0.5), lambda i, j: 0.5 * piece[i, j])
    state.weighted_sum[rays] = running_sum[:, -1]
    state.length[rays] = running_len[:, -1]
    return np.zeros(len(rays), dtype=bool), valid


def mode_end(state: ModeState) -> tuple[np.ndarray, np.ndarray]:
    """The mean through the TF, premultiplied; 0 where nothing was marched.

    Twin: glsl/modes/average.glsl:mode_end.
    """
    length = state.length
    with np.errstate(invalid="ignore", divide="ignore"):
        value = np.where(length > 0, state.weighted_sum / np.where(length > 0, length, 1), 0.0)
    c = state.transfer.evaluate(value)
    rgba = np.concatenate([c[:, :3] * c[:, 3:4], c[:, 3:4]], axis=1)
    rgba[length <= 0] = 0.0
    return rgba, state.depth
