"""Reading volumes and writing images.

Volumes: ``.npy`` (pickling disabled), ``.raw`` (+ shape, dtype, byte order
from the scene), NRRD (pynrrd) and NIfTI (nibabel) as the ``formats`` extra.
Images: PNG (8-bit sRGB, straight alpha) and EXR (linear float,
premultiplied) through OpenImageIO, written to a temporary name and renamed,
so a failed write leaves no partial file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from .errors import GlvolError, SceneError, VolumeError

RAW_DTYPES = ("uint8", "uint16", "int16", "float32", "float64")
BYTE_ORDERS = ("little", "big")
IMAGE_EXTENSIONS = (".png", ".exr")


def _available_memory() -> int:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def _check_allocation(path: Path, shape: tuple[int, ...], itemsize: int) -> int:
    nbytes = int(np.prod(shape, dtype=np.float64)) * itemsize
    limit = _available_memory() // 2
    if nbytes > limit:
        raise VolumeError(
            f"{path}: header claims {nbytes / 2**30:.1f} GiB of voxels (shape {list(shape)}), "
            f"more than half the memory of this machine ({limit / 2**30:.1f} GiB)"
        )
    return nbytes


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
    return options


def read_volume(
    path: str | Path,
    *,
    shape: tuple[int, int, int] | None = None,
    dtype: str | None = None,
    byte_order: str = "little",
) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """Read a volume file.

    Returns
    -------
    data : ndarray, shape (nz, ny, nx)
    spacing : (sx, sy, sz) from the file's header, or None if the format has none.
    """
    path = Path(path)
    if not path.is_file():
        raise VolumeError(f"{path}: volume file not found")
    name = path.name.lower()
    is_raw = name.endswith(".raw")
    if (shape is not None or dtype is not None) and not is_raw:
        raise SceneError(f"{path}: shape/dtype are only for .raw files")
    if name.endswith(".npy"):
        return _read_npy(path), None
    if is_raw:
        return _read_raw(path, shape, dtype, byte_order), None
    if name.endswith(".nrrd") or name.endswith(".nhdr"):
        return _read_nrrd(path)
    if name.endswith(".nii") or name.endswith(".nii.gz"):
        return _read_nifti(path)
    raise VolumeError(f"{path}: unknown volume format (expected .npy, .raw, .nrrd, .nii or .nii.gz)")


def _read_npy(path: Path) -> np.ndarray:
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
    if dtype.hasobject:
        raise VolumeError(f"{path}: .npy holds Python objects (dtype {dtype}); pickled data is refused")
    nbytes = _check_allocation(path, shape, dtype.itemsize)
    if path.stat().st_size < offset + nbytes:
        raise VolumeError(
            f"{path}: truncated .npy: header says {nbytes} bytes of data, file has "
            f"{path.stat().st_size - offset}"
        )
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:
        raise VolumeError(f"{path}: cannot read .npy ({exc})") from None


def _read_raw(path: Path, shape: tuple[int, int, int] | None, dtype: str | None, byte_order: str) -> np.ndarray:
    if shape is None or dtype is None:
        raise SceneError(f"{path}: a .raw volume needs [volume] shape = [nz, ny, nx] and dtype")
    dt = np.dtype(dtype).newbyteorder("<" if byte_order == "little" else ">")
    nbytes = _check_allocation(path, shape, dt.itemsize)
    size = path.stat().st_size
    if size != nbytes:
        raise VolumeError(
            f"{path}: file has {size} bytes, shape {list(shape)} x {dtype} needs {nbytes}"
        )
    data = np.fromfile(path, dtype=dt).reshape(shape)
    return data.astype(dt.newbyteorder("="))


def _missing_extra(path: Path, module: str) -> GlvolError:
    return VolumeError(f"{path}: reading this format needs {module}; pip install 'glvol[formats]'")


def _read_nrrd(path: Path) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    try:
        import nrrd
    except ImportError:
        raise _missing_extra(path, "pynrrd") from None
    try:
        data, header = nrrd.read(str(path), index_order="C")
    except Exception as exc:
        raise VolumeError(f"{path}: malformed NRRD ({exc})") from None
    spacing = None
    if "space directions" in header and header["space directions"] is not None:
        dirs = np.asarray(header["space directions"], dtype=np.float64)
        if dirs.ndim == 2 and dirs.shape[0] == 3 and np.all(np.isfinite(dirs)):
            spacing = tuple(float(x) for x in np.linalg.norm(dirs, axis=1))
    elif "spacings" in header:
        spacing = tuple(float(x) for x in header["spacings"])
    return np.asarray(data), spacing  # type: ignore[return-value]


def _read_nifti(path: Path) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    try:
        import nibabel
    except ImportError:
        raise _missing_extra(path, "nibabel") from None
    try:
        image = nibabel.load(str(path))
        data = np.asanyarray(image.dataobj)
        zooms = image.header.get_zooms()[:3]
    except Exception as exc:
        raise VolumeError(f"{path}: malformed NIfTI ({exc})") from None
    if data.ndim != 3:
        raise VolumeError(f"{path}: expected a 3-D image, got shape {data.shape}")
    # NIfTI stores data[i, j, k] (x fastest in memory): transpose to [k, j, i].
    return np.ascontiguousarray(data.transpose(2, 1, 0)), tuple(float(z) for z in zooms)  # type: ignore[return-value]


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


def _atomic_write(path: Path, pixels: np.ndarray, channel_names: list[str] | None = None) -> None:
    import OpenImageIO as oiio

    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise GlvolError(f"{path}: output folder {directory} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=directory)
    os.close(fd)
    try:
        height, width = pixels.shape[:2]
        channels = 1 if pixels.ndim == 2 else pixels.shape[2]
        fmt = oiio.UINT8 if pixels.dtype == np.uint8 else oiio.FLOAT
        spec = oiio.ImageSpec(width, height, channels, fmt)
        if channel_names:
            spec.channelnames = tuple(channel_names)
        if channels == 4:
            spec.alpha_channel = 3
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise GlvolError(f"{path}: cannot write image ({oiio.geterror()})")
        ok = out.write_image(np.ascontiguousarray(pixels))
        out.close()
        if not ok:
            raise GlvolError(f"{path}: cannot write image ({out.geterror()})")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_image(path: str | Path, rgba: np.ndarray) -> None:
    """Write a rendered image.

    ``.png``: 8-bit sRGB, alpha straight (opaque if the scene had a
    background, since it is then already composited).  ``.exr``: linear
    float32 premultiplied RGBA, as rendered.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".png":
        _atomic_write(path, to_png_pixels(rgba))
    elif suffix == ".exr":
        _atomic_write(path, rgba.astype(np.float32), ["R", "G", "B", "A"])
    else:
        raise GlvolError(f"{path}: output must end in .png or .exr")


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


def read_image(path: str | Path) -> np.ndarray:
    """Read an image back as float32 (H, W, C) (used by tests and tools)."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise GlvolError(f"{path}: cannot read image ({oiio.geterror()})")
    try:
        pixels = inp.read_image(oiio.FLOAT)
    finally:
        inp.close()
    return np.asarray(pixels, dtype=np.float32)
