"""AOV ``error``: a per-pixel estimate of a render's error, from one march (docs/accuracy.md).

dvr (:class:`RefinedPasses`): the march computes a better answer beside the
image where the image depends on where its samples fall
(``glsl/lib/error_refine.glsl``, ``glsl/modes/dvr.glsl``: the two pieces
of each pair of consecutive samples whose premultiplied RGBA differ by
more than REFINE_THRESHOLD, or between whose values and the value between
them the TF can change by more than that, from REFINE_SUBSAMPLES
sub-samples each; the other pieces as the image has them) and returns image - refined and a
margin for what the sub-samples leave; the estimate is

    E = |image - refined| * R / (R - 1) + margin

in the largest channel (R = REFINE_SUBSAMPLES: Richardson's step for
order 1, the order of a jump; the margin is the mean error of a jump at a
uniformly random place between two sub-samples).

mip and minip with the filters on the voxels' own values
(:data:`EXACT_EXTREME_FILTERS`: nearest, linear, linear-exact;
:class:`ExactPasses`): the limit of the
sampled extreme is the extreme of the reconstruction over the ray's
interval, which the GPU finds exactly by walking the cells the ray crosses
(``glsl/lib/error_extreme.glsl``: along the ray a cell's trilinear
interpolant is a cubic); the renderer returns image - limit (the TF of
each, the background on both) and the estimate is its largest channel
(plus EXACT_MARGIN for float32 rounding), with ``[render] samples = N``
that of the passes' mean.

mip and minip with the cubic filters (:class:`PassSpreads`): the march
that makes the image at step h also composites the same samples into four
coarser images (``glsl/lib/coarse.glsl``): two of step 2h (the
even- and the odd-numbered pieces) and two of step 4h (pieces n % 4 == r
and r + 2, the pair r = 0 or 1 alternating from pixel to pixel:
:func:`phase_pairs`), each sample counting for a cell centred on it.  Rules
of one step on grids apart differ where the image depends on where its
samples fall, which is what its error is made of (the discretisation along
the ray and, with jitter, the noise).  The renderer returns their
differences (``coarse``): 2h phase 0 - 1, 4h phases 0 - 2 and 1 - 3 (each
0 on the pixels that march the other pair).

The estimate of pixel p is

    E(p) = factor(mode) * sqrt(mean over the 5 x 5 pixels around p of Y^2)
    Y = S2 / 2^q, or S4 / 2 where the window is degenerate

where S2 = |2h phase 0 - phase 1| and S4 = |the pixel's 4h pair's
difference| (each the largest of the premultiplied RGBA channels) and q =
log2(sum S4 / sum S2) over the pixels that are not degenerate, clipped to
[0, 2], is the order at which the spread falls from 4h to 2h: S2 / 2^q
carries the spread of the 2h rules to step h.  For one jump in the
integrand S2 is the same whatever the phase and S2 / 2 is the largest error
at step h (q = 1): factor 1 for dvr.  A sampled maximum (mip, minip) errs
most where the two 2h rules are equally far from the peak, which is where
they agree: factor 1.65, the ratio of the 95th percentile of the error to
the RMS of S2 / 2^q for a peak at a uniformly random offset from the
samples (a tent, q = 1; a parabola with q = 2 gives 1.56).  A window is
degenerate where S2 is rounding on all of it (DEGENERATE_SPREAD): the rays'
samples are symmetric and each 2h rule holds the mirror images of the
other's, so they agree whatever the error; the 4h pair does not, and the h
rule then equals the 2h rules, whose largest error for a jump is S4 / 2.
The neighbourhood stands in for the phases a single pixel does not show.
With ``[render] samples = N`` see :class:`PassSpreads`.  Pure numpy; the
GPU renderer and the reference both use :func:`pass_errors`
(:func:`estimate_error` is the one-pass case); ``glvol bench error``
measures it.
"""

from __future__ import annotations

import math

import numpy as np

from .constants import REFINE_SUBSAMPLES

NEIGHBOURHOOD = 5            # pixels on a side of the RMS window
ORDER_LIMITS = (0.0, 2.0)    # q is clipped to these
MODE_FACTOR = {"dvr": 1.0, "mip": 1.65, "minip": 1.65}
# mip, minip: the filters whose limit ExactPasses computes (a piecewise trilinear or constant field).
EXACT_EXTREME_FILTERS = ("nearest", "linear", "linear-exact")
# Added to ExactPasses' estimate where image and limit differ: float32 rounding of the sample points,
# of the interpolation and of the colours (32 ulps of 1).  Where the truth is as extreme as the limit
# (a truth sampled finer than the image) the estimate equals the true error up to that rounding,
# and would fall short of it on about half those pixels by up to 1e-6 (measured, docs/accuracy.md).
EXACT_MARGIN = 2.0 ** -18
# Whether the mean of jittered passes divides the error the spread measures by
# sqrt(N) (PassSpreads): in dvr it is noise about the limit; a sampled maximum
# (minimum) is never above (below) the true one, so its error is a bias.
PASSES_AVERAGE_IT = {"dvr": True, "mip": False, "minip": False}
# A step-2h spread at or below 8 float32 ulps of 1 is rounding.  Where it is
# that on every pixel of the NEIGHBOURHOOD window, the two 2h rules agree for
# a reason other than convergence: the rays' samples are symmetric about the
# middle of what they cross (a centred object on a fixed grid: each rule
# holds the mirror images of the other's samples).  There S2 says nothing
# and the estimate is made from S4 (see the module).  (One pixel's S2 is 0
# whenever an even number of its samples fall inside an object; 25 in a row
# do not, unless the window is empty.)
DEGENERATE_SPREAD = 2.0 ** -16


