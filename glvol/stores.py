"""Volumes that stay on disk: chunked stores (zarr v2/v3, OME-Zarr) and memory maps,
read lazily, only where a render needs them.

A :class:`LazyVolume` is a :class:`glvol.volume.Volume` whose ``data`` is
any array that slices lazily (``np.memmap``, a zarr array, a dask array):
nothing is read when it is made.  Bricked rendering (docs/bricks.md) reads
one brick's block at a time, and the per-brick value ranges come from one
pass over z slabs that keeps none of them (:func:`glvol.bricks.brick_value_ranges`);
bricks the TF leaves empty are then never read again.  Checks that need
every voxel (non-finite float voxels, the value range) are done in slabs,
once, when asked for.
"""

from __future__ import annotations

import numbers
import re
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import GlvolError, VolumeError
from .progress import count_read
from .volume import _STORAGE, Volume, _texels

# Bytes of one slab when a check passes over the whole array.
SLAB_BYTES = 64 << 20
# Bytes of decoded chunks a sparse store's reader (StoredChunks) holds; docs/bricks.md
# measures what it takes for the range pass and the uploads to decode each chunk once.
STORED_CHUNKS_BYTES = 256 << 20


def is_lazy(data: Any) -> bool:
    """True for an array that slices lazily: np.memmap, zarr, dask (not a plain ndarray)."""
    if isinstance(data, (np.memmap, _Squeezed)):
        return True
    if isinstance(data, np.ndarray):
        return False
    return type(data).__module__.split(".")[0] in ("zarr", "dask")


