"""Scenes: one TOML file (or one object built in code) fully describes a render.

The schema is the SPEC's (``../shared/SPEC.md``).  Unknown keys, wrong types
and out-of-range values raise :class:`~glvol.errors.SceneError` naming the
file and the key; nothing is silently defaulted or clamped.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
import os
import re
import sys
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import layers as layer_model
from . import synthetic
from .camera import PROJECTIONS, Camera, unit_vector
from .constants import MAX_CLIP_PLANES, MAX_ISOS, MAX_LIGHTS, WORLD_LIMIT
from .errors import GlvolError, SceneError
from .layers import BLENDS, VolumeLayer
from .transfer import TransferFunction, validate_points, window_points
from .transfer2d import TransferFunction2D, load_transfer2d
from .volume import _STORAGE, NONFINITE_POLICIES, Volume

MODES = ("dvr", "mip", "minip", "average", "iso")
FILTERS = ("nearest", "linear", "linear-exact", "cubic", "catmull-rom", "bspline")
ACCUMULATIONS = ("plain", "log")
SKIPPING = ("none", "proxy", "hierarchy", "segments", "auto")
AOVS = ("steps", "normal", "error")
REFINE_METHODS = ("bisection", "secant")
SHADOW_METHODS = ("rays", "volume")
MAX_IMAGE_SIDE = 16384
MAX_SAMPLES = 4096  # [render] samples: jittered passes averaged (docs/accuracy.md)
_log = logging.getLogger("glvol")  # the package adds a NullHandler; the CLI prints to stderr
# 1 - termination must be below 1 in float32 (the GPU's u_min_transmittance):
# below 2^-24 the GPU stops after the first piece while the float64
# reference (below 2^-53) takes none (docs/hard-cases.md, the ranges table).
MIN_TERMINATION = 1e-7
# A float32 uniform: far below this it rounds to 0 on the GPU (docs/hard-cases.md).
MIN_OCCLUSION_RADIUS = 1e-30
# An eye farther from the box centre than this many box diagonals puts more
# float64 error into the centre-plane point q (|eye| * 2^-52) than float32
# resolves at the box (diagonal * 2^-24): 2^28 = 2.7e8, rounded down.
FAR_EYE_DIAGONALS = 1e8
# The image must be at least this fraction of the box diagonal tall where it
# meets the box's far side (ortho_height, or 2 d tan(fov/2) at distance d):
# smaller views lose the box in the rasterized proxy's float32 projection
# (docs/hard-cases.md: where it broke on llvmpipe; this keeps a wide margin).
MIN_VIEW_FRACTION = 1e-5
# Light intensities up to this keep the shaded colour of MAX_LIGHTS lights finite in float32.
MAX_LIGHT_INTENSITY = 1e30
# Light directions are normalised in float64 by the shading code (iso.scene_lights):
# their squared length must not under- or overflow.
LIGHT_DIRECTION_LENGTH = (1e-150, 1e150)
FLOAT32_MAX = float(np.finfo(np.float32).max)
# The TF's value span: (tf_resolution - 1) / span is a float32 uniform
# that must stay well inside float32's range (docs/hard-cases.md, the ranges table).
MIN_TF_SPAN = 1e-30
# [render] brick_size: voxels per brick axis (glvol/bricks.py; docs/bricks.md)
MAX_BRICK_SIZE = 4096
_BYTE_UNITS = {"B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
               "KIB": 2**10, "MIB": 2**20, "GIB": 2**30, "TIB": 2**40}


def parse_bytes(where: str, text: Any) -> int:
    """A byte count written as ``"512MiB"``, ``"1.5 GiB"``, ``"800MB"`` or ``"4096B"`` (> 0)."""
    import re

    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([A-Za-z]+)\s*", text) if isinstance(text, str) else None
    unit = match.group(2).upper() if match else ""
    if match is None or unit not in _BYTE_UNITS or float(match.group(1)) * _BYTE_UNITS[unit] < 1:
        raise SceneError(f"{where}: expected a size such as \"512MiB\" (units B, KB, MB, GB, TB, KiB, MiB, GiB, TiB), "
                         f"got {text!r}")
    return int(float(match.group(1)) * _BYTE_UNITS[unit])


@dataclass(frozen=True)
class RenderSettings:
    """How to render: mode, image size and quality knobs (SPEC ``[render]``).

    ``step`` and ``reference_step`` are in voxels of the smallest spacing.
    ``termination`` stops a ray once accumulated opacity reaches it (1.0
    disables early termination).  ``background`` is linear RGB or None.
    """

    mode: str = "dvr"
    width: int = 512
    height: int = 512
    step: float = 0.5
    termination: float = 0.99
    background: tuple[float, float, float] | None = None
    refine: int = 4
    refine_method: str = "bisection"
    adaptive: bool = False
    filter: str = "linear"
    tf_resolution: int = 4096
    opacity_correction: bool = True
    preintegrated: bool = False
    accumulation: str = "plain"
    jitter: bool = False
    skipping: str = "auto"
    shading: bool = False
    shadows: bool = False
    shadow_method: str = "rays"
    occlusion: bool = False
    occlusion_radius: float = 4.0
    aov: tuple[str, ...] = ()
    samples: int = 1
    brick_size: int | None = None
    memory_budget: str | None = None
    blend: str | None = None  # several volumes: "mix" | "additive" | "max" (glvol/layers.py; docs/volumes.md)

    def __post_init__(self) -> None:
        _choice("[render] mode", self.mode, MODES)
        _choice("[render] filter", self.filter, FILTERS)
        _choice("[render] skipping", self.skipping, SKIPPING)
        _choice("[render] accumulation", self.accumulation, ACCUMULATIONS)
        _choice("[render] refine_method", self.refine_method, REFINE_METHODS)
        _choice("[render] shadow_method", self.shadow_method, SHADOW_METHODS)
        for key in ("width", "height"):
            v = getattr(self, key)
            if not (_is_int(v) and 1 <= v <= MAX_IMAGE_SIDE):
                raise SceneError(f"[render] {key}: expected an integer in 1..{MAX_IMAGE_SIDE}, got {v!r}")
        if not (_is_num(self.step) and self.step > 0):
            raise SceneError(f"[render] step: expected a number > 0 (voxels), got {self.step!r}")
        if not (_is_num(self.termination) and MIN_TERMINATION <= self.termination <= 1):
            raise SceneError(
                f"[render] termination: expected {MIN_TERMINATION:g} <= termination <= 1, got {self.termination!r}"
            )
        if not (_is_int(self.refine) and 0 <= self.refine <= 32):
            raise SceneError(f"[render] refine: expected an integer in 0..32, got {self.refine!r}")
        if not (_is_int(self.tf_resolution) and 2 <= self.tf_resolution <= 16384):
            raise SceneError(f"[render] tf_resolution: expected an integer in 2..16384, got {self.tf_resolution!r}")
        if self.background is not None:
            bg = _color("[render] background", self.background)
            object.__setattr__(self, "background", bg)
        if not (_is_num(self.occlusion_radius) and MIN_OCCLUSION_RADIUS <= self.occlusion_radius <= 1e6):
            raise SceneError(
                f"[render] occlusion_radius: expected {MIN_OCCLUSION_RADIUS:g} .. 1e6 voxels, "
                f"got {self.occlusion_radius!r}"
            )
        for key in ("opacity_correction", "preintegrated", "jitter", "shading", "shadows", "occlusion", "adaptive"):
            if not isinstance(getattr(self, key), bool):
                raise SceneError(f"[render] {key}: expected true or false, got {getattr(self, key)!r}")
        if self.preintegrated is True and self.mode != "dvr":
            raise SceneError(f"[render] preintegrated: only mode \"dvr\" uses it, got mode {self.mode!r}")
        if self.brick_size is not None and not (_is_int(self.brick_size) and 1 <= self.brick_size <= MAX_BRICK_SIZE):
            raise SceneError(f"[render] brick_size: expected an integer in 1..{MAX_BRICK_SIZE} (voxels), "
                             f"got {self.brick_size!r}")
        if self.memory_budget is not None:
            parse_bytes("[render] memory_budget", self.memory_budget)
        if self.accumulation != "plain" and self.mode != "dvr":
            raise SceneError(
                f"[render] accumulation: only mode \"dvr\" composites, got mode {self.mode!r}"
            )
        if isinstance(self.aov, str) or not isinstance(self.aov, (tuple, list)):
            raise SceneError(f"[render] aov: expected a list of names ({', '.join(AOVS)}), got {self.aov!r}")
        aov = tuple(self.aov)
        for index, name in enumerate(aov):
            _choice(f"[render] aov[{index}]", name, AOVS)
        object.__setattr__(self, "aov", aov)
        if not (_is_int(self.samples) and 1 <= self.samples <= MAX_SAMPLES):
            raise SceneError(f"[render] samples: expected an integer in 1..{MAX_SAMPLES} (jittered passes), "
                             f"got {self.samples!r}")
        if self.blend is not None:
            _choice("[render] blend", self.blend, BLENDS)
        if self.samples > 1 and not self.jitter:
            raise SceneError(f"[render] samples = {self.samples}: the passes differ only by their jitter; "
                             "set jitter = true")


@dataclass(frozen=True)
class IsoSurface:
    """One iso value (data units) with its linear colour and opacity in [0, 1]."""

    value: float
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    opacity: float = 1.0

    def __post_init__(self) -> None:
        if not (_is_num(self.value) and abs(self.value) <= FLOAT32_MAX):
            raise SceneError(
                f"[[iso]] value: expected a number within float32's range (|value| <= {FLOAT32_MAX:.8g}), "
                f"got {self.value!r}"
            )
        object.__setattr__(self, "color", _color("[[iso]] color", self.color))
        if not (_is_num(self.opacity) and 0 <= self.opacity <= 1):
            raise SceneError(f"[[iso]] opacity: expected a number in [0, 1], got {self.opacity!r}")


@dataclass(frozen=True)
class Light:
    """A directional light: ``direction`` is the way the light travels (world)."""

    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "direction", _direction("[[light]] direction", self.direction))
        length = _length(self.direction)
        if not LIGHT_DIRECTION_LENGTH[0] <= length <= LIGHT_DIRECTION_LENGTH[1]:
            raise SceneError(
                f"[[light]] direction: length {length:.3g}; expected {LIGHT_DIRECTION_LENGTH[0]:g} .. "
                f"{LIGHT_DIRECTION_LENGTH[1]:g} (the shading code normalises it in float64)"
            )
        object.__setattr__(self, "color", _color("[[light]] color", self.color))
        if not (_is_num(self.intensity) and 0 <= self.intensity <= MAX_LIGHT_INTENSITY):
            raise SceneError(
                f"[[light]] intensity: expected a number in [0, {MAX_LIGHT_INTENSITY:g}], got {self.intensity!r}"
            )


@dataclass(frozen=True)
class ClipPlane:
    """Keeps the half-space ``dot(p, normal) <= offset`` (world units)."""

    normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    offset: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _direction("[[clip]] normal", self.normal))
        if not (_is_num(self.offset) and math.isfinite(self.offset)):
            raise SceneError(f"[[clip]] offset: expected a finite number, got {self.offset!r}")
        distance = self.offset / _length(self.normal) if self.offset else 0.0
        if not abs(distance) <= WORLD_LIMIT:
            raise SceneError(
                f"[[clip]] offset: the plane is {abs(distance):.3g} world units from the origin "
                f"(offset / |normal|); the limit is {WORLD_LIMIT:g}"
            )

    def unit(self) -> tuple[np.ndarray, float]:
        """``(n / |n|, offset / |n|)`` in float64: the same half-space with a unit normal."""
        return unit_vector(self.normal), self.offset / _length(self.normal)


@dataclass(frozen=True)
class CropBox:
    """Keeps the world-space box ``min <= p <= max`` (SPEC extension ``[crop]``)."""

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo, hi = _vec3("[crop] min", self.min), _vec3("[crop] max", self.max)
        for key, v in (("min", lo), ("max", hi)):
            if not max(abs(x) for x in v) <= WORLD_LIMIT:
                raise SceneError(f"[crop] {key}: {list(v)} is beyond {WORLD_LIMIT:g} world units")
        for axis, a, b in zip("xyz", lo, hi, strict=True):
            if not a < b:
                raise SceneError(f"[crop] min/max: expected min < max along {axis}, got {a} and {b}")
        object.__setattr__(self, "min", lo)
        object.__setattr__(self, "max", hi)

    def planes(self) -> tuple[ClipPlane, ...]:
        """The six clip planes whose kept half-spaces intersect to this box."""
        out = []
        for axis in range(3):
            n = [0.0, 0.0, 0.0]
            n[axis] = 1.0
            out.append(ClipPlane(tuple(n), self.max[axis]))  # x <= max
            n = [0.0, 0.0, 0.0]
            n[axis] = -1.0
            out.append(ClipPlane(tuple(n), -self.min[axis]))  # -x <= -min
        return tuple(out)


# A mesh transform whose smallest singular value is below this fraction of
# its largest flattens the mesh below float32 resolution (2^-24 = 6e-8).
MESH_MIN_CONDITION = 1e-6
IDENTITY = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))


@dataclass(frozen=True)
class MeshSpec:
    """An opaque triangle mesh file (PLY/OBJ) in world units.

    ``transform`` is a row-major 4x4 affine matrix applied to the file's
    vertices (``p_world = M @ [p, 1]``); its last row must be ``0 0 0 1``.
    """

    path: Path
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    shading: bool = True
    transform: tuple[tuple[float, float, float, float], ...] = IDENTITY

    def __post_init__(self) -> None:
        if not isinstance(self.path, (str, os.PathLike)) or not str(self.path).strip():
            raise SceneError(f"[[mesh]] path: expected a file path, got {self.path!r}")
        object.__setattr__(self, "path", Path(self.path))
        object.__setattr__(self, "color", _color("[[mesh]] color", self.color))
        if not isinstance(self.shading, bool):
            raise SceneError(f"[[mesh]] shading: expected true or false, got {self.shading!r}")
        m = self.transform
        try:
            rows = tuple(tuple(row) for row in m)
        except TypeError:
            rows = ()
        if len(rows) != 4 or not all(
            len(row) == 4 and all(_is_num(x) and math.isfinite(x) for x in row) for row in rows
        ):
            raise SceneError(f"[[mesh]] transform: expected 4 rows of 4 finite numbers, got {m!r}")
        rows = tuple(tuple(float(x) for x in row) for row in rows)
        if rows[3] != (0.0, 0.0, 0.0, 1.0):
            raise SceneError(f"[[mesh]] transform: the last row must be [0, 0, 0, 1], got {list(rows[3])}")
        singular = np.linalg.svd(np.array(rows)[:3, :3], compute_uv=False)
        if not singular[-1] > MESH_MIN_CONDITION * singular[0]:
            raise SceneError(
                f"[[mesh]] transform: the 3x3 part is singular or nearly so (singular values "
                f"{singular[0]:.3g} .. {singular[-1]:.3g}, ratio below {MESH_MIN_CONDITION:g}: flat in float32)"
            )
        object.__setattr__(self, "transform", rows)


@dataclass(frozen=True)
class Keyframe:
    """One ``[[keyframe]]``: the state at ``time`` (seconds) of what it sets; an
    animation interpolates each property linearly between the keyframes that
    set it (constant before the first and after the last).

    ``eye``/``target``/``up``: the camera; ``points``: TF control points (every
    keyframe that sets them has the same count); ``iso``: the first
    ``[[iso]]`` value; ``clip``: the first ``[[clip]]`` as ``[nx, ny, nz, offset]``.
    """

    time: float
    eye: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    up: tuple[float, float, float] | None = None
    points: tuple[tuple[float, float, float, float, float], ...] | None = None
    iso: float | None = None
    clip: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if not (_is_num(self.time) and math.isfinite(self.time) and self.time >= 0):
            raise SceneError(f"[[keyframe]] time: expected a finite number >= 0 (seconds), got {self.time!r}")
        for key in ("eye", "target", "up"):
            if getattr(self, key) is not None:
                object.__setattr__(self, key, _vec3(f"[[keyframe]] {key}", getattr(self, key)))
        if self.up is not None and not any(self.up):
            raise SceneError("[[keyframe]] up: must not be the zero vector")
        if self.points is not None:
            pts = tuple(tuple(float(x) for x in p) for p in self.points)
            validate_points(pts, "[[keyframe]] points")
            object.__setattr__(self, "points", pts)
        if self.iso is not None and not (_is_num(self.iso) and math.isfinite(self.iso)):
            raise SceneError(f"[[keyframe]] iso: expected a finite number, got {self.iso!r}")
        if self.clip is not None:
            c = tuple(self.clip)
            if len(c) != 4 or not all(_is_num(x) and math.isfinite(x) for x in c) or not any(c[:3]):
                raise SceneError(f"[[keyframe]] clip: expected [nx, ny, nz, offset] with a non-zero normal, got {c!r}")
            object.__setattr__(self, "clip", tuple(float(x) for x in c))


@dataclass(frozen=True)
class VolumeSource:
    """Where a scene's volume came from (kept so a scene can be saved again)."""

    path: Path | None = None
    synthetic: str | None = None
    size: int | None = None
    url: str | None = None  # [volume] url: a zarr store zarr/fsspec open (glvol/stores.py:open_zarr)
    options: tuple[tuple[str, Any], ...] = ()
    nonfinite: str = "error"
    orientation: str | None = None  # [volume] orientation of a bare array
    # time series ([volume] time, paths; docs/tf2d-time.md): ``path`` is the file read
    paths: tuple[Path, ...] | None = None  # [volume] paths: one 3-D file per time step
    time: int | None = None  # the step shown
    steps: int | None = None  # how many the series has


