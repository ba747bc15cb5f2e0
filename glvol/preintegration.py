"""Pre-integrated transfer functions (Engel, Kraus & Ertl 2001), computed accurately.

Model: across one piece of length ``D`` the value runs *linearly* from the
front sample ``sf`` (at the piece's start) to the back sample ``sb`` (at its
end); the piece's colour and opacity are the exact emission-absorption
integral of the SPEC along that ramp,

    rgb = ∫0^D c(v(s)) sigma(v(s)) T(s) ds,   alpha = 1 - T(D),

tabulated on an ``N x N`` grid of (front, back) values over the TF's value
range for the current step (``D / d_ref`` is the table's ``ratio``).

Accuracy: the ramp is cut into ``k`` sub-pieces per table cell it crosses
(``k = SUBSTEPS``, at least ``MIN_SUBSTEPS`` per piece), each composited exactly with the TF at its midpoint
(exact opacity correction); a homogeneous piece (``sf = sb``) is the closed
form ``alpha = 1 - (1 - a)^ratio``.  The error is second order in the TF's
variation within ``1/k`` of a cell (tested against a much finer split).

Partial pieces (the first and last of a ray, shorter than ``D``) use the
full-step entry with the SPEC's correction, ``alpha' = 1 - (1 - alpha)^(dt_i/D)``
and ``rgb' = rgb * alpha' / alpha`` -- exact for homogeneous pieces.

:func:`table_fast` is the paper's fast approximation (colour without
self-attenuation inside the piece); it is offered for measurement only.
"""

from __future__ import annotations

import functools

import numpy as np

from .constants import TAU_OPAQUE
from .transfer import TransferFunction, corrected_alpha

DEFAULT_RESOLUTION = 256   # table side; the renderer uses min(tf_resolution, this)
SUBSTEPS = 8               # sub-pieces per table cell crossed
MIN_SUBSTEPS = 32          # ... but at least this many per piece


def resolution_for(tf_resolution: int) -> int:
    """Side of the 2D table for a scene's ``tf_resolution``: at most :data:`DEFAULT_RESOLUTION`."""
    return min(int(tf_resolution), DEFAULT_RESOLUTION)


def table_values(tf: TransferFunction, resolution: int) -> np.ndarray:
    """The data values of the table's rows/columns (float64)."""
    v0, v1 = tf.value_range
    return v0 + (v1 - v0) * np.arange(resolution, dtype=np.float64) / (resolution - 1)


