"""DICOM series (a folder or one ``.dcm`` file) through pydicom, the ``formats`` extra."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeError
from .checks import check_spacing, missing_extra
from .orientation import LPS_TO_RAS, orient


def read_dicom(path: Path, oblique: str) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """A DICOM series (a folder of single-frame files, or one multi-frame file) via pydicom.

    Slices are ordered by ImagePositionPatient projected on the slice
    normal (row x column direction of ImageOrientationPatient), not by file
    name or InstanceNumber; the slice spacing is the distance between
    neighbouring positions (an error if it varies by more than 1 %).
    Voxels are rescaled to data units (``RescaleSlope * stored +
    RescaleIntercept``, or ``DoseGridScaling`` for RT dose): int16 when
    every slope is 1 and the intercepts are integers that keep the values
    in range, else float32.  Patient coordinates (LPS) become RAS.
    A folder must hold exactly one series; files that are not DICOM are
    an error naming the file.
    """
    try:
        import pydicom
    except ImportError:
        raise missing_extra(path, "DICOM", "pydicom") from None
    if path.is_dir():  # every file but hidden ones and a DICOMDIR index
        files = sorted(p for p in path.iterdir()
                       if p.is_file() and not p.name.startswith(".") and p.name.upper() != "DICOMDIR")
    else:
        files = [path]
    if not files:
        raise VolumeError(f"{path}: empty folder, expected a DICOM series")
    datasets = []
    for file in files:
        try:
            ds = pydicom.dcmread(str(file))
        except Exception as exc:
            raise VolumeError(f"{file}: not a readable DICOM file ({' '.join(str(exc).split())})") from None
        datasets.append((file, ds))
    series = {str(ds.get("SeriesInstanceUID", "")) for _, ds in datasets}
    if len(series) > 1:
        names = ", ".join(sorted(series))
        raise VolumeError(f"{path}: {len(series)} DICOM series in one folder ({names}); expected one")

    def need(file: Path, ds: Any, key: str) -> Any:
        value = ds.get(key)
        if value is None:
            raise VolumeError(f"{file}: DICOM attribute {key} is missing")
        return value

    slices = []  # (position along normal, pixels[j, i] in data units as float64, file)
    first_file, first = datasets[0]
    try:
        orientation = np.array([float(x) for x in need(first_file, first, "ImageOrientationPatient")])
        row_dir, col_dir = orientation[:3], orientation[3:]
        pixel_spacing = [float(x) for x in need(first_file, first, "PixelSpacing")]
    except VolumeError:
        raise
    except Exception as exc:
        raise VolumeError(f"{first_file}: bad ImageOrientationPatient/PixelSpacing ({exc})") from None
    if orientation.shape != (6,) or len(pixel_spacing) != 2:
        raise VolumeError(f"{first_file}: ImageOrientationPatient needs 6 numbers and PixelSpacing 2")
    check_spacing(first_file, "PixelSpacing", pixel_spacing)
    if not np.all(np.isfinite(orientation)):
        raise VolumeError(f"{first_file}: ImageOrientationPatient: expected finite numbers, got {orientation.tolist()}")
    normal = np.cross(row_dir, col_dir)
    if not np.isclose(np.linalg.norm(normal), 1.0, atol=1e-3):
        raise VolumeError(f"{first_file}: ImageOrientationPatient rows/columns are not orthonormal")
    integer_rescale = True
    for file, ds in datasets:
        try:
            iop = np.array([float(x) for x in need(file, ds, "ImageOrientationPatient")])
            if not np.allclose(iop, orientation, atol=1e-4):
                raise VolumeError(f"{file}: ImageOrientationPatient differs from {first_file.name}")
            position = np.array([float(x) for x in need(file, ds, "ImagePositionPatient")])
            pixels = ds.pixel_array
            slope = float(ds.get("RescaleSlope", 1.0))
            intercept = float(ds.get("RescaleIntercept", 0.0))
            if "DoseGridScaling" in ds:
                slope *= float(ds.DoseGridScaling)
            frames = int(ds.get("NumberOfFrames", 1))
        except VolumeError:
            raise
        except Exception as exc:
            raise VolumeError(f"{file}: cannot read the DICOM image ({' '.join(str(exc).split())})") from None
        if pixels.ndim != (3 if frames > 1 else 2):
            raise VolumeError(f"{file}: expected greyscale frames, got pixel data of shape {list(pixels.shape)}")
        integer_rescale &= slope == 1.0 and intercept == round(intercept) and pixels.dtype.kind in "iu"
        if frames > 1:
            offsets = ds.get("GridFrameOffsetVector")
            if offsets is None or len(offsets) != frames:
                raise VolumeError(f"{file}: a multi-frame volume needs GridFrameOffsetVector with {frames} entries")
            base = float(position @ normal)
            for offset, frame in zip(offsets, pixels, strict=True):
                slices.append((base + float(offset), frame * slope + intercept, file))
        else:
            slices.append((float(position @ normal), pixels * slope + intercept, file))
    slices.sort(key=lambda s: s[0])
    shapes = {s[1].shape for s in slices}
    if len(shapes) > 1:
        raise VolumeError(f"{path}: slices have different sizes {sorted(shapes)}")
    positions = np.array([s[0] for s in slices])
    if len(slices) > 1:
        gaps = np.diff(positions)
        if np.any(gaps <= 1e-6):
            k = int(np.argmin(gaps))
            raise VolumeError(f"{slices[k][2]} and {slices[k + 1][2]}: two slices at the same position")
        dz = float(np.median(gaps))
        if np.max(np.abs(gaps - dz)) > 0.01 * dz:
            raise VolumeError(
                f"{path}: slice spacing varies from {gaps.min():.4g} to {gaps.max():.4g} mm; expected uniform"
            )
    else:
        key = "SpacingBetweenSlices" if "SpacingBetweenSlices" in first else "SliceThickness"
        dz = float(first.get(key, 1.0))  # a single slice: its thickness (1 where the file has none)
        check_spacing(first_file, key, [dz])
    values = np.stack([s[1] for s in slices])  # [k, j, i]
    if integer_rescale and values.min() >= -32768 and values.max() <= 32767:
        values = values.astype(np.int16)
    else:
        values = values.astype(np.float32)
    # PixelSpacing = (between rows, between columns): i steps along row_dir
    # by the column spacing, j along col_dir by the row spacing.
    axes = np.column_stack([row_dir * pixel_spacing[1], col_dir * pixel_spacing[0], normal * dz])
    return orient(values.transpose(2, 1, 0), LPS_TO_RAS @ axes, str(path), oblique)
