"""Constants shared by the scene, the GPU program and the reference integrator.

This is the lowest layer: it imports nothing from glvol, so every other
module (scene, features, shader assembly, GPU resources, the reference) can
read its numbers from here instead of keeping a copy.
"""

from __future__ import annotations

# Array sizes of the program (0 = none): ISO_COUNT [[iso]] entries,
# NUM_LIGHTS [[light]] entries (0 with shading = the head light),
# CLIP_PLANES [[clip]] entries + 6 planes of a [crop] box.
MAX_COUNTS = {"ISO_COUNT": 16, "NUM_LIGHTS": 8, "CLIP_PLANES": 14}
MAX_ISOS = MAX_COUNTS["ISO_COUNT"]
MAX_LIGHTS = MAX_COUNTS["NUM_LIGHTS"]
MAX_CLIP_PLANES = MAX_COUNTS["CLIP_PLANES"]

# Largest |coordinate| of a world position or extent glvol renders
# (camera eye/target, crop box, clip offsets, mesh vertices, volume extent):
# float32 squares it in length() and dot(), and sqrt(FLT_MAX) = 1.8e19.
WORLD_LIMIT = 1e18
