"""Transfer functions: piecewise-linear (value, r, g, b, a) control points.

Values are in data units; ``r, g, b`` are linear and not premultiplied;
``a`` is the opacity of a slab of thickness ``reference_step`` (in voxels of
the smallest spacing).  Beyond the first and last point the TF is constant.
Coincident points make a step: at the jump value the later point wins
(the TF is right-continuous).
"""

from __future__ import annotations

import functools
import numbers
from dataclasses import dataclass

import numpy as np

from .constants import TAU_OPAQUE
from .errors import SceneError

DEFAULT_RESOLUTION = 4096


@dataclass(frozen=True)
class TransferFunction:
    """Control points ``(value, r, g, b, a)`` sorted by value.

    Parameters
    ----------
    points : sequence of 5-tuples
        At least one point; values non-decreasing and finite; colours and
        opacity in [0, 1].
    reference_step : float
        Thickness, in voxels of the smallest spacing, of the slab whose
        opacity ``a`` is.  Default 1.0.
    """

    points: tuple[tuple[float, float, float, float, float], ...]
    reference_step: float = 1.0

    def __post_init__(self) -> None:
        where = "transfer function"
        if isinstance(self.points, (str, bytes)) or not hasattr(self.points, "__iter__"):
            raise SceneError(f"{where}: points: expected a sequence of [value, r, g, b, a], got {self.points!r}")
        pts = []
        for index, p in enumerate(self.points):
            if isinstance(p, (str, bytes)) or not hasattr(p, "__iter__") or not all(_is_real(x) for x in p):
                raise SceneError(f"{where}: points[{index}]: expected [value, r, g, b, a] numbers, got {p!r}")
            pts.append(tuple(float(x) for x in p))
        pts = tuple(pts)
        object.__setattr__(self, "points", pts)
        validate_points(pts, where=where)
        if not _is_real(self.reference_step):
            raise SceneError(f"{where}: reference_step: expected a number > 0 (voxels), got {self.reference_step!r}")
        if not (np.isfinite(self.reference_step) and self.reference_step > 0):
            raise SceneError(
                f"transfer function: reference_step must be > 0, got {self.reference_step}"
            )

    @property
    def array(self) -> np.ndarray:
        """(n, 5) float64 array of the control points."""
        return np.array(self.points, dtype=np.float64)

    @property
    def value_range(self) -> tuple[float, float]:
        """Values of the first and last control points (the table's domain)."""
        v0, v1 = self.points[0][0], self.points[-1][0]
        if v1 <= v0:  # one point, or all coincident: a step at v0
            v1 = v0 + max(abs(v0), 1.0) * 1e-6
        return v0, v1

    def evaluate(self, values: np.ndarray) -> np.ndarray:
        """Exact TF at ``values`` (data units): array (..., 4) of r, g, b, a (float64)."""
        pts = self.array
        v = np.asarray(values, dtype=np.float64)
        xp = pts[:, 0]
        k = np.searchsorted(xp, v, side="right") - 1  # segment [xp[k], xp[k+1])
        below = k < 0
        above = k >= len(xp) - 1
        k = np.clip(k, 0, max(len(xp) - 2, 0))
        if len(xp) == 1:
            return np.broadcast_to(pts[0, 1:], v.shape + (4,)).copy()
        x0, x1 = xp[k], xp[k + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(x1 > x0, (v - x0) / (x1 - x0), 0.0)
        w = np.clip(w, 0.0, 1.0)
        out = pts[k, 1:] * (1 - w)[..., None] + pts[k + 1, 1:] * w[..., None]
        out[below] = pts[0, 1:]
        out[above] = pts[-1, 1:]
        return out

    def table(
        self,
        resolution: int = DEFAULT_RESOLUTION,
        *,
        step_ratio: float | None = None,
        optical_depth: bool = False,
    ) -> np.ndarray:
        """The TF sampled at ``resolution`` evenly spaced values over ``value_range``.

        Parameters
        ----------
        resolution : int
            Number of entries (>= 2); entry ``m`` holds the TF at
            ``v0 + m * (v1 - v0) / (resolution - 1)``.
        step_ratio : float or None
            ``dt / d_ref``.  If given, the alpha channel is opacity-corrected
            for a full step, ``1 - (1 - a)**step_ratio`` (computed in float64);
            if None it is the raw opacity ``a``.
        optical_depth : bool
            Store the optical depth ``-ln(1 - alpha)`` of that piece instead
            of its opacity (``[render] accumulation = "log"``); opaque
            entries hold ``TAU_OPAQUE`` (glvol.constants).

        Returns
        -------
        (resolution, 4) float32 array of linear r, g, b and alpha.
        """
        if resolution < 2:
            raise SceneError(f"transfer function: tf_resolution must be >= 2, got {resolution}")
        v0, v1 = self.value_range
        values = v0 + (v1 - v0) * np.arange(resolution, dtype=np.float64) / (resolution - 1)
        rgba = self.evaluate(values)
        if step_ratio is not None:
            rgba[:, 3] = corrected_alpha(rgba[:, 3], step_ratio)
        if optical_depth:
            ratio = 1.0 if step_ratio is None else step_ratio
            with np.errstate(divide="ignore"):
                rgba[:, 3] = np.minimum(-ratio * np.log1p(-self.evaluate(values)[:, 3]), TAU_OPAQUE)
        return rgba.astype(np.float32)


OPTICAL_DEPTH_CAP = 1.0e30  # stands for +inf (a = 1) in the table: exp(-cap * f) = 0


def step_optical_depth_row(tf: TransferFunction, resolution: int, step_ratio: float | None) -> np.ndarray:
    """Optical depth of a full step, ``-step_ratio * ln(1 - a)``, at the entries of :meth:`TransferFunction.table`.

    The second row of the GPU's TF texture.  The first row's corrected alpha
    ``1 - (1 - a)**ratio`` rounds to 1.0 in float32 once it exceeds
    ``1 - 6e-8`` (``a = 1 - 1e-7`` at a step of 2 reference steps), and the
    transmittance itself underflows (``1e-51`` at 7.3); the optical depth
    keeps full precision, so partial pieces get ``1 - exp(-tau * dt_i/dt)``.
    ``a = 1`` is stored as :data:`OPTICAL_DEPTH_CAP` (texture filtering of
    ``inf`` would give NaN).  Without opacity correction (``step_ratio``
    None) it is ``-ln(1 - a)``.
    """
    v0, v1 = tf.value_range
    values = v0 + (v1 - v0) * np.arange(resolution, dtype=np.float64) / (resolution - 1)
    a = tf.evaluate(values)[:, 3]  # float64: a = 1 - 1e-7 is 1 - 1.19e-7 in float32
    ratio = 1.0 if step_ratio is None else step_ratio
    with np.errstate(divide="ignore"):
        tau = -ratio * np.log1p(-np.minimum(a, 1.0))
    return np.minimum(tau, OPTICAL_DEPTH_CAP).astype(np.float32)


def variation_sums(tf: TransferFunction, resolution: int, step_ratio: float | None) -> np.ndarray:
    """Prefix sums of the TF's total variation, per channel, at the entries of :meth:`TransferFunction.table`:
    (resolution, 4) float32, entry ``m`` the sum over entries ``k < m`` of ``|P(k + 1) - P(k)|``, where
    ``P`` is the premultiplied RGBA of a full step (``rgb * f, f``, ``f = 1 - (1 - a)**step_ratio``).

    Row 2 of the GPU's TF texture with AOV ``error`` in dvr: ``S[j] - S[i]`` bounds how much the
    (linearly interpolated) TF changes between entries ``i < j``, so the refined march re-samples a
    piece whose neighbouring samples' values straddle a feature of the TF that neither shows
    (glsl/lib/error_refine.glsl: tf_variation; twin glvol/reference/lib/error_refine.py).
    """
    v0, v1 = tf.value_range
    values = v0 + (v1 - v0) * np.arange(resolution, dtype=np.float64) / (resolution - 1)
    rgba = tf.evaluate(values)
    full = rgba[:, 3] if step_ratio is None else corrected_alpha(rgba[:, 3], step_ratio)
    premultiplied = np.concatenate([rgba[:, :3] * full[:, None], full[:, None]], axis=1)
    sums = np.zeros((resolution, 4))
    sums[1:] = np.cumsum(np.abs(np.diff(premultiplied, axis=0)), axis=0)
    return sums.astype(np.float32)


@functools.lru_cache(maxsize=64)
def interpolation_errors(tf: TransferFunction, resolution: int, step_ratio: float) -> tuple[float, float]:
    """Largest error of a full step's opacity read from the GPU's table, by row.

    The shader interpolates linearly between entries.  Returns (error when
    it interpolates row 0's corrected alpha, error when it interpolates row
    1's optical depth and takes ``1 - exp(-tau)``), against the exact
    ``1 - (1 - a(v))**step_ratio``, in float64, at every entry's midpoint and
    every control point.  A step much longer than ``reference_step`` bends
    the corrected alpha within one entry (``1 - (1 - a)**1000`` goes from 0
    to 1 while ``a`` moves by 1e-3), where the optical depth stays linear.
    """
    v0, v1 = tf.value_range
    index = np.arange(resolution, dtype=np.float64)
    entries = v0 + (v1 - v0) * index / (resolution - 1)
    a = tf.evaluate(entries)[:, 3]
    alpha = corrected_alpha(a, step_ratio)
    with np.errstate(divide="ignore"):
        tau = np.minimum(-step_ratio * np.log1p(-np.minimum(a, 1.0)), OPTICAL_DEPTH_CAP)
    inside = [p[0] for p in tf.points if v0 < p[0] < v1]
    x = np.concatenate([index[:-1] + 0.5, (np.asarray(inside, dtype=np.float64) - v0) / (v1 - v0) * (resolution - 1)])
    i = np.minimum(x.astype(np.int64), resolution - 2)
    w = x - i
    exact = corrected_alpha(tf.evaluate(v0 + (v1 - v0) * x / (resolution - 1))[:, 3], step_ratio)
    from_alpha = alpha[i] * (1 - w) + alpha[i + 1] * w
    from_tau = -np.expm1(-(tau[i] * (1 - w) + tau[i + 1] * w))
    return float(np.max(np.abs(from_alpha - exact))), float(np.max(np.abs(from_tau - exact)))


def corrected_alpha(a: np.ndarray, ratio: np.ndarray | float) -> np.ndarray:
    """Opacity correction ``1 - (1 - a)**ratio`` (SPEC), exact for ``a = 1``.

    ``ratio`` is the piece length over ``d_ref``.  Uses ``expm1/log1p`` so
    that small opacities and tiny steps keep their relative precision.
    """
    a = np.asarray(a, dtype=np.float64)
    ratio = np.asarray(ratio, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = -np.expm1(ratio * np.log1p(-a))
    return np.where(a >= 1.0, np.where(ratio > 0, 1.0, 0.0), out)


def _is_real(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def validate_points(points: tuple, where: str) -> None:
    """Check control points; raise :class:`SceneError` naming ``where`` and the index."""
    if len(points) == 0:
        raise SceneError(f"{where}: points must hold at least one control point")
    previous = -np.inf
    for index, p in enumerate(points):
        if len(p) != 5:
            raise SceneError(
                f"{where}: points[{index}] must be [value, r, g, b, a], got {len(p)} numbers"
            )
        value, *rgba = p
        if not np.isfinite(value):
            raise SceneError(f"{where}: points[{index}] value must be finite, got {value}")
        if value < previous:
            raise SceneError(
                f"{where}: points must be sorted by value; points[{index}] = {value} < {previous}"
            )
        previous = value
        for name, c in zip("rgba", rgba, strict=True):
            if not (0.0 <= c <= 1.0):
                raise SceneError(f"{where}: points[{index}] {name} must be in [0, 1], got {c}")


# --------------------------------------------------------------------------- window / level

WINDOW_POINTS = 257  # control points of a window ramp: sRGB decode is smooth enough at 1/256 steps


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """Inverse of the sRGB transfer curve (IEC 61966-2-1), for display values in [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, np.power((x + 0.055) / 1.055, 2.4))


def window_value(values: np.ndarray, level: float, width: float) -> np.ndarray:
    """The radiology window: ``clamp((v - (level - width/2)) / width, 0, 1)`` (display value)."""
    v = np.asarray(values, dtype=np.float64)
    return np.clip((v - (level - 0.5 * width)) / width, 0.0, 1.0)


def window_points(level: float, width: float, opacity: str = "opaque") -> tuple[tuple[float, ...], ...]:
    """Control points of a grey window TF whose PNG grey is ``round(255 * window(v))``.

    The PNG writer sRGB-encodes linear colour, so the TF's colour is the
    sRGB *decoding* of the window value, sampled at :data:`WINDOW_POINTS`
    values across ``[level - width/2, level + width/2]`` (the TF is constant
    beyond).  ``opacity = "opaque"`` gives ``a = 1`` everywhere (mip, minip,
    average: the pixel is the classified value itself); ``"ramp"`` gives
    ``a = window(v)`` (dvr: below the window is transparent).
    """
    if not (np.isfinite(level) and np.isfinite(width) and width > 0):
        raise SceneError(f"[transfer] window: expected [level, width] with width > 0, got [{level}, {width}]")
    lo = level - 0.5 * width
    fractions = np.linspace(0.0, 1.0, WINDOW_POINTS)
    grey = srgb_to_linear(fractions)
    alpha = np.ones_like(fractions) if opacity == "opaque" else fractions
    return tuple(
        (float(lo + f * width), float(g), float(g), float(g), float(a))
        for f, g, a in zip(fractions, grey, alpha, strict=True)
    )
