"""Numpy twins of ``glsl/modes/*.glsl``: one module per mode file, the same hooks.

Each module has ``mode_begin``, ``sample_position``, ``mode_step`` and
``mode_end`` (see :mod:`glvol.reference.march`), vectorized over rays and
chunks of pieces.  ``mip`` serves mip and minip, as ``glsl/modes/mip.glsl``
does.  The ceiling modes (benchmarks) have no twin.
"""

from __future__ import annotations

from types import ModuleType

from . import average, dvr, iso, mip

MODULES: dict[str, ModuleType] = {"dvr": dvr, "mip": mip, "minip": mip, "average": average, "iso": iso}
