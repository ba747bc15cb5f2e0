"""Reading volumes and writing images.

Volumes: ``.npy`` (pickling disabled), ``.raw`` (+ shape, dtype, byte order
from the scene), and with the ``formats`` extra NRRD (pynrrd), NIfTI
(nibabel), TIFF stacks (tifffile) and DICOM series (pydicom); orientation
handling is described at :func:`orient`.
Images: PNG (8-bit sRGB, straight alpha) and EXR (linear float,
premultiplied) through OpenImageIO, written to a temporary name and renamed,
so a failed write leaves no partial file.
"""

from __future__ import annotations

import bz2
import gzip
import os
import stat
import tempfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from .errors import GlvolError, SceneError, VolumeError

KNOWN_EXTENSIONS = (".npy", ".nrrd", ".nhdr", ".nii", ".nii.gz", ".tif", ".tiff", ".dcm")
RAW_DTYPES = ("uint8", "uint16", "int16", "float32", "float64")
BYTE_ORDERS = ("little", "big")
IMAGE_EXTENSIONS = (".png", ".exr")


def _available_memory() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def _check_allocation(path: Path, shape: tuple[int, ...], itemsize: int) -> int:
    """Bytes of a body of ``shape`` x ``itemsize``; refused above half this machine's memory."""
    nbytes = int(np.prod([int(n) for n in shape], dtype=object)) * itemsize
    limit = _available_memory() // 2
    if nbytes > limit:
        raise VolumeError(
            f"{path}: header claims {nbytes / 2**30:.1f} GiB of voxels (shape {list(shape)}), "
            f"more than half the memory of this machine ({limit / 2**30:.1f} GiB)"
        )
    return nbytes


# Deflate (gzip, zlib) expands at most 1032:1 (a 258-byte match per 2 bits
# in the best case), so a gzip body of n bytes decodes to at most 1032 n.
DEFLATE_MAX_RATIO = 1032


def _check_compressed(path: Path, nbytes: int, compressed: int, what: str = "gzip data") -> None:
    if nbytes > DEFLATE_MAX_RATIO * compressed:
        raise VolumeError(
            f"{path}: header declares {nbytes} bytes of voxels, but {compressed} bytes of {what} decode "
            f"to at most {DEFLATE_MAX_RATIO * compressed} (deflate's 1032:1 limit): the file is truncated or forged"
        )


def _check_dims(path: Path, field: str, dims: Any) -> tuple[int, ...]:
    return _check_dims_from(path, field, dims, 0)


def _check_dims_from(path: Path, field: str, dims: Any, first_index: int) -> tuple[int, ...]:
    """Every size a header declares must be an integer >= 1 (``field[i]`` numbered from ``first_index``)."""
    values = [int(d) for d in np.asarray(dims).ravel()]
    for index, d in enumerate(values):
        if d < 1:
            raise VolumeError(f"{path}: {field}[{index + first_index}] = {d}: expected a size >= 1")
    return tuple(values)


def _check_spacing(path: Path, field: str, values: Any, first_index: int = 0) -> None:
    """Voxel sizes must be finite and > 0 (``field[i]`` numbered from ``first_index``)."""
    arr = np.asarray(values, dtype=np.float64).ravel()
    for index, s in enumerate(arr):
        if not (np.isfinite(s) and s > 0):
            raise VolumeError(f"{path}: {field}[{index + first_index}] = {s}: expected a finite number > 0")


def read_options_from_table(table: Any) -> dict[str, Any]:
    """Reader options from a scene ``[volume]`` table (only ``.raw`` has any)."""
    options: dict[str, Any] = {}
    if table.has("shape"):
        shape = table.array("shape")
        if len(shape) != 3 or not all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape):
            raise SceneError(f"[volume] shape: expected 3 integers > 0 as [nz, ny, nx], got {shape!r}")
        options["shape"] = tuple(shape)
    if table.has("dtype"):
        dtype = table.string("dtype")
        if dtype not in RAW_DTYPES:
            raise SceneError(f"[volume] dtype: expected one of {', '.join(RAW_DTYPES)}, got {dtype!r}")
        options["dtype"] = dtype
    if table.has("byte_order"):
        order = table.string("byte_order")
        if order not in BYTE_ORDERS:
            raise SceneError(f"[volume] byte_order: expected 'little' or 'big', got {order!r}")
        options["byte_order"] = order
    if table.has("oblique"):
        policy = table.string("oblique")
        if policy not in OBLIQUE_POLICIES:
            raise SceneError(f"[volume] oblique: expected 'error' or 'nearest', got {policy!r}")
        options["oblique"] = policy
    if table.has("allow_outside_data"):
        options["allow_outside_data"] = table.boolean("allow_outside_data")
    if table.has("lazy"):
        options["lazy"] = table.boolean("lazy")
    return options


