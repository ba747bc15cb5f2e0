"""NIfTI (``.nii``, ``.nii.gz``) through nibabel, the ``formats`` extra; 4-D files are time series."""

from __future__ import annotations

import gzip
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import VolumeError
from .checks import (
    check_allocation,
    check_compressed,
    check_dims_from,
    check_spacing,
    missing_extra,
    native_voxels,
    spatial_3d,
)
from .orientation import orient


def check_nifti_header(path: Path, series: bool = False) -> list[int]:
    """Check the header as stored (nibabel's loader silently "fixes" zero
    pixdims and guesses byte order from ``dim[0]``) before anything is read:
    ``dim``, ``pixdim`` where used, scaling, and the declared body size.
    Returns ``dim``.  ``series``: one time step (dims 1..3) is read, so only
    it is checked against memory."""
    from nibabel.nifti1 import Nifti1Header
    from nibabel.nifti2 import Nifti2Header

    compressed = path.name.lower().endswith(".gz")
    opener: Any = gzip.open if compressed else open
    with opener(path, "rb") as fh:
        block = fh.read(540)
    sizes = {"<": int.from_bytes(block[:4], "little"), ">": int.from_bytes(block[:4], "big")}
    cls: Any = Nifti2Header if 540 in sizes.values() else Nifti1Header
    endian = next((e for e, n in sizes.items() if n == cls.template_dtype.itemsize), None)
    if endian is None or len(block) < cls.template_dtype.itemsize:
        raise VolumeError(
            f"{path}: malformed NIfTI (sizeof_hdr = {sizes['<']}, expected 348 or 540; file of {len(block)} bytes)"
        )
    header = cls(block[: cls.template_dtype.itemsize], endianness=endian, check=False)
    dim = [int(d) for d in header["dim"]]
    if not 1 <= dim[0] <= 7:
        raise VolumeError(f"{path}: dim[0] = {dim[0]}: expected the number of dimensions, 1..7")
    shape = check_dims_from(path, "dim", dim[1: dim[0] + 1], first_index=1)
    itemsize = header.get_data_dtype().itemsize
    nbytes = check_allocation(path, shape[:3] if series else shape, itemsize)
    nbytes = int(np.prod(shape, dtype=object)) * itemsize
    size = path.stat().st_size
    offset = int(header.get_data_offset())
    if compressed:
        check_compressed(path, nbytes, size)
    elif size < offset + nbytes:
        raise VolumeError(
            f"{path}: truncated NIfTI: dim x datatype declare {nbytes} bytes at offset {offset}, "
            f"the file has {max(size - offset, 0)}"
        )
    if int(header["sform_code"]) <= 0:  # qform and "method 1" take the voxel sizes from pixdim
        check_spacing(path, "pixdim", np.asarray(header["pixdim"])[1:4], first_index=1)
    else:
        sform = np.array([header["srow_x"], header["srow_y"], header["srow_z"]], dtype=np.float64)
        if not np.all(np.isfinite(sform)):
            raise VolumeError(f"{path}: srow_x/y/z: expected finite numbers, got {sform.tolist()}")
    for field in ("scl_slope", "scl_inter"):
        value = float(header[field])
        if np.isinf(value):
            raise VolumeError(f"{path}: {field} = {value}: expected a finite number (or NaN/0 for none)")
    return dim


def read_nifti(path: Path, oblique: str,
                time: int | None = None) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """NIfTI-1/2 via nibabel: the sform (else qform) affine, scl_slope/inter applied.

    With neither sform nor qform set (both codes 0, "method 1" of the
    standard) the axes are x, y, z scaled by pixdim, without the x flip
    nibabel's Analyze-style fallback affine would add.  The header's
    ``dim`` x datatype is checked against memory, the file's size (or for
    ``.gz`` what deflate can decode from it) before the body is read.
    """
    try:
        import nibabel
    except ImportError:
        raise missing_extra(path, "NIfTI", "nibabel") from None
    try:
        dim = check_nifti_header(path, series=time is not None)
        image = nibabel.load(str(path))
        header = image.header
        if not hasattr(header, "get_sform"):
            raise ValueError(f"not a NIfTI image ({type(image).__name__})")
        sform_code, qform_code = int(header["sform_code"]), int(header["qform_code"])
        if time is None:
            raw = np.asanyarray(image.dataobj)
        else:  # one step of (i, j, k, t[, 1...]): only its bytes are read (time_steps checked the range)
            raw = np.asanyarray(image.dataobj[(slice(None),) * 3 + (time,) + (0,) * (dim[0] - 4)])
        if sform_code > 0:
            affine = header.get_sform()
        elif qform_code > 0:
            affine = header.get_qform()
        else:
            affine = np.diag(list(header.get_zooms()[:3]) + [1.0])
    except VolumeError:
        raise
    except Exception as exc:
        raise VolumeError(f"{path}: malformed NIfTI ({' '.join(str(exc).split()) or type(exc).__name__})") from None
    raw = spatial_3d(raw, str(path))
    return orient(native_voxels(raw, str(path)), np.asarray(affine)[:3, :3], str(path), oblique)
