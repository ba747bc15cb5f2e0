"""Volume files: one module per format, one entry point (:func:`read_volume`).

``.npy`` (pickling disabled) and ``.raw`` (+ shape, dtype, byte order from
the scene) need nothing more; with the ``formats`` extra, NRRD (pynrrd),
NIfTI (nibabel), TIFF stacks (tifffile) and DICOM series (pydicom).  Every
reader checks the sizes its header declares before it allocates
(:mod:`.checks`); medical orientations become glvol's axis-aligned box
(:func:`orient`).  Chunked zarr stores and memory-mapped files are opened
lazily by :mod:`glvol.stores`.
"""

from .checks import file_kind
from .orientation import OBLIQUE_POLICIES, orient
from .read import (
    BYTE_ORDERS,
    KNOWN_EXTENSIONS,
    RAW_DTYPES,
    carries_orientation,
    read_options_from_table,
    read_volume,
    time_steps,
)

__all__ = ["BYTE_ORDERS", "KNOWN_EXTENSIONS", "OBLIQUE_POLICIES", "RAW_DTYPES", "carries_orientation", "file_kind",
           "orient", "read_options_from_table", "read_volume", "time_steps"]
