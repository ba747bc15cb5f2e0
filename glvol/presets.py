"""Transfer-function presets, in data units.

CT presets are in Hounsfield units (air -1000, fat about -100, water 0,
soft tissue 20..80, cancellous bone 300..800, cortical bone above 1000), so
they apply to any CT volume whose voxels are HU (the DICOM reader applies
rescale slope/intercept).  MRI intensities have no physical unit, so the MRI
presets are placed on a given intensity range, by default the 1st..99th
percentile of the volume (:func:`intensity_range`).

``preset(name, volume)`` builds one; ``get(name)`` gives the :class:`Preset`
with its render hints; ``NAMES`` lists them in the order the viewer cycles
through them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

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


CT_SKIN_BONE: Points = (
    (-1000.0, 0.0, 0.0, 0.0, 0.0),
    (-500.0, 0.0, 0.0, 0.0, 0.0),
    (-400.0, 0.95, 0.72, 0.58, 0.30),  # skin: only the partial-volume air/skin boundary, a thin shell
    (-250.0, 0.95, 0.72, 0.58, 0.30),
    (-150.0, 0.95, 0.72, 0.58, 0.0),   # fat, soft tissue: clear, so the bone shows through
    (250.0, 0.95, 0.90, 0.80, 0.0),
    (450.0, 0.97, 0.93, 0.85, 0.70),   # bone, near opaque
    (3000.0, 1.0, 1.0, 1.0, 1.0),
)
# Fractions of the intensity range, for T1-weighted MRI (white matter brightest).
MRI_BRAIN: Points = (
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (0.30, 0.0, 0.0, 0.0, 0.0),        # background, CSF, skull
    (0.45, 0.75, 0.45, 0.40, 0.05),    # grey matter, faint
    (0.65, 0.95, 0.80, 0.70, 0.30),    # white matter
    (1.0, 1.0, 0.95, 0.90, 0.60),
)


@dataclass(frozen=True)
class Preset:
    """One named preset: its control points, what data it suits, and render hints.

    ``relative`` presets have values as fractions of an intensity range (MRI,
    no physical unit); the others are in Hounsfield units.  ``render`` holds
    ``[render]`` settings the preset looks right with (shading, jitter ...);
    a scene applies them in mode ``dvr`` wherever its ``[render]`` table
    does not set that key itself (explicit keys win).
    """

    name: str
    points: Points
    suits: str
    relative: bool = False
    render: tuple[tuple[str, Any], ...] = ()

    def transfer(
        self, volume: Volume | None = None, value_range: tuple[float, float] | None = None,
        reference_step: float = 1.0,
    ) -> TransferFunction:
        """The TF in data units; a relative preset goes on ``value_range``, by
        default the volume's 1st..99th percentile (:func:`intensity_range`)."""
        if not self.relative:
            if value_range is not None:
                raise GlvolError(f"preset {self.name!r}: range is only for MRI / ramp presets (this one is in HU)")
            return TransferFunction(self.points, reference_step=reference_step)
        if value_range is None:
            if volume is None:
                raise GlvolError("preset: an MRI / ramp preset needs the volume (its intensity range)")
            value_range = intensity_range(volume)
        lo, hi = value_range
        if not hi > lo:
            raise GlvolError(f"preset {self.name!r}: range must have lo < hi, got [{lo}, {hi}]")
        return TransferFunction(_on_range(self.points, lo, hi), reference_step=reference_step)


_LOOKS = (("shading", True), ("jitter", True))  # lit surfaces; jitter hides slice rings
PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("ramp", RAMP, "anything: a grey ramp over the 1st..99th percentile", relative=True),
    Preset("mri-head", MRI_HEAD, "T1 MRI of a head: skin, muscle, brain", relative=True, render=_LOOKS),
    Preset("mri-brain", MRI_BRAIN, "T1 MRI: brain tissue, white matter brightest (clip the scalp)",
           relative=True, render=_LOOKS),
    Preset("ct-bone", CT_BONE, "CT: bone only", render=_LOOKS),
    Preset("ct-soft-tissue", CT_SOFT_TISSUE, "CT: fat, muscle and organs, bone brightest", render=_LOOKS),
    Preset("ct-skin", CT_SKIN, "CT: the skin surface", render=_LOOKS),
    Preset("ct-skin-bone", CT_SKIN_BONE, "CT: translucent skin over opaque bone", render=_LOOKS),
)}
NAMES: tuple[str, ...] = tuple(PRESETS)


def get(name: str) -> Preset:
    """The :class:`Preset` ``name``; an unknown name is a one-line error listing the known ones."""
    if name not in PRESETS:
        raise GlvolError(f"preset: expected one of {', '.join(NAMES)}, got {name!r}")
    return PRESETS[name]


def preset(name: str, volume: Volume | None = None) -> TransferFunction:
    """The transfer function ``name`` (one of :data:`NAMES`), in data units.

    ``volume`` is needed by the range-relative presets (``ramp``, ``mri-*``).
    """
    return get(name).transfer(volume)


def describe() -> str:
    """One line per preset: name, unit and what data it suits (``glvol presets``)."""
    width = max(len(n) for n in NAMES)
    lines = []
    for p in PRESETS.values():
        hints = ", ".join(f"{k} = {str(v).lower()}" for k, v in p.render)
        unit = "range" if p.relative else "HU"
        lines.append(f"{p.name:<{width}}  {unit:<5}  {p.suits}" + (f"  [render: {hints}]" if hints else ""))
    return "\n".join(lines)
