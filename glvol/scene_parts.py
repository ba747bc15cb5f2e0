"""The parts of a scene: ``[render]`` settings, iso surfaces, lights, clip planes, crop,
meshes, keyframes, the volume's source, and the small validators they share.

Each part checks itself on construction and raises :class:`~glvol.errors.SceneError`
naming its table and key.  :mod:`glvol.scene` re-exports every public name.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .camera import unit_vector
from .constants import WORLD_LIMIT
from .errors import SceneError
from .layers import BLENDS
from .transfer import validate_points

MODES = ("dvr", "mip", "minip", "average", "iso")
FILTERS = ("nearest", "linear", "linear-exact", "cubic", "catmull-rom", "bspline")
ACCUMULATIONS = ("plain", "log")
SKIPPING = ("none", "proxy", "hierarchy", "segments", "auto")
AOVS = ("steps", "normal", "error")
REFINE_METHODS = ("bisection", "secant")
SHADOW_METHODS = ("rays", "volume")
MAX_IMAGE_SIDE = 16384
MAX_SAMPLES = 4096  # [render] samples: jittered passes averaged (docs/accuracy.md)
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
