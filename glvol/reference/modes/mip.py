"""Twin of ``glsl/modes/mip.glsl``: modes mip and minip.

The max (mip) or min (minip) of the sampled values, mapped through the TF
as rgb = c * a, alpha = a.  Depth: where the running extreme's opacity
first reaches 0.5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...scene import Scene
from ...transfer import TransferFunction
from ..lib.coarse import RULES, coarse_rules
from ..march import Pieces, Rays, Sampler, record_first_crossing


@dataclass
class ModeState:
    transfer: TransferFunction
    sign: float          # +1 mip, -1 minip: the extreme is the max of sign * value
    value: np.ndarray    # the extreme so far (-inf for mip, +inf for minip)
    samples: np.ndarray  # valid samples so far
    depth: np.ndarray    # inf where none
    coarse: np.ndarray | None = None  # AOV error: (6, n) the extremes of lib.coarse's rules


def mode_begin(scene: Scene, rays: Rays, sample: Sampler, *, coarse: bool = False) -> ModeState:
    """Twin: glsl/modes/mip.glsl:mode_begin."""
    mip = scene.render.mode == "mip"
    n = rays.count
    return ModeState(
        transfer=scene.transfer,
        sign=1.0 if mip else -1.0,
        value=np.full(n, -np.inf if mip else np.inf),
        samples=np.zeros(n, dtype=np.int64),
        depth=np.full(n, np.inf),
        coarse=np.full((len(RULES), n), -np.inf if mip else np.inf) if coarse else None,
    )


def sample_position(state: ModeState, pieces: Pieces) -> np.ndarray:
    """Each piece's midpoint.  Twin: glsl/raycast.frag:march_piece."""
    return pieces.midpoint


def mode_step(state: ModeState, pieces: Pieces, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the extreme; depth where a better value first has opacity >= 0.5.

    Twin: glsl/modes/mip.glsl:mode_step.
    """
    rays, valid, sign = pieces.rays, pieces.valid, state.sign
    masked = np.where(valid, sign * values, -np.inf)
    running = np.maximum.accumulate(np.concatenate([sign * state.value[rays, None], masked], axis=1), axis=1)
    better = valid & (masked > running[:, :-1])
    a = state.transfer.evaluate(values)[..., 3]
    record_first_crossing(state.depth, pieces, better & (a >= 0.5), lambda i, j: 0.5 * pieces.piece[i, j])
    state.value[rays] = sign * running[:, -1]
    state.samples[rays] += valid.sum(axis=1)
    if state.coarse is not None:  # Twin: glsl/modes/mip.glsl:mode_coarse_step
        for rule, cells in enumerate(coarse_rules(pieces)):
            extreme = np.where(valid & (cells > 0), sign * values, -np.inf).max(axis=1)
            state.coarse[rule, rays] = sign * np.maximum(sign * state.coarse[rule, rays], extreme)
    return np.zeros(len(rays), dtype=bool), valid


def mode_end(state: ModeState) -> tuple[np.ndarray, np.ndarray]:
    """The extreme through the TF, premultiplied; 0 without samples.  Twin: glsl/modes/mip.glsl:mode_end."""
    value = np.where(np.isfinite(state.value), state.value, 0.0)
    c = state.transfer.evaluate(value)
    rgba = np.concatenate([c[:, :3] * c[:, 3:4], c[:, 3:4]], axis=1)
    rgba[state.samples == 0] = 0.0
    return rgba, state.depth


def extreme_color(state: ModeState, values: np.ndarray) -> np.ndarray:
    """(n, 4) the TF of ``values`` (extremes, one per ray), premultiplied; 0 where infinite (no sample).
    Twin: glsl/modes/mip.glsl:extreme_color."""
    out = np.zeros((len(values), 4))
    some = np.isfinite(values)
    c = state.transfer.evaluate(values[some])
    out[some] = np.concatenate([c[:, :3] * c[:, 3:4], c[:, 3:4]], axis=1)
    return out


def mode_end_coarse(state: ModeState) -> np.ndarray:
    """(6, n, 4) the TF of each coarser rule's extreme.  Twin: glsl/modes/mip.glsl:mode_end_coarse."""
    out = np.zeros((*state.coarse.shape, 4))
    some = np.isfinite(state.coarse)
    rgba = state.transfer.evaluate(state.coarse[some])
    out[some] = np.concatenate([rgba[..., :3] * rgba[..., 3:], rgba[..., 3:]], axis=-1)
    return out
