"""Volumes: a scalar field ``data[k, j, i]`` on a cell-centred grid.

World conventions (SPEC): index ``i`` runs along x, ``j`` along y, ``k``
along z; ``spacing = (sx, sy, sz)`` in world units per voxel; the box is
``[-E/2, +E/2]`` with ``E = (nx*sx, ny*sy, nz*sz)``; voxel ``(i, j, k)``
sits at ``-E/2 + ((i+0.5)*sx, (j+0.5)*sy, (k+0.5)*sz)``.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .constants import WORLD_LIMIT
from .errors import VolumeError

# Voxel sizes whose squares (float32 lengths, gradients per world unit)
# stay within float32's normal range, 1.2e-38 .. 3.4e38.
SPACING_RANGE = (1e-18, 1e18)
SUPPORTED_DTYPES = (np.uint8, np.uint16, np.int16, np.float32)
NONFINITE_POLICIES = ("error", "zero", "min", "max")
# Texels per write when a volume is uploaded (Volume.write_texture).
UPLOAD_SLAB_BYTES = 64 << 20


@dataclass(frozen=True)
class Storage:
    """How a dtype is stored in a GL texture and mapped back to data units.

    ``data = texel * scale + offset``, where ``texel`` is what the shader
    reads (normalised to [0, 1] for integer storage).
    """

    moderngl_dtype: str
    scale: float
    offset: float


_STORAGE = {
    np.dtype(np.uint8): Storage("f1", 255.0, 0.0),
    np.dtype(np.uint16): Storage("nu2", 65535.0, 0.0),
    # int16 is shifted into uint16 so that -32768 maps exactly (SNORM cannot).
    np.dtype(np.int16): Storage("nu2", 65535.0, -32768.0),
    np.dtype(np.float32): Storage("f4", 1.0, 0.0),
}


class Volume:
    """A read-only scalar volume with its voxel spacing.

    Parameters
    ----------
    data : array_like, shape (nz, ny, nx)
        uint8, uint16, int16 or float32 (float64 is converted to float32).
    spacing : (sx, sy, sz)
        World units per voxel along x, y, z; each > 0 and finite.
    nonfinite : {"error", "zero", "min", "max"}
        What to do with NaN/inf voxels: an error (default) or a replacement
        by 0 or by the finite minimum / maximum.
    name : str
        Where the data came from, for error messages.
    copy : bool
        Keep a private copy of the caller's array (default).  ``False``
        takes the array over instead (made read-only, no copy): for an array
        nobody else writes, such as one just read from a file.
    """

    def __init__(
        self,
        data: np.ndarray,
        spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
        *,
        nonfinite: str = "error",
        name: str = "volume",
        copy: bool = True,
    ) -> None:
        arr = np.asarray(data)
        if not arr.dtype.isnative:  # big-endian .npy / .raw: same numbers, native order
            arr = arr.astype(arr.dtype.newbyteorder("="))
        if arr.dtype == np.float64:
            with np.errstate(over="ignore"):
                converted = arr.astype(np.float32)
            if np.any(np.isfinite(arr) & ~np.isfinite(converted)):
                raise VolumeError(f"{name}: float64 values exceed the float32 range")
            arr = converted
        if arr.dtype not in _STORAGE:
            raise VolumeError(
                f"{name}: dtype {arr.dtype} is not supported; expected uint8, uint16, int16, "
                "float32 or float64"
            )
        if arr.ndim != 3:
            raise VolumeError(f"{name}: expected a 3-D array (nz, ny, nx), got shape {arr.shape}")
        if arr.size == 0:
            raise VolumeError(f"{name}: the array is empty (shape {arr.shape})")
        try:
            if isinstance(spacing, (str, bytes)) or not all(
                isinstance(s, numbers.Real) and not isinstance(s, bool) for s in spacing
            ):
                raise TypeError
            spacing_t = tuple(float(s) for s in spacing)
        except TypeError:
            raise VolumeError(f"{name}: spacing must be three finite numbers > 0, got {spacing!r}") from None
        if len(spacing_t) != 3 or not all(np.isfinite(s) and s > 0 for s in spacing_t):
            raise VolumeError(f"{name}: spacing must be three finite numbers > 0, got {spacing}")
        lo, hi = SPACING_RANGE
        if not all(lo <= s <= hi for s in spacing_t):
            raise VolumeError(f"{name}: spacing {list(spacing_t)}: each must be in [{lo:g}, {hi:g}] world units")
        extent = max(n * s for n, s in zip(arr.shape[::-1], spacing_t, strict=True))
        if extent > WORLD_LIMIT:
            raise VolumeError(
                f"{name}: the box is {extent:.3g} world units wide (shape x spacing), beyond {WORLD_LIMIT:g}"
            )
        if nonfinite not in NONFINITE_POLICIES:
            raise VolumeError(
                f"{name}: nonfinite policy must be one of {NONFINITE_POLICIES}, got {nonfinite!r}"
            )
        value_range = None
        if arr.dtype == np.float32:
            # min / max propagate NaN and show +-inf: no full-size boolean
            # temporary unless there is something to replace.
            lo, hi = arr.min(), arr.max()
            if np.isfinite(lo) and np.isfinite(hi):
                value_range = (float(lo), float(hi))
            else:
                bad = ~np.isfinite(arr)
                count = int(bad.sum())
                if nonfinite == "error":
                    first = tuple(int(x) for x in np.argwhere(bad)[0])
                    raise VolumeError(
                        f"{name}: {count} non-finite voxel(s) (NaN or inf), first at index "
                        f"[k, j, i] = {list(first)}; set [volume] nonfinite to replace them"
                    )
                finite = arr[~bad]
                if finite.size == 0:
                    raise VolumeError(f"{name}: every voxel is non-finite")
                fill = {"zero": 0.0, "min": finite.min(), "max": finite.max()}[nonfinite]
                del finite
                arr = np.where(bad, np.float32(fill), arr)
        # Own a private read-only array: the renderer caches uploads by identity.
        # A conversion above already made a new one; only the caller's memory
        # is copied, and only if asked to (copy=False takes it over).
        if copy and (np.may_share_memory(arr, data) or not isinstance(data, np.ndarray)):
            arr = np.array(arr, order="C", copy=True)
        else:
            arr = np.ascontiguousarray(arr)
        arr.setflags(write=False)
        self._data = arr
        self.spacing: tuple[float, float, float] = spacing_t  # type: ignore[assignment]
        self.name = name
        self._range: tuple[float, float] | None = value_range

    @property
    def data(self) -> np.ndarray:
        """The voxels, shape (nz, ny, nx), read-only."""
        return self._data

    @property
    def shape(self) -> tuple[int, int, int]:
        """(nz, ny, nx)."""
        return self._data.shape  # type: ignore[return-value]

    @property
    def size_xyz(self) -> tuple[int, int, int]:
        """(nx, ny, nz): voxel counts in world-axis order."""
        nz, ny, nx = self._data.shape
        return nx, ny, nz

    @property
    def extent(self) -> np.ndarray:
        """E = (nx*sx, ny*sy, nz*sz), world units; the box is [-E/2, E/2]."""
        return np.array(self.size_xyz, dtype=np.float64) * np.array(self.spacing)

    @property
    def storage(self) -> Storage:
        return _STORAGE[self._data.dtype]

    @property
    def value_range(self) -> tuple[float, float]:
        """(min, max) of the data in data units."""
        if self._range is None:
            self._range = (float(self._data.min()), float(self._data.max()))
        return self._range

    def texture_data(self) -> np.ndarray:
        """The array as uploaded to GL (int16 shifted into uint16); the data itself otherwise."""
        return _texels(self._data)

    def texture_slabs(self, max_bytes: int = UPLOAD_SLAB_BYTES):
        """``(z0, texels)`` for runs of whole z slices of at most ``max_bytes`` (at least one slice).

        Views of the data, except int16, shifted one slab at a time: an
        upload never holds more than the data plus one slab.
        """
        nz, ny, nx = self._data.shape
        step = max(1, int(max_bytes) // (ny * nx * np.dtype(self._data.dtype).itemsize))
        for z0 in range(0, nz, step):
            yield z0, _texels(self._data[z0 : z0 + step])

    def write_texture(self, texture, max_bytes: int = UPLOAD_SLAB_BYTES) -> None:
        """Write the texels into ``texture`` (a moderngl Texture3D of the volume's size and
        ``storage.moderngl_dtype``) slab by slab, without a bytes copy."""
        nz, ny, nx = self._data.shape
        for z0, slab in self.texture_slabs(max_bytes):
            texture.write(slab, viewport=(0, 0, z0, nx, ny, slab.shape[0]), alignment=1)

    def __repr__(self) -> str:
        return f"Volume({self.name!r}, shape={self.shape}, dtype={self._data.dtype}, spacing={self.spacing})"


def _texels(data: np.ndarray) -> np.ndarray:
    """``data`` as GL reads it: int16 ``v`` becomes uint16 ``v + 32768`` (the sign bit flipped)."""
    if data.dtype == np.int16:
        return data.view(np.uint16) ^ np.uint16(0x8000)
    return data
