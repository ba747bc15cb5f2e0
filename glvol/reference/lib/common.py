"""Twin of ``glsl/lib/common.glsl``: the constants every part of the march shares."""

from __future__ import annotations

# A piece shorter than this fraction of its grid step is skipped (zero-length
# pieces where an interval ends on a grid plane).  glsl/lib/common.glsl.
PIECE_EPSILON = 1.0e-5