def table(
    tf: TransferFunction,
    resolution: int = DEFAULT_RESOLUTION,
    ratio: float = 1.0,
    *,
    substeps: int = SUBSTEPS,
) -> np.ndarray:
    """The accurate pre-integrated table, float64, shape ``(N_back, N_front, 4)``.

    Entry ``[j, i]`` holds premultiplied ``rgb`` and ``alpha`` of a piece of
    length ``ratio * d_ref`` whose value runs from ``values[i]`` (front) to
    ``values[j]`` (back).
    """
    n = int(resolution)
    k = int(substeps)
    v0, v1 = tf.value_range
    cell = (v1 - v0) / (n - 1)
    # the TF at the midpoints of the k sub-cells of every cell
    grids: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def grid(kd: int) -> tuple[np.ndarray, np.ndarray]:
        """The TF at the midpoints of the kd sub-cells of every cell, and ln(1 - a)."""
        if kd not in grids:
            fine = tf.evaluate(v0 + cell * (np.arange(kd * (n - 1), dtype=np.float64) + 0.5) / kd)
            with np.errstate(divide="ignore"):
                grids[kd] = fine, np.log1p(-np.minimum(fine[:, 3], 1.0))  # per d_ref, -inf if opaque
        return grids[kd]

    def windows(fine: np.ndarray, log_t: np.ndarray, kd: int, m: int, r: float) -> tuple[np.ndarray, np.ndarray]:
        """Composite, front to back, the windows of m sub-cells starting every kd sub-cells.

        T before sub-cell q of the window starting at p is exp(P[q] - P[p])
        with P the running sum of ln(1 - a_sub); the windows are strided
        views, so nothing is gathered.
        """
        # opaque sub-pieces: ln T = -800 (exp is 0 in float64) keeps the running sum finite
        log_sub = np.maximum(r * log_t, -800.0)
        a_sub = -np.expm1(log_sub)
        prefix = np.concatenate([[0.0], np.cumsum(log_sub)])
        rows = (len(log_t) - m) // kd + 1
        starts = prefix[: rows * kd : kd]
        view_p = np.lib.stride_tricks.sliding_window_view(prefix[:-1], m)[::kd][:rows]
        emit = a_sub[:, None] * fine[:, :3]
        view_e = np.lib.stride_tricks.sliding_window_view(emit, m, axis=0)[::kd][:rows]  # (rows, 3, m)
        t_before = np.exp(view_p - starts[:, None])
        rgb = np.einsum("rm,rcm->rc", t_before, view_e)
        alpha = -np.expm1(prefix[m : m + rows * kd : kd] - starts)
        return rgb, alpha

    out = np.empty((n, n, 4))
    # diagonal: homogeneous pieces, closed form
    node = tf.evaluate(table_values(tf, n))
    alpha = corrected_alpha(node[:, 3], ratio)
    idx = np.arange(n)
    out[idx, idx, :3] = node[:, :3] * alpha[:, None]
    out[idx, idx, 3] = alpha
    for d in range(1, n):
        kd = max(k, -(-MIN_SUBSTEPS // d))
        fine, log_t = grid(kd)
        m = kd * d
        r = ratio / m                      # sub-piece length / d_ref
        # ascending: front i, back i + d
        rgb, a_seg = windows(fine, log_t, kd, m, r)
        out[idx[d:], idx[:-d], :3] = rgb
        out[idx[d:], idx[:-d], 3] = a_seg
        # descending: front i + d, back i -- the same on the reversed sub-cells
        rgb, a_seg = windows(fine[::-1], log_t[::-1], kd, m, r)
        out[idx[:-d], idx[d:], :3] = rgb[::-1]
        out[idx[:-d], idx[d:], 3] = a_seg[::-1]
    return out


@functools.lru_cache(maxsize=8)
def cached_table(tf: TransferFunction, resolution: int, ratio: float, *, optical_depth: bool = False) -> np.ndarray:
    """:func:`table` in float64 (alpha as optical depth if asked), cached for the reference."""
    out = table(tf, resolution, ratio)
    if optical_depth:
        with np.errstate(divide="ignore"):
            out[..., 3] = np.minimum(-np.log1p(-out[..., 3]), TAU_OPAQUE)
    out.setflags(write=False)
    return out


def table_fast(tf: TransferFunction, resolution: int = DEFAULT_RESOLUTION, ratio: float = 1.0,
               *, substeps: int = SUBSTEPS) -> np.ndarray:
    """Engel et al.'s fast approximation, same layout as :func:`table`.

    Opacity is exact for the ramp (from the integral of extinction);
    colour is ``ratio/Δ ∫ c·tau dv`` with no attenuation inside the piece,
    so it overshoots (unboundedly) as the piece becomes opaque.
    """
    n = int(resolution)
    k = int(substeps)
    v0, v1 = tf.value_range
    cell = (v1 - v0) / (n - 1)
    fine = tf.evaluate(v0 + cell * (np.arange(k * (n - 1), dtype=np.float64) + 0.5) / k)
    tau = -np.log1p(-np.minimum(fine[:, 3], 1.0 - 1e-12))     # per d_ref
    s_int = np.concatenate([[0.0], np.cumsum(tau)]) / k        # ∫ tau dv in cell units
    c_int = np.concatenate([np.zeros((1, 3)), np.cumsum(tau[:, None] * fine[:, :3], axis=0)]) / k
    node = tf.evaluate(table_values(tf, n))
    node_tau = -np.log1p(-np.minimum(node[:, 3], 1.0 - 1e-12))
    i = np.arange(n)[None, :]   # front
    j = np.arange(n)[:, None]   # back
    delta = (j - i).astype(np.float64)
    same = delta == 0
    safe = np.where(same, 1.0, delta)
    mean_tau = np.where(same, node_tau[i + 0 * j], (s_int[j * k] - s_int[i * k]) / safe)
    mean_ctau = np.where(same[..., None], (node_tau[:, None] * node[:, :3])[i + 0 * j],
                         (c_int[j * k] - c_int[i * k]) / safe[..., None])
    out = np.empty((n, n, 4))
    out[..., 3] = -np.expm1(-ratio * mean_tau)
    out[..., :3] = ratio * mean_ctau
    return out


def lookup(tab: np.ndarray, tf: TransferFunction, front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Bilinear lookup (float64, clamp to edge) of ``tab`` at data values; twin of ``preint_lookup``."""
    n = tab.shape[0]
    v0, v1 = tf.value_range
    x = np.clip((np.asarray(front, dtype=np.float64) - v0) / (v1 - v0) * (n - 1), 0.0, n - 1)
    y = np.clip((np.asarray(back, dtype=np.float64) - v0) / (v1 - v0) * (n - 1), 0.0, n - 1)
    x0 = np.minimum(np.floor(x).astype(np.int64), n - 2)
    y0 = np.minimum(np.floor(y).astype(np.int64), n - 2)
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    top = tab[y0, x0] * (1 - fx) + tab[y0, x0 + 1] * fx
    bottom = tab[y0 + 1, x0] * (1 - fx) + tab[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bottom * fy


def partial_piece(rgba: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Correct full-step entries for pieces of ``fraction`` of the step (see module doc)."""
    alpha = rgba[..., 3]
    a_part = corrected_alpha(alpha, fraction)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(alpha > 0, a_part / np.where(alpha > 0, alpha, 1.0), fraction)
    out = rgba.copy()
    out[..., :3] *= scale[..., None]
    out[..., 3] = a_part
    return out


def gpu_table(tf: TransferFunction, resolution: int, ratio: float, *, optical_depth: bool = False) -> np.ndarray:
    """The float32 texture data: :func:`table`, alpha replaced by the optical depth if asked."""
    return cached_table.__wrapped__(tf, resolution, ratio, optical_depth=optical_depth).astype(np.float32)