def _largest_channel(image: np.ndarray) -> np.ndarray:
    """(H, W) max over the last axis of abs(image) (4 channels), without a slow axis reduction."""
    a = np.abs(image)
    return np.maximum(np.maximum(a[..., 0], a[..., 1]), np.maximum(a[..., 2], a[..., 3]))


def spreads(coarse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S2, S4): the spreads of the 2h and of the pixel's pair of 4h rules, (H, W) float32, largest channel."""
    coarse = np.asarray(coarse, np.float32)
    return _largest_channel(coarse[0]), _largest_channel(coarse[1]) + _largest_channel(coarse[2])


def phase_pairs(height: int, width: int) -> np.ndarray:
    """(H, W) int: the 4h pair each pixel marches (0: phases 0, 2; 1: phases 1, 3), row 0 at the top.

    Twin: glsl/lib/coarse.glsl:coarse_pair_of (GL counts rows from the bottom).
    """
    rows = height - 1 - np.arange(height)
    return (rows[:, None] + np.arange(width)[None, :]) & 1


def order_from_totals(total2: float, total4: float) -> float:
    """q = log2(sum S4 / sum S2) over the pixels that are not degenerate, clipped to ORDER_LIMITS."""
    if total2 <= 0.0:
        return ORDER_LIMITS[1]
    if total4 <= 0.0:
        return ORDER_LIMITS[0]
    return min(max(math.log2(total4 / total2), ORDER_LIMITS[0]), ORDER_LIMITS[1])


def box_max(image: np.ndarray, size: int) -> np.ndarray:
    """Max over the size x size window around each pixel (edges repeated)."""
    r = size // 2
    padded = np.pad(image, r, mode="edge")
    h, w = image.shape
    rows = padded[:h]
    for i in range(1, size):
        rows = np.maximum(rows, padded[i:i + h])
    out = rows[:, :w]
    for j in range(1, size):
        out = np.maximum(out, rows[:, j:j + w])
    return out


def box_mean(image: np.ndarray, size: int) -> np.ndarray:
    """Mean over the size x size window around each pixel (edges repeated), float64."""
    r = size // 2
    padded = np.pad(np.asarray(image, np.float64), r, mode="edge")
    total = np.zeros((padded.shape[0] + 1, padded.shape[1] + 1))
    np.cumsum(np.cumsum(padded, axis=0), axis=1, out=total[1:, 1:])
    h, w = image.shape
    window = total[size:size + h, size:size + w] - total[:h, size:size + w] - total[size:size + h, :w] + total[:h, :w]
    return window / (size * size)


class PassSpreads:
    """The spreads of ``[render] samples`` passes, added one pass at a time (:meth:`add`).

    What the spread measures is the part of the error that depends on where
    the samples fall; in dvr jitter turns it into noise about the limit,
    which the mean of N passes divides by sqrt(N).  So the estimate of N
    passes is the single pass's, with the squares averaged over the passes,
    divided by sqrt(N) in dvr (not in mip and minip: PASSES_AVERAGE_IT), and
    q comes from the spreads of all passes.  (The spread of the passes' mean
    would not do: every pass's grid starts at the ray's entry, so the even
    rule always holds the first piece, and that part of the spread does not
    average out although the image's error does.)
    """

    def __init__(self) -> None:
        self.passes = 0
        self.s2_squares: np.ndarray | None = None   # S2^2 summed over passes, 0 where degenerate
        self.s4_squares: np.ndarray | None = None   # (S4 / 2)^2 where degenerate
        self.total2 = 0.0
        self.total4 = 0.0

    def add(self, coarse: np.ndarray) -> None:
        """One pass's ``coarse`` differences (3, H, W, 4)."""
        s2, s4 = spreads(coarse)
        degenerate = box_max(s2, NEIGHBOURHOOD) <= DEGENERATE_SPREAD
        s2 = np.where(degenerate, 0.0, s2.astype(np.float64))
        s4 = s4.astype(np.float64)
        s2_squares, s4_squares = s2 * s2, np.where(degenerate, 0.25 * s4 * s4, 0.0)
        if self.s2_squares is None:
            self.s2_squares, self.s4_squares = s2_squares, s4_squares
        else:
            self.s2_squares += s2_squares
            self.s4_squares += s4_squares
        self.total2 += float(s2.sum())
        self.total4 += float(np.where(degenerate, 0.0, s4).sum())
        self.passes += 1

    def order(self) -> float:
        """q over every pass (:func:`order_from_totals`)."""
        return order_from_totals(self.total2, self.total4)

    def estimate(self, mode: str) -> np.ndarray:
        """(H, W) float32 estimated abs error of the passes' mean image (premultiplied RGBA, largest channel)."""
        assert self.s2_squares is not None and self.s4_squares is not None, "no pass added"
        mean_squares = (self.s2_squares / 4.0 ** self.order() + self.s4_squares) / self.passes
        scale = MODE_FACTOR[mode]
        if PASSES_AVERAGE_IT[mode]:
            scale /= math.sqrt(self.passes)
        return (scale * np.sqrt(np.maximum(box_mean(mean_squares, NEIGHBOURHOOD), 0.0))).astype(np.float32)


