"""TIFF page stacks through tifffile, the ``formats`` extra."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import VolumeError
from .checks import check_allocation, missing_extra, native_voxels


def read_tiff(path: Path) -> tuple[np.ndarray, tuple[float, float, float] | None]:
    """A multi-page greyscale TIFF stack via tifffile: page = z slice.

    Page row 0 is the top of the image, so rows are flipped to make ``j``
    run upwards (+y): seen from +z with +y up, each page looks as it does
    in an image viewer.  Spacing: x/y from the resolution tags (their
    inverse), z from ImageJ's ``spacing``; 1 where missing.
    """
    try:
        import tifffile
    except ImportError:
        raise missing_extra(path, "TIFF", "tifffile") from None
    try:
        with tifffile.TiffFile(str(path)) as tif:
            series = tif.series[0]
            check_allocation(path, tuple(series.shape), np.dtype(series.dtype).itemsize)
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
    data = native_voxels(data, str(path))[:, ::-1, :]
    return np.ascontiguousarray(data), (float(sx), float(sy), float(sz))
