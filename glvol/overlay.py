"""Overlays drawn onto a rendered image when asked for: a TF colour bar and a
scale bar in world units (``glvol render --overlay colorbar --overlay scalebar``).

They are drawn after rendering, in image space, onto the premultiplied
linear RGBA (opaque where drawn), so they cost nothing unless requested and
never change the rendered pixels around them.

- **Colour bar**: at the right edge, the TF's value range bottom (first
  point) to top (last point); row ``r`` of ``n`` shows the value at the
  row's centre.  Its left half is the TF colour ``c(v)``, its right half the
  opacity ``a(v)`` as a grey whose PNG byte is ``round(255 a)`` (sRGB-decoded,
  as ``[transfer] window`` does).  The end values are written beside it.
- **Scale bar**: at the bottom left, white, the longest of 1, 2, 5 x 10^k
  world units that fits a quarter of the width, measured at the target's
  depth (orthographic: anywhere); its length is written above it.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import GlvolError
from .transfer import TransferFunction, srgb_to_linear

OVERLAYS = ("colorbar", "scalebar")

_GLYPHS = {  # 3 x 5 bitmaps, rows top to bottom
    "0": "111101101101111", "1": "010110010010111", "2": "111001111100111", "3": "111001111001111",
    "4": "101101111001001", "5": "111100111001111", "6": "111100111101111", "7": "111001001001001",
    "8": "111101111101111", "9": "111101111001111", ".": "000000000000010", "-": "000000111000000",
    "e": "000111111100111", "+": "000010111010000",
}


def _label(text: str) -> np.ndarray:
    """A boolean bitmap (5 rows) of ``text`` in the 3 x 5 font, one blank column between glyphs."""
    cols = []
    for ch in text:
        glyph = np.array([c == "1" for c in _GLYPHS[ch]]).reshape(5, 3)
        cols += [glyph, np.zeros((5, 1), bool)]
    return np.concatenate(cols[:-1], axis=1) if cols else np.zeros((5, 0), bool)


def _stamp(out: np.ndarray, text: str, row: int, col: int, scale: int, grey: float = 1.0) -> None:
    """Draw ``text`` with its top-left at (row, col), clipped to the image."""
    mask = np.kron(_label(text), np.ones((scale, scale), bool))
    h, w = out.shape[:2]
    r0, c0 = max(row, 0), max(col, 0)
    r1, c1 = min(row + mask.shape[0], h), min(col + mask.shape[1], w)
    if r1 <= r0 or c1 <= c0:
        return
    sub = mask[r0 - row:r1 - row, c0 - col:c1 - col]
    out[r0:r1, c0:c1][sub] = (grey, grey, grey, 1.0)


def _fmt(value: float) -> str:
    return f"{value:.4g}".replace("e+0", "e").replace("e-0", "e-")


def colorbar_geometry(width: int, height: int) -> tuple[int, int, int, int]:
    """(top row, left column, rows, columns) of the colour bar."""
    margin = max(4, height // 40)
    rows = max(2, height // 2)
    cols = max(6, width // 40) // 2 * 2
    return (height - rows) // 2, width - margin - cols, rows, cols


def nice_length(units_per_pixel: float, max_pixels: float) -> float:
    """The longest of 1, 2, 5 x 10^k world units not longer than ``max_pixels``."""
    limit = units_per_pixel * max_pixels
    k = math.floor(math.log10(limit))
    for mantissa in (5.0, 2.0, 1.0):
        if mantissa * 10.0**k <= limit * (1 + 1e-12):
            return mantissa * 10.0**k
    return 10.0**k  # unreachable: 1 x 10^floor(log10(limit)) <= limit


def units_per_pixel(scene: object, height: int) -> float:
    """World units per pixel at the target's depth (perspective) or anywhere (orthographic)."""
    cam = scene.camera  # type: ignore[attr-defined]
    if cam.projection == "orthographic":
        return cam.ortho_height / height
    depth = float(np.linalg.norm(np.subtract(cam.target, cam.eye)))
    return 2.0 * depth * math.tan(math.radians(cam.fov) / 2.0) / height


def draw(rgba: np.ndarray, scene: object, overlays: tuple[str, ...] | list[str] = OVERLAYS) -> np.ndarray:
    """A copy of ``rgba`` (H, W, 4 premultiplied linear) with ``overlays`` drawn."""
    for name in overlays:
        if name not in OVERLAYS:
            raise GlvolError(f"--overlay: expected one of {', '.join(OVERLAYS)}, got {name!r}")
    out = np.array(rgba, dtype=np.float32, copy=True)
    height, width = out.shape[:2]
    scale = max(1, height // 200)
    if "colorbar" in overlays:
        tf: TransferFunction | None = scene.transfer  # type: ignore[attr-defined]
        if tf is None:
            raise GlvolError("--overlay colorbar: the scene has no [transfer] (mode iso)")
        top, left, rows, cols = colorbar_geometry(width, height)
        v0, v1 = tf.value_range
        values = v1 - (v1 - v0) * (np.arange(rows) + 0.5) / rows
        colour = tf.evaluate(values)
        half = cols // 2
        out[top:top + rows, left:left + half, :3] = colour[:, None, :3]
        out[top:top + rows, left + half:left + cols, :3] = srgb_to_linear(colour[:, 3])[:, None, None]
        out[top:top + rows, left:left + cols, 3] = 1.0
        for text, row in ((_fmt(v1), top), (_fmt(v0), top + rows - 5 * scale)):
            _stamp(out, text, row, left - 2 * scale - len(text) * 4 * scale, scale)
    if "scalebar" in overlays:
        upp = units_per_pixel(scene, height)
        length = nice_length(upp, width / 4)
        pixels = int(round(length / upp))
        thick = max(2, height // 128)
        margin = max(4, height // 40)
        row = height - margin - thick
        out[row:row + thick, margin:margin + pixels] = (1.0, 1.0, 1.0, 1.0)
        _stamp(out, _fmt(length), row - 2 * scale - 5 * scale, margin, scale)
    return out
