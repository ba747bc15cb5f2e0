"""Transfer-function presets, in data units.

CT presets are in Hounsfield units (air -1000, fat about -100, water 0,
soft tissue 20..80, cancellous bone 300..800, cortical bone above 1000), so
they apply to any CT volume whose voxels are HU (the DICOM reader applies
rescale slope/intercept).  MRI intensities have no physical unit, so the MRI
presets are placed on a given intensity range, by default the 1st..99th
percentile of the volume (:func:`intensity_range`).

``preset(name, volume)`` builds one; ``NAMES`` lists them in the order the
viewer cycles through them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .errors import GlvolError
from .transfer import TransferFunction
from .volume import Volume

Points = tuple[tuple[float, float, float, float, float], ...]

# Hounsfield units.  Colours linear RGB; opacities per reference step (1 voxel).
CT_BONE: Points = (
    (-1000.0, 0.0, 0.0, 0.0, 0.0),
    (150.0, 0.0, 0.0, 0.0, 0.0),
    (300.0, 0.80, 0.55, 0.35, 0.10),
    (700.0, 0.95, 0.90, 0.80, 0.60),
    (1500.0, 1.0, 1.0, 0.95, 0.90),
    (3000.0, 1.0, 1.0, 1.0, 1.0),
)
CT_SOFT_TISSUE: Points = (
    (-1000.0, 0.0, 0.0, 0.0, 0.0),
    (-120.0, 0.0, 0.0, 0.0, 0.0),
    (-60.0, 0.90, 0.75, 0.45, 0.01),   # fat, faint
    (20.0, 0.80, 0.25, 0.20, 0.02),
    (80.0, 0.95, 0.45, 0.35, 0.08),    # muscle, organs
    (300.0, 1.0, 0.95, 0.85, 0.30),
    (3000.0, 1.0, 1.0, 1.0, 0.60),
)
CT_SKIN: Points = (
    (-1000.0, 0.0, 0.0, 0.0, 0.0),
    (-600.0, 0.0, 0.0, 0.0, 0.0),
    (-400.0, 0.95, 0.70, 0.55, 0.60),  # the air/skin boundary
    (100.0, 0.95, 0.75, 0.60, 0.90),
    (3000.0, 1.0, 1.0, 1.0, 1.0),
)


def intensity_range(volume: Volume, lower: float = 1.0, upper: float = 99.0) -> tuple[float, float]:
    """Percentiles of the volume's values (data units), on a strided subsample."""
    data = volume.data
    stride = max(1, round((data.size / 2e6) ** (1 / 3)))
    sample = data[::stride, ::stride, ::stride].astype(np.float64)
    lo, hi = (float(x) for x in np.percentile(sample, [lower, upper]))
    if hi <= lo:
        lo, hi = volume.value_range
    if hi <= lo:
        hi = lo + 1.0
    return lo, hi


def _on_range(fractions: Points, lo: float, hi: float) -> Points:
    return tuple((lo + f * (hi - lo), r, g, b, a) for f, r, g, b, a in fractions)


# Fractions of the intensity range (0 = lower percentile, 1 = upper).
MRI_HEAD: Points = (
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (0.12, 0.0, 0.0, 0.0, 0.0),        # background noise
    (0.25, 0.85, 0.55, 0.42, 0.20),    # skin: the first tissue a ray meets
    (0.50, 0.90, 0.70, 0.60, 0.25),    # grey matter, muscle
    (0.80, 1.0, 0.90, 0.80, 0.40),     # white matter, fat
    (1.0, 1.0, 1.0, 1.0, 0.5),
)
RAMP: Points = ((0.0, 0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 1.0, 0.5))


def _fixed(points: Points) -> Callable[[Volume | None], TransferFunction]:
    return lambda volume: TransferFunction(points)


def _relative(points: Points) -> Callable[[Volume | None], TransferFunction]:
    def make(volume: Volume | None) -> TransferFunction:
        if volume is None:
            raise GlvolError("preset: an MRI / ramp preset needs the volume (its intensity range)")
        return TransferFunction(_on_range(points, *intensity_range(volume)))

    return make


_PRESETS: dict[str, Callable[[Volume | None], TransferFunction]] = {
    "ramp": _relative(RAMP),
    "mri-head": _relative(MRI_HEAD),
    "ct-bone": _fixed(CT_BONE),
    "ct-soft-tissue": _fixed(CT_SOFT_TISSUE),
    "ct-skin": _fixed(CT_SKIN),
}
NAMES: tuple[str, ...] = tuple(_PRESETS)


def preset(name: str, volume: Volume | None = None) -> TransferFunction:
    """The transfer function ``name`` (one of :data:`NAMES`), in data units.

    ``volume`` is needed by the range-relative presets (``ramp``, ``mri-head``).
    """
    if name not in _PRESETS:
        raise GlvolError(f"preset: expected one of {', '.join(NAMES)}, got {name!r}")
    return _PRESETS[name](volume)
