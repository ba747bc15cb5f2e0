"""Several volumes in one ray cast: the volume layers of a scene and their geometry.

A scene with ``[[volume]]`` tables holds one :class:`VolumeLayer` per table
(``Scene.layers``).  Each layer is a volume on its own grid, with its own
spacing, transfer function (or label table) and a 4x4 row-major affine
``transform`` from its centred box ``[-E/2, E/2]`` to world
(``p_world = M @ [p_box, 1]``).  The mixing model, the global step and the
blends are in docs/volumes.md; :mod:`glvol.reference.volumes` and
``glsl/volumes.frag`` implement them.

Pure numpy: imports nothing of the GPU side, the reference or the scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constants import WORLD_LIMIT
from .errors import SceneError
from .transfer import OPTICAL_DEPTH_CAP, TransferFunction, corrected_alpha
from .volume import Volume

# [[volume]] entries one program marches (arrays of samplers in glsl/volumes.frag)
MAX_VOLUMES = 4
# How the layers are combined ([render] blend; docs/volumes.md):
# "mix" the exact mixture of media (dvr), "additive" the sum of each layer's
# own image, "max" their component-wise maximum.
BLENDS = ("mix", "additive", "max")
# Label values are indices into a dense table of this many entries (a row of
# the GPU's table image; GL guarantees 16384 texels per row).
MAX_LABEL = 16383
# How a label volume is sampled between voxel centres (docs/volumes.md): "nearest" (the
# nearest voxel's label), "smooth" (each label's indicator interpolated trilinearly: the
# labels of the 8 neighbours mixed as media, in proportion to their weights).
LABEL_BOUNDARIES = ("nearest", "smooth")
LABEL_DTYPES = ("bool", "uint8", "uint16", "int8", "int16", "int32", "int64", "uint32", "uint64")
# Opacity of a label without an entry in the table (per reference step).
DEFAULT_LABEL_OPACITY = 0.5
# A transform whose 3x3 part has a singular-value ratio below this flattens
# the box below float32 resolution (as [[mesh]] transforms).
MIN_CONDITION = 1e-6
IDENTITY = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
# The default palette (linear RGB) of label 1, 2, ... (label 0 is the background: invisible).
PALETTE = (
    (0.90, 0.10, 0.10), (0.10, 0.70, 0.15), (0.10, 0.25, 0.90), (0.95, 0.80, 0.05),
    (0.75, 0.15, 0.80), (0.05, 0.75, 0.80), (0.95, 0.45, 0.05), (0.55, 0.35, 0.15),
    (0.60, 0.90, 0.30), (0.95, 0.50, 0.70), (0.40, 0.40, 0.95), (0.70, 0.70, 0.70),
)


def _is_num(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Label:
    """One entry of a label table: its value, linear colour, opacity per reference step, visibility, name."""

    value: int
    color: tuple[float, float, float]
    opacity: float = DEFAULT_LABEL_OPACITY
    visible: bool = True
    name: str = ""

    def __post_init__(self) -> None:
        where = f"[[volume.label]] value {self.value!r}"
        if not (isinstance(self.value, int) and not isinstance(self.value, bool) and 0 <= self.value <= MAX_LABEL):
            raise SceneError(f"[[volume.label]] value: expected an integer in 0..{MAX_LABEL}, got {self.value!r}")
        color = tuple(self.color) if isinstance(self.color, (tuple, list)) else ()
        if len(color) != 3 or not all(_is_num(c) and 0.0 <= c <= 1.0 for c in color):
            raise SceneError(f"{where} color: expected 3 numbers in [0, 1], got {self.color!r}")
        object.__setattr__(self, "color", tuple(float(c) for c in color))
        if not (_is_num(self.opacity) and 0.0 <= self.opacity <= 1.0):
            raise SceneError(f"{where} opacity: expected a number in [0, 1], got {self.opacity!r}")
        object.__setattr__(self, "opacity", float(self.opacity))
        if not isinstance(self.visible, bool):
            raise SceneError(f"{where} visible: expected true or false, got {self.visible!r}")
        if not isinstance(self.name, str):
            raise SceneError(f"{where} name: expected a string, got {self.name!r}")


def default_label(value: int, opacity: float = DEFAULT_LABEL_OPACITY) -> Label:
    """The palette's entry for ``value``: label 0 invisible, label n the palette's (n - 1) mod 12."""
    if value == 0:
        return Label(0, (0.0, 0.0, 0.0), 0.0, False, "background")
    return Label(value, PALETTE[(value - 1) % len(PALETTE)], opacity, True, f"label {value}")


@dataclass(frozen=True)
class LabelTable:
    """The labels a label layer shows: explicit entries, the palette for the rest.

    ``reference_step`` (voxels of the layer's smallest world voxel edge) is
    the slab thickness the opacities are defined for, as a TF's.
    """

    labels: tuple[Label, ...] = ()
    default_opacity: float = DEFAULT_LABEL_OPACITY
    reference_step: float = 1.0
    boundaries: str = "nearest"  # LABEL_BOUNDARIES

    def __post_init__(self) -> None:
        values = [label.value for label in self.labels]
        if len(set(values)) != len(values):
            dup = next(v for v in values if values.count(v) > 1)
            raise SceneError(f"[[volume.label]] value: label {dup} is listed twice")
        if not (_is_num(self.default_opacity) and 0.0 <= self.default_opacity <= 1.0):
            raise SceneError(f"[[volume]] label_opacity: expected a number in [0, 1], got {self.default_opacity!r}")
        if not (_is_num(self.reference_step) and math.isfinite(self.reference_step) and self.reference_step > 0):
            raise SceneError(f"[[volume]] reference_step: expected a number > 0 (voxels), got {self.reference_step!r}")
        if self.boundaries not in LABEL_BOUNDARIES:
            raise SceneError(f"[[volume]] label_boundaries: expected one of {', '.join(map(repr, LABEL_BOUNDARIES))}, "
                             f"got {self.boundaries!r}")

    def entry(self, value: int) -> Label:
        for label in self.labels:
            if label.value == value:
                return label
        return default_label(value, self.default_opacity)

    def rgba(self, entries: int) -> np.ndarray:
        """(entries, 4) float64: colour and opacity of labels 0..entries-1 (opacity 0 where not visible)."""
        out = np.zeros((entries, 4))
        for value in range(entries):
            label = self.entry(value)
            out[value, :3] = label.color
            out[value, 3] = label.opacity if label.visible else 0.0
        return out


@dataclass(frozen=True)
class Mask:
    """Restrict a layer to where label layer ``layer`` (its index in ``[[volume]]``) holds one of ``labels``."""

    layer: int
    labels: tuple[int, ...]


@dataclass(frozen=True)
class VolumeLayer:
    """One ``[[volume]]`` entry.

    ``transfer`` for a scalar layer, ``labels`` (a :class:`LabelTable`) for a
    label layer (then ``volume`` holds integer labels, uint8 or uint16);
    ``transform`` maps the centred box to world; ``visible = False`` keeps a
    layer out of the image (a label layer used only as a ``mask``).
    """

    volume: Volume
    transfer: TransferFunction | None = None
    transform: tuple[tuple[float, float, float, float], ...] = IDENTITY
    labels: LabelTable | None = None
    mask: Mask | None = None
    visible: bool = True
    source: object | None = None  # glvol.scene.VolumeSource (kept for Scene.save)
    transfer_keys: object | None = None  # glvol.scene.TableKeys of [volume.transfer] as written

    def __post_init__(self) -> None:
        if not isinstance(self.volume, Volume):
            raise SceneError(f"[[volume]]: expected a glvol.Volume, got {type(self.volume).__name__}")
        object.__setattr__(self, "transform", check_transform("[[volume]] transform", self.transform))
        if (self.transfer is None) == (self.labels is None):
            raise SceneError("[[volume]]: give exactly one of [volume.transfer] (a scalar volume) "
                             "or labels = true (a label volume)")
        if self.labels is not None:
            kind = self.volume.data.dtype
            if kind not in (np.uint8, np.uint16):
                raise SceneError(f"{self.volume.name}: a label layer holds uint8 or uint16 labels, got {kind} "
                                 "(label_volume converts bool and integer arrays)")
        if not isinstance(self.visible, bool):
            raise SceneError(f"[[volume]] visible: expected true or false, got {self.visible!r}")

    @property
    def is_labels(self) -> bool:
        return self.labels is not None

    @property
    def is_smooth_labels(self) -> bool:
        return self.labels is not None and self.labels.boundaries == "smooth"

    @property
    def matrix(self) -> np.ndarray:
        return np.array(self.transform, dtype=np.float64)

    def voxel_length(self) -> float:
        """The shortest world length of a voxel edge: ``min_k |M e_k| s_k``."""
        lengths = np.linalg.norm(self.matrix[:3, :3], axis=0) * np.asarray(self.volume.spacing)
        return float(lengths.min())

    def corners(self) -> np.ndarray:
        """(8, 3) world corners of the layer's box."""
        half = 0.5 * self.volume.extent
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        box = signs * half
        m = self.matrix
        return box @ m[:3, :3].T + m[:3, 3]

    def world_to_box(self) -> np.ndarray:
        """4x4 inverse of the transform: world point -> point of the centred box."""
        return np.linalg.inv(self.matrix)

    def world_to_texcoord(self) -> np.ndarray:
        """4x4: world point -> texture coordinate ``p_box / E + 0.5`` (rows; last row 0 0 0 1)."""
        out = np.diag([*(1.0 / self.volume.extent), 1.0]) @ self.world_to_box()
        out[:3, 3] += 0.5
        return out


def check_transform(where: str, m: object) -> tuple[tuple[float, float, float, float], ...]:
    """A row-major 4x4 affine matrix (last row 0 0 0 1, a well-conditioned 3x3 part) as float tuples."""
    try:
        rows = tuple(tuple(row) for row in m)  # type: ignore[union-attr]
    except TypeError:
        rows = ()
    if len(rows) != 4 or not all(len(row) == 4 and all(_is_num(x) and math.isfinite(x) for x in row)
                                 for row in rows):
        raise SceneError(f"{where}: expected 4 rows of 4 finite numbers, got {m!r}")
    rows = tuple(tuple(float(x) for x in row) for row in rows)
    if rows[3] != (0.0, 0.0, 0.0, 1.0):
        raise SceneError(f"{where}: the last row must be [0, 0, 0, 1], got {list(rows[3])}")
    if max(abs(x) for row in rows for x in row) > WORLD_LIMIT:
        raise SceneError(f"{where}: an entry is beyond {WORLD_LIMIT:g}")
    singular = np.linalg.svd(np.array(rows)[:3, :3], compute_uv=False)
    if not singular[-1] > MIN_CONDITION * singular[0]:
        raise SceneError(f"{where}: the 3x3 part is singular or nearly so (singular values "
                         f"{singular[0]:.3g} .. {singular[-1]:.3g}, ratio below {MIN_CONDITION:g})")
    return rows  # type: ignore[return-value]


def label_volume(data: np.ndarray, spacing: tuple[float, float, float] = (1.0, 1.0, 1.0), *,
                 name: str = "labels") -> Volume:
    """A label array (bool, or integers 0..MAX_LABEL) as a uint8 / uint16 :class:`Volume`, values unchanged."""
    arr = np.asarray(data)
    if arr.dtype == np.bool_:
        return Volume(arr.astype(np.uint8), spacing, name=name, copy=False)
    if arr.dtype.kind == "f":  # a label map stored as floats (NIfTI often is): whole numbers only
        if not np.all(np.isfinite(arr)) or not np.array_equal(arr, np.round(arr)):
            raise SceneError(f"{name}: labels must be whole numbers; the {arr.dtype} array holds others")
    elif arr.dtype.kind not in "iu":
        raise SceneError(f"{name}: labels must be integers or booleans, got dtype {arr.dtype}")
    if arr.size:
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi > MAX_LABEL:
            raise SceneError(f"{name}: label values {lo}..{hi}; expected 0..{MAX_LABEL} "
                             "(indices into the label table)")
        kind = np.uint8 if hi <= 255 else np.uint16
        return Volume(arr.astype(kind, copy=arr.dtype != kind), spacing, name=name, copy=False)
    return Volume(arr, spacing, name=name)


def step_unit(layers: tuple[VolumeLayer, ...]) -> float:
    """World length of one step voxel: the shortest voxel edge of any layer (``[render] step`` counts these)."""
    return min(layer.voxel_length() for layer in layers)


def union_box(layers: tuple[VolumeLayer, ...]) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned bounds (lo, hi) of every layer's box."""
    corners = np.concatenate([layer.corners() for layer in layers])
    return corners.min(axis=0), corners.max(axis=0)


def symmetric_extent(layers: tuple[VolumeLayer, ...]) -> np.ndarray:
    """Extent of the box centred on the origin that holds every layer (the proxy, camera fitting)."""
    lo, hi = union_box(layers)
    return 2.0 * np.maximum(np.abs(lo), np.abs(hi))


def step_ratio(layer: VolumeLayer, world_step: float) -> float:
    """``dt / d_ref`` of a layer: ``d_ref = reference_step * voxel_length()`` (its own voxels, as alone)."""
    ref = layer.transfer.reference_step if layer.transfer is not None else layer.labels.reference_step
    return world_step / (ref * layer.voxel_length())


def label_entries(layer: VolumeLayer) -> int:
    """Entries of a label layer's table: its largest label (in the data or the table) + 1."""
    hi = int(layer.volume.value_range[1])
    listed = max((label.value for label in layer.labels.labels), default=0)
    return max(hi, listed) + 1


def label_rows(layer: VolumeLayer, world_step: float) -> tuple[np.ndarray, np.ndarray]:
    """A label layer's table rows: (entries, 4) rgb + corrected alpha, and (entries,) full-step optical depth."""
    ratio = step_ratio(layer, world_step)
    rgba = layer.labels.rgba(label_entries(layer))
    a = rgba[:, 3].copy()
    rgba[:, 3] = corrected_alpha(a, ratio)
    with np.errstate(divide="ignore"):
        tau = np.minimum(-ratio * np.log1p(-np.minimum(a, 1.0)), OPTICAL_DEPTH_CAP)
    return rgba, tau


def mask_row(mask: Mask, layers: tuple[VolumeLayer, ...]) -> np.ndarray:
    """(entries of the mask's label layer,): 1 where the label is kept, else 0."""
    entries = label_entries(layers[mask.layer])
    row = np.zeros(entries)
    kept = [v for v in mask.labels if v < entries]
    row[kept] = 1.0
    return row


# --------------------------------------------------------------------------- per-volume empty-space skipping

# Voxels the occupied box is grown by on each side (float32 rounding at its faces; docs/volumes.md).
OCCUPIED_MARGIN = 1.0


def occupied_box(layer: VolumeLayer, alpha: np.ndarray, tf_map: tuple[float, float],
                 filter: str) -> tuple[np.ndarray, np.ndarray] | None:
    """The box (lo, hi, in the layer's centred box coordinates) of the bricks whose samples can have
    non-zero table alpha (:func:`glvol.skipping.tf_occupancy`), grown by OCCUPIED_MARGIN voxels;
    None where no brick is occupied or the layer is not visible.  Outside it the layer adds nothing."""
    from . import skipping

    if not layer.visible:
        return None
    ranges = skipping.reconstruction_ranges(layer.volume, "nearest" if layer.is_labels else filter)
    occupied = skipping.tf_occupancy(ranges, alpha, tf_map, "range")
    if not occupied.any():
        return None
    where = np.argwhere(occupied)  # (k, j, i) brick indices
    first = where.min(axis=0)[::-1].astype(np.float64) * ranges.brick
    last = (where.max(axis=0)[::-1].astype(np.float64) + 1) * ranges.brick
    size = np.asarray(layer.volume.size_xyz, dtype=np.float64)
    first = np.maximum(first - OCCUPIED_MARGIN, 0.0)
    last = np.minimum(last + OCCUPIED_MARGIN, size)
    spacing = np.asarray(layer.volume.spacing)
    half = 0.5 * layer.volume.extent
    return first * spacing - half, last * spacing - half