def estimate_error(coarse: np.ndarray, mode: str, filter: str) -> np.ndarray:
    """(H, W) float32 estimated abs error of a one-pass image, from its AOV outputs (3, H, W, 4).

    Units: premultiplied linear RGBA, the largest channel.
    """
    spread = pass_errors(mode, filter)
    spread.add(coarse)
    return spread.estimate(mode)


class RefinedPasses:
    """dvr: image - refined and the margin of ``[render] samples`` passes, added one pass at a time.

    Each pass's ``parts`` (3, H, W, 4) is the GPU's three outputs: image -
    refined (premultiplied RGBA, background included), (margin, 0, 0, 0)
    and 0.  The estimate of the passes' mean is that of the mean difference
    (the refined march is nearly free of the jitter the image's error is
    made of, so the mean of the differences is the mean image's error) plus
    the mean margin over sqrt(N): the sub-samples' own error is noise under
    jitter too.
    """

    def __init__(self) -> None:
        self.passes = 0
        self.difference: np.ndarray | None = None  # summed over passes
        self.margin: np.ndarray | None = None

    def add(self, parts: np.ndarray) -> None:
        parts = np.asarray(parts, np.float64)
        if self.difference is None:
            self.difference, self.margin = parts[0].copy(), parts[1][..., 0].copy()
        else:
            self.difference += parts[0]
            self.margin += parts[1][..., 0]
        self.passes += 1

    def order(self) -> None:
        """No observed order (the refinement assumes order 1: a jump)."""
        return None

    def estimate(self, mode: str) -> np.ndarray:
        """(H, W) float32 estimated abs error of the passes' mean image (premultiplied RGBA, largest channel)."""
        assert self.difference is not None and self.margin is not None, "no pass added"
        difference = _largest_channel(self.difference / self.passes)
        richardson = REFINE_SUBSAMPLES / (REFINE_SUBSAMPLES - 1.0)
        return (difference * richardson + self.margin / self.passes / math.sqrt(self.passes)).astype(np.float32)


class ExactPasses:
    """mip, minip with :data:`EXACT_EXTREME_FILTERS`: image - limit of ``[render] samples`` passes.

    Each pass's ``parts`` (3, H, W, 4) is the GPU's three outputs: the pass's
    image - the limit (premultiplied RGBA, background included; the limit,
    the TF of the exact extreme over the ray's interval, is the same in
    every pass: jitter moves the samples, not the interval), 0 and 0.  The
    passes' mean image - the limit is their mean difference, whose largest
    channel is the estimate, plus EXACT_MARGIN where it is not 0: exact up
    to float32 and the TF table (which maps image and limit alike).
    """

    def __init__(self) -> None:
        self.passes = 0
        self.difference: np.ndarray | None = None  # summed over passes

    def add(self, parts: np.ndarray) -> None:
        parts = np.asarray(parts, np.float64)
        self.difference = parts[0].copy() if self.difference is None else self.difference + parts[0]
        self.passes += 1

    def order(self) -> None:
        """No observed order (the limit is computed, not extrapolated)."""
        return None

    def estimate(self, mode: str) -> np.ndarray:
        """(H, W) float32 abs error of the passes' mean image (premultiplied RGBA, largest channel)."""
        assert self.difference is not None, "no pass added"
        difference = _largest_channel(self.difference / self.passes)
        return np.where(difference > 0.0, difference + EXACT_MARGIN, 0.0).astype(np.float32)


def exact_extreme(mode: str, filter: str) -> bool:
    """Whether AOV ``error`` of ``mode`` with ``filter`` computes the limit exactly (:class:`ExactPasses`)."""
    return mode in ("mip", "minip") and filter in EXACT_EXTREME_FILTERS


def pass_errors(mode: str, filter: str) -> PassSpreads | RefinedPasses | ExactPasses:
    """The accumulator of AOV error outputs: refinement for dvr; for mip and minip the exact limit
    (:func:`exact_extreme`), else the coarser rules."""
    if mode == "dvr":
        return RefinedPasses()
    return ExactPasses() if exact_extreme(mode, filter) else PassSpreads()
