"""Constants shared by the scene, the GPU program and the reference integrator.

This is the lowest layer: it imports nothing from glvol, so every other
module (scene, features, shader assembly, GPU resources, the reference) can
read its numbers from here instead of keeping a copy.

:data:`GLSL_CONSTANTS` is the one table of numbers and binding points that
Python and GLSL share: :func:`glvol.shaders.assemble` emits each entry as a
``#define`` after ``#version``, so the shaders use these names and no
number is mirrored by hand (``tests/test_constants.py`` checks that no
``glsl/`` file keeps a literal copy and that every name is used there).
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

class Uint(int):
    """An integer that GLSL spells as ``uint`` (``4096u``)."""


# --- optics
BIG = 3.0e38  # "no hit" ray parameter; larger than any world distance
PIECE_EPSILON = 1.0e-5  # pieces shorter than this fraction of a step are dropped
TAU_OPAQUE = 64.0  # optical depth the tables hold for opacity 1 (exp(-64) ~ 1.6e-28)
# Above this full-step opacity, 1 - alpha keeps < 6 bits in float32: dvr's
# partial pieces and depth then read the optical depth from the TF table's
# float64 row (features.near_opaque; glsl/modes/dvr.glsl).
NEAR_OPAQUE_ALPHA = 0.984375

# --- AOV "error": the refined march beside the image (glsl/lib/error_refine.glsl, docs/accuracy.md)
REFINE_SUBSAMPLES = 8  # sub-samples of a refined piece (dvr)
# dvr refines the two pieces of samples whose premultiplied RGBA over a full
# step differ by more than this in a channel, or between whose values (and
# the value between them) the TF can change by more: a jump of it anywhere
# between them errs by at most half of it, 1e-4, the floor below which bench
# error scores no pixel.
REFINE_THRESHOLD = 2.0e-4

# --- texture units (samplers) of the ray-casting program
VOLUME_UNIT = 0  # the volume (or its cubic coefficients)
MESH_COLOR_UNIT = 2  # the mesh pass's colour
MESH_S_UNIT = 3  # the mesh pass's ray parameter
LIGHT_VOLUME_UNIT = 4  # the light volume (shadow_method = "volume")
PROXY_UNIT = 8  # skipping "proxy": per-pixel face crossings
SEGMENT_HEADS_UNIT = 8  # skipping "segments": list heads
SEGMENT_NODES_UNIT = 9  # skipping "segments": list nodes

# --- image units (imageLoad / imageStore)
LIGHT_OUT_IMAGE_UNIT = 0  # shadow_volume.comp writes the light volume here
TF_IMAGE_UNIT = 1  # the TF table (imageLoad is cheaper than texelFetch on llvmpipe)
PREINT_IMAGE_UNIT = 2  # the pre-integration table
TF2D_IMAGE_UNIT = 2  # the 2-D TF table ([transfer2d]; never with pre-integration: glvol/support.py)
HIERARCHY_IMAGE_UNIT = 3  # the skipping pyramid
VALUE_LISTS_IMAGE_UNIT = 3  # the seeded march's tile lists (value skipping never reads the pyramid's occupancy)
HIERARCHY_BOUND_IMAGE_UNIT = 4  # its per-node value bounds (mip, minip: skipping.value_pyramid)
BRICK_STATE_IMAGE_UNIT = 5  # bricked rendering: a ray's mode state between bricks (4 units from here)

# --- storage buffers of segments.frag
SEGMENT_HEADS_BUFFER = 0
SEGMENT_NODES_BUFFER = 1
SEGMENT_COUNTER_BUFFER = 2
SEGMENT_ROW = Uint(4096)  # list nodes per texture row
SEGMENT_END = Uint(0xFFFFFFFF)  # end of a list (and an empty head)

# --- the seeded march's per-tile brick lists (lib/skipping.glsl VALUE_LISTS, tile_lists.tile_lists)
VALUE_LIST_WIDTH = 4096  # texels per row of their rgba32ui image (VALUE_LISTS_IMAGE_UNIT; a power of two)
VALUE_TILE = 8  # a tile's side, pixels (a multiple of llvmpipe's 4x4 blocks)
VALUE_LIST_LIMIT = 4096  # entries of a tile's list; a longer one becomes one entry: every piece
VALUE_LIST_ALL = Uint(0xFFFFFFFF)  # that entry's cell: every piece of the ray
VALUE_CELL_BITS = 10  # bits per axis of an entry's cell, x | y << 10 | z << 20 (1024 bricks per axis)
HALF_OFFSET_BITS = 10  # an entry's half bound: how far below its brick's, in units of HALF_OFFSET_SHIFT ...
HALF_OFFSET_SHIFT = 16  # ... 2^16 steps of the bound's float32 bits (tile_lists.half_offsets)

# --- skipping pyramid and effects
MAX_PYRAMID_LEVELS = 16  # u_level_offset[] entries
EFFECT_SHADOWS = 1  # bits of u_effects (uber program)
EFFECT_OCCLUSION = 2
LIGHT_VOLUME_GROUP = 4  # shadow_volume.comp work-group side
OCCLUSION_RAYS = 6  # ambient occlusion: rays along the six axis directions
OCCLUSION_PIECES = 4  # ambient occlusion: pieces per ray within the radius

GLSL_CONSTANTS: dict[str, int | float] = {
    name: value for name, value in dict(globals()).items()
    if name.isupper() and isinstance(value, (int, float)) and not isinstance(value, bool)
    and name not in ("MAX_ISOS", "MAX_LIGHTS", "MAX_CLIP_PLANES", "WORLD_LIMIT", "VALUE_LIST_LIMIT")
}


def glsl_literal(value: int | float) -> str:
    """GLSL spelling of one constant: ``4096u``, ``16``, ``1e-05``, ``64.0``."""
    if isinstance(value, Uint):
        return f"{int(value)}u"
    if isinstance(value, int):
        return str(value)
    text = repr(float(value))
    return text if any(c in text for c in ".e") else text + ".0"
