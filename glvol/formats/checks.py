"""What every reader checks: sizes a header declares before anything is
allocated, what a file is, and voxel arrays glvol can store (native byte
order, a supported type, three axes)."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GlvolError, VolumeError


def available_memory() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def check_allocation(path: Path, shape: tuple[int, ...], itemsize: int) -> int:
    """Bytes of a body of ``shape`` x ``itemsize``; refused above half this machine's memory."""
    nbytes = int(np.prod([int(n) for n in shape], dtype=object)) * itemsize
    limit = available_memory() // 2
    if nbytes > limit:
        raise VolumeError(
            f"{path}: header claims {nbytes / 2**30:.1f} GiB of voxels (shape {list(shape)}), "
            f"more than half the memory of this machine ({limit / 2**30:.1f} GiB)"
        )
    return nbytes


# Deflate (gzip, zlib) expands at most 1032:1 (a 258-byte match per 2 bits
# in the best case), so a gzip body of n bytes decodes to at most 1032 n.
DEFLATE_MAX_RATIO = 1032


def check_compressed(path: Path, nbytes: int, compressed: int, what: str = "gzip data") -> None:
    if nbytes > DEFLATE_MAX_RATIO * compressed:
        raise VolumeError(
            f"{path}: header declares {nbytes} bytes of voxels, but {compressed} bytes of {what} decode "
            f"to at most {DEFLATE_MAX_RATIO * compressed} (deflate's 1032:1 limit): the file is truncated or forged"
        )


def check_dims(path: Path, field: str, dims: Any) -> tuple[int, ...]:
    return check_dims_from(path, field, dims, 0)


def check_dims_from(path: Path, field: str, dims: Any, first_index: int) -> tuple[int, ...]:
    """Every size a header declares must be an integer >= 1 (``field[i]`` numbered from ``first_index``)."""
    values = [int(d) for d in np.asarray(dims).ravel()]
    for index, d in enumerate(values):
        if d < 1:
            raise VolumeError(f"{path}: {field}[{index + first_index}] = {d}: expected a size >= 1")
    return tuple(values)


def check_spacing(path: Path, field: str, values: Any, first_index: int = 0) -> None:
    """Voxel sizes must be finite and > 0 (``field[i]`` numbered from ``first_index``)."""
    arr = np.asarray(values, dtype=np.float64).ravel()
    for index, s in enumerate(arr):
        if not (np.isfinite(s) and s > 0):
            raise VolumeError(f"{path}: {field}[{index + first_index}] = {s}: expected a finite number > 0")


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


def missing_extra(path: Path, fmt: str, module: str) -> GlvolError:
    return VolumeError(
        f"{path}: reading {fmt} needs the Python package {module}, part of the 'formats' extra: "
        f"pip install 'glvol[formats]'"
    )


def native_voxels(data: np.ndarray, where: str) -> np.ndarray:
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


def spatial_3d(data: np.ndarray, where: str) -> np.ndarray:
    """Drop trailing axes of length 1; anything but 3-D is an error."""
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise VolumeError(f"{where}: expected a 3-D volume, got shape {list(data.shape)}")
    if 0 in data.shape:
        raise VolumeError(f"{where}: the volume is empty (shape {list(data.shape)})")
    return data
