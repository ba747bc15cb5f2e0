"""Numpy twins of the optional effects: clip planes, shadows, ambient occlusion.

Each function mirrors the GLSL function of the same name (same order of
operations, float64, vectorized over points or rays) and is called by
:mod:`glvol.reference`:

- ``clip_segment``: ``glsl/lib/clipping.glsl``; a plane keeps the half-space
  ``dot(p, normal) <= offset`` (SPEC ``[[clip]]``); ``[crop]`` adds six.
- ``shadow_transmittance``: ``glsl/lib/shadows.glsl``; the transmittance
  from a point toward the first light, by a shadow ray marched with the
  camera ray's step on a grid anchored at the point.
- ``shadow_volume`` / ``light_transmittance``: ``glsl/shadow_volume.comp``,
  the light-attenuation volume (shadow rays from voxel centres, read back
  by trilinear interpolation) used with ``shadow_method = "volume"``.
- ``ambient_occlusion``: ``glsl/lib/occlusion.glsl``; the mean
  transmittance over the six axis directions within a short radius.

The light the shadows follow is :meth:`Scene.light_direction`: the first
``[[light]]``'s direction of travel, or the SPEC's default head light (the
camera's forward direction) when the scene has none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import intersect_box
from .scene import Scene
from .transfer import TransferFunction, corrected_alpha

PIECE_EPSILON = 1.0e-5  # glsl/lib/common.glsl
OCCLUSION_DIRS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)  # glsl/lib/occlusion.glsl
OCCLUSION_PIECES = 4
SHADOW_POINT_CHUNK = 16384  # points per vectorized shadow-ray batch (memory, not results)


def clip_segment(
    origin: np.ndarray, direction: np.ndarray, s0: np.ndarray, s1: np.ndarray, planes: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Twin of ``clip_segment``: cut ``[s0, s1]`` of ``origin + s * direction``.

    Returns ``(ok, s0, s1)``; ``ok`` is false where nothing is left.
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


@dataclass(frozen=True)
class Medium:
    """What a secondary ray needs: the field, the TF's opacity, the step, the clip planes."""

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
        from .reference import sample_volume

        return self.transfer.evaluate(sample_volume(self.data, self.spacing, points, self.filter))[
            ..., 3
        ]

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


def shadow_transmittance(medium: Medium, points: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Twin of ``shadow_transmittance``: transmittance from each point (M, 3) toward the light."""
    out = np.ones(points.shape[0])
    toward = -np.asarray(light, dtype=np.float64)
    dt = medium.dt
    for start in range(0, points.shape[0], SHADOW_POINT_CHUNK):
        p = points[start : start + SHADOW_POINT_CHUNK]
        ok, s0, s1 = medium.interval(p, toward)
        with np.errstate(invalid="ignore"):
            n_first = np.where(ok, np.floor(s0 / dt), 0).astype(np.int64)
            n_last = np.where(ok, np.ceil(s1 / dt) - 1, -1).astype(np.int64)
        count = int(np.max(n_last - n_first + 1, initial=0))
        transmittance = np.ones(p.shape[0])
        for k in range(count):
            n = n_first + k
            sa = np.maximum(n * dt, s0)
            sb = np.minimum((n + 1) * dt, s1)
            piece = sb - sa
            use = ok & (n <= n_last) & (piece > PIECE_EPSILON * dt)
            if not np.any(use):
                continue
            mid = 0.5 * (sa[use] + sb[use])
            a = medium.opacity(p[use] + mid[:, None] * toward)
            partial = ((n == n_first) | (n == n_last))[use]
            alpha = medium.piece_alpha(a, piece[use], partial & (a < 1.0))
            transmittance[use] *= 1.0 - alpha
        out[start : start + SHADOW_POINT_CHUNK] = transmittance
    return out


def shadow_volume(medium: Medium, light: np.ndarray) -> np.ndarray:
    """Twin of ``shadow_volume.comp``: ``shadow_transmittance`` at every voxel centre, (nz, ny, nx)."""
    nz, ny, nx = medium.data.shape
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    index = np.stack([i, j, k], axis=-1).reshape(-1, 3).astype(np.float64)
    centres = -medium.half + (index + 0.5) * medium.spacing
    return shadow_transmittance(medium, centres, light).reshape(nz, ny, nx)


def light_transmittance(
    medium: Medium, points: np.ndarray, light: np.ndarray, volume: np.ndarray | None
) -> np.ndarray:
    """Twin of ``light_transmittance``: the shadow ray, or the light volume interpolated
    trilinearly between voxel centres (clamp to edge) when ``volume`` is given."""
    if volume is None:
        return shadow_transmittance(medium, points, light)
    from .reference import sample_volume

    return sample_volume(volume, medium.spacing, points, "linear")


def ambient_occlusion(medium: Medium, points: np.ndarray, radius: float) -> np.ndarray:
    """Twin of ``ambient_occlusion``: mean transmittance over the six axes within ``radius``."""
    piece_length = radius / OCCLUSION_PIECES
    total = np.zeros(points.shape[0])
    for direction in OCCLUSION_DIRS:
        ok, s0, s1 = medium.interval(points, direction)
        s1 = np.minimum(s1, radius)
        transmittance = np.ones(points.shape[0])
        for k in range(OCCLUSION_PIECES):
            sa = np.maximum(k * piece_length, s0)
            sb = np.minimum((k + 1) * piece_length, s1)
            piece = sb - sa
            use = ok & (piece > PIECE_EPSILON * piece_length)
            if not np.any(use):
                continue
            mid = 0.5 * (sa[use] + sb[use])
            a = medium.opacity(points[use] + mid[:, None] * direction)
            alpha = medium.piece_alpha(a, piece[use], a < 1.0)
            transmittance[use] *= 1.0 - alpha
        total += transmittance
    return total / len(OCCLUSION_DIRS)
