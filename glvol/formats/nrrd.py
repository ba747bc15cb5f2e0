"""NRRD (``.nrrd``, detached ``.nhdr``) through pynrrd, the ``formats`` extra."""

from __future__ import annotations

import bz2
import os
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SceneError, VolumeError
from .checks import (
    check_allocation,
    check_compressed,
    check_dims,
    check_spacing,
    file_kind,
    missing_extra,
    native_voxels,
)
from .orientation import NRRD_SPACES, OBLIQUE_POLICIES, orient


def read_nrrd(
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
        raise missing_extra(path, "NRRD", "pynrrd") from None
    try:
        with open(path, "rb") as fh:
            header = nrrd.read_header(fh)
            if int(header.get("dimension", 0)) != 3:
                raise VolumeError(
                    f"{path}: expected a 3-D scalar NRRD, got dimension {header.get('dimension')} "
                    f"(sizes {np.asarray(header.get('sizes', [])).tolist()})"
                )
            sizes = check_dims(path, "sizes", header["sizes"])
            if len(sizes) != 3:
                raise VolumeError(f"{path}: sizes: expected 3 sizes for dimension 3, got {list(sizes)}")
            dtype = _determine_datatype(header)
            nbytes = check_allocation(path, sizes, dtype.itemsize)
            body = _nrrd_body(path, header, fh, nbytes, allow_outside_data)
        data = np.frombuffer(body, dtype=dtype).reshape(sizes[::-1]).transpose(2, 1, 0)  # data[i, j, k]
    except VolumeError:
        raise
    except Exception as exc:
        raise VolumeError(f"{path}: malformed NRRD ({' '.join(str(exc).split())})") from None
    data = native_voxels(data, str(path))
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
        to_ras = NRRD_SPACES.get(space, np.eye(3))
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
        check_spacing(path, "spacings", spacings)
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
            check_compressed(path, nbytes + skip, compressed)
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