def _slabs(data: Any) -> Any:
    nz, ny, nx = data.shape
    step = max(1, SLAB_BYTES // max(1, ny * nx * np.dtype(data.dtype).itemsize))
    for z0 in range(0, nz, step):
        yield z0, np.asarray(data[z0 : z0 + step])


class LazyVolume(Volume):
    """A read-only volume whose voxels stay in ``data`` (a lazily sliced array) until read.

    Same parameters as :class:`Volume`; ``nonfinite`` must be ``"error"``
    (a replacement would rewrite the store), checked in slabs on first use
    of :attr:`value_range` or :meth:`check_finite`.
    """

    def __init__(self, data: Any, spacing: tuple[float, float, float] = (1.0, 1.0, 1.0), *,
                 nonfinite: str = "error", name: str = "volume") -> None:
        dtype = np.dtype(data.dtype)
        if dtype not in _STORAGE or not dtype.isnative:
            raise VolumeError(f"{name}: a lazily read volume must be uint8, uint16, int16 or float32 in native "
                              f"byte order, got {dtype}")
        if len(data.shape) != 3 or 0 in data.shape:
            raise VolumeError(f"{name}: expected a non-empty 3-D array (nz, ny, nx), got shape {tuple(data.shape)}")
        if nonfinite != "error":
            raise VolumeError(f"{name}: [volume] nonfinite = {nonfinite!r} is not available for a lazily read volume")
        # Volume's own checks of spacing and box size, on a one-voxel stand-in
        probe = Volume(np.zeros((1, 1, 1), dtype), spacing, name=name)
        extent = max(n * s for n, s in zip(tuple(data.shape)[::-1], probe.spacing, strict=True))
        from .volume import WORLD_LIMIT

        if extent > WORLD_LIMIT:
            raise VolumeError(f"{name}: the box is {extent:.3g} world units wide (shape x spacing), "
                              f"beyond {WORLD_LIMIT:g}")
        self._data = data
        self.spacing = probe.spacing
        self.name = name
        self._range: tuple[float, float] | None = None
        self._finite_checked = dtype != np.float32

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self._data.shape)  # type: ignore[return-value]

    @property
    def size_xyz(self) -> tuple[int, int, int]:
        nz, ny, nx = self.shape
        return nx, ny, nz

    @property
    def storage(self) -> Any:
        return _STORAGE[np.dtype(self._data.dtype)]

    def check_finite(self) -> None:
        """Raise :class:`VolumeError` if a float voxel is NaN or inf (one pass in slabs)."""
        if self._finite_checked:
            return
        for z0, slab in _slabs(self._data):
            bad = ~np.isfinite(slab)
            if bad.any():
                first = np.argwhere(bad)[0] + (z0, 0, 0)
                raise VolumeError(f"{self.name}: non-finite voxel (NaN or inf) at index [k, j, i] = "
                                  f"{[int(x) for x in first]}; a lazily read volume must be finite")
        self._finite_checked = True

    def texture_slabs(self, max_bytes: int = SLAB_BYTES):
        """:meth:`Volume.texture_slabs` (any lazily sliced array: zarr has no ``itemsize``), each
        slab checked for non-finite voxels as it is read."""
        nz, ny, nx = self.shape
        step = max(1, int(max_bytes) // (ny * nx * np.dtype(self._data.dtype).itemsize))
        for z0 in range(0, nz, step):
            slab = _texels(np.asarray(self._data[z0 : z0 + step]))
            if not self._finite_checked and not np.isfinite(slab).all():
                first = np.argwhere(~np.isfinite(slab))[0] + (z0, 0, 0)
                raise VolumeError(f"{self.name}: non-finite voxel (NaN or inf) at index [k, j, i] = "
                                  f"{[int(x) for x in first]}; a lazily read volume must be finite")
            yield z0, slab

    def set_value_range(self, lo: float, hi: float) -> None:
        """Take the value range computed elsewhere from every voxel, each checked finite (sort-last:
        the regions' own reads, :func:`glvol.sortlast.region_statistics`), instead of reading it."""
        self._range = (float(lo), float(hi))

    @property
    def value_range(self) -> tuple[float, float]:
        if self._range is None:
            self.check_finite()
            lo, hi = np.inf, -np.inf
            for _, slab in _slabs(self._data):
                lo, hi = min(lo, float(slab.min())), max(hi, float(slab.max()))
            self._range = (lo, hi)
        return self._range

    def __repr__(self) -> str:
        dtype = np.dtype(self._data.dtype)
        return f"LazyVolume({self.name!r}, shape={self.shape}, dtype={dtype}, spacing={self.spacing})"


def make_volume(data: Any, spacing: tuple[float, float, float], *, nonfinite: str = "error", name: str,
                copy: bool = True) -> Volume:
    """A :class:`LazyVolume` for a lazily sliced array, else a :class:`Volume` (``copy=False``:
    an array the caller just read and hands over, see :class:`Volume`)."""
    if is_lazy(data):
        return LazyVolume(data, spacing, nonfinite=nonfinite, name=name)
    return Volume(data, spacing, nonfinite=nonfinite, name=name, copy=copy)


# ----------------------------------------------------------------- readers


# A URL: a scheme (RFC 3986: a letter, then letters, digits, + - .) and "://".
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def is_url(text: Any) -> bool:
    """True for a string like ``file:///data/v.zarr``, ``memory://v.zarr``, ``s3://bucket/v.zarr``
    (what zarr hands to fsspec); not for a local path."""
    return isinstance(text, str) and _URL.match(text) is not None


def _zarr(path: Path | str) -> Any:
    try:
        import zarr
    except ImportError:
        raise GlvolError(f"{path}: reading zarr stores needs zarr-python (pip install 'glvol[zarr]')") from None
    return zarr


def is_zarr_store(path: Path) -> bool:
    """A folder holding zarr metadata (v3 ``zarr.json``, v2 ``.zarray`` / ``.zgroup``), or a name ending in .zarr."""
    return path.name.lower().endswith(".zarr") or any((path / m).is_file() for m in ("zarr.json", ".zarray", ".zgroup"))


def _multiscales(attrs: dict[str, Any]) -> list[Any] | None:
    if "multiscales" in attrs:  # OME-NGFF 0.4 (zarr v2)
        return attrs["multiscales"]
    ome = attrs.get("ome")
    if isinstance(ome, dict) and "multiscales" in ome:  # OME-NGFF 0.5 (zarr v3)
        return ome["multiscales"]
    return None


def _scale(transforms: Any, where: str) -> np.ndarray | None:
    scale = None
    for t in transforms or ():
        if isinstance(t, dict) and t.get("type") == "scale":
            values = t.get("scale")
            if not isinstance(values, list) or not all(isinstance(v, numbers.Real) for v in values):
                raise VolumeError(f"{where}: coordinateTransformations scale must be a list of numbers, got {values!r}")
            scale = np.asarray(values, dtype=np.float64) if scale is None else scale * np.asarray(values)
    return scale


def open_zarr(path: str | Path, level: int = 0) -> tuple[Any, tuple[float, float, float] | None]:
    """The 3-D array of a zarr store (v2 or v3), lazily, and its spacing (x, y, z) or None.

    ``path``: a local path, or a URL that zarr opens through fsspec
    (:func:`is_url`: ``file://``, ``memory://``, and ``s3://``, ``http(s)://``
    ... where fsspec's backend for it is installed).

    A group with OME-Zarr ``multiscales`` gives dataset ``level`` (0 = full
    resolution) and its ``coordinateTransformations`` scale (times the
    multiscale's own) as spacing; leading axes of length 1 (t, c) are dropped.
    A plain group must hold exactly one array.
    """
    if is_url(path):
        node = _open_url(str(path))
    else:
        path = Path(path)
        zarr = _zarr(path)
        if not path.exists():
            raise VolumeError(f"{path}: zarr store not found")
        try:
            node = zarr.open(str(path), mode="r")
        except Exception as exc:
            raise VolumeError(f"{path}: not a readable zarr store ({' '.join(str(exc).split())})") from None
    spacing = None
    where = str(path)
    if not hasattr(node, "shape"):  # a group
        attrs = dict(node.attrs)
        multiscales = _multiscales(attrs)
        if multiscales:
            ms = multiscales[0]
            datasets = ms.get("datasets", [])
            if not (0 <= level < len(datasets)):
                raise VolumeError(f"{path}: OME-Zarr multiscales has {len(datasets)} levels, asked for {level}")
            ds = datasets[level]
            where = f"{path}/{ds.get('path')}"
            array = node[ds["path"]]
            scale = _scale(ds.get("coordinateTransformations"), where)
            outer = _scale(ms.get("coordinateTransformations"), str(path))
            if scale is not None and outer is not None:
                scale = scale * outer
            elif scale is None:
                scale = outer
        else:
            arrays = list(node.array_keys())
            if len(arrays) != 1:
                raise VolumeError(f"{path}: a zarr group without OME-Zarr multiscales must hold one array, "
                                  f"has {len(arrays)}")
            array, scale = node[arrays[0]], None
    else:
        array, scale = node, None
    shape = tuple(array.shape)
    drop = 0
    while len(shape) - drop > 3 and shape[drop] == 1:
        drop += 1
    if len(shape) - drop != 3:
        raise VolumeError(f"{where}: expected a 3-D array (z, y, x) after dropping leading axes of length 1, "
                          f"got shape {list(shape)}")
    if drop:
        array = _Squeezed(array, drop)
    if scale is not None:
        if len(scale) != len(shape) or not np.all(np.isfinite(scale)) or np.any(scale[-3:] <= 0):
            raise VolumeError(f"{where}: scale {scale.tolist()} does not fit shape {list(shape)} (positive numbers)")
        spacing = tuple(float(s) for s in scale[-3:][::-1])
    return array, spacing  # type: ignore[return-value]


def _open_url(url: str) -> Any:
    """The zarr node (array or group) at ``url``, read-only; one-line errors naming the URL."""
    zarr = _zarr(url)
    try:
        import fsspec
    except ImportError:
        raise GlvolError(f"{url}: reading zarr URLs needs fsspec (pip install 'glvol[zarr]')") from None
    protocol = url.split("://", 1)[0]
    try:
        fsspec.get_filesystem_class(protocol)
    except (ImportError, ValueError) as exc:
        raise VolumeError(f"{url}: fsspec cannot open {protocol}:// URLs ({' '.join(str(exc).split())})") from None
    try:
        return zarr.open(url, mode="r")
    except Exception as exc:  # noqa: BLE001 - zarr and each fsspec backend raise their own kinds
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise VolumeError(f"{url}: not a readable zarr store ({reason})") from None


class _Squeezed:
    """A lazy view of an array without its first ``drop`` axes (each of length 1)."""

    def __init__(self, array: Any, drop: int) -> None:
        self.array, self.drop = array, drop
        self.shape = tuple(array.shape)[drop:]
        self.dtype = array.dtype
        self.chunks = tuple(getattr(array, "chunks", ()))[drop:]

    def __getitem__(self, key: Any) -> np.ndarray:
        key = key if isinstance(key, tuple) else (key,)
        return np.asarray(self.array[(0,) * self.drop + key])


@dataclass(frozen=True)
class ChunkPresence:
    """Which chunks of a zarr array are stored: the others read as ``fill`` (data units).

    ``chunks``: chunk shape (nz, ny, nx); ``present``: bool array over the
    chunk grid (z, y, x).
    """

    chunks: tuple[int, int, int]
    present: np.ndarray
    fill: float


def chunk_presence(array: Any) -> ChunkPresence | None:
    """:class:`ChunkPresence` of a zarr array (or its squeezed view), listed from its store; None
    for other arrays, sharded ones, or where zarr's listing is not available."""
    drop = 0
    if isinstance(array, _Squeezed):
        array, drop = array.array, array.drop
    if type(array).__module__.split(".")[0] != "zarr" or getattr(array, "shards", None) is not None:
        return None
    try:  # zarr-python 3: the listing behind Array.nchunks_initialized
        from zarr.core.array import _shards_initialized
        from zarr.core.sync import sync

        keys = set(sync(_shards_initialized(array._async_array)))
        grid = tuple(-(-n // c) for n, c in zip(array.shape, array.chunks, strict=True))
        present = np.zeros(grid[drop:], dtype=bool)
        for coords in np.ndindex(*grid[drop:]):
            present[coords] = array.metadata.encode_chunk_key((0,) * drop + coords) in keys
        fill = float(array.fill_value if array.fill_value is not None else 0)
    except Exception:  # noqa: BLE001 - an older or newer zarr: read everything instead
        return None
    return ChunkPresence(tuple(int(c) for c in array.chunks[drop:]), present, fill)  # type: ignore[arg-type]


class StoredChunks:
    """Blocks of a sparse zarr array assembled from its stored chunks: absent chunks are
    the fill value, unread; stored ones are read once into an LRU of decoded chunks
    within ``max_bytes`` (default :data:`STORED_CHUNKS_BYTES`; bricks whose blocks
    straddle chunk faces share them).

    ``reader[z0:z1, y0:y1, x0:x1]`` (plain slices, step 1) returns the block;
    ``chunks_read`` counts the chunks read.
    """

    def __init__(self, array: Any, presence: ChunkPresence, max_bytes: int | None = None) -> None:
        self.array, self.presence = array, presence
        self.max_bytes = STORED_CHUNKS_BYTES if max_bytes is None else int(max_bytes)
        self.shape = tuple(int(n) for n in array.shape)
        self.dtype = np.dtype(array.dtype)
        self.held: OrderedDict[tuple[int, ...], np.ndarray] = OrderedDict()
        self.held_bytes = 0
        self.chunks_read = 0

    def read_chunk(self, coords: tuple[int, ...]) -> np.ndarray:
        """Stored chunk ``coords`` (z, y, x), decoded (from the LRU if held)."""
        block = self.held.get(coords)
        if block is not None:
            self.held.move_to_end(coords)
            return block
        size = self.presence.chunks
        lo = [c * n for c, n in zip(coords, size, strict=True)]
        hi = [min(v + n, m) for v, n, m in zip(lo, size, self.shape, strict=True)]
        block = np.asarray(self.array[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
        self.chunks_read += 1
        count_read()
        while self.held and self.held_bytes + block.nbytes > self.max_bytes:
            _, old = self.held.popitem(last=False)
            self.held_bytes -= old.nbytes
        self.held[coords] = block
        self.held_bytes += block.nbytes
        return block

    def __getitem__(self, key: tuple[slice, slice, slice]) -> np.ndarray:
        lo = [0 if k.start is None else int(k.start) for k in key]
        hi = [n if k.stop is None else int(k.stop) for k, n in zip(key, self.shape, strict=True)]
        out = np.full([b - a for a, b in zip(lo, hi, strict=True)], self.presence.fill, dtype=self.dtype)
        size = self.presence.chunks
        c0 = [a // n for a, n in zip(lo, size, strict=True)]
        c1 = [(b - 1) // n + 1 for b, n in zip(hi, size, strict=True)]
        for coords in np.ndindex(*[b - a for a, b in zip(c0, c1, strict=True)]):
            coords = tuple(int(c + o) for c, o in zip(coords, c0, strict=True))
            if not self.presence.present[coords]:
                continue
            origin = [c * n for c, n in zip(coords, size, strict=True)]
            s0 = [max(a, o) for a, o in zip(lo, origin, strict=True)]
            s1 = [min(b, o + n) for b, o, n in zip(hi, origin, size, strict=True)]
            part = self.read_chunk(coords)[s0[0] - origin[0]:s1[0] - origin[0], s0[1] - origin[1]:s1[1] - origin[1],
                                       s0[2] - origin[2]:s1[2] - origin[2]]
            out[s0[0] - lo[0]:s1[0] - lo[0], s0[1] - lo[1]:s1[1] - lo[1], s0[2] - lo[2]:s1[2] - lo[2]] = part
        return out


class CountedReads:
    """A lazily sliced array whose reads are counted (:func:`glvol.progress.count_read`): the
    chunks each slice touches for an array with regular ``chunks`` (zarr), one per slice
    otherwise (``np.memmap``, dask).  ``reader[...]`` returns an ndarray."""

    def __init__(self, array: Any) -> None:
        self.array = array
        self.shape = tuple(int(n) for n in array.shape)
        self.dtype = np.dtype(array.dtype)
        chunks = tuple(getattr(array, "chunks", None) or ())
        self.chunks = chunks if len(chunks) == 3 and all(isinstance(c, numbers.Integral) for c in chunks) else None

    def __getitem__(self, key: Any) -> np.ndarray:
        key = key if isinstance(key, tuple) else (key,)
        block = np.asarray(self.array[key])
        touched = 1
        if self.chunks is not None and all(isinstance(k, slice) for k in key):
            for k, n, c in zip(key + (slice(None),) * (3 - len(key)), self.shape, self.chunks, strict=True):
                start, stop, _ = k.indices(n)
                touched *= max(0, -(-stop // c) - start // c)
        count_read(touched)
        return block


class BoxReads:
    """A lazily sliced array that reads only inside ``box`` ((x0, x1), (y0, y1), (z0, z1)
    voxels, [lo, hi)): a block reaching outside it gets, there, the nearest voxel inside (its
    edge values), so that a min or max over a block's part that meets the box is that part's.
    A block that misses the box reads nothing and is zeros.  ``reader[...]`` (plain slices,
    step 1) returns an ndarray."""

    def __init__(self, array: Any, box: tuple[tuple[int, int], ...]) -> None:
        self.array = array
        self.shape = tuple(int(n) for n in array.shape)
        self.dtype = np.dtype(array.dtype)
        self.box = tuple(tuple(int(v) for v in axis) for axis in box[::-1])  # (z, y, x)

    def __getitem__(self, key: Any) -> np.ndarray:
        key = key if isinstance(key, tuple) else (key,)
        wanted = [k.indices(n)[:2] for k, n in zip(key + (slice(None),) * (3 - len(key)), self.shape, strict=True)]
        inside = [(max(a, b0), min(b, b1)) for (a, b), (b0, b1) in zip(wanted, self.box, strict=True)]
        if any(b <= a for a, b in inside):
            return np.zeros(tuple(max(0, b - a) for a, b in wanted), dtype=self.dtype)
        block = np.asarray(self.array[tuple(slice(a, b) for a, b in inside)])
        pad = [(i0 - a, b - i1) for (a, b), (i0, i1) in zip(wanted, inside, strict=True)]
        return np.pad(block, pad, mode="edge") if any(any(p) for p in pad) else block


def counted_reads(data: Any) -> Any:
    """``data`` with its reads counted (:class:`CountedReads`) when it is lazy; else ``data``."""
    return CountedReads(data) if is_lazy(data) and not isinstance(data, CountedReads) else data


def open_npy(path: str | Path) -> np.memmap:
    """A ``.npy`` file memory-mapped read-only (pickles refused)."""
    try:
        data = np.load(path, mmap_mode="r", allow_pickle=False)
    except Exception as exc:
        raise VolumeError(f"{path}: cannot map .npy ({' '.join(str(exc).split())})") from None
    if not isinstance(data, np.memmap):
        raise VolumeError(f"{path}: .npy could not be memory-mapped")
    return data


def open_raw(path: str | Path, shape: tuple[int, int, int], dtype: str, byte_order: str = "little") -> np.memmap:
    """A raw file of ``shape`` (nz, ny, nx) and ``dtype`` memory-mapped read-only (native byte order only)."""
    dt = np.dtype(dtype).newbyteorder("<" if byte_order == "little" else ">")
    need = int(np.prod(shape)) * dt.itemsize
    size = Path(path).stat().st_size
    if size != need:
        raise VolumeError(f"{path}: file has {size} bytes, shape {list(shape)} x {dtype} needs {need}")
    if not dt.isnative:
        raise VolumeError(f"{path}: a memory-mapped raw file must be in native byte order")
    return np.memmap(path, dtype=dt, mode="r", shape=tuple(shape))

