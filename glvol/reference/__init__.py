"""The numpy reference integrator: the readable twin of ``glsl/``, module for module.

=============================  =========================================
``glsl/raycast.frag`` main()   :mod:`glvol.reference.raycast`
``glsl/raycast.frag`` march    :mod:`glvol.reference.march`
``glsl/modes/<mode>.glsl``     :mod:`glvol.reference.modes.<mode>`
``glsl/lib/<name>.glsl``       :mod:`glvol.reference.lib.<name>`
``glsl/shadow_volume.comp``    :mod:`glvol.reference.shadow_volume`
=============================  =========================================

Float64, vectorized over rays; pure numpy (no GL).  The public entry points
are :func:`render` and :func:`render_outputs`; which scenes it refuses is
decided in :mod:`glvol.support`, the same place as for the GPU renderer.
"""

from __future__ import annotations

from .lib.common import PIECE_EPSILON
from .lib.hash import pcg_hash, pixel_jitter
from .lib.volume import sample_volume
from .raycast import DEFAULT_CHUNK, Field, ReferenceOutput, render, render_outputs

__all__ = [
    "DEFAULT_CHUNK", "PIECE_EPSILON", "Field", "ReferenceOutput", "pcg_hash", "pixel_jitter",
    "render", "render_outputs", "sample_volume",
]
