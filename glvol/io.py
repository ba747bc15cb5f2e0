"""The public file API in one namespace: ``glvol.io.read_volume`` and the image
writers and reader, for scripts.

The readers live in :mod:`glvol.formats` (one module per format), the image
files in :mod:`glvol.image_files`; glvol's own modules import those.
"""

from .formats import orient, read_volume, time_steps
from .image_files import (
    linear_to_srgb,
    read_image,
    to_png_pixels,
    write_depth,
    write_image,
    write_normals,
    write_png8,
)

__all__ = ["linear_to_srgb", "orient", "read_image", "read_volume", "time_steps", "to_png_pixels", "write_depth",
           "write_image", "write_normals", "write_png8"]
