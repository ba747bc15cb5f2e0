"""Twin of ``glsl/lib/common.glsl``: the constants every part of the march shares.

They come from :mod:`glvol.constants`, the one table the GLSL gets as
``#define``s: a piece shorter than ``PIECE_EPSILON`` of its grid step is
skipped (zero-length pieces where an interval ends on a grid plane).
"""

from __future__ import annotations

from ...constants import BIG, PIECE_EPSILON, TAU_OPAQUE

__all__ = ["BIG", "PIECE_EPSILON", "TAU_OPAQUE"]
