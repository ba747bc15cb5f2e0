"""One entry point for every volume file: :func:`read_volume` picks the reader
by name, checks the options a scene gives against the format, and reads."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SceneError, VolumeError
from .checks import file_kind, missing_extra
from .dicom import read_dicom
from .nifti import check_nifti_header, read_nifti
from .npy_raw import npy_header, read_npy, read_npy_step, read_raw
from .nrrd import read_nrrd
from .orientation import OBLIQUE_POLICIES
from .tiff import read_tiff

KNOWN_EXTENSIONS = (".npy", ".nrrd", ".nhdr", ".nii", ".nii.gz", ".tif", ".tiff", ".dcm")
RAW_DTYPES = ("uint8", "uint16", "int16", "float32", "float64")
BYTE_ORDERS = ("little", "big")


def read_options_from_table(table: Any) -> dict[str, Any]:
    """Reader options from a scene ``[volume]`` table (only ``.raw`` has any)."""
    options: dict[str, Any] = {}
    if table.has("shape"):
        shape = table.array("shape")
        if len(shape) != 3 or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape):
            raise SceneError(f"[volume] shape: expected 3 integers > 0 as [nz, ny, nx], got {shape!r}")
        options["shape"] = tuple(shape)
    for key, choices in (("dtype", RAW_DTYPES), ("byte_order", BYTE_ORDERS), ("oblique", OBLIQUE_POLICIES)):
        if table.has(key):
            value = table.string(key)
            if value not in choices:
                raise SceneError(f"[volume] {key}: expected one of {', '.join(choices)}, got {value!r}")
            options[key] = value
    if table.has("allow_outside_data"):
        options["allow_outside_data"] = table.boolean("allow_outside_data")
    if table.has("lazy"):
        options["lazy"] = table.boolean("lazy")
    return options


def read_volume(
    path: str | Path,
    *,
    shape: tuple[int, int, int] | None = None,
    dtype: str | None = None,
    byte_order: str = "little",
    oblique: str = "error",
    allow_outside_data: bool = False,
    time: int | None = None,
    lazy: bool = False,
) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """Read a volume file (or a DICOM series folder); ``time``: step ``time`` of a time series
    (a 4-D ``.npy`` or NIfTI file, :func:`time_steps`).

    ``lazy``: memory-map a ``.npy`` or ``.raw`` file read-only instead of
    reading it (a :class:`numpy.memmap`; :class:`glvol.stores.LazyVolume`
    reads only the blocks a render needs); zarr stores are always lazy,
    other formats cannot be.  A URL (``file://``, ``memory://``, ``s3://`` ...;
    :func:`glvol.stores.is_url`) is a zarr store that zarr opens through fsspec.

    Formats by name: ``.npy``, ``.raw`` (+ ``shape``, ``dtype``,
    ``byte_order``), ``.nrrd``/``.nhdr``, ``.nii``/``.nii.gz``,
    ``.tif``/``.tiff`` (a page stack), ``.dcm`` or a folder (a DICOM series).
    ``oblique`` ("error" or "nearest") is for formats with an orientation
    (NRRD, NIfTI, DICOM; see :func:`orient`).  A file of any other name
    with ``shape`` and ``dtype`` is raw.  A detached NRRD header's data
    file must lie in the header's folder unless ``allow_outside_data``.
    Sizes a header declares are checked before its body is read
    (:func:`check_allocation`, :func:`check_compressed`).

    Returns
    -------
    data : ndarray, shape (nz, ny, nx)
    spacing : (sx, sy, sz) from the file's header, or None if the format has none.
    """
    from .. import stores

    if stores.is_url(path):  # a zarr store through fsspec, read lazily
        if shape is not None or dtype is not None or oblique != "error" or allow_outside_data or time is not None:
            raise SceneError(f"{path}: shape, dtype, oblique, allow_outside_data and time are not for zarr URLs")
        return stores.open_zarr(path)
    path = Path(path)
    if str(path) in ("", ".") or path.name == "":
        raise SceneError(f"[volume] path: empty path {str(path)!r}; expected a volume file or a DICOM folder")

    if time is not None and (stores.is_zarr_store(path) or file_kind(path) == "a folder"):
        raise SceneError(f"[volume] time: {path.name} is not a time series (a 4-D .npy (t, z, y, x) or "
                         "NIfTI (i, j, k, t) file; or give [volume] paths)")
    if stores.is_zarr_store(path):  # chunked, read lazily (docs/bricks.md)
        if shape is not None or dtype is not None or oblique != "error" or allow_outside_data:
            raise SceneError(f"{path}: [volume] shape, dtype, oblique and allow_outside_data are not for zarr stores")
        return stores.open_zarr(path)
    kind = file_kind(path)
    if kind == "a folder":
        if allow_outside_data:
            raise SceneError(f"{path}: [volume] allow_outside_data is only for NRRD files")
        return read_dicom(path, oblique)
    if kind == "not found":
        raise VolumeError(f"{path}: volume file not found")
    if kind is not None:
        raise VolumeError(f"{path}: {kind}, not a volume file")
    name = path.name.lower()
    known = name.endswith(KNOWN_EXTENSIONS)
    is_raw = name.endswith(".raw") or (not known and (shape is not None or dtype is not None))
    if (shape is not None or dtype is not None) and not is_raw:
        raise SceneError(f"{path}: shape/dtype are only for raw files (any name but {', '.join(KNOWN_EXTENSIONS)})")
    oriented = name.endswith((".nrrd", ".nhdr", ".nii", ".nii.gz", ".dcm"))
    if oblique not in OBLIQUE_POLICIES:
        raise SceneError(f"{path}: oblique: expected 'error' or 'nearest', got {oblique!r}")
    if oblique != "error" and not oriented:
        raise SceneError(f"{path}: [volume] oblique is only for NRRD, NIfTI and DICOM files")
    if allow_outside_data and not name.endswith((".nrrd", ".nhdr")):
        raise SceneError(f"{path}: [volume] allow_outside_data is only for NRRD files")
    if lazy and not (name.endswith(".npy") or is_raw):
        raise SceneError(f"{path}: [volume] lazy = true: only .npy and .raw files are memory-mapped "
                         "(zarr stores are always read lazily)")
    if lazy and time is not None:
        raise SceneError(f"{path}: [volume] lazy = true with time: a time step is read into memory")
    if time is not None:
        steps = time_steps(path)
        if steps is None:
            raise SceneError(f"[volume] time: {path.name} is not a time series (a 4-D .npy (t, z, y, x) or "
                             "NIfTI (i, j, k, t) file; or give [volume] paths)")
        if not 0 <= time < steps:
            raise SceneError(f"[volume] time = {time}: {path.name} has {steps} time steps (0..{steps - 1})")
        if name.endswith(".npy"):
            return read_npy_step(path, time), None
        return read_nifti(path, oblique, time)
    if name.endswith(".npy"):
        return read_npy(path, lazy), None
    if is_raw:
        return read_raw(path, shape, dtype, byte_order, lazy), None
    if name.endswith((".nrrd", ".nhdr")):
        return read_nrrd(path, oblique, allow_outside_data)
    if name.endswith((".nii", ".nii.gz")):
        return read_nifti(path, oblique)
    if name.endswith((".tif", ".tiff")):
        return read_tiff(path)
    if name.endswith(".dcm"):
        return read_dicom(path, oblique)
    raise VolumeError(
        f"{path}: unknown volume format (expected .npy, .raw, .nrrd, .nhdr, .nii, .nii.gz, .tif, .tiff, "
        ".dcm or a DICOM folder)"
    )


def carries_orientation(path: Path) -> bool:
    """Whether the file (or folder: a DICOM series) has its own orientation."""
    return Path(path).is_dir() or Path(path).name.lower().endswith((".nrrd", ".nhdr", ".nii", ".nii.gz", ".dcm"))


def time_steps(path: str | Path) -> int | None:
    """Time steps of a 4-D ``.npy`` (t, z, y, x) or NIfTI (i, j, k, t) file, from its header; None for
    any other file (a 3-D volume, another format)."""
    path = Path(path)
    name = path.name.lower()
    if file_kind(path) is not None:
        return None
    if name.endswith(".npy"):
        shape = npy_header(path)[0]
        return int(shape[0]) if len(shape) == 4 else None
    if name.endswith((".nii", ".nii.gz")):
        try:
            import nibabel  # noqa: F401
        except ImportError:
            raise missing_extra(path, "NIfTI", "nibabel") from None
        dim = check_nifti_header(path, series=True)
        if dim[0] >= 4 and dim[4] > 1 and all(d == 1 for d in dim[5: dim[0] + 1]):
            return dim[4]
    return None
