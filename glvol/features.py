"""The closed set of compile-time features of the ray-casting program.

Structure goes in defines, values in uniforms: everything here changes which
code exists; nothing here changes when a slider moves.  Every flag is always
defined (0/1 or an enum integer) and tested with ``#if`` in ``glsl/``; a test
checks that the identifiers used there are exactly these.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from . import skipping as skipping_structures
from .constants import MAX_CLIP_PLANES, MAX_COUNTS, NEAR_OPAQUE_ALPHA, VALUE_CELL_BITS
from .error_estimate import exact_extreme
from .errors import UnsupportedError
from .first_frame import first_frame_estimate, value_march_estimate
from .limits import needs_long_rays
from .transfer import interpolation_errors

if TYPE_CHECKING:
    from .scene import Scene

# Enum-valued features: name -> allowed values (index = the integer in GLSL,
# spelled NAME_VALUE there, e.g. MODE_DVR).
ENUMS: dict[str, tuple[str, ...]] = {
    "MODE": ("dvr", "mip", "minip", "average", "iso", "ceiling", "ceiling-tf"),
    "FILTER": ("nearest", "linear", "linear-exact", "cubic", "catmull-rom", "bspline"),
    # iso: how a bracketed crossing is refined (docs/iso.md)
    "REFINE_METHOD": ("bisection", "secant"),
    # dvr compositing: plain float32 front to back (SPEC), or optical depth
    # and colour summed with Kahan compensation (for very small steps).
    "ACCUMULATION": ("plain", "log"),
    "SKIPPING": ("none", "proxy", "hierarchy", "segments"),
    # bricked rendering (glvol/gpu/bricks.py): the single pass, one brick's
    # march (state in images), or the pass that turns the state into pixels
    "BRICKS": ("none", "march", "resolve"),
}

# Modes in which empty-space skipping is exact (glvol/skipping.py says why);
# "auto" resolves to AUTO_SKIPPING there and to "none" elsewhere.
SKIPPING_EXACT_MODES: tuple[str, ...] = ("dvr", "mip", "minip", "iso")
# What "auto" resolves to from the scene alone, before features_for looks
# at the occupancy (auto_skipping_kind).
AUTO_SKIPPING = "segments"
# Segment lists pay per box a ray crosses: they win on sparse data and lose
# to the proxy on compact structures; the threshold and the measurements
# behind it are in docs/skipping.md (glvol bench ess).
AUTO_SEGMENTS_MAX_OCCUPANCY = 0.10


# Above this fraction of bricks that are certainly occupied (a lower bound
# from a few voxels per brick, skipping.sampled_ranges), "auto" takes "none":
# the structures cannot shorten the rays by more than the empty bricks, and
# building them (a pass over every voxel) would make the first image slower
# than no skipping (issue 21; docs/first-image.md).
AUTO_NONE_MIN_OCCUPANCY = 0.90
# The seeded march takes per-tile lists up to this occupied fraction of the bricks, brick
# walks above (docs/skipping.md, "The seeded march by lists": faster at 0.14-0.44, slower
# on dense data, where every tile lists every brick its rays pass).
VALUE_LISTS_MAX_OCCUPANCY = 0.5


def auto_skipping_kind(occupied_fraction: float) -> str:
    """The kind ``skipping = "auto"`` uses, given the fraction of occupied bricks."""
    return "segments" if occupied_fraction <= AUTO_SEGMENTS_MAX_OCCUPANCY else "proxy"

# Boolean features (0/1 in GLSL).
FLAGS: tuple[str, ...] = (
    "OPACITY_CORRECTION",
    "PREINTEGRATED",
    "TERMINATION",
    "JITTER",
    "BACKGROUND",
    "DEPTH_OUTPUT",
    "AOV_STEPS",
    "COMPENSATION",
    "NEAR_OPAQUE",
    "AOV_NORMAL",
    "ADAPTIVE",
    "SHADING",
    "MESH",
    "SHADOWS",
    "SHADOW_VOLUME",
    "OCCLUSION",
    "UBER",
    "LONG_RAYS",
    "LERP_OPTICAL_DEPTH",
    "ISO_OPAQUE",
    "TRANSFER_2D",
    "AOV_ERROR",
    "ISO_DEFERRED",
)

# Counts (array sizes; 0 = none): ISO_COUNT [[iso]] entries, NUM_LIGHTS
# [[light]] entries (0 with shading = the head light), CLIP_PLANES [[clip]]
# entries + 6 planes of a [crop] box.
COUNTS: tuple[str, ...] = ("ISO_COUNT", "NUM_LIGHTS", "CLIP_PLANES")

# Integers derived from the flags: output locations, and SPLIT_PARTIAL_PIECES
# (raycast.frag marches the two pieces an interval cuts apart from the whole
# ones, so that the hot loop has none of their extra work: dvr's opacity
# correction, the cut-piece test of mip/minip/average.  Iso, whose partial
# pieces sample their ends, keeps one loop (splitting did not pay at large
# steps with the hit in the loop) unless ISO_OPAQUE takes the hit out of the
# loop.  Measured by glvol bench render, scripts/peers/bare_loop.py and
# docs/performance.md).
DERIVED: tuple[str, ...] = ("LOC_DEPTH", "LOC_STEPS", "LOC_NORMAL", "LOC_COARSE", "SPLIT_PARTIAL_PIECES",
                            "VALUE_SKIPPING", "VALUE_LISTS", "ERROR_EXTREME")

# Several volumes in one ray cast (glsl/volumes.frag, glvol/layers.py, docs/volumes.md).
# Defined only in the programs of scenes with [[volume]] entries (volume_count > 0), so
# that a single-volume program is exactly what it was before they existed.
# VOLUME_COUNT: layers; BLEND: how they combine; LABEL_LAYERS / MASK_LAYERS:
# bit i set where layer i is a label volume / is restricted by a mask; SMOOTH_LABELS: where a
# label volume interpolates its labels' indicators (label_boundaries = "smooth").
VOLUMES_ENUMS: dict[str, tuple[str, ...]] = {"BLEND": ("mix", "additive", "max")}
VOLUMES_COUNTS: tuple[str, ...] = ("VOLUME_COUNT", "LABEL_LAYERS", "MASK_LAYERS", "SMOOTH_LABELS")
VOLUMES_MAX = 4  # glvol.layers.MAX_VOLUMES
LAYER_UNIT = 10  # first texture unit of the layers' samplers (units LAYER_UNIT .. + VOLUME_COUNT - 1)


def value_skipping(features: Features) -> bool:
    """Whether mip / minip take the seeded march by value (lib/skipping.glsl: value_march;
    glvol/skipping.py: value_floor, value_occupancy, value_brick_bounds): along the whole
    ray in the hierarchy kind, within the proxy's interval or the lists' hull.  Not with
    depth output: the depth is that of the first sample reaching the extreme, which the
    seed may pass over (the hierarchy's pyramid walk by value keeps it, lib/hierarchy.glsl)."""
    return (features.mode in ("mip", "minip") and features.skipping in ("proxy", "segments", "hierarchy")
            and not features.depth_output and features.bricks == "none")


def takes_value_lists(scene: Scene, occupied: float) -> bool:
    """Whether "auto"'s seeded march takes per-tile lists (Features.value_lists) where
    ``occupied`` of the bricks are: up to VALUE_LISTS_MAX_OCCUPANCY, on a brick grid the
    lists' cells can number (tile_lists.tile_lists: 2^VALUE_CELL_BITS bricks per axis),
    and with the whole box in front of a perspective eye: a brick that reaches behind the
    eye's plane goes to every tile's list (a camera inside: 3.3x none's time, the walks 0.40)."""
    grid = max(-(-n // skipping_structures.BRICK) for n in scene.volume.size_xyz)
    camera = scene.camera
    if camera.projection != "orthographic":
        f, _, _ = camera.basis()
        half = np.asarray(scene.volume.extent, np.float64) / 2
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        if float(((corners - np.asarray(camera.eye, np.float64)) @ f).min()) <= 1e-6 * float(np.linalg.norm(2 * half)):
            return False
    return occupied <= VALUE_LISTS_MAX_OCCUPANCY and grid <= 1 << VALUE_CELL_BITS


def error_extreme(features: Features) -> bool:
    """Whether AOV ``error`` finds the exact extreme of mip / minip (glsl/lib/error_extreme.glsl;
    glvol.error_estimate.exact_extreme says for which filters) instead of marching the coarser rules."""
    return features.aov_error and exact_extreme(features.mode, features.filter)


def enum_constant(feature: str, value: str) -> str:
    """GLSL spelling of an enum value, e.g. ``("FILTER", "linear-exact") -> FILTER_LINEAR_EXACT``."""
    return f"{feature}_{value.upper().replace('-', '_')}"


@dataclass(frozen=True)
class Features:
    """One program variant.  Hashable: programs are cached by it."""

    mode: str = "dvr"
    filter: str = "linear"
    accumulation: str = "plain"
    skipping: str = "none"
    opacity_correction: bool = True
    preintegrated: bool = False
    termination: bool = True
    jitter: bool = False
    background: bool = False
    depth_output: bool = False
    aov_steps: bool = False
    compensation: bool = False
    near_opaque: bool = False
    aov_normal: bool = False
    adaptive: bool = False
    shading: bool = False
    refine_method: str = "bisection"
    iso_count: int = 0
    num_lights: int = 0
    clip_planes: int = 0
    mesh: bool = False
    shadows: bool = False
    shadow_volume: bool = False
    occlusion: bool = False
    uber: bool = False
    long_rays: bool = False  # glvol/limits.py: rays too long for the plain loops
    lerp_optical_depth: bool = False  # dvr: opacity from the table's optical-depth row
    # iso: every surface opaque and no adaptive sub-sampling, so the first
    # bracket ends the ray: the march only finds it, mode_end refines and
    # shades it once per ray (a CPU rasterizer runs an in-loop hit branch at
    # every sample; docs/performance.md)
    iso_opaque: bool = False
    # iso otherwise (translucent surfaces, adaptive sub-sampling): the whole
    # pieces' loop only tests for a bracket (with adaptive: or a pair that
    # needs sub-sampling) and stops there; mode_resume does the bracket's
    # work and the march goes on (raycast.frag:march_pieces)
    iso_deferred: bool = False
    bricks: str = "none"  # glvol/gpu/bricks.py: "march" one brick, "resolve" the image
    transfer_2d: bool = False  # dvr: RGBA over value x |gradient| ([transfer2d], glvol/transfer2d.py)
    # several volumes (VOLUMES_ENUMS, VOLUMES_COUNTS): 0 = the single-volume program raycast.frag
    volume_count: int = 0
    blend: str = "mix"
    label_layers: int = 0
    mask_layers: int = 0
    smooth_labels: int = 0
    # AOV "error": dvr's refined march, mip's exact extreme or coarser rules (glvol/error_estimate.py)
    aov_error: bool = False
    # the seeded march (value_skipping) by per-tile brick lists instead of brick walks
    # (lib/skipping.glsl, VALUE_LISTS; "auto" takes them up to VALUE_LISTS_MAX_OCCUPANCY)
    value_lists: bool = False

    def __post_init__(self) -> None:
        for name, allowed in ENUMS.items():
            value = getattr(self, name.lower())
            if value not in allowed:
                raise ValueError(f"feature {name.lower()}: expected one of {allowed}, got {value!r}")
        for name in COUNTS:
            value = getattr(self, name.lower())
            if not (isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_COUNTS[name]):
                raise ValueError(f"feature {name.lower()}: expected an integer in 0..{MAX_COUNTS[name]}, got {value!r}")
        if self.mode == "iso" and self.iso_count < 1:
            raise ValueError("feature iso_count: mode iso needs at least one iso value")
        if self.iso_opaque and (self.mode != "iso" or self.adaptive):
            raise ValueError("feature iso_opaque: needs mode iso without adaptive sampling")
        if self.iso_deferred and (self.mode != "iso" or self.iso_opaque):
            raise ValueError("feature iso_deferred: needs mode iso without iso_opaque")
        if self.shadow_volume and not self.shadows:
            raise ValueError("feature shadow_volume: needs shadows")
        if self.blend not in VOLUMES_ENUMS["BLEND"]:
            raise ValueError(f"feature blend: expected one of {VOLUMES_ENUMS['BLEND']}, got {self.blend!r}")
        if not (isinstance(self.volume_count, int) and 0 <= self.volume_count <= VOLUMES_MAX):
            raise ValueError(f"feature volume_count: expected an integer in 0..{VOLUMES_MAX}, "
                             f"got {self.volume_count!r}")
        for name in ("label_layers", "mask_layers", "smooth_labels"):
            bits = getattr(self, name)
            if not (isinstance(bits, int) and 0 <= bits < (1 << max(self.volume_count, 0))):
                raise ValueError(f"feature {name}: expected a bit mask of the {self.volume_count} layers, got {bits!r}")

    def defines(self) -> list[tuple[str, int]]:
        """All ``#define NAME VALUE`` pairs, enum constants first, in a fixed order."""
        out: list[tuple[str, int]] = []
        for name, allowed in ENUMS.items():
            for index, value in enumerate(allowed):
                out.append((enum_constant(name, value), index))
        for name, allowed in ENUMS.items():
            out.append((name, allowed.index(getattr(self, name.lower()))))
        for name in FLAGS:
            out.append((name, int(getattr(self, name.lower()))))
        for name in COUNTS:
            out.append((name, int(getattr(self, name.lower()))))
        location = 1
        loc_depth = location if self.depth_output else -1
        location += int(self.depth_output)
        loc_steps = location if self.aov_steps else -1
        location += int(self.aov_steps)
        loc_normal = location if self.aov_normal else -1
        location += int(self.aov_normal)
        loc_coarse = location if self.aov_error else -1
        out.append(("LOC_DEPTH", loc_depth))
        out.append(("LOC_STEPS", loc_steps))
        out.append(("LOC_NORMAL", loc_normal))
        out.append(("LOC_COARSE", loc_coarse))  # three outputs from here
        split = ((self.mode == "dvr" and self.opacity_correction) or self.mode not in ("dvr", "iso")
                 or self.iso_opaque or self.iso_deferred)
        out.append(("SPLIT_PARTIAL_PIECES", int(split)))
        if self.volume_count:
            for name, allowed in VOLUMES_ENUMS.items():
                out += [(enum_constant(name, value), index) for index, value in enumerate(allowed)]
                out.append((name, allowed.index(getattr(self, name.lower()))))
            out += [(name, int(getattr(self, name.lower()))) for name in VOLUMES_COUNTS]
            out.append(("LAYER_UNIT", LAYER_UNIT))
        out.append(("VALUE_SKIPPING", int(value_skipping(self))))
        out.append(("VALUE_LISTS", int(value_skipping(self) and self.value_lists)))
        out.append(("ERROR_EXTREME", int(error_extreme(self))))
        return out

    def summary(self) -> str:
        """Short human-readable form for error messages and ``--print-shader``."""
        parts = []
        for f in fields(self):
            if f.name == "blend" and not self.volume_count:
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool):
                if value:
                    parts.append(f.name)
            elif isinstance(value, int):
                if value:
                    parts.append(f"{f.name}={value}")
            else:
                parts.append(f"{f.name}={value}")
        return " ".join(parts)


def all_identifiers() -> set[str]:
    """Every identifier the Python side defines for GLSL."""
    names = set(ENUMS) | set(FLAGS) | set(COUNTS) | set(DERIVED)
    for name, allowed in ENUMS.items():
        names |= {enum_constant(name, v) for v in allowed}
    return names | volumes_identifiers()


def volumes_identifiers() -> set[str]:
    """The identifiers defined only in programs of several volumes (``volume_count > 0``)."""
    names = set(VOLUMES_ENUMS) | set(VOLUMES_COUNTS) | {"LAYER_UNIT"}
    for name, allowed in VOLUMES_ENUMS.items():
        names |= {enum_constant(name, v) for v in allowed}
    return names


# Plain float32 sums of n pieces err by up to about n * 2^-25 (3e-5 at 1024
# pieces, below the GPU-vs-reference tolerance): dvr compiles compensated
# (Kahan) sums in only when a ray can have more pieces than this.
COMPENSATION_PIECES = 1024


def max_pieces(scene: Scene) -> float:
    """Upper bound on the pieces of one ray: the box diagonal over the step."""
    return math.hypot(*scene.volume.extent) / scene.world_step


# NEAR_OPAQUE_ALPHA (glvol.constants) is a compile-time switch: the float64
# row's fetch costs time even in a branch no pixel takes (docs/hard-cases.md,
# "Cost of the fixes").


def near_opaque(scene: Scene) -> bool:
    """Whether the TF's largest opacity, corrected for a full step, exceeds NEAR_OPAQUE_ALPHA."""
    tf = scene.transfer
    if tf is None:
        return False
    a = max(p[4] for p in tf.points)
    if a >= 1.0:
        return True
    ratio = scene.world_step / scene.reference_length
    return -math.expm1(ratio * math.log1p(-a)) > NEAR_OPAQUE_ALPHA


# Above this error of a full step's opacity read from the table's corrected
# alpha (transfer.interpolation_errors), dvr interpolates the optical-depth
# row instead, when that errs less: steps much longer than reference_step.
# A compile-time switch: the second table read costs in the hot loop.
ALPHA_LERP_TOLERANCE = 1.0e-6


def lerp_optical_depth(scene: Scene) -> bool:
    """Whether the table's optical depth gives a step's opacity better than its alpha (see ALPHA_LERP_TOLERANCE)."""
    tf = scene.transfer
    if tf is None:
        return False
    ratio = scene.world_step / scene.reference_length
    from_alpha, from_tau = interpolation_errors(tf, scene.render.tf_resolution, ratio)
    return from_alpha > ALPHA_LERP_TOLERANCE and from_tau < from_alpha


def resolve_skipping(scene: Scene) -> str:
    """The skipping kind a scene asks for, with ``"auto"`` resolved (see SKIPPING_EXACT_MODES)."""
    requested = scene.render.skipping
    if requested != "auto":
        return requested
    if scene.render.preintegrated:  # pieces pair with the previous sample: not across a gap
        return "none"
    if scene.transfer2d is not None:  # no occupancy rule for a 2-D TF yet (glvol/support.py)
        return "none"
    return AUTO_SKIPPING if scene.render.mode in SKIPPING_EXACT_MODES else "none"


OccupiedFraction = Callable[["Scene", "Features"], float]
SampledOccupancy = Callable[["Scene", "Features"], np.ndarray]
StructuresWanted = Callable[["Scene", "Features"], bool]
SampledRanges = Callable[["Scene"], skipping_structures.BrickRanges]


def features_for(scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = (),
                 occupied_fraction: OccupiedFraction | None = None,
                 occupied_lower_bound: OccupiedFraction | None = None,
                 sampled_occupancy: SampledOccupancy | None = None,
                 structures_wanted: StructuresWanted | None = None, bricked: bool = False,
                 sampled_value_ranges: SampledRanges | None = None) -> Features:
    """The features ``render()`` uses for ``scene``: only what it calls for is compiled in.

    The one place that decides them (the renderer, ``--print-shader`` and
    the benchmarks all call it).  ``skipping = "auto"`` is resolved here, in
    three steps:

    1. a lower bound of the occupied fraction from a few voxels per brick
       (``sampled_occupancy``, default :func:`brick_sampled_occupancy`; or
       ``occupied_lower_bound`` where the caller has its own, and then no
       step 2): above ``AUTO_NONE_MIN_OCCUPANCY`` the volume is dense under
       this classification and "auto" takes "none" without a pass over it;
    2. unless ``structures_wanted`` says the structures are wanted anyway
       (the renderer: they are built, or this volume was rendered before, so
       this is not its first frame), the first-frame cost model
       (:mod:`glvol.first_frame`) on that occupancy: "none" where building
       them would cost more than they save on one frame;
    3. the exact fraction (:func:`auto_skipping_kind`), which
       ``occupied_fraction`` computes (the renderer passes its cached ones;
       default: computed in numpy, the same arithmetic, :func:`brick_occupied_fraction`);
       mip and minip by value then take the seeded march ("hierarchy") instead of a
       proxy or list pass, except where the renderer renders in bricks (``bricked``;
       also where ``[render] brick_size`` is set), which keep the proxy; by per-tile
       lists (``value_lists``, :func:`takes_value_lists`) up to
       ``VALUE_LISTS_MAX_OCCUPANCY`` of the bricks occupied, by brick walks above.
    """
    if scene.layers:
        return layers_features(scene, depth, aov)
    features = _scene_features(scene, depth, aov)
    if scene.render.skipping == "auto" and features.skipping != "none":
        bricked = bricked or scene.render.brick_size is not None
        if occupied_lower_bound is not None:
            bound, sampled = occupied_lower_bound(scene, features), None
        else:
            sampled = (sampled_occupancy or brick_sampled_occupancy)(scene, features)
            bound = float(sampled.mean())
        later = bool(structures_wanted and structures_wanted(scene, features))
        itemsize = 4 if features.filter == "cubic" else scene.volume.data.dtype.itemsize  # coefficients

        def without_occupancy() -> Features:
            """Where occupancy says skipping does not pay: "none", but mip and minip by value
            ask the seeded march's own cost model (occupancy does not say what it skips)."""
            seeded = dataclasses.replace(features, skipping="hierarchy", value_lists=takes_value_lists(scene, bound))
            if sampled is not None and not bricked and value_skipping(seeded):
                ranges = (sampled_value_ranges or sampled_ranges)(scene)
                floor = skipping_structures.value_floor(ranges, features.mode, features.filter)
                estimate = value_march_estimate(scene, ranges, sampled, features.mode, floor, itemsize)
                if estimate.saving_s > (0.0 if later else estimate.cost_s):
                    return seeded
            return dataclasses.replace(features, skipping="none")

        if bound > AUTO_NONE_MIN_OCCUPANCY:
            return without_occupancy()
        if sampled is not None and not later:
            if not first_frame_estimate(scene, sampled, auto_skipping_kind(bound), itemsize).pays:
                return without_occupancy()
        fraction = (occupied_fraction or brick_occupied_fraction)(scene, features)
        kind = auto_skipping_kind(fraction)
        if not bricked and value_skipping(dataclasses.replace(features, skipping=kind)):
            # by value the seeded march's brick walk skips between the structures itself,
            # along the whole ray: a proxy or list pass would only cost (docs/skipping.md)
            kind = "hierarchy"
            features = dataclasses.replace(features, value_lists=takes_value_lists(scene, fraction))
        features = dataclasses.replace(features, skipping=kind)
    return features


def tf_index_map(scene: Scene, entries: int) -> tuple[float, float]:
    """``u_tf_map``: texel value -> data units -> index into a table of ``entries``, as one multiply-add."""
    storage = scene.volume.storage
    v0, v1 = scene.transfer.value_range
    scale = (entries - 1) / (v1 - v0)
    return storage.scale * scale, (storage.offset - v0) * scale


def tf_table_rgba(scene: Scene, features: Features) -> np.ndarray:
    """Row 0 of the GPU's TF table (float32): what is sampled, and what skipping classifies."""
    ratio = scene.world_step / scene.reference_length if features.opacity_correction else None
    table = scene.transfer.table(scene.render.tf_resolution, step_ratio=ratio,
                                 optical_depth=features.accumulation == "log")
    return np.asarray(table, dtype=np.float32)


def brick_occupancy(scene: Scene, features: Features, ranges: skipping_structures.BrickRanges,
                    tf_alpha: np.ndarray | None) -> np.ndarray:
    """Which bricks ``features``' classification occupies (glvol.skipping), from brick ranges;
    for mip skipping by value (:func:`value_skipping`) also only those above the value floor."""
    volume = scene.volume
    if features.mode == "iso":
        values = tuple(iso.value for iso in scene.isos)
        return skipping_structures.iso_occupancy(ranges, values, volume.storage.scale, volume.storage.offset)
    rule = skipping_structures.RULE_FOR_MODE.get(features.mode)
    if rule is None:
        raise UnsupportedError(
            f"[render] skipping = {features.skipping!r}: no occupancy rule for mode {features.mode!r}"
        )
    occupied = skipping_structures.tf_occupancy(ranges, tf_alpha, tf_index_map(scene, scene.render.tf_resolution),
                                                rule)
    if value_skipping(features):  # and the bricks that can raise the running maximum
        occupied &= skipping_structures.value_occupancy(ranges, features.mode, features.filter)
    return occupied


def brick_occupied_fraction(scene: Scene, features: Features) -> float:
    """Fraction of the volume's bricks ``features``' classification occupies (numpy, uncached)."""
    ranges = skipping_structures.reconstruction_ranges(scene.volume, features.filter)
    alpha = tf_table_rgba(scene, features)[:, 3].copy() if features.mode != "iso" else None
    return float(brick_occupancy(scene, features, ranges, alpha).mean())


def sampled_ranges(scene: Scene) -> skipping_structures.BrickRanges:
    """Sub-ranges of the bricks from a few voxels each (skipping.sampled_ranges), in texel units.

    Voxel values for every filter: the interpolating kernels (trilinear,
    Catmull-Rom, the prefiltered B-spline) take them at the voxel centres, so
    they lie within the reconstruction ranges too (up to the prefilter's
    float error; the bound only decides "auto", never the image).
    """
    storage = scene.volume.storage
    return skipping_structures.sampled_ranges(scene.volume.data, skipping_structures.BRICK, storage.scale,
                                              storage.offset)


def brick_sampled_occupancy(scene: Scene, features: Features) -> np.ndarray:
    """The bricks :func:`sampled_ranges` occupies: a subset of the occupied ones (numpy, uncached)."""
    alpha = tf_table_rgba(scene, features)[:, 3].copy() if features.mode != "iso" else None
    return brick_occupancy(scene, features, sampled_ranges(scene), alpha)


def brick_occupied_lower_bound(scene: Scene, features: Features) -> float:
    """A lower bound of :func:`brick_occupied_fraction` from :func:`sampled_ranges` (numpy, uncached)."""
    return float(brick_sampled_occupancy(scene, features).mean())


def _scene_features(scene: Scene, depth: bool, aov: tuple[str, ...]) -> Features:
    settings = scene.render
    mode = settings.mode
    dvr = mode == "dvr"
    iso = mode == "iso"
    shading = dvr and settings.shading
    plain = dvr and settings.accumulation == "plain"  # log accumulation has its own Kahan sums
    error = "error" in aov or "error" in settings.aov
    features = Features(
        mode=mode,
        filter=settings.filter,
        accumulation=settings.accumulation if dvr else "plain",
        # the coarser rules need every piece; "auto" skips none then (skipping is exact)
        skipping="none" if error and settings.skipping == "auto" else resolve_skipping(scene),
        opacity_correction=dvr and settings.opacity_correction,
        preintegrated=dvr and settings.preintegrated,
        termination=mode in ("dvr", "iso") and settings.termination < 1.0,
        jitter=settings.jitter,
        background=settings.background is not None,
        depth_output=depth,
        aov_steps="steps" in aov or "steps" in settings.aov,
        compensation=plain and max_pieces(scene) > COMPENSATION_PIECES,
        near_opaque=plain and settings.opacity_correction and not settings.preintegrated
        and near_opaque(scene),
        aov_normal="normal" in aov or "normal" in settings.aov,
        adaptive=iso and settings.adaptive,
        shading=shading,
        refine_method=settings.refine_method if iso else "bisection",
        iso_count=len(scene.isos) if iso else 0,
        num_lights=len(scene.lights) if (iso or shading) else 0,
        clip_planes=len(scene.clips) + (6 if scene.crop is not None else 0),
        mesh=bool(scene.meshes),
        shadows=dvr and settings.shadows,
        shadow_volume=dvr and settings.shadows and settings.shadow_method == "volume",
        occlusion=dvr and settings.occlusion,
        lerp_optical_depth=plain and settings.opacity_correction and not settings.preintegrated
        and lerp_optical_depth(scene),
        iso_opaque=iso and not settings.adaptive and all(s.opacity >= 1.0 for s in scene.isos),
        transfer_2d=dvr and scene.transfer2d is not None,
        aov_error=error,
        iso_deferred=iso and (settings.adaptive or any(s.opacity < 1.0 for s in scene.isos)),
    )
    return dataclasses.replace(features, long_rays=needs_long_rays(scene, features))


def layers_skipping(scene: Scene) -> str:
    """Skipping of several volumes: "proxy" (each layer's box of occupied bricks, exact in dvr) or "none";
    ``"auto"`` is "proxy" in dvr, "none" in mip (the TF of a maximum is not bounded by occupancy)."""
    requested = scene.render.skipping
    if requested == "auto":
        return "proxy" if scene.render.mode == "dvr" else "none"
    return requested


def layers_features(scene: Scene, depth: bool = False, aov: tuple[str, ...] = ()) -> Features:
    """The features of a scene with ``[[volume]]`` entries (glsl/volumes.frag).

    Skipping as :func:`layers_skipping` says (what it cannot do is refused
    by glvol.support); the blend defaults to "mix" in dvr and "additive" in mip.
    """
    settings = scene.render
    mode = settings.mode
    label_bits = sum(1 << i for i, layer in enumerate(scene.layers) if layer.is_labels)
    mask_bits = sum(1 << i for i, layer in enumerate(scene.layers) if layer.mask is not None)
    return Features(
        mode=mode,
        filter=settings.filter,
        skipping=layers_skipping(scene),
        opacity_correction=mode == "dvr" and settings.opacity_correction,
        termination=mode == "dvr" and settings.termination < 1.0,
        jitter=settings.jitter,
        background=settings.background is not None,
        depth_output=depth,
        aov_steps="steps" in aov or "steps" in settings.aov,
        aov_normal="normal" in aov or "normal" in settings.aov,
        aov_error="error" in aov or "error" in settings.aov,  # refused by glvol.support
        clip_planes=len(scene.clips) + (6 if scene.crop is not None else 0),
        mesh=bool(scene.meshes),
        iso_count=len(scene.isos) if mode == "iso" else 0,  # refused by glvol.support
        volume_count=len(scene.layers),
        blend=settings.blend or ("mix" if mode == "dvr" else "additive"),
        label_layers=label_bits,
        mask_layers=mask_bits,
        smooth_labels=sum(1 << i for i, layer in enumerate(scene.layers) if layer.is_smooth_labels),
    )


def uber_features(features: Features) -> Features:
    """The one-program-for-everything variant of ``features`` (benchmarks).

    Every effect that can be switched at run time is compiled in (the most
    clip planes, shadows, occlusion) and ``UBER`` makes each one test a
    uniform (``u_effects``, ``u_clip_count``) instead: the cost of runtime
    branches, against the specialized program ``features`` itself.  Meshes
    stay as they are (they need a separate raster pass either way).
    """
    return dataclasses.replace(
        features, clip_planes=MAX_CLIP_PLANES, shadows=features.mode == "dvr",
        occlusion=features.mode == "dvr", uber=True,
    )
