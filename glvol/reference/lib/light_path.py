"""Twin of ``glsl/lib/light_path.glsl``: transmittance along short secondary rays.

Shadow rays (:mod:`.shadows`, ``shadow_volume``) and occlusion rays
(:mod:`.occlusion`) march the same way: the pieces of a grid
``s = n * piece`` anchored at the ray's start, each sampled at its midpoint,
their opacities multiplied.  :class:`Medium` is what such a ray needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...camera import intersect_box
from ...scene import Scene
from ...transfer import TransferFunction, corrected_alpha
from ...volume import Volume
from .clipping import clip_segment
from .common import PIECE_EPSILON
from .volume import sample_volume

POINT_CHUNK = 16384  # points per vectorized secondary-ray batch (memory, not results)


@dataclass(frozen=True)
class Medium:
    """What a secondary ray needs: the field, the TF's opacity, the camera step, the clip planes."""

    volume: Volume
    data: np.ndarray
    spacing: np.ndarray
    filter: str
    transfer: TransferFunction
    d_ref: float
    dt: float
    opacity_correction: bool
    planes: np.ndarray

    @classmethod
    def of(cls, scene: Scene, dt: float) -> Medium:
        return cls(
            volume=scene.volume,
            data=scene.volume.data,
            spacing=np.asarray(scene.volume.spacing, dtype=np.float64),
            filter=scene.render.filter,
            transfer=scene.transfer,
            d_ref=scene.reference_length,
            dt=dt,
            opacity_correction=scene.render.opacity_correction,
            planes=scene.clip_plane_array(),
        )

    @property
    def half(self) -> np.ndarray:
        nz, ny, nx = self.data.shape
        return 0.5 * np.array([nx, ny, nz], dtype=np.float64) * self.spacing

    def opacity(self, points: np.ndarray) -> np.ndarray:
        """Raw TF opacity ``a(v(p))`` at world points (exact TF, as the reference does)."""
        return self.transfer.evaluate(sample_volume(self.data, self.spacing, points, self.filter))[..., 3]

    def piece_alpha(self, a: np.ndarray, piece: np.ndarray, corrected: np.ndarray) -> np.ndarray:
        """Opacity of a piece: corrected to its length where the GLSL corrects it.

        The GPU's table alpha is already corrected for a full step, and a
        piece the GLSL leaves uncorrected has (up to rounding) that length.
        """
        if not self.opacity_correction:
            return a
        return corrected_alpha(a, np.where(corrected, piece, self.dt) / self.d_ref)

    def interval(
        self, points: np.ndarray, direction: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``intersect_box`` with ``t_offset = 0`` then ``clip_segment``, from each point."""
        d = np.broadcast_to(direction, points.shape)
        hit, s0, s1 = intersect_box(points, d, self.half)
        s0 = np.maximum(s0, 0.0)
        hit &= s1 > s0
        ok, s0, s1 = clip_segment(points, d, s0, s1, self.planes)
        return hit & ok, s0, s1


def light_path_transmittance(
    medium: Medium, points: np.ndarray, direction: np.ndarray, ok: np.ndarray,
    s0: np.ndarray, s1: np.ndarray, piece: float,
) -> np.ndarray:
    """Transmittance along ``points + s * direction``, s in [s0, s1], where ``ok``.

    The grid ``n * piece`` is anchored at each point; a piece that is not a
    whole camera step (``piece != dt``, or the first or last one) gets the
    opacity correction to its length, unless a = 1.
    Twin: glsl/lib/light_path.glsl:light_path_transmittance.
    """
    with np.errstate(invalid="ignore"):
        n_first = np.where(ok, np.floor(s0 / piece), 0).astype(np.int64)
        n_last = np.where(ok, np.ceil(s1 / piece) - 1, -1).astype(np.int64)
    count = int(np.max(n_last - n_first + 1, initial=0))
    transmittance = np.ones(points.shape[0])
    whole_steps = piece == medium.dt
    for k in range(count):
        n = n_first + k
        sa = np.maximum(n * piece, s0)
        sb = np.minimum((n + 1) * piece, s1)
        length = sb - sa
        use = ok & (n <= n_last) & (length > PIECE_EPSILON * piece)
        if not np.any(use):
            continue
        mid = 0.5 * (sa[use] + sb[use])
        a = medium.opacity(points[use] + mid[:, None] * direction)
        partial = ((n == n_first) | (n == n_last))[use] if whole_steps else np.ones(a.shape, dtype=bool)
        alpha = medium.piece_alpha(a, length[use], partial & (a < 1.0))
        transmittance[use] *= 1.0 - alpha
    return transmittance