def file_kind(path: Path) -> str | None:
    """What a non-regular ``path`` is ("a folder", "a character device", ...), or None for a regular file."""
    if "\0" in str(path):
        return "not a file name (it contains a NUL character)"
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "not found"
    except OSError as exc:
        return f"not readable ({exc.strerror or exc})"
    for test, kind in ((stat.S_ISREG, None), (stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a named pipe"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a regular file"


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
    (:func:`_check_allocation`, :func:`_check_compressed`).

    Returns
    -------
    data : ndarray, shape (nz, ny, nx)
    spacing : (sx, sy, sz) from the file's header, or None if the format has none.
    """
    from . import stores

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
        return _read_dicom(path, oblique)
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
            return _read_npy_step(path, time), None
        return _read_nifti(path, oblique, time)
    if name.endswith(".npy"):
        return _read_npy(path, lazy), None
    if is_raw:
        return _read_raw(path, shape, dtype, byte_order, lazy), None
    if name.endswith((".nrrd", ".nhdr")):
        return _read_nrrd(path, oblique, allow_outside_data)
    if name.endswith((".nii", ".nii.gz")):
        return _read_nifti(path, oblique)
    if name.endswith((".tif", ".tiff")):
        return _read_tiff(path)
    if name.endswith(".dcm"):
        return _read_dicom(path, oblique)
    raise VolumeError(
        f"{path}: unknown volume format (expected .npy, .raw, .nrrd, .nhdr, .nii, .nii.gz, .tif, .tiff, "
        ".dcm or a DICOM folder)"
    )




def carries_orientation(path: Path) -> bool:
    """Whether the file (or folder: a DICOM series) has its own orientation."""
    return Path(path).is_dir() or Path(path).name.lower().endswith((".nrrd", ".nhdr", ".nii", ".nii.gz", ".dcm"))


def npy_header(path: Path) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """``(shape, fortran_order, dtype, data offset)`` of an ``.npy`` file, read without its body."""
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise VolumeError(f"{path}: unsupported .npy version {version}")
            offset = fh.tell()
    except VolumeError:
        raise
    except Exception as exc:
        raise VolumeError(f"{path}: not a valid .npy file ({exc})") from None
    return shape, fortran, dtype, offset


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
            raise _missing_extra(path, "NIfTI", "nibabel") from None
        dim = _check_nifti_header(path, series=True)
        if dim[0] >= 4 and dim[4] > 1 and all(d == 1 for d in dim[5: dim[0] + 1]):
            return dim[4]
    return None


def _read_npy_step(path: Path, time: int) -> np.ndarray:
    """Step ``time`` of a 4-D ``.npy`` (t, z, y, x): only that step is read (memory-mapped)."""
    shape, _, dtype, offset = npy_header(path)
    if dtype.hasobject:
        raise VolumeError(f"{path}: .npy holds Python objects (dtype {dtype}); pickled data is refused")
    _check_allocation(path, shape[1:], dtype.itemsize)
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if path.stat().st_size < offset + nbytes:
        raise VolumeError(f"{path}: truncated .npy: header says {nbytes} bytes of data, file has "
                          f"{path.stat().st_size - offset}")
    try:
        series = np.load(path, mmap_mode="r", allow_pickle=False)
        return np.ascontiguousarray(series[time])
    except Exception as exc:
        raise VolumeError(f"{path}: cannot read .npy ({exc})") from None


def _read_npy(path: Path, lazy: bool = False) -> np.ndarray:
    shape, _, dtype, offset = npy_header(path)
    if dtype.hasobject:
        raise VolumeError(f"{path}: .npy holds Python objects (dtype {dtype}); pickled data is refused")
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize if lazy else \
        _check_allocation(path, shape, dtype.itemsize)
    if path.stat().st_size < offset + nbytes:
        raise VolumeError(
            f"{path}: truncated .npy: header says {nbytes} bytes of data, file has "
            f"{path.stat().st_size - offset}"
        )
    if lazy:
        from . import stores

        return stores.open_npy(path)
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:
        raise VolumeError(f"{path}: cannot read .npy ({exc})") from None


def _read_raw(path: Path, shape: tuple[int, int, int] | None, dtype: str | None, byte_order: str,
              lazy: bool = False) -> np.ndarray:
    if shape is None or dtype is None:
        raise SceneError(f"{path}: a .raw volume needs [volume] shape = [nz, ny, nx] and dtype")
    if lazy:
        from . import stores

        return stores.open_raw(path, shape, dtype, byte_order)
    dt = np.dtype(dtype).newbyteorder("<" if byte_order == "little" else ">")
    nbytes = _check_allocation(path, shape, dt.itemsize)
    size = path.stat().st_size
    if size != nbytes:
        raise VolumeError(
            f"{path}: file has {size} bytes, shape {list(shape)} x {dtype} needs {nbytes}"
        )
    data = np.fromfile(path, dtype=dt).reshape(shape)
    return data.astype(dt.newbyteorder("="))


def _missing_extra(path: Path, fmt: str, module: str) -> GlvolError:
    return VolumeError(
        f"{path}: reading {fmt} needs the Python package {module}, part of the 'formats' extra: "
        f"pip install 'glvol[formats]'"
    )


# --------------------------------------------------------------------------- orientation
#
# World axes for medical formats are RAS+ (x to the patient's right... more
# precisely x increases towards Right, y towards Anterior, z towards
# Superior), the NIfTI convention; NRRD files in an LPS/LAS space and DICOM
# (always LPS) are converted.  The volume box is axis-aligned and centred
# (SPEC), so a file's orientation is applied by flipping and transposing
# the voxel array until index i runs along +x, j along +y and k along +z;
# the file's origin is dropped.  An *oblique* orientation (an index axis
# more than OBLIQUE_DEGREES from every world axis) cannot be represented
# that way: it is an error unless the scene says ``[volume] oblique =
# "nearest"``, which renders it in the nearest axis-aligned orientation
# (the rotation is dropped, the voxel sizes kept).

OBLIQUE_DEGREES = 0.01
OBLIQUE_POLICIES = ("error", "nearest")
_LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])
_SPACES = {  # NRRD space -> matrix taking its coordinates to RAS
    "right-anterior-superior": np.eye(3), "ras": np.eye(3),
    "left-anterior-superior": np.diag([-1.0, 1.0, 1.0]), "las": np.diag([-1.0, 1.0, 1.0]),
    "left-posterior-superior": _LPS_TO_RAS, "lps": _LPS_TO_RAS,
    "scanner-xyz": np.eye(3), "3d-right-handed": np.eye(3),
}


def orient(
    data_ijk: np.ndarray, axes: np.ndarray, where: str, oblique: str = "error"
) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Bring a volume indexed ``[i, j, k]`` to glvol's ``data[z, y, x]``.

    Parameters
    ----------
    data_ijk : (ni, nj, nk) array
        Voxels in the file's index order.
    axes : (3, 3) array
        Column ``n`` is the world (RAS) vector of one step along index ``n``
        (the affine's 3x3 part); its length is the voxel size.
    oblique : {"error", "nearest"}
        What to do when an axis is more than :data:`OBLIQUE_DEGREES` off
        the nearest world axis.

    Returns ``(data[z, y, x], (sx, sy, sz))``.
    """
    axes = np.asarray(axes, dtype=np.float64)
    if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
        raise VolumeError(f"{where}: orientation must be a finite 3x3 matrix, got {axes.tolist()}")
    sizes = np.linalg.norm(axes, axis=0)
    if not np.all(sizes > 0):
        raise VolumeError(f"{where}: voxel size 0 along index axis {int(np.argmin(sizes))} (axes {axes.tolist()})")
    unit = axes / sizes
    # Nearest world axis of each index axis: largest |component| first.
    world_of = [-1, -1, -1]
    free_w, free_n = [0, 1, 2], [0, 1, 2]
    for _ in range(3):
        w, n = max(((w, n) for w in free_w for n in free_n), key=lambda wn: abs(unit[wn[0], wn[1]]))
        world_of[n] = w
        free_w.remove(w)
        free_n.remove(n)
    cosines = np.array([abs(unit[world_of[n], n]) for n in range(3)])
    degrees = float(np.degrees(np.arccos(np.clip(cosines.min(), -1.0, 1.0))))
    if degrees > OBLIQUE_DEGREES and oblique != "nearest":
        n = int(np.argmin(cosines))
        raise VolumeError(
            f"{where}: oblique orientation: index axis {n} is {degrees:.3g} degrees from the nearest "
            "world axis; set [volume] oblique = \"nearest\" to render it axis-aligned (rotation dropped)"
        )
    data = data_ijk
    for n in range(3):
        if unit[world_of[n], n] < 0:
            data = np.flip(data, axis=n)
    index_of = [world_of.index(w) for w in range(3)]  # index axis along world x, y, z
    data = np.transpose(data, (index_of[2], index_of[1], index_of[0]))  # -> [z, y, x]
    spacing = tuple(float(sizes[index_of[w]]) for w in range(3))
    return np.ascontiguousarray(data), spacing  # type: ignore[return-value]


def _native(data: np.ndarray, where: str) -> np.ndarray:
    """Native byte order, and integer types glvol cannot store mapped without loss."""
    data = np.asarray(data)
    if data.dtype.byteorder not in ("=", "|"):
        data = data.astype(data.dtype.newbyteorder("="))
    kind, dt = data.dtype.kind, data.dtype
    if dt in (np.uint8, np.uint16, np.int16, np.float32, np.float64):
        return data
    if kind == "b":
        return data.astype(np.uint8)
    if kind in "iu":
        lo, hi = (int(data.min()), int(data.max())) if data.size else (0, 0)
        for target in (np.uint8, np.int16, np.uint16):
            info = np.iinfo(target)
            if info.min <= lo and hi <= info.max:
                return data.astype(target)
        if max(abs(lo), abs(hi)) <= 2**24:
            return data.astype(np.float32)
        raise VolumeError(f"{where}: {dt} values in [{lo}, {hi}] do not fit uint16/int16 or float32 exactly")
    if kind == "f":
        return data.astype(np.float32)
    raise VolumeError(f"{where}: voxel type {dt} is not supported (expected integers or floats)")


def _spatial(data: np.ndarray, where: str) -> np.ndarray:
    """Drop trailing axes of length 1; anything but 3-D is an error."""
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise VolumeError(f"{where}: expected a 3-D volume, got shape {list(data.shape)}")
    if 0 in data.shape:
        raise VolumeError(f"{where}: the volume is empty (shape {list(data.shape)})")
    return data


# --------------------------------------------------------------------------- NRRD


def _read_nrrd(
    path: Path, oblique: str, allow_outside_data: bool = False
) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """NRRD via pynrrd: ``space directions`` (or ``spacings``) and ``space``.

    Without ``space directions`` the axes are taken as x, y, z with the
    ``spacings`` (or 1); with them, a named anatomical ``space`` (RAS, LAS,
    LPS) is converted to RAS and the directions are applied by
    :func:`orient`.  The header is read first: ``sizes`` x ``type`` is
    checked against memory (and the file's size) before the body is read,
    and a compressed body is decoded no further than that size.
    """
    try:
        import nrrd
        from nrrd.reader import _determine_datatype
    except ImportError:
        raise _missing_extra(path, "NRRD", "pynrrd") from None
    try:
        with open(path, "rb") as fh:
            header = nrrd.read_header(fh)
            if int(header.get("dimension", 0)) != 3:
                raise VolumeError(
                    f"{path}: expected a 3-D scalar NRRD, got dimension {header.get('dimension')} "
                    f"(sizes {np.asarray(header.get('sizes', [])).tolist()})"
                )
            sizes = _check_dims(path, "sizes", header["sizes"])
            if len(sizes) != 3:
                raise VolumeError(f"{path}: sizes: expected 3 sizes for dimension 3, got {list(sizes)}")
            dtype = _determine_datatype(header)
            nbytes = _check_allocation(path, sizes, dtype.itemsize)
            body = _nrrd_body(path, header, fh, nbytes, allow_outside_data)
        data = np.frombuffer(body, dtype=dtype).reshape(sizes[::-1]).transpose(2, 1, 0)  # data[i, j, k]
    except VolumeError:
        raise
    except Exception as exc:
        raise VolumeError(f"{path}: malformed NRRD ({' '.join(str(exc).split())})") from None
    data = _native(data, str(path))
    directions = header.get("space directions")
    if directions is not None:
        if oblique not in OBLIQUE_POLICIES:
            raise SceneError(f"{path}: oblique: expected 'error' or 'nearest', got {oblique!r}")
        dirs = np.asarray(directions, dtype=np.float64)
        if dirs.shape != (3, 3) or not np.all(np.isfinite(dirs)):
            raise VolumeError(f"{path}: space directions: expected 3 vectors of 3 numbers, got {dirs.tolist()}")
        for index, vector in enumerate(dirs):
            if not np.any(vector):
                raise VolumeError(f"{path}: space directions[{index}] is the zero vector (voxel size 0)")
        space = str(header.get("space", "")).lower()
        to_ras = _SPACES.get(space, np.eye(3))
        if header.get("space dimension", 3) != 3:
            raise VolumeError(f"{path}: space dimension {header.get('space dimension')}: expected 3")
        return orient(data, to_ras @ dirs.T, str(path), oblique)
    if oblique != "error":
        raise SceneError(f"{path}: [volume] oblique applies only to files with an orientation")
    spacing = (1.0, 1.0, 1.0)
    if "spacings" in header:
        spacings = np.asarray(header["spacings"], dtype=np.float64)
        if spacings.shape != (3,):
            raise VolumeError(f"{path}: spacings: expected 3 numbers > 0, got {spacings.tolist()}")
        _check_spacing(path, "spacings", spacings)
        spacing = tuple(float(s) for s in spacings)
    return np.ascontiguousarray(data.transpose(2, 1, 0)), spacing  # type: ignore[return-value]


_READ_CHUNK = 1 << 20


def _nrrd_body(path: Path, header: dict, fh: Any, nbytes: int, allow_outside_data: bool) -> bytes:
    """Exactly ``nbytes`` of a NRRD body (attached after the header, or a detached data file)."""
    data_name = header.get("datafile", header.get("data file"))
    data_fh = fh
    if data_name is not None:
        data_name = str(data_name)
        if data_name.upper().startswith("LIST") or "%" in data_name:
            raise VolumeError(f"{path}: data file {data_name!r}: lists and patterns of data files are not supported")
        folder = os.path.realpath(path.parent)
        data_path = Path(os.path.realpath(os.path.join(folder, data_name)))
        if os.path.commonpath([folder, str(data_path)]) != folder and not allow_outside_data:
            raise VolumeError(
                f"{path}: data file {data_name!r} is outside the header's folder {folder}; "
                "set [volume] allow_outside_data = true to read it"
            )
        kind = file_kind(data_path)
        if kind is not None:
            raise VolumeError(f"{path}: data file {data_name!r}: {data_path} is {kind}")
        data_fh = open(data_path, "rb")
    try:
        return _nrrd_decode(path, header, data_fh, nbytes)
    finally:
        if data_fh is not fh:
            data_fh.close()


def _nrrd_decode(path: Path, header: dict, fh: Any, nbytes: int) -> bytes:
    line_skip = int(header.get("lineskip", header.get("line skip", 0)))
    byte_skip = int(header.get("byteskip", header.get("byte skip", 0)))
    if line_skip < 0:
        raise VolumeError(f"{path}: line skip = {line_skip}: expected >= 0")
    if byte_skip < -1:
        raise VolumeError(f"{path}: byte skip = {byte_skip}: expected >= -1")
    for _ in range(line_skip):
        fh.readline(1 << 16)
    encoding = str(header.get("encoding", "")).lower()
    size = os.fstat(fh.fileno()).st_size
    if encoding == "raw":
        start = size - nbytes if byte_skip == -1 else fh.tell() + byte_skip
        if start < 0 or size - start != nbytes:
            raise VolumeError(
                f"{path}: {'truncated NRRD' if start < 0 or size - start < nbytes else 'NRRD with extra data'}: "
                f"sizes x type declare {nbytes} bytes, the data file has {max(size - max(start, 0), 0)} "
                "after the header"
            )
        fh.seek(start)
        return fh.read(nbytes)
    if encoding in ("gzip", "gz", "bzip2", "bz2"):
        compressed = size - fh.tell()
        skip = 0 if byte_skip == -1 else byte_skip
        if encoding in ("gzip", "gz"):
            _check_compressed(path, nbytes + skip, compressed)
            decoder: Any = zlib.decompressobj(zlib.MAX_WBITS | 32)  # gzip or zlib header
        else:
            decoder = bz2.BZ2Decompressor()
        want = nbytes + skip
        out = bytearray()
        pending = b""
        while len(out) < want:
            if not pending:
                pending = fh.read(_READ_CHUNK)
                if not pending:
                    break
            if encoding in ("gzip", "gz"):
                out += decoder.decompress(pending, want - len(out))
                pending = decoder.unconsumed_tail
                if decoder.eof and not pending and decoder.unused_data:
                    break
            else:
                out += decoder.decompress(pending, want - len(out))
                pending = b""
                if decoder.eof:
                    break
        if len(out) < want:
            raise VolumeError(
                f"{path}: truncated NRRD: sizes x type declare {nbytes} bytes, the {encoding} data decodes to "
                f"{max(len(out) - skip, 0)}"
            )
        if not decoder.eof:  # one byte more than declared is enough to refuse (decoding stops here)
            more = pending or fh.read(_READ_CHUNK)
            if more and decoder.decompress(more, 1):
                raise VolumeError(
                    f"{path}: NRRD with extra data: the {encoding} data decodes to more than the {nbytes} bytes "
                    "sizes x type declare"
                )
        return bytes(out[skip:want])
    if encoding in ("ascii", "text", "txt"):
        if size > 64 * nbytes + (1 << 20):  # a number is at most ~25 characters; refuse a text bomb
            raise VolumeError(f"{path}: ascii data of {size} bytes for {nbytes} bytes of voxels")
        from nrrd.reader import _determine_datatype

        dtype = _determine_datatype(header)
        values = np.array(fh.read().split(), dtype=np.float64)
        if values.size != nbytes // dtype.itemsize:
            raise VolumeError(
                f"{path}: ascii data holds {values.size} numbers, sizes declare {nbytes // dtype.itemsize}"
            )
        return values.astype(dtype).tobytes()
    raise VolumeError(f"{path}: encoding {encoding!r} is not supported (raw, gzip, bzip2, ascii)")


# --------------------------------------------------------------------------- NIfTI


def _check_nifti_header(path: Path, series: bool = False) -> list[int]:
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
    shape = _check_dims_from(path, "dim", dim[1: dim[0] + 1], first_index=1)
    itemsize = header.get_data_dtype().itemsize
    nbytes = _check_allocation(path, shape[:3] if series else shape, itemsize)
    nbytes = int(np.prod(shape, dtype=object)) * itemsize
    size = path.stat().st_size
    offset = int(header.get_data_offset())
    if compressed:
        _check_compressed(path, nbytes, size)
    elif size < offset + nbytes:
        raise VolumeError(
            f"{path}: truncated NIfTI: dim x datatype declare {nbytes} bytes at offset {offset}, "
            f"the file has {max(size - offset, 0)}"
        )
    if int(header["sform_code"]) <= 0:  # qform and "method 1" take the voxel sizes from pixdim
        _check_spacing(path, "pixdim", np.asarray(header["pixdim"])[1:4], first_index=1)
    else:
        sform = np.array([header["srow_x"], header["srow_y"], header["srow_z"]], dtype=np.float64)
        if not np.all(np.isfinite(sform)):
            raise VolumeError(f"{path}: srow_x/y/z: expected finite numbers, got {sform.tolist()}")
    for field in ("scl_slope", "scl_inter"):
        value = float(header[field])
        if np.isinf(value):
            raise VolumeError(f"{path}: {field} = {value}: expected a finite number (or NaN/0 for none)")
    return dim


def _read_nifti(path: Path, oblique: str,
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
        raise _missing_extra(path, "NIfTI", "nibabel") from None
    try:
        dim = _check_nifti_header(path, series=time is not None)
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
    raw = _spatial(raw, str(path))
    return orient(_native(raw, str(path)), np.asarray(affine)[:3, :3], str(path), oblique)


# --------------------------------------------------------------------------- TIFF


def _read_tiff(path: Path) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """A multi-page greyscale TIFF stack via tifffile: page = z slice.

    Page row 0 is the top of the image, so rows are flipped to make ``j``
    run upwards (+y): seen from +z with +y up, each page looks as it does
    in an image viewer.  Spacing: x/y from the resolution tags (their
    inverse), z from ImageJ's ``spacing``; 1 where missing.
    """
    try:
        import tifffile
    except ImportError:
        raise _missing_extra(path, "TIFF", "tifffile") from None
    try:
        with tifffile.TiffFile(str(path)) as tif:
            series = tif.series[0]
            _check_allocation(path, tuple(series.shape), np.dtype(series.dtype).itemsize)
            data = series.asarray()
            axes = series.axes
            page = tif.pages[0]
            sx = sy = 1.0
            for tag_name, store in (("XResolution", "x"), ("YResolution", "y")):
                tag = page.tags.get(tag_name)
                if tag is not None:
                    num, den = tag.value
                    if not (num > 0 and den > 0):
                        raise VolumeError(f"{path}: {tag_name} = {num}/{den}: expected a resolution > 0")
                    if (num, den) != (1, 1):
                        if store == "x":
                            sx = den / num
                        else:
                            sy = den / num
            sz = 1.0
            meta = tif.imagej_metadata or {}
            if "spacing" in meta:
                sz = float(meta["spacing"])
    except VolumeError:
        raise
    except Exception as exc:
        raise VolumeError(f"{path}: malformed TIFF ({' '.join(str(exc).split())})") from None
    keep = [i for i, a in enumerate(axes) if data.shape[i] != 1 or a in "YX"]
    data = data.reshape([data.shape[i] for i in keep])
    axes = "".join(axes[i] for i in keep)
    if data.ndim != 3 or axes[-2:] != "YX" or "S" in axes:
        raise VolumeError(
            f"{path}: expected a stack of greyscale pages (axes ZYX), got axes {axes} shape {list(data.shape)}"
        )
    if not (np.isfinite(sz) and sz > 0):
        raise VolumeError(f"{path}: ImageJ spacing must be a number > 0, got {sz}")
    data = _native(data, str(path))[:, ::-1, :]
    return np.ascontiguousarray(data), (float(sx), float(sy), float(sz))


# --------------------------------------------------------------------------- DICOM


def _read_dicom(path: Path, oblique: str) -> tuple[np.ndarray, tuple[float, float, float] | None]:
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
        raise _missing_extra(path, "DICOM", "pydicom") from None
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
    _check_spacing(first_file, "PixelSpacing", pixel_spacing)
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
        _check_spacing(first_file, key, [dz])
    values = np.stack([s[1] for s in slices])  # [k, j, i]
    if integer_rescale and values.min() >= -32768 and values.max() <= 32767:
        values = values.astype(np.int16)
    else:
        values = values.astype(np.float32)
    # PixelSpacing = (between rows, between columns): i steps along row_dir
    # by the column spacing, j along col_dir by the row spacing.
    axes = np.column_stack([row_dir * pixel_spacing[1], col_dir * pixel_spacing[0], normal * dz])
    return orient(values.transpose(2, 1, 0), _LPS_TO_RAS @ axes, str(path), oblique)


# --------------------------------------------------------------------------- images


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve (IEC 61966-2-1) on linear values in [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def to_png_pixels(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied linear RGBA -> 8-bit sRGB RGBA with straight alpha (uint8)."""
    rgb, alpha = rgba[..., :3].astype(np.float64), rgba[..., 3:4].astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        straight = np.where(alpha > 0, rgb / np.maximum(alpha, 1e-12), 0.0)
    out = np.concatenate([linear_to_srgb(straight), np.clip(alpha, 0, 1)], axis=-1)
    return np.round(out * 255.0).astype(np.uint8)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Temporary files are ``.glvol-XXXXXXXX<suffix>`` in the output's folder:
# short (19 bytes for .png/.exr), so an output name up to NAME_MAX (255
# bytes) still works, and on the same file system, so the rename is atomic.
TEMP_PREFIX = ".glvol-"
_live_temps: set[str] = set()  # temporaries not yet renamed or removed, for signal handlers


def remove_temporaries() -> None:
    """Remove every temporary output file this process still has (for SIGTERM/SIGINT handlers)."""
    for tmp in list(_live_temps):
        try:
            os.unlink(tmp)
        except OSError:
            pass
        _live_temps.discard(tmp)


def _output_folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def check_output_path(path: str | Path) -> None:
    """Refuse an output that cannot be written before anything is rendered.

    The folder must exist and be writable, and the name must not be a
    folder or a non-regular file; errors name ``path`` as given.
    """
    path = Path(path)
    folder = _output_folder(path)
    if not folder.is_dir():
        raise GlvolError(f"{path}: output folder {folder} does not exist")
    if len(os.fsencode(path.name)) > _name_max(folder):
        raise GlvolError(f"{path}: file name is {len(os.fsencode(path.name))} bytes, "
                         f"longer than this file system allows ({_name_max(folder)})")
    if os.path.lexists(path):
        if path.is_dir():
            raise GlvolError(f"{path}: output is a folder")
        if path.exists() and not path.is_file():
            raise GlvolError(f"{path}: output exists and is not a regular file")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise GlvolError(f"{path}: output folder {folder} is not writable")


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def check_distinct_outputs(paths: list[tuple[str, Path]]) -> None:
    """Refuse two outputs that name one file (same path, a symlink to it, a
    relative spelling, a hard link); ``paths`` are ``(flag, path)`` pairs."""
    seen: list[tuple[str, Path, str]] = []
    for flag, path in paths:
        real = os.path.realpath(path)
        for other_flag, other, other_real in seen:
            same = real == other_real
            if not same and os.path.exists(real) and os.path.exists(other_real):
                same = os.path.samefile(real, other_real)
            if same:
                raise GlvolError(f"{path}: {flag} and {other_flag} name the same file ({other}); "
                                 "give each output its own file")
        seen.append((flag, Path(path), real))


def _encode(pixels: np.ndarray, channel_names: list[str] | None, tmp: str, path: Path) -> None:
    import OpenImageIO as oiio

    if pixels.ndim == 2:
        pixels = pixels[..., None]
    height, width, channels = pixels.shape
    fmt = oiio.UINT8 if pixels.dtype == np.uint8 else oiio.FLOAT
    spec = oiio.ImageSpec(width, height, channels, fmt)
    if channel_names:
        spec.channelnames = tuple(channel_names)
    if channels == 4:
        spec.alpha_channel = 3
        if fmt == oiio.UINT8:  # we hand PNG straight alpha; OIIO must not divide again
            spec.attribute("oiio:UnassociatedAlpha", 1)

    def failed(detail: str) -> GlvolError:  # OIIO's message names the temporary: name the output
        return GlvolError(f"{path}: cannot write image ({' '.join(detail.replace(tmp, str(path)).split())})")

    out = oiio.ImageOutput.create(tmp)
    if out is None or not out.open(tmp, spec):
        raise failed(oiio.geterror())
    ok = out.write_image(np.ascontiguousarray(pixels))
    out.close()
    if not ok:
        raise failed(out.geterror())


class StagedOutputs:
    """Outputs written to temporaries first and renamed only when all succeeded.

    ``add`` encodes one image into a short hidden temporary in its output's
    folder; ``commit`` renames every temporary onto its output; leaving the
    ``with`` block without ``commit`` (an error, a signal turned into an
    exception) removes them, so no output is replaced or half-written.
    """

    def __init__(self) -> None:
        self._staged: list[tuple[str, Path]] = []

    def __enter__(self) -> StagedOutputs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()

    def add(self, path: str | Path, pixels: np.ndarray, channel_names: list[str] | None = None) -> None:
        path = Path(path)
        check_output_path(path)
        folder = _output_folder(path)
        try:
            fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=path.suffix.lower(), dir=folder)
        except OSError as exc:
            raise GlvolError(f"{path}: cannot write to folder {folder} ({exc.strerror or exc})") from None
        _live_temps.add(tmp)
        self._staged.append((tmp, path))
        os.close(fd)
        _encode(pixels, channel_names, tmp, path)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; an output file gets the usual mode

    def commit(self) -> None:
        """Rename every staged temporary onto its output (each rename is atomic)."""
        for tmp, path in self._staged:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise GlvolError(f"{path}: cannot write image ({exc.strerror or exc})") from None
            _live_temps.discard(tmp)
        self._staged.clear()

    def discard(self) -> None:
        for tmp, _ in self._staged:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            _live_temps.discard(tmp)
        self._staged.clear()


def _atomic_write(path: Path, pixels: np.ndarray, channel_names: list[str] | None = None) -> None:
    with StagedOutputs() as staged:
        staged.add(path, pixels, channel_names)
        staged.commit()


def image_pixels(path: str | Path, rgba: np.ndarray) -> tuple[np.ndarray, list[str] | None]:
    """What :func:`write_image` stores for ``path``: PNG 8-bit sRGB pixels or EXR float RGBA."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return to_png_pixels(rgba), None
    if suffix == ".exr":
        return rgba.astype(np.float32), ["R", "G", "B", "A"]
    raise GlvolError(f"{path}: output must end in .png or .exr")


def write_image(path: str | Path, rgba: np.ndarray) -> None:
    """Write a rendered image.

    ``.png``: 8-bit sRGB, alpha straight (opaque if the scene had a
    background, since it is then already composited).  ``.exr``: linear
    float32 premultiplied RGBA, as rendered.
    """
    _atomic_write(Path(path), *image_pixels(path, rgba))


def write_png8(path: str | Path, pixels: np.ndarray) -> None:
    """Write (H, W, 3 or 4) uint8 pixels, row 0 at the top, as a PNG (e.g. a window's pixels)."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise GlvolError(f"{path}: expected a .png file name")
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
        raise GlvolError(f"{path}: expected (H, W, 3|4) uint8 pixels, got {pixels.dtype} {pixels.shape}")
    _atomic_write(path, pixels)


def write_depth(path: str | Path, depth: np.ndarray) -> None:
    """Write a depth image as a one-channel float EXR (channel ``Z``; +inf where no hit)."""
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise GlvolError(f"{path}: depth output must be an .exr file")
    _atomic_write(path, depth.astype(np.float32), ["Z"])


def write_normals(path: str | Path, normal: np.ndarray) -> None:
    """Write an (H, W, 3) normal image as a float EXR (channels X, Y, Z; 0 where no hit)."""
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise GlvolError(f"{path}: normal output must be an .exr file")
    _atomic_write(path, normal.astype(np.float32), ["X", "Y", "Z"])


def read_image(path: str | Path) -> np.ndarray:
    """Read an image back as float32 (H, W, C), channel values as stored
    (PNG alpha stays straight, not premultiplied on read)."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise GlvolError(f"{path}: cannot read image ({oiio.geterror()})")
    try:
        pixels = inp.read_image(oiio.FLOAT)
    finally:
        inp.close()
    return np.asarray(pixels, dtype=np.float32)