def _frozen(value: Any) -> Any:
    return tuple(_frozen(v) for v in value) if isinstance(value, list) else value


def _thawed(value: Any) -> Any:
    return [_thawed(v) for v in value] if isinstance(value, tuple) else value


@dataclass(frozen=True)
class TableKeys:
    """The keys a ``[transfer]`` or ``[camera]`` table was written with.

    A preset, a window or a named view is resolved on load (to points, or to
    an eye); :meth:`Scene.save` writes these keys back instead of the
    resolved values whenever resolving them again for the scene being saved
    gives exactly its transfer function or camera, so the file keeps the
    user's intent and still renders the same.
    """

    items: tuple[tuple[str, Any], ...]

    @classmethod
    def of(cls, table: Any) -> TableKeys | None:
        return cls(tuple((k, _frozen(v)) for k, v in table.items())) if isinstance(table, dict) else None

    def as_dict(self) -> dict[str, Any]:
        return {k: _thawed(v) for k, v in self.items}


@dataclass(frozen=True)
class Scene:
    """Everything one render needs.

    Parameters
    ----------
    volume : Volume
        The scalar field and its spacing.
    transfer : TransferFunction or None
        Required for every mode except ``iso``.
    render : RenderSettings
    camera : Camera
    isos, lights, clips, meshes : tuples
        ``[[iso]]``, ``[[light]]``, ``[[clip]]``, ``[[mesh]]`` entries.
    crop : CropBox or None
        ``[crop]``: keep only the part of the volume inside this world box.
    """

    volume: Volume
    transfer: TransferFunction | None = None
    render: RenderSettings = field(default_factory=RenderSettings)
    camera: Camera = field(default_factory=Camera)
    isos: tuple[IsoSurface, ...] = ()
    lights: tuple[Light, ...] = ()
    clips: tuple[ClipPlane, ...] = ()
    meshes: tuple[MeshSpec, ...] = ()
    crop: CropBox | None = None
    source: VolumeSource | None = None
    path: Path | None = None
    keyframes: tuple[Keyframe, ...] = ()  # [[keyframe]]: only animations (glvol animate) use them
    transfer_keys: TableKeys | None = None  # [transfer] as written (presets, windows): see TableKeys
    camera_keys: TableKeys | None = None    # [camera] as written (named views): see TableKeys
    transfer2d: TransferFunction2D | None = None  # [transfer2d]: instead of [transfer] (glvol/transfer2d.py)
    # [[volume]] entries (several volumes in one ray cast, glvol/layers.py); empty for the
    # single [volume] form.  With layers, ``volume`` and ``transfer`` are the first layer's.
    layers: tuple[VolumeLayer, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.volume, Volume):
            if not isinstance(self.volume, np.ndarray):
                raise SceneError(f"Scene volume: expected a glvol.Volume or a numpy array, got {_type(self.volume)}")
            object.__setattr__(self, "volume", Volume(self.volume))
        for name, cls in (("transfer", TransferFunction), ("crop", CropBox), ("source", VolumeSource),
                          ("transfer2d", TransferFunction2D)):
            value = getattr(self, name)
            if value is not None and not isinstance(value, cls):
                raise SceneError(f"Scene {name}: expected a {cls.__name__} or None, got {_type(value)}")
        for name, cls in (("render", RenderSettings), ("camera", Camera)):
            if not isinstance(getattr(self, name), cls):
                raise SceneError(f"Scene {name}: expected a {cls.__name__}, got {_type(getattr(self, name))}")
        for name, cls in (("isos", IsoSurface), ("lights", Light), ("clips", ClipPlane), ("meshes", MeshSpec)):
            value = getattr(self, name)
            if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)):
                raise SceneError(f"Scene {name}: expected a tuple of {cls.__name__}, got {_type(value)}")
            for index, item in enumerate(value):
                if not isinstance(item, cls):
                    raise SceneError(f"Scene {name}[{index}]: expected a {cls.__name__}, got {_type(item)}")
            object.__setattr__(self, name, tuple(value))
        if self.path is not None and not isinstance(self.path, (str, os.PathLike)):
            raise SceneError(f"Scene path: expected a file path or None, got {_type(self.path)}")
        if self.transfer is not None:
            values = [p[0] for p in self.transfer.points]
            span = max(values) - min(values)
            if 0 < span < MIN_TF_SPAN:
                raise SceneError(
                    f"[transfer] points: the values span {span:.3g} ({min(values):.6g} to {max(values):.6g}); "
                    f"the GPU's table index (tf_resolution - 1) / span overflows float32 below {MIN_TF_SPAN:g}"
                )
        _check_layers(self)
        diagonal = float(np.linalg.norm(self.box_extent))
        eye = _length(self.camera.eye)
        if eye > FAR_EYE_DIAGONALS * diagonal:
            raise SceneError(
                f"[camera] eye: {eye:.3g} world units from the volume's centre, more than {FAR_EYE_DIAGONALS:g} "
                f"box diagonals ({diagonal:.3g}); farther, the float64 ray set-up errs by more than float32 "
                "resolves at the box"
            )
        camera = self.camera
        if camera.projection == "orthographic":
            view, key = camera.ortho_height, "ortho_height"
        else:
            view, key = 2.0 * (eye + 0.5 * diagonal) * math.tan(math.radians(camera.fov) / 2.0), "fov"
        if view < MIN_VIEW_FRACTION * diagonal:
            raise SceneError(
                f"[camera] {key}: the view is {view:.3g} world units tall at the volume, less than "
                f"{MIN_VIEW_FRACTION:g} of its diagonal ({diagonal:.3g}); the GPU's float32 projection cannot "
                "resolve so narrow a view"
            )
        if self.render.mode == "iso":
            if not self.isos:
                raise SceneError("[render] mode = \"iso\" needs at least one [[iso]] entry")
            if len(self.isos) > MAX_ISOS:
                raise SceneError(f"[[iso]]: at most {MAX_ISOS} entries, got {len(self.isos)}")
        elif self.transfer is None and self.transfer2d is None and not self.layers:
            raise SceneError(f"[transfer] is required for mode {self.render.mode!r}")
        if self.transfer is not None and self.transfer2d is not None:
            raise SceneError("[transfer2d]: a scene has either [transfer] or [transfer2d], not both")
        if self.layers and self.transfer2d is not None:
            raise SceneError("[transfer2d]: not implemented with [[volume]] entries (several volumes); "
                             "give each [[volume]] a [volume.transfer]")
        _check_keyframes(self)
        if len(self.lights) > MAX_LIGHTS:
            raise SceneError(f"[[light]]: at most {MAX_LIGHTS} entries, got {len(self.lights)}")
        if len(self.all_clip_planes) > MAX_CLIP_PLANES:
            raise SceneError(
                f"[[clip]]: at most {MAX_CLIP_PLANES} planes ([crop] counts 6), got {len(self.all_clip_planes)}"
            )

    @property
    def all_clip_planes(self) -> tuple[ClipPlane, ...]:
        """``[[clip]]`` planes followed by the six planes of ``[crop]``, if any."""
        return self.clips + (self.crop.planes() if self.crop is not None else ())

    def light_direction(self) -> np.ndarray:
        """Unit world direction the first light travels; default head light = camera forward."""
        if self.lights:
            d = np.asarray(self.lights[0].direction, dtype=np.float64)
        else:
            d, _, _ = self.camera.basis()
        return unit_vector(d)

    def clip_plane_array(self, count: int | None = None) -> np.ndarray:
        """``(count, 4)`` rows ``(normal, offset)``: ``[[clip]]`` then ``[crop]``, padded.

        Padding rows keep everything (normal 0, offset 0: ``0 <= 0``); the uber
        program skips them anyway by ``u_clip_count``.
        """
        planes = self.all_clip_planes
        count = len(planes) if count is None else count
        if count > MAX_CLIP_PLANES or len(planes) > count:
            raise ValueError(f"clip planes: {len(planes)} do not fit in {count} (max {MAX_CLIP_PLANES})")
        out = np.zeros((count, 4), dtype=np.float64)
        for i, plane in enumerate(planes):  # unit normals: float32 sees no tiny or huge products
            out[i, :3], out[i, 3] = plane.unit()
        return out

    @property
    def world_step(self) -> float:
        """Step length in world units: ``step * min(spacing)`` (several volumes: of the finest world voxel edge)."""
        if self.layers:
            return self.render.step * layer_model.step_unit(self.layers)
        return self.render.step * min(self.volume.spacing)

    @property
    def box_extent(self) -> np.ndarray:
        """Extent of the box the camera sees: the volume's, or (several volumes) the origin-centred box holding all."""
        return layer_model.symmetric_extent(self.layers) if self.layers else self.volume.extent

    @classmethod
    def of_layers(cls, volume_layers: Any, **fields: Any) -> Scene:
        """A scene of several volumes (:class:`glvol.layers.VolumeLayer`); ``fields`` as for :class:`Scene`."""
        volume_layers = tuple(volume_layers)
        if not volume_layers:
            raise SceneError("Scene.of_layers: expected at least one VolumeLayer")
        return cls(volume=volume_layers[0].volume, transfer=volume_layers[0].transfer, layers=volume_layers,
                   **fields)

    @property
    def reference_length(self) -> float:
        """``d_ref = reference_step * min(spacing)`` in world units."""
        ref = self.transfer.reference_step if self.transfer is not None else (
            self.transfer2d.reference_step if self.transfer2d is not None else 1.0)
        return ref * min(self.volume.spacing)

    def at_time(self, time: int) -> Scene:
        """This scene at step ``time`` of its volume's time series (``[volume] time``); only the
        volume (and its source) changes.  The step is read from its file now."""
        src = self.source
        if src is None or src.steps is None:
            raise SceneError("[volume] time: the scene's volume is not a time series")
        if not (_is_int(time) and 0 <= time < src.steps):
            raise SceneError(f"[volume] time = {time!r}: the series has {src.steps} steps (0..{src.steps - 1})")
        if time == src.time:
            return self
        volume, source = _read_file_volume(None if src.paths else src.path, src.paths, time, dict(src.options),
                                           src.orientation, src.nonfinite, self.volume.spacing, announce=False)
        return self.replace(volume=volume, source=source)

    def replace(self, **changes: Any) -> Scene:
        """A copy with top-level fields replaced (``render=``, ``camera=``, ...)."""
        return dataclasses.replace(self, **changes)

    def with_render(self, **changes: Any) -> Scene:
        """A copy with ``[render]`` settings replaced, e.g. ``scene.with_render(step=0.25)``."""
        return dataclasses.replace(self, render=dataclasses.replace(self.render, **changes))

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read and validate a TOML scene file; errors name the file and the key."""
        return load_scene(path)

    def save(self, path: str | Path) -> Path:
        """Write this scene as a TOML file that :meth:`load` reads back to the same render.

        The volume is referenced by its source (file path, relative to the
        new file's folder where possible, or synthetic name); a scene built
        in code from an array gets the array written beside it as
        ``<stem>.volume.npy``.  Returns the path written.
        """
        return save_scene(self, path)


# --------------------------------------------------------------------------- helpers


def _type(value: Any) -> str:
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def _length(v: Any) -> float:
    """Euclidean length in float64 without overflow (scaled by the largest component)."""
    a = np.asarray(v, dtype=np.float64)
    m = float(np.max(np.abs(a)))
    return 0.0 if m == 0 else m * float(np.linalg.norm(a / m))


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _choice(where: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise SceneError(f"{where}: expected one of {', '.join(map(repr, choices))}, got {value!r}")


def _vec3(where: str, value: Any) -> tuple[float, float, float]:
    try:
        v = tuple(value)
    except TypeError:
        raise SceneError(f"{where}: expected 3 numbers, got {value!r}") from None
    if len(v) != 3 or not all(_is_num(x) and math.isfinite(x) for x in v):
        raise SceneError(f"{where}: expected 3 finite numbers, got {value!r}")
    return tuple(float(x) for x in v)  # type: ignore[return-value]


def _color(where: str, value: Any) -> tuple[float, float, float]:
    v = _vec3(where, value)
    if not all(0.0 <= x <= 1.0 for x in v):
        raise SceneError(f"{where}: colour components must be in [0, 1], got {list(v)}")
    return v


def _direction(where: str, value: Any) -> tuple[float, float, float]:
    v = _vec3(where, value)
    if not any(v):
        raise SceneError(f"{where}: must not be the zero vector")
    return v


class _Table:
    """Typed, strict access to one TOML table; :meth:`done` rejects unknown keys."""

    def __init__(self, data: Any, where: str) -> None:
        if not isinstance(data, dict):
            raise SceneError(f"{where}: expected a table, got {type(data).__name__}")
        self.data = data
        self.where = where
        self.used: set[str] = set()

    # When a set, every (table, key) the loader asks for is added to it: the
    # loader's schema, which tests compare with what Scene.save writes.
    schema_log: set[tuple[str, str]] | None = None

    def _ask(self, key: str) -> None:
        if _Table.schema_log is not None:
            _Table.schema_log.add((re.sub(r"\[\d+\]", "", self.where), key))

    def has(self, key: str) -> bool:
        self._ask(key)
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        self._ask(key)
        self.used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise SceneError(f"{self.where} {key}: required key is missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = None) -> Any:
        v = self._get(key, default)
        if v is not default and not (_is_num(v) and math.isfinite(v)):
            raise SceneError(f"{self.where} {key}: expected a finite number, got {v!r}")
        return float(v) if v is not None and v is not _REQUIRED else v

    def integer(self, key: str, default: Any = None) -> Any:
        v = self._get(key, default)
        if v is not default and not _is_int(v):
            raise SceneError(f"{self.where} {key}: expected an integer, got {v!r}")
        return v

    def boolean(self, key: str, default: Any = None) -> Any:
        v = self._get(key, default)
        if v is not default and not isinstance(v, bool):
            raise SceneError(f"{self.where} {key}: expected true or false, got {v!r}")
        return v

    def string(self, key: str, default: Any = None) -> Any:
        v = self._get(key, default)
        if v is not default and not isinstance(v, str):
            raise SceneError(f"{self.where} {key}: expected a string, got {v!r}")
        return v

    def array(self, key: str, default: Any = None) -> Any:
        v = self._get(key, default)
        if v is not default and not isinstance(v, list):
            raise SceneError(f"{self.where} {key}: expected an array, got {v!r}")
        return v

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise SceneError(f"{self.where}: unknown key {unknown[0]!r}")


_REQUIRED = object()
_TOP_LEVEL = ("volume", "transfer", "render", "camera", "iso", "light", "clip", "mesh", "crop", "keyframe",
              "transfer2d")


def _kwargs(**values: Any) -> dict[str, Any]:
    return {k: v for k, v in values.items() if v is not None}


MAX_SCENE_BYTES = 16 * 2**20  # a scene is a few kB of TOML; TF tables of 10^5 points still fit


def load_scene(path: str | Path) -> Scene:
    """Load a scene file (a regular file of at most :data:`MAX_SCENE_BYTES`).  See :class:`Scene`."""
    from .io import file_kind

    path = Path(path)
    kind = file_kind(path)
    if kind == "not found":
        raise SceneError(f"{path}: scene file not found")
    if kind is not None:
        raise SceneError(f"{path}: {kind}, not a scene file")
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_SCENE_BYTES + 1)
        if len(data) > MAX_SCENE_BYTES:
            raise SceneError(
                f"{path}: scene file is larger than {MAX_SCENE_BYTES // 2**20} MiB (the limit for a scene)"
            )
        text = data.decode("utf-8")
    except OSError as exc:
        raise SceneError(f"{path}: cannot read scene file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: scene file is not UTF-8 text ({exc})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: invalid TOML ({exc})") from None
    except RecursionError:  # tomllib recurses once per nested array or inline table
        raise SceneError(f"{path}: arrays or inline tables nested too deeply for the TOML reader") from None
    try:
        return scene_from_dict(doc, base_dir=path.parent, path=path)
    except GlvolError as exc:
        message = str(exc)
        if not message.startswith(str(path)):
            message = f"{path}: {message}"
        raise type(exc)(message) from None


def _entries(doc: dict, key: str) -> list[_Table]:
    value = doc.get(key, [])
    if isinstance(value, dict):
        raise SceneError(f"[[{key}]]: expected an array of tables ([[{key}]]), got a single [{key}] table")
    if not isinstance(value, list):
        raise SceneError(f"[[{key}]]: expected an array of tables, got {value!r}")
    return [_Table(item, f"[[{key}]][{i}]") for i, item in enumerate(value)]


def scene_from_dict(doc: dict, base_dir: Path = Path("."), path: Path | None = None) -> Scene:
    """Build a :class:`Scene` from a parsed TOML document; relative paths resolve
    against ``base_dir``."""
    from . import io
    unknown = sorted(set(doc) - set(_TOP_LEVEL))
    if unknown:
        raise SceneError(f"unknown table [{unknown[0]}]")
    if "volume" not in doc:
        raise SceneError("[volume]: required table is missing")
    render_doc = doc.get("render", {})
    bricked = isinstance(render_doc, dict) and render_doc.get("brick_size") is not None

    mode = render_doc.get("mode", "dvr") if isinstance(render_doc, dict) else "dvr"
    scene_layers: tuple[VolumeLayer, ...] = ()
    transfer, hints = None, {}
    if isinstance(doc["volume"], list):  # [[volume]]: several volumes (glvol/layers.py)
        if "transfer" in doc:
            raise SceneError("[transfer]: with [[volume]] each volume has its own [volume.transfer]")
        scene_layers = _load_layers(doc["volume"], base_dir, mode)
        volume, source, transfer = scene_layers[0].volume, scene_layers[0].source, scene_layers[0].transfer
    else:
        volume, source = _load_volume(_Table(doc["volume"], "[volume]"), base_dir, bricked=bricked)
    if "transfer" in doc:
        transfer, hints = _load_transfer(_Table(doc["transfer"], "[transfer]"), volume, mode)

    r = _Table(render_doc, "[render]")
    if mode == "dvr" and isinstance(render_doc, dict):  # a preset's render hints; explicit keys win
        r = _Table({**{k: v for k, v in hints.items() if k not in render_doc}, **render_doc}, "[render]")
    background = r.array("background")
    aov = r.array("aov")
    render = RenderSettings(
        **_kwargs(
            mode=r.string("mode"),
            width=r.integer("width"),
            height=r.integer("height"),
            step=r.number("step"),
            termination=r.number("termination"),
            background=tuple(background) if background is not None else None,
            refine=r.integer("refine"),
            refine_method=r.string("refine_method"),
            adaptive=r.boolean("adaptive"),
            filter=r.string("filter"),
            tf_resolution=r.integer("tf_resolution"),
            opacity_correction=r.boolean("opacity_correction"),
            preintegrated=r.boolean("preintegrated"),
            accumulation=r.string("accumulation"),
            jitter=r.boolean("jitter"),
            skipping=r.string("skipping"),
            shading=r.boolean("shading"),
            shadows=r.boolean("shadows"),
            shadow_method=r.string("shadow_method"),
            occlusion=r.boolean("occlusion"),
            occlusion_radius=r.number("occlusion_radius"),
            aov=tuple(aov) if aov is not None else None,
            samples=r.integer("samples"),
            brick_size=r.integer("brick_size"),
            memory_budget=r.string("memory_budget"),
            blend=r.string("blend"),
        )
    )
    r.done()

    camera = _load_camera(_Table(doc.get("camera", {}), "[camera]"), _camera_volume(volume, scene_layers), render)

    isos = []
    for t in _entries(doc, "iso"):
        color = t.array("color")
        isos.append(IsoSurface(**_kwargs(
            value=t.number("value", _REQUIRED),
            color=tuple(color) if color is not None else None,
            opacity=t.number("opacity"),
        )))
        t.done()
    lights = []
    for t in _entries(doc, "light"):
        d, col = t.array("direction"), t.array("color")
        lights.append(Light(**_kwargs(
            direction=tuple(d) if d is not None else None,
            color=tuple(col) if col is not None else None,
            intensity=t.number("intensity"),
        )))
        t.done()
    clips = []
    for t in _entries(doc, "clip"):
        n = t.array("normal")
        clips.append(ClipPlane(**_kwargs(normal=tuple(n) if n is not None else None, offset=t.number("offset"))))
        t.done()
    meshes = []
    for t in _entries(doc, "mesh"):
        col = t.array("color")
        mesh_path = _resolve(base_dir, _nonempty_path(f"{t.where} path", t.string("path", _REQUIRED)))
        kind = io.file_kind(mesh_path)
        if kind == "not found":
            raise SceneError(f"{t.where} path: file not found: {mesh_path}")
        if kind is not None:
            raise SceneError(f"{t.where} path: {mesh_path} is {kind}, not a mesh file")
        transform = t.array("transform")
        spec = MeshSpec(**_kwargs(
            path=mesh_path, color=tuple(col) if col is not None else None, shading=t.boolean("shading"),
            transform=transform,
        ))
        t.done()
        from .mesh import load_mesh

        load_mesh(spec)  # read once here, so a bad file is reported with the scene file before rendering
        meshes.append(spec)
    crop = None
    if "crop" in doc:
        t = _Table(doc["crop"], "[crop]")
        lo, hi = t.array("min", _REQUIRED), t.array("max", _REQUIRED)
        t.done()
        crop = CropBox(_vec3("[crop] min", lo), _vec3("[crop] max", hi))
    return Scene(
        volume=volume, transfer=transfer, render=render, camera=camera,
        isos=tuple(isos), lights=tuple(lights), clips=tuple(clips), meshes=tuple(meshes),
        crop=crop, source=source, path=path, keyframes=_load_keyframes(doc),
        transfer_keys=TableKeys.of(doc.get("transfer")), camera_keys=TableKeys.of(doc.get("camera")),
        transfer2d=load_transfer2d(_Table(doc["transfer2d"], "[transfer2d]"), base_dir) if "transfer2d" in doc
        else None,
        layers=scene_layers,
    )


_VIEW_KEYS = ("view", "distance", "zoom", "azimuth", "elevation")


def _load_camera(c: _Table, volume: Volume, render: RenderSettings) -> Camera:
    """``[camera]``: an explicit ``eye`` (with ``target``, ``up``), or without
    ``eye`` a named RAS view fitted to the volume (:func:`~glvol.camera.fit_camera`)."""
    from .camera import VIEWS, fit_camera

    projection = c.string("projection", "perspective")
    _choice("[camera] projection", projection, PROJECTIONS)
    if projection == "perspective" and c.has("ortho_height"):
        raise SceneError("[camera] ortho_height: only for projection = \"orthographic\"")
    if projection == "orthographic" and c.has("fov"):
        raise SceneError("[camera] fov: only for projection = \"perspective\"")
    target = _vec3("[camera] target", c.array("target")) if c.has("target") else None
    if not c.has("eye"):
        if c.has("up"):
            raise SceneError("[camera] up: only with eye (a view sets up)")
        view = c.string("view", "anterior")
        _choice("[camera] view", view, tuple(VIEWS))
        fitted = fit_camera(
            volume.extent, render.width / render.height, view=view,
            target=target or (0.0, 0.0, 0.0), distance=c.number("distance"), zoom=c.number("zoom", 1.0),
            azimuth=c.number("azimuth", 0.0), elevation=c.number("elevation", 0.0),
            projection=projection, fov=c.number("fov", 30.0),
        )
        ortho_height = c.number("ortho_height")
        c.done()
        if ortho_height is not None:
            fitted = dataclasses.replace(fitted, ortho_height=ortho_height / c.data.get("zoom", 1.0))
        return fitted
    given = [k for k in _VIEW_KEYS if c.has(k)]
    if given:
        raise SceneError(f"[camera] {given[0]}: only without eye (a named view places the eye)")
    cam_kwargs = _kwargs(
        eye=_vec3("[camera] eye", c.array("eye")),
        target=target,
        up=_vec3("[camera] up", c.array("up")) if c.has("up") else None,
        fov=c.number("fov"),
        ortho_height=c.number("ortho_height"),
    )
    if projection == "orthographic" and "ortho_height" not in cam_kwargs:
        raise SceneError("[camera] ortho_height: required for projection = \"orthographic\" with an eye")
    c.done()
    return Camera(projection=projection, **cam_kwargs)


_KEYFRAME_KEYS = ("time", "eye", "target", "up", "points", "iso", "clip")


def _load_keyframes(doc: dict) -> tuple[Keyframe, ...]:
    out = []
    for t in _entries(doc, "keyframe"):
        values = {k: t.array(k) if k in ("eye", "target", "up", "points", "clip") else t.number(k)
                  for k in _KEYFRAME_KEYS if k != "time"}
        points = values["points"]
        if points is not None:
            for index, p in enumerate(points):
                if not isinstance(p, list) or not all(_is_num(x) for x in p):
                    raise SceneError(f"{t.where} points[{index}]: expected [value, r, g, b, a] numbers, got {p!r}")
        out.append(Keyframe(time=t.number("time", _REQUIRED), **_kwargs(**values)))
        t.done()
    return tuple(out)


def _check_keyframes(scene: Scene) -> None:
    """Keyframes in increasing time, each setting something this scene has."""
    frames = scene.keyframes
    for index, (a, b) in enumerate(zip(frames, frames[1:], strict=False)):
        if not b.time > a.time:
            raise SceneError(f"[[keyframe]][{index + 1}] time: expected times in increasing order, "
                             f"got {b.time} after {a.time}")
    counts = {len(k.points) for k in frames if k.points is not None}
    if len(counts) > 1:
        raise SceneError(f"[[keyframe]] points: every keyframe needs the same number of points, got {sorted(counts)}")
    for index, k in enumerate(frames):
        if k.points is not None and scene.transfer is None:
            raise SceneError(f"[[keyframe]][{index}] points: the scene has no [transfer]")
        if k.iso is not None and not scene.isos:
            raise SceneError(f"[[keyframe]][{index}] iso: the scene has no [[iso]]")
        if k.clip is not None and not scene.clips:
            raise SceneError(f"[[keyframe]][{index}] clip: the scene has no [[clip]]")


def _load_transfer(t: _Table, volume: Volume, mode: Any) -> tuple[TransferFunction, dict[str, Any]]:
    """``[transfer]``: exactly one of ``points``, ``preset``, ``window``; returns the
    TF and the preset's ``[render]`` hints (empty for points and window)."""
    from . import presets

    given = [k for k in ("points", "preset", "window") if t.has(k)]
    if len(given) != 1:
        raise SceneError(
            "[transfer]: give exactly one of points, preset or window"
            + (f", got {' and '.join(given)}" if given else "")
        )
    ref = t.number("reference_step", 1.0)
    if ref <= 0:
        raise SceneError(f"[transfer] reference_step: expected a number > 0 (voxels), got {ref}")
    hints: dict[str, Any] = {}
    if given[0] == "points":
        points = t.array("points", _REQUIRED)
        for index, p in enumerate(points):
            if not isinstance(p, list) or not all(_is_num(x) for x in p):
                raise SceneError(f"[transfer] points[{index}]: expected [value, r, g, b, a] numbers, got {p!r}")
        points = tuple(tuple(float(x) for x in p) for p in points)
        validate_points(points, "[transfer] points")
    elif given[0] == "preset":
        name = t.string("preset")
        _choice("[transfer] preset", name, presets.NAMES)
        chosen = presets.get(name)
        value_range = t.array("range")
        if value_range is not None:
            if not chosen.relative:
                raise SceneError(f"[transfer] range: only for MRI / ramp presets; {name!r} is in HU")
            if len(value_range) != 2 or not all(_is_num(x) and math.isfinite(x) for x in value_range) \
                    or not value_range[0] < value_range[1]:
                raise SceneError(f"[transfer] range: expected [lo, hi] numbers with lo < hi, got {value_range!r}")
            value_range = (float(value_range[0]), float(value_range[1]))
        points = chosen.transfer(volume, value_range).points
        hints = dict(chosen.render)
    else:
        window = t.array("window")
        if len(window) != 2 or not all(_is_num(x) and math.isfinite(x) for x in window) or not window[1] > 0:
            raise SceneError(f"[transfer] window: expected [level, width] numbers with width > 0, got {window!r}")
        points = window_points(float(window[0]), float(window[1]), "ramp" if mode == "dvr" else "opaque")
    if given[0] != "preset" and t.has("range"):
        raise SceneError("[transfer] range: only with preset")
    t.done()
    return TransferFunction(points, reference_step=ref), hints


def _nonempty_path(where: str, value: str) -> str:
    if not value.strip():
        raise SceneError(f"{where}: empty path {value!r}; expected a file name")
    return value


def _resolve(base_dir: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else (base_dir / p)


def _load_volume(v: _Table, base_dir: Path, make: Any = None, bricked: bool = False) -> tuple[Volume, VolumeSource]:
    """``make``: see :func:`_read_file_volume`.  ``bricked``: the scene sets ``[render] brick_size``;
    a ``.npy`` or ``.raw`` file is then memory-mapped unless ``[volume] lazy = false`` (or it needs
    the whole array: an orientation, a nonfinite policy, a time step)."""
    from . import io  # io imports scene-free helpers only; import here to keep modules light

    spacing = v.array("spacing")
    spacing_t = _vec3("[volume] spacing", spacing) if spacing is not None else None
    if spacing_t is not None and not all(s > 0 for s in spacing_t):
        raise SceneError(f"[volume] spacing: expected 3 numbers > 0, got {list(spacing_t)}")
    nonfinite = v.string("nonfinite", "error")
    _choice("[volume] nonfinite", nonfinite, NONFINITE_POLICIES)
    has_path, has_synth, has_paths, has_url = v.has("path"), v.has("synthetic"), v.has("paths"), v.has("url")
    if has_path + has_synth + has_paths + has_url != 1:
        raise SceneError("[volume]: give exactly one of path or synthetic "
                         "(or paths, a time series; or url, a zarr store)")
    if has_url:  # a zarr store that zarr opens through fsspec; nothing but spacing and nonfinite beside it
        url = v.string("url")
        from .stores import is_url, make_volume, open_zarr

        if not is_url(url):
            raise SceneError(f"[volume] url: expected a URL (scheme://...), got {url!r}; a local store is a path")
        v.done()
        data, store_spacing = open_zarr(url)
        vol = (make or make_volume)(data, spacing_t or store_spacing or (1.0, 1.0, 1.0), nonfinite=nonfinite,
                                    name=url, copy=False)
        return vol, VolumeSource(url=url, nonfinite=nonfinite)
    if has_synth:
        name = v.string("synthetic")
        _choice("[volume] synthetic", name, synthetic.NAMES)
        size = v.integer("size", synthetic.DEFAULT_SIZE[name])
        if not 1 <= size <= 1024:
            raise SceneError(f"[volume] size: expected an integer in 1..1024, got {size}")
        v.done()
        data = synthetic.make(name, size)
        vol = Volume(data, spacing_t or (1.0, 1.0, 1.0), nonfinite=nonfinite, name=f"synthetic {name}", copy=False)
        return vol, VolumeSource(synthetic=name, size=size, nonfinite=nonfinite)
    paths = None
    if has_paths:
        listed = v.array("paths")
        if not listed or not all(isinstance(p, str) for p in listed):
            raise SceneError(f"[volume] paths: expected a non-empty list of file names (one per time step), "
                             f"got {listed!r}")
        paths = tuple(_resolve(base_dir, _nonempty_path(f"[volume] paths[{i}]", p)) for i, p in enumerate(listed))
    else:
        given = v.string("path")
        if isinstance(given, str) and "://" in given:
            raise SceneError(f"[volume] path: {given!r} is a URL; give it as [volume] url")
        file_path = _resolve(base_dir, _nonempty_path("[volume] path", given))
    options = io.read_options_from_table(v)
    orientation = v.string("orientation")
    time = v.integer("time")
    v.done()
    return _read_file_volume(file_path if paths is None else None, paths, time, options, orientation, nonfinite,
                             spacing_t, make=make, bricked=bricked)


def _read_file_volume(file_path: Path | None, paths: tuple[Path, ...] | None, time: int | None,
                      options: dict[str, Any], orientation: str | None, nonfinite: str,
                      spacing_t: tuple[float, float, float] | None,
                      announce: bool = True, make: Any = None, bricked: bool = False
                      ) -> tuple[Volume, VolumeSource]:
    """A volume file, or step ``time`` of a time series (a 4-D file, or ``paths``); checks the step
    before anything is read.  ``announce``: log what was assumed (once per scene, not per step);
    ``make``: builds the Volume from the array (a label volume for ``[[volume]]`` labels;
    default :func:`glvol.stores.make_volume`)."""
    from . import io

    steps = None
    if paths is not None:
        steps = len(paths)
        if time is None:
            raise SceneError(f"[volume] time: required with paths (a series of {steps} steps: 0..{steps - 1})")
        if not 0 <= time < steps:
            raise SceneError(f"[volume] time = {time}: the series has {steps} steps (0..{steps - 1})")
        file_path = paths[time]
        if io.file_kind(file_path) == "not found":
            raise SceneError(f"[volume] paths[{time}]: file not found: {file_path}")
    else:
        steps = io.time_steps(file_path)
        if steps is not None and time is None:
            raise SceneError(f"[volume] time: {file_path.name} is a time series of {steps} steps; "
                             f"set time = 0..{steps - 1}")
    oriented = io.carries_orientation(file_path)
    if orientation is not None:
        if oriented:
            raise SceneError(f"[volume] orientation: {file_path.name} carries its own orientation; "
                             "the key is for .npy, raw and TIFF files")
        axes = orientation_axes(orientation)
    if options.get("lazy") and (orientation is not None or nonfinite != "error"):
        raise SceneError("[volume] lazy = true: orientation and nonfinite need the whole array in memory")
    step_of_file = paths is None and time is not None  # a step of a 4-D file: read into memory
    lower = file_path.name.lower()
    mappable = lower.endswith(".npy") or lower.endswith(".raw") or "shape" in options
    native = options.get("byte_order", "little") == sys.byteorder
    auto_lazy = bricked and mappable and native and orientation is None and nonfinite == "error" \
        and not step_of_file
    read = {**options, "time": time} if step_of_file else dict(options)
    data, file_spacing = io.read_volume(file_path, **{**read, "lazy": read.get("lazy", auto_lazy)})
    if "lazy" not in options and auto_lazy and np.dtype(data.dtype) not in _STORAGE:
        data, file_spacing = io.read_volume(file_path, **read)  # a type the GPU converts in memory
    if orientation is not None:
        data, _ = io.orient(np.transpose(data, (2, 1, 0)), axes, str(file_path))
    assumed = []
    if not oriented and orientation is None:
        assumed.append('orientation = "RAS" (index i -> +x right, j -> +y anterior, k -> +z superior)')
    if spacing_t is None and file_spacing is None:
        assumed.append("spacing = [1, 1, 1]")
    from .stores import make_volume  # a zarr store stays lazy (glvol/stores.py)

    name = str(file_path) if time is None else f"{file_path} (time step {time})"
    vol = (make or make_volume)(data, spacing_t or file_spacing or (1.0, 1.0, 1.0), nonfinite=nonfinite,
                                name=name, copy=False)
    if assumed and announce:  # said once the volume is known good, so an error is the only line
        _log.warning("%s: the file has no %s; assumed %s (set %s in [volume])", file_path.name,
                     " or ".join(a.split(" = ")[0] for a in assumed), " and ".join(assumed),
                     "them" if len(assumed) > 1 else "it")
    return vol, VolumeSource(path=file_path, options=tuple(sorted(options.items())), nonfinite=nonfinite,
                             orientation=orientation, paths=paths, time=time, steps=steps)


# --------------------------------------------------------------------------- several volumes ([[volume]])

# The keys of a [[volume]] entry beyond [volume]'s (glvol/layers.py; docs/contract.md, docs/volumes.md).
_LAYER_KEYS = ("transfer", "transform", "labels", "label", "label_opacity", "reference_step", "mask",
               "mask_labels", "visible", "label_boundaries")


def _check_layers(scene: Scene) -> None:
    """``Scene.layers``: VolumeLayers, at most MAX_VOLUMES, the first one's volume and TF, masks on label layers."""
    found = scene.layers
    if isinstance(found, (str, bytes)) or not isinstance(found, (tuple, list)):
        raise SceneError(f"Scene layers: expected a tuple of VolumeLayer, got {_type(found)}")
    object.__setattr__(scene, "layers", tuple(found))
    if not found:
        if scene.render.blend is not None:
            raise SceneError("[render] blend: only for several volumes ([[volume]] entries)")
        return
    for index, layer in enumerate(found):
        if not isinstance(layer, VolumeLayer):
            raise SceneError(f"Scene layers[{index}]: expected a VolumeLayer, got {_type(layer)}")
    if len(found) > layer_model.MAX_VOLUMES:
        raise SceneError(f"[[volume]]: at most {layer_model.MAX_VOLUMES} entries, got {len(found)}")
    if scene.volume is not found[0].volume or scene.transfer is not found[0].transfer:
        raise SceneError("Scene: with layers, volume and transfer are the first layer's (use Scene.of_layers)")
    for index, layer in enumerate(found):
        mask = layer.mask
        if mask is None:
            continue
        where = f"[[volume]][{index}] mask"
        if not (0 <= mask.layer < len(found)) or mask.layer == index:
            raise SceneError(f"{where}: expected the index of another [[volume]] entry (0..{len(found) - 1}), "
                             f"got {mask.layer}")
        if not found[mask.layer].is_labels:
            raise SceneError(f"{where}: [[volume]][{mask.layer}] is not a label volume (labels = true)")


def _camera_volume(volume: Volume, scene_layers: tuple[VolumeLayer, ...]) -> Volume:
    """What a named view is fitted to: the volume, or a stand-in box holding every layer."""
    if not scene_layers:
        return volume
    extent = layer_model.symmetric_extent(scene_layers)
    return Volume(np.zeros((1, 1, 1), np.float32), tuple(float(e) for e in extent), name="the volumes' box")


def _relabel(where: str, exc: SceneError, old: str) -> SceneError:
    """``exc`` with a leading ``old`` table name replaced by ``where`` (messages of the [volume]/[transfer] loaders)."""
    message = str(exc)
    return SceneError(where + message[len(old):] if message.startswith(old) else f"{where}: {message}")


def _load_layers(entries: list, base_dir: Path, mode: Any) -> tuple[VolumeLayer, ...]:
    from .stores import make_volume

    if not 1 <= len(entries) <= layer_model.MAX_VOLUMES:
        raise SceneError(f"[[volume]]: expected 1..{layer_model.MAX_VOLUMES} entries, got {len(entries)}")
    out: list[VolumeLayer] = []
    masks: list[tuple[str, int, int, Any]] = []
    for index, item in enumerate(entries):
        where = f"[[volume]][{index}]"
        if not isinstance(item, dict):
            raise SceneError(f"{where}: expected a table, got {type(item).__name__}")
        t = _Table({k: v for k, v in item.items() if k in _LAYER_KEYS}, where)
        is_labels = t.boolean("labels", False)
        if is_labels and "synthetic" in item:
            raise SceneError(f"{where} labels: a synthetic volume holds no labels; give a path")

        def make(data: Any, spacing: Any, *, nonfinite: str, name: str, copy: bool,
                 labels: bool = is_labels) -> Volume:
            if labels:
                return layer_model.label_volume(np.asarray(data), spacing, name=name)
            return make_volume(data, spacing, nonfinite=nonfinite, name=name, copy=copy)

        try:
            volume, source = _load_volume(_Table({k: v for k, v in item.items() if k not in _LAYER_KEYS}, where),
                                          base_dir, make)
        except SceneError as exc:
            raise _relabel(where, exc, "[volume]") from None
        transform = t.array("transform")
        transfer = transfer_keys = label_table = None
        if is_labels:
            if t.has("transfer"):
                raise SceneError(f"{where}: a label volume (labels = true) has a label table, not [volume.transfer]")
            label_table = _load_label_table(t, where)
        else:
            for key in ("label", "label_opacity", "reference_step", "label_boundaries"):
                if t.has(key):
                    raise SceneError(f"{where} {key}: only for a label volume (labels = true)")
            if not t.has("transfer"):
                raise SceneError(f"{where}: [volume.transfer] is required (or labels = true)")
            raw = t.data["transfer"]
            t.used.add("transfer")
            try:
                transfer, _ = _load_transfer(_Table(raw, f"{where}.transfer"), volume, mode)
            except SceneError as exc:
                raise _relabel(f"{where}.transfer", exc, "[transfer]") from None
            transfer_keys = TableKeys.of(raw)
        if t.has("mask_labels") and not t.has("mask"):
            raise SceneError(f"{where} mask_labels: only with mask")
        mask_index = t.integer("mask")
        if mask_index is not None:
            masks.append((where, index, mask_index, t.array("mask_labels")))
        visible = t.boolean("visible", True)
        t.done()
        try:
            out.append(VolumeLayer(volume, transfer, transform if transform is not None else layer_model.IDENTITY,
                                   label_table, None, visible, source, transfer_keys))
        except SceneError as exc:
            raise _relabel(where, exc, "[[volume]]") from None
    resolved = list(out)
    for where, index, target, kept in masks:
        if not (0 <= target < len(out)) or target == index:
            raise SceneError(f"{where} mask: expected the index of another [[volume]] entry (0..{len(out) - 1}), "
                             f"got {target}")
        if not out[target].is_labels:
            raise SceneError(f"{where} mask: [[volume]][{target}] is not a label volume (labels = true)")
        if kept is None:
            kept_t = tuple(range(1, layer_model.label_entries(out[target])))
        else:
            if not all(_is_int(v) and 0 <= v <= layer_model.MAX_LABEL for v in kept) or not kept:
                raise SceneError(f"{where} mask_labels: expected a non-empty list of labels in "
                                 f"0..{layer_model.MAX_LABEL}, got {kept!r}")
            kept_t = tuple(sorted(set(kept)))
        resolved[index] = dataclasses.replace(out[index], mask=layer_model.Mask(target, kept_t))
    return tuple(resolved)


def _load_label_table(t: _Table, where: str) -> layer_model.LabelTable:
    """``[[volume.label]]`` entries (value, color, opacity, visible, name), label_opacity, reference_step."""
    entries = t.array("label", [])
    labels = []
    for number, raw in enumerate(entries):
        e = _Table(raw, f"{where}.label[{number}]")
        value = e.integer("value", _REQUIRED)
        color = e.array("color")
        default = layer_model.default_label(value if _is_int(value) and value > 0 else 1)
        labels.append(layer_model.Label(
            value, tuple(color) if color is not None else default.color,
            e.number("opacity", t.data.get("label_opacity", layer_model.DEFAULT_LABEL_OPACITY)),
            e.boolean("visible", True), e.string("name", f"label {value}"),
        ))
        e.done()
    return layer_model.LabelTable(tuple(labels), t.number("label_opacity", layer_model.DEFAULT_LABEL_OPACITY),
                                  t.number("reference_step", 1.0), t.string("label_boundaries", "nearest"))


_ORIENTATION_LETTERS = {"R": (0, 1.0), "L": (0, -1.0), "A": (1, 1.0), "P": (1, -1.0), "S": (2, 1.0), "I": (2, -1.0)}


def orientation_axes(orientation: Any) -> np.ndarray:
    """``[volume] orientation``: three letters, the (RAS world) direction index
    axes i, j, k of ``data[k, j, i]`` point to, e.g. ``"LPS"`` (i -> left,
    j -> posterior, k -> superior).  Returns the 3x3 matrix whose column n is
    the unit world vector of index axis n."""
    letters = orientation.upper() if isinstance(orientation, str) else None
    if letters is None or len(letters) != 3 or any(c not in _ORIENTATION_LETTERS for c in letters) \
            or len({_ORIENTATION_LETTERS[c][0] for c in letters}) != 3:
        raise SceneError(
            "[volume] orientation: expected three letters, one of R/L, one of A/P and one of S/I "
            f"(the directions of index axes i, j, k), got {orientation!r}"
        )
    axes = np.zeros((3, 3))
    for n, c in enumerate(letters):
        world, sign = _ORIENTATION_LETTERS[c]
        axes[world, n] = sign
    return axes



# --------------------------------------------------------------------------- writing


def _toml_value(value: Any) -> str:
    """One TOML value: bool, int, float (repr, so it reads back bit-exact), str, array."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        v = float(value)
        if not math.isfinite(v):
            raise SceneError(f"scene writer: cannot write the non-finite number {v}")
        text = repr(v)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, (str, Path)):
        text = str(value)
        escaped = "".join(
            {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}.get(c, c)
            if c in '\\"\n\t\r' or ord(c) >= 0x20 and ord(c) != 0x7F
            else f"\\u{ord(c):04x}"
            for c in text
        )
        return f'"{escaped}"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise SceneError(f"scene writer: cannot write a value of type {type(value).__name__}")


def _toml_table(header: str, items: list[tuple[str, Any]]) -> str:
    lines = [header]
    lines += [f"{key} = {_toml_value(value)}" for key, value in items if value is not None]
    return "\n".join(lines) + "\n"


def _intent_keys(scene: Scene, table: str) -> dict[str, Any] | None:
    """The ``[transfer]``/``[camera]`` keys as written, if they still resolve to exactly
    the scene's transfer function / camera (else None: write the resolved values)."""
    written = scene.transfer_keys if table == "transfer" else scene.camera_keys
    if written is None:
        return None
    keys = written.as_dict()
    if table == "transfer":
        if "points" in keys:
            return None  # plain points: written from the TF itself
        try:
            resolved, _ = _load_transfer(_Table(keys, "[transfer]"), scene.volume, scene.render.mode)
        except SceneError:
            return None
        return keys if resolved == scene.transfer else None
    if "eye" in keys:
        return None
    try:
        resolved = _load_camera(_Table(keys, "[camera]"), _camera_volume(scene.volume, scene.layers), scene.render)
    except SceneError:
        return None
    return keys if resolved == scene.camera else None


def scene_to_toml(scene: Scene, path: str | Path) -> str:
    """The TOML text of ``scene`` as it would be saved to ``path`` (see :meth:`Scene.save`).

    Every ``[render]`` field is written, so the file does not depend on
    defaults; a volume without a source raises :class:`SceneError`.
    """
    path = Path(path)
    source = scene.source
    if source is None:
        raise SceneError(f"{path}: the scene's volume has no source file (built in code); use Scene.save")
    if scene.layers:
        parts = [_layer_toml(layer, path, scene.render.mode) for layer in scene.layers]
    else:
        parts = [_toml_table("[volume]", _volume_items(source, scene.volume, path))]
    if scene.transfer is not None and not scene.layers:
        tf = scene.transfer
        keys = _intent_keys(scene, "transfer")
        if keys is not None:
            parts.append(_toml_table("[transfer]", list(keys.items())))
        else:
            points = "\n".join(f"  {_toml_value(list(p))}," for p in tf.points)
            parts.append(f"[transfer]\npoints = [\n{points}\n]\nreference_step = {_toml_value(tf.reference_step)}\n")
    if scene.transfer2d is not None:
        parts.append(_transfer2d_toml(scene.transfer2d, path))
    return _scene_rest_toml(scene, parts)


def _volume_items(source: VolumeSource, vol: Volume, path: Path) -> list[tuple[str, Any]]:
    """The ``[volume]`` keys of a volume read from ``source``, with paths relative to ``path``'s folder."""
    volume: list[tuple[str, Any]] = []
    if source.synthetic is not None:
        volume += [("synthetic", source.synthetic), ("size", source.size)]
    elif source.url is not None:
        volume.append(("url", source.url))
    elif source.paths is not None:
        volume.append(("paths", [_relative(p, path) for p in source.paths]))
        volume += [(k, list(v) if isinstance(v, tuple) else v) for k, v in source.options]
    else:
        assert source.path is not None
        volume.append(("path", _relative(source.path, path)))
        volume += [(k, list(v) if isinstance(v, tuple) else v) for k, v in source.options]
    if source.time is not None:
        volume.append(("time", source.time))
    if source.orientation is not None:
        volume.append(("orientation", source.orientation))
    volume.append(("spacing", list(vol.spacing)))
    if source.nonfinite != "error":
        volume.append(("nonfinite", source.nonfinite))
    return volume


def _transfer_toml(header: str, tf: TransferFunction, written: TableKeys | None, volume: Volume, mode: str) -> str:
    """A transfer table: the keys as written if they still resolve to ``tf``, else its points."""
    if written is not None and "points" not in written.as_dict():
        try:
            resolved, _ = _load_transfer(_Table(written.as_dict(), header), volume, mode)
        except SceneError:
            resolved = None
        if resolved == tf:
            return _toml_table(header, list(written.as_dict().items()))
    points = "\n".join(f"  {_toml_value(list(p))}," for p in tf.points)
    return f"{header}\npoints = [\n{points}\n]\nreference_step = {_toml_value(tf.reference_step)}\n"


def _layer_toml(layer: VolumeLayer, path: Path, mode: str) -> str:
    """One ``[[volume]]`` entry with its ``[volume.transfer]`` or ``[[volume.label]]`` tables."""
    if not isinstance(layer.source, VolumeSource):
        raise SceneError(f"{path}: volume {layer.volume.name!r} has no source file (built in code)")
    items = _volume_items(layer.source, layer.volume, path)
    if layer.transform != layer_model.IDENTITY:
        items.append(("transform", [list(row) for row in layer.transform]))
    if not layer.visible:
        items.append(("visible", False))
    if layer.mask is not None:
        items += [("mask", layer.mask.layer), ("mask_labels", list(layer.mask.labels))]
    if layer.labels is None:
        return _toml_table("[[volume]]", items) + _transfer_toml("[volume.transfer]", layer.transfer,
                                                                 layer.transfer_keys, layer.volume, mode)
    table = layer.labels
    items += [("labels", True), ("label_opacity", table.default_opacity), ("reference_step", table.reference_step),
              ("label_boundaries", table.boundaries)]
    parts = [_toml_table("[[volume]]", items)]
    for label in table.labels:
        parts.append(_toml_table("[[volume.label]]", [
            ("value", label.value), ("color", list(label.color)), ("opacity", label.opacity),
            ("visible", label.visible), ("name", label.name)]))
    return "".join(parts)


def _scene_rest_toml(scene: Scene, parts: list[str]) -> str:
    r = scene.render
    parts.append(_toml_table("[render]", [
        (f.name, list(getattr(r, f.name)) if isinstance(getattr(r, f.name), tuple) else getattr(r, f.name))
        for f in dataclasses.fields(r)
    ]))
    cam = scene.camera
    keys = _intent_keys(scene, "camera")
    if keys is not None:
        parts.append(_toml_table("[camera]", list(keys.items())))
    else:
        camera = [("eye", list(cam.eye)), ("target", list(cam.target)), ("up", list(cam.up)),
                  ("projection", cam.projection)]
        camera.append(("fov", cam.fov) if cam.projection == "perspective" else ("ortho_height", cam.ortho_height))
        parts.append(_toml_table("[camera]", camera))
    for iso in scene.isos:
        parts.append(_toml_table("[[iso]]", [("value", iso.value), ("color", list(iso.color)),
                                             ("opacity", iso.opacity)]))
    for light in scene.lights:
        parts.append(_toml_table("[[light]]", [("direction", list(light.direction)),
                                               ("color", list(light.color)), ("intensity", light.intensity)]))
    for clip in scene.clips:
        parts.append(_toml_table("[[clip]]", [("normal", list(clip.normal)), ("offset", clip.offset)]))
    for mesh in scene.meshes:
        parts.append(_toml_table("[[mesh]]", [("path", str(Path(mesh.path).resolve())),
                                              ("color", list(mesh.color)), ("shading", mesh.shading),
                                              ("transform", [list(row) for row in mesh.transform])]))
    if scene.crop is not None:
        parts.append(_toml_table("[crop]", [("min", list(scene.crop.min)), ("max", list(scene.crop.max))]))
    for key in scene.keyframes:
        items: list[tuple[str, Any]] = [("time", key.time)]
        items += [(name, list(getattr(key, name))) for name in ("eye", "target", "up", "clip")
                  if getattr(key, name) is not None]
        items.append(("iso", key.iso))
        if key.points is not None:
            items.append(("points", [list(p) for p in key.points]))
        parts.append(_toml_table("[[keyframe]]", items))
    return "# glvol scene\n" + "\n".join(parts)


def _relative(target: Path, path: Path) -> str:
    """``target`` as written in a scene file at ``path``: relative to its folder where possible."""
    try:
        return Path(os.path.relpath(Path(target).resolve(), path.resolve().parent)).as_posix()
    except ValueError:  # another drive (Windows)
        return str(Path(target).resolve())


def _transfer2d_toml(tf: TransferFunction2D, path: Path) -> str:
    """``[transfer2d]`` and its ``[[transfer2d.widget]]`` tables."""
    from .transfer2d import toml_items

    if tf.table is not None and tf.path is None:
        raise SceneError(f"{path}: the [transfer2d] table has no file (built in code); use Scene.save")
    items, widgets = toml_items(tf, _relative(tf.path, path) if tf.table is not None else None)
    return "\n".join([_toml_table("[transfer2d]", items)] + [_toml_table("[[transfer2d.widget]]", w) for w in widgets])


def save_scene(scene: Scene, path: str | Path) -> Path:
    """Write ``scene`` to ``path`` (TOML, written to a temporary name and renamed)."""

    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise SceneError(f"{path}: output folder {folder} does not exist")
    if scene.layers and any(layer.source is None for layer in scene.layers):
        written = []
        for index, layer in enumerate(scene.layers):
            if layer.source is None:
                array_path = path.with_name(f"{path.stem}.volume{index}.npy")
                np.save(array_path, layer.volume.data, allow_pickle=False)
                layer = dataclasses.replace(layer, source=VolumeSource(path=array_path))
            written.append(layer)
        scene = scene.replace(layers=tuple(written), source=written[0].source)
    if scene.source is None:
        array_path = path.with_name(path.stem + ".volume.npy")
        np.save(array_path, scene.volume.data, allow_pickle=False)
        scene = scene.replace(source=VolumeSource(path=array_path))
    tf2d = scene.transfer2d
    if tf2d is not None and tf2d.table is not None and tf2d.path is None:
        table_path = path.with_name(path.stem + ".tf2d.npy")
        np.save(table_path, tf2d.nodes, allow_pickle=False)
        scene = scene.replace(transfer2d=dataclasses.replace(tf2d, path=table_path))
    text = scene_to_toml(scene, path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".toml", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
