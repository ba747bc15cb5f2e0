"""``.npy`` (pickling disabled) and ``.raw`` files: read whole, one time step,
or memory-mapped (``lazy``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import SceneError, VolumeError
from .checks import check_allocation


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


def read_npy_step(path: Path, time: int) -> np.ndarray:
    """Step ``time`` of a 4-D ``.npy`` (t, z, y, x): only that step is read (memory-mapped)."""
    shape, _, dtype, offset = npy_header(path)
    if dtype.hasobject:
        raise VolumeError(f"{path}: .npy holds Python objects (dtype {dtype}); pickled data is refused")
    check_allocation(path, shape[1:], dtype.itemsize)
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if path.stat().st_size < offset + nbytes:
        raise VolumeError(f"{path}: truncated .npy: header says {nbytes} bytes of data, file has "
                          f"{path.stat().st_size - offset}")
    try:
        series = np.load(path, mmap_mode="r", allow_pickle=False)
        return np.ascontiguousarray(series[time])
    except Exception as exc:
        raise VolumeError(f"{path}: cannot read .npy ({exc})") from None


def read_npy(path: Path, lazy: bool = False) -> np.ndarray:
    shape, _, dtype, offset = npy_header(path)
    if dtype.hasobject:
        raise VolumeError(f"{path}: .npy holds Python objects (dtype {dtype}); pickled data is refused")
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize if lazy else \
        check_allocation(path, shape, dtype.itemsize)
    if path.stat().st_size < offset + nbytes:
        raise VolumeError(
            f"{path}: truncated .npy: header says {nbytes} bytes of data, file has "
            f"{path.stat().st_size - offset}"
        )
    if lazy:
        from .. import stores

        return stores.open_npy(path)
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:
        raise VolumeError(f"{path}: cannot read .npy ({exc})") from None


def read_raw(path: Path, shape: tuple[int, int, int] | None, dtype: str | None, byte_order: str,
              lazy: bool = False) -> np.ndarray:
    if shape is None or dtype is None:
        raise SceneError(f"{path}: a .raw volume needs [volume] shape = [nz, ny, nx] and dtype")
    if lazy:
        from .. import stores

        return stores.open_raw(path, shape, dtype, byte_order)
    dt = np.dtype(dtype).newbyteorder("<" if byte_order == "little" else ">")
    nbytes = check_allocation(path, shape, dt.itemsize)
    size = path.stat().st_size
    if size != nbytes:
        raise VolumeError(
            f"{path}: file has {size} bytes, shape {list(shape)} x {dtype} needs {nbytes}"
        )
    data = np.fromfile(path, dtype=dt).reshape(shape)
    return data.astype(dt.newbyteorder("="))
