"""Rendered images in Python: save them, and show them in Jupyter.

``save_image(path, image)`` writes a rendered image (an ``(H, W, 4)``
premultiplied linear RGBA array, or anything with a ``.color`` such as a
``RenderOutput``) as PNG (8-bit sRGB) or EXR (linear float), like
``glvol render``.  ``show(image)`` wraps it in an :class:`Image` that a
notebook displays (``_repr_png_``); :func:`png_bytes` is the encoding both
use, done in memory with zlib (no file, no extra package).
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from . import image_files
from .errors import GlvolError


def _color(image: Any) -> np.ndarray:
    rgba = getattr(image, "color", image)
    rgba = np.asarray(rgba)
    if rgba.ndim != 3 or rgba.shape[2] != 4:
        raise GlvolError(f"image: expected (H, W, 4) premultiplied linear RGBA, got shape {rgba.shape}")
    return rgba


def png_bytes(image: Any) -> bytes:
    """The PNG file (bytes) of a rendered image: the pixels ``glvol render`` writes
    (8-bit sRGB, straight alpha; see the contract)."""
    pixels = image_files.to_png_pixels(_color(image))
    height, width, _ = pixels.shape
    rows = np.concatenate([np.zeros((height, 1), np.uint8), pixels.reshape(height, width * 4)], axis=1)

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    header = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)  # 8-bit RGBA, no interlace
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"sRGB", b"\x00")
            + chunk(b"IDAT", zlib.compress(rows.tobytes(), 6)) + chunk(b"IEND", b""))


def save_image(path: str | Path, image: Any) -> Path:
    """Write ``image`` to ``path`` (``.png`` or ``.exr``), atomically; returns the path."""
    image_files.write_image(path, _color(image))
    return Path(path)


class Image:
    """A rendered image that displays itself in Jupyter.

    ``rgba`` is the ``(H, W, 4)`` premultiplied linear float array.
    """

    def __init__(self, image: Any) -> None:
        self.rgba = _color(image)

    def _repr_png_(self) -> bytes:
        return png_bytes(self.rgba)

    def save(self, path: str | Path) -> Path:
        """Write as ``.png`` or ``.exr`` (see :func:`save_image`)."""
        return save_image(path, self.rgba)

    def __repr__(self) -> str:
        h, w, _ = self.rgba.shape
        return f"<glvol.Image {w}x{h}>"


def show(image: Any) -> Image:
    """Wrap a rendered image (array or ``RenderOutput``) so a notebook cell displays it."""
    return Image(image)
