"""Resolution levels of a volume: the full volume (level 0) and coarser ones, each half the
voxels per axis of the one before, all covering the same world box.

Levels come from an OME-Zarr store's ``multiscales`` pyramid (dataset ``k`` is level ``k``)
or are built on the fly by 2x downsampling (:func:`downsample`: the mean of each 2x2x2
block, an odd axis' last voxel repeated), block by block so that host memory stays the
output plus one slab of the input.  The interactive viewer shows a coarse level while the
full level's bricks stream in (docs/viewer.md); offline renders never use one.

Level ``k`` of a volume of ``n`` voxels per axis has ``ceil(n / 2^k)`` (built) or the store's
own shape (pyramid); its spacing is the full volume's extent over its shape per axis, so
its box is the full volume's box exactly (a pyramid's ``coordinateTransformations`` scale
differs from that only by the rounding of odd sizes).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import VolumeError
from .stores import (
    SLAB_BYTES,
    StoredChunks,
    _multiscales,
    _zarr,
    chunk_presence,
    is_lazy,
    is_zarr_store,
    make_volume,
    open_zarr,
)
from .volume import Volume

# The largest coarse level the viewer holds in memory and one texture while bricks stream (bytes).
PREVIEW_BYTES = 64 << 20


def level_shape(shape: tuple[int, int, int], index: int) -> tuple[int, int, int]:
    """(nz, ny, nx) of built level ``index`` of a volume of ``shape``: ``ceil(n / 2^index)``."""
    f = 1 << index
    return tuple(-(-int(n) // f) for n in shape)  # type: ignore[return-value]


def _spacing_for(full: Volume, shape: tuple[int, int, int]) -> tuple[float, float, float]:
    """Spacing (x, y, z) that gives a volume of ``shape`` (nz, ny, nx) the box of ``full``."""
    return tuple(float(e / n) for e, n in zip(full.extent, shape[::-1], strict=True))  # type: ignore[return-value]


@dataclass
class Level:
    """Level ``index`` of ``full`` (0: ``full`` itself): ``shape`` (nz, ny, nx), ``spacing``
    (x, y, z, world units per voxel), ``origin``: ``"full"``, ``"pyramid"`` (an OME-Zarr
    dataset, ``array``, read lazily) or ``"built"`` (``halvings`` 2x downsamplings of
    ``array``: the full data or a pyramid's coarsest level, done when :attr:`volume` is
    first asked for)."""

    index: int
    shape: tuple[int, int, int]
    spacing: tuple[float, float, float]
    origin: str
    full: Volume = field(repr=False)
    array: Any = field(default=None, repr=False)
    halvings: int = 0
    _volume: Volume | None = field(default=None, repr=False)

    @property
    def nbytes(self) -> int:
        """Bytes of the level's voxels in the full volume's data type."""
        return int(np.prod(self.shape)) * np.dtype(self.full.data.dtype).itemsize

    @property
    def volume(self) -> Volume:
        """The level as a :class:`Volume` (a pyramid's read lazily, a built one in memory; cached)."""
        if self.index == 0:
            return self.full
        if self._volume is None:
            name = f"{self.full.name} (level {self.index})"
            if self.origin == "built":
                self._volume = Volume(downsample(self.array, self.halvings), self.spacing, name=name, copy=False)
            else:
                self._volume = make_volume(self.array, self.spacing, name=name, copy=False)
        return self._volume


def levels(volume: Volume, path: str | Path | None = None) -> list[Level]:
    """The levels of ``volume`` down to one voxel on the longest axis: an OME-Zarr store's
    pyramid when ``path`` is one, then levels built by 2x downsampling of its coarsest
    dataset (of ``volume`` itself without a pyramid).  Nothing is read or built here."""
    out = _pyramid(volume, Path(path)) if path is not None else None
    if out is None:
        out = [Level(0, volume.shape, volume.spacing, "full", volume)]
    base = out[-1]
    base_array = volume.data if base.index == 0 else base.array
    halvings = 0
    while max(out[-1].shape) > 1:
        halvings += 1
        shape = level_shape(base.shape, halvings)
        out.append(Level(len(out), shape, _spacing_for(volume, shape), "built", volume, base_array, halvings))
    return out


def _pyramid(volume: Volume, path: Path) -> list[Level] | None:
    """The OME-Zarr datasets of ``path`` as levels, or None when it is no multiscales store."""
    if not is_zarr_store(path):
        return None
    zarr = _zarr(path)
    try:
        node = zarr.open(str(path), mode="r")
    except Exception:  # noqa: BLE001 - open_zarr, which read the volume, reports a bad store
        return None
    multiscales = None if hasattr(node, "shape") else _multiscales(dict(node.attrs))
    if not multiscales:
        return None
    count = len(multiscales[0].get("datasets", []))
    out = [Level(0, volume.shape, volume.spacing, "full", volume)]
    for index in range(1, count):
        array, _ = open_zarr(path, index)
        shape = tuple(int(n) for n in array.shape)
        if any(a > b for a, b in zip(shape, out[-1].shape, strict=True)):
            raise VolumeError(f"{path}: OME-Zarr level {index} has shape {list(shape)}, larger than level "
                              f"{index - 1}'s {list(out[-1].shape)}")
        out.append(Level(index, shape, _spacing_for(volume, shape), "pyramid", volume, array))  # type: ignore[arg-type]
    return out


def preview_level(all_levels: list[Level], max_texture_size: int, max_bytes: int = PREVIEW_BYTES) -> Level:
    """The finest level above 0 that fits one texture (every axis <= ``max_texture_size``) and
    ``max_bytes``; the coarsest level when none does."""
    for level in all_levels[1:]:
        if max(level.shape) <= max_texture_size and level.nbytes <= max_bytes:
            return level
    return all_levels[-1]


# ----------------------------------------------------------------- downsampling


def halve(block: np.ndarray) -> np.ndarray:
    """The mean of each 2x2x2 block of ``block`` (float64), an odd axis' last plane repeated:
    per axis, the even planes plus the odd ones, halved."""
    out = block
    for axis in range(3):
        if out.shape[axis] % 2:
            out = np.concatenate([out, np.take(out, [-1], axis=axis)], axis=axis)
        even, odd = [slice(None)] * 3, [slice(None)] * 3
        even[axis], odd[axis] = slice(0, None, 2), slice(1, None, 2)
        out = np.add(out[tuple(even)], out[tuple(odd)], dtype=np.float64)
        out *= 0.5
    return out


def _slabs(data: Any, index: int, slab_bytes: int) -> Iterator[tuple[int, np.ndarray]]:
    """(z0 of the output, source block) for runs of output planes whose source (2^index planes
    each) fits ``slab_bytes``; every run starts at a multiple of 2^index source planes."""
    nz, ny, nx = (int(n) for n in data.shape)
    f = 1 << index
    plane = ny * nx * np.dtype(data.dtype).itemsize * f
    planes = max(1, slab_bytes // max(1, plane))
    out_nz = -(-nz // f)
    for z0 in range(0, out_nz, planes):
        z1 = min(out_nz, z0 + planes)
        yield z0, np.asarray(data[z0 * f : min(nz, z1 * f), 0:ny, 0:nx])


def _level_of(block: np.ndarray, index: int, dtype: np.dtype) -> np.ndarray:
    mean = block
    for _ in range(index):
        mean = halve(mean)
    return np.rint(mean) if dtype.kind in "iu" else mean


def downsample(data: Any, index: int, slab_bytes: int = SLAB_BYTES) -> np.ndarray:
    """Level ``index`` of ``data`` (nz, ny, nx), any array that slices lazily: ``index`` halvings
    (:func:`halve`), computed slab by slab; integers rounded to the nearest (ties to even),
    in ``data``'s type.  Host memory: the output plus one slab of ``slab_bytes``.

    A sparse zarr store whose chunks are multiples of 2^index voxels is read chunk by
    stored chunk (each its own output block; an absent chunk's block is the fill value)."""
    if index < 1:
        raise ValueError(f"downsample: index must be >= 1, got {index}")
    dtype = np.dtype(data.dtype)
    f = 1 << index
    shape = level_shape(tuple(data.shape), index)
    presence = chunk_presence(data) if is_lazy(data) else None
    if presence is not None and presence.present.mean() < 0.5 and all(c % f == 0 for c in presence.chunks):
        out = np.full(shape, _level_of(np.full((1, 1, 1), presence.fill), 0, dtype), dtype)
        reader = StoredChunks(data, presence)
        for coords in zip(*np.nonzero(presence.present), strict=True):
            coords = tuple(int(c) for c in coords)
            o = [c * n // f for c, n in zip(coords, presence.chunks, strict=True)]
            part = _level_of(reader.read_chunk(coords), index, dtype)
            out[o[0]:o[0] + part.shape[0], o[1]:o[1] + part.shape[1], o[2]:o[2] + part.shape[2]] = part
            reader.held.clear()  # each chunk is read once here: hold none
            reader.held_bytes = 0
        return out
    out = np.empty(shape, dtype)
    for z0, block in _slabs(data, index, slab_bytes):
        part = _level_of(block, index, dtype)
        out[z0 : z0 + part.shape[0]] = part
    return out
