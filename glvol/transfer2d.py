"""Two-dimensional transfer functions: RGBA over value x gradient magnitude.

Kniss, Kindlmann and Hansen 2002 (RTVG ch. 10): classifying by the data
value ``v`` and by ``g = |grad v|`` separates a boundary between two
materials (where ``g`` is large) from the materials themselves, which the
value alone cannot (the boundary passes through every value in between).

The function is a table of ``nv x ng`` nodes over ``value_range`` x
``gradient_range``: node ``(m, n)`` sits at value ``v0 + m (v1 - v0) / (nv - 1)``
and gradient magnitude ``g0 + n (g1 - g0) / (ng - 1)``; between nodes the TF
is the bilinear interpolant, beyond the ranges it is constant (as the 1-D
TF beyond its first and last point).  GPU and reference both interpolate
the same nodes (the reference in float64).  ``v`` is in data units, ``g`` in
data units per world unit (the gradient of :mod:`glvol.reference.lib.gradient`,
the one shading uses).  ``r, g, b`` are linear and not premultiplied;
``a`` is the opacity of a slab ``reference_step`` voxels thick; a sample's
opacity is the interpolated ``a`` corrected for its piece, ``1 - (1 - a)^(dt / d_ref)``
(the GPU corrects per sample, not per node: glsl/lib/transfer2d.glsl).

The nodes come from an array (``[transfer2d] table``, an ``.npy`` file of
shape ``(ng, nv, 4)``) or from Kniss-style widgets evaluated at the nodes:

- ``rectangle``: ``value = [lo, hi]``, ``gradient = [lo, hi]``; opacity
  constant inside (edges included), 0 outside.
- ``triangle``: apex at ``(value, 0)``, widening linearly to ``width`` (full
  width in value units) at ``gradient[1]``, cut to ``gradient[0] <= g <=
  gradient[1]``; the opacity falls linearly from the centre line to 0 at
  the edges (a boundary of the two materials around ``value`` forms an arch
  in v x g that the triangle covers).

Widgets combine as layers of one medium: ``a = 1 - prod(1 - a_i)`` and the
colour is the opacity-weighted mean ``sum(a_i c_i) / sum(a_i)``.
"""

from __future__ import annotations

import hashlib
import math
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SceneError

WIDGET_SHAPES = ("rectangle", "triangle")
DEFAULT_RESOLUTION = (1024, 256)  # (nv, ng) nodes of a widget TF
MAX_NODES = 4096  # per axis (the GPU table is an image of nv x ng texels)
FLOAT32_MAX = float(np.finfo(np.float32).max)


def _is_num(x: Any) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _range(where: str, value: Any, minimum: float | None = None) -> tuple[float, float]:
    try:
        pair = tuple(value)
    except TypeError:
        pair = ()
    if len(pair) != 2 or not all(_is_num(x) and math.isfinite(x) and abs(x) <= FLOAT32_MAX for x in pair) \
            or not pair[0] < pair[1]:
        raise SceneError(f"{where}: expected [lo, hi] finite numbers with lo < hi, got {value!r}")
    if minimum is not None and pair[0] < minimum:
        raise SceneError(f"{where}: expected lo >= {minimum:g}, got {list(pair)}")
    return float(pair[0]), float(pair[1])


@dataclass(frozen=True)
class Widget:
    """One Kniss-style widget (see the module docstring); ``color`` linear RGB, ``opacity`` per reference step."""

    shape: str
    gradient: tuple[float, float]
    value: Any  # rectangle: (lo, hi); triangle: the apex value
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    opacity: float = 1.0
    width: float | None = None  # triangle: full width in value units at gradient[1]

    def __post_init__(self) -> None:
        where = f"[[transfer2d.widget]] ({self.shape})"
        if self.shape not in WIDGET_SHAPES:
            raise SceneError(f"[[transfer2d.widget]] shape: expected one of {', '.join(map(repr, WIDGET_SHAPES))}, "
                             f"got {self.shape!r}")
        object.__setattr__(self, "gradient", _range(f"{where} gradient", self.gradient, minimum=0.0))
        if self.shape == "rectangle":
            object.__setattr__(self, "value", _range(f"{where} value", self.value))
            if self.width is not None:
                raise SceneError(f"{where} width: only for triangles")
        else:
            if not (_is_num(self.value) and math.isfinite(self.value)):
                raise SceneError(f"{where} value: expected the apex value (a finite number), got {self.value!r}")
            object.__setattr__(self, "value", float(self.value))
            if not (_is_num(self.width) and math.isfinite(self.width) and self.width > 0):
                raise SceneError(f"{where} width: expected a number > 0 (value units at gradient[1]), "
                                 f"got {self.width!r}")
            object.__setattr__(self, "width", float(self.width))
        try:
            color = tuple(self.color)
        except TypeError:
            color = ()
        if len(color) != 3 or not all(_is_num(c) and 0.0 <= c <= 1.0 for c in color):
            raise SceneError(f"{where} color: expected 3 numbers in [0, 1], got {self.color!r}")
        color = tuple(float(c) for c in color)
        object.__setattr__(self, "color", color)
        if not (_is_num(self.opacity) and 0.0 <= self.opacity <= 1.0):
            raise SceneError(f"{where} opacity: expected a number in [0, 1], got {self.opacity!r}")
        object.__setattr__(self, "opacity", float(self.opacity))

    def opacity_at(self, v: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The widget's opacity at values ``v`` and gradient magnitudes ``g`` (broadcast), float64."""
        g_lo, g_hi = self.gradient
        band = (g >= g_lo) & (g <= g_hi)
        if self.shape == "rectangle":
            lo, hi = self.value
            return np.where(band & (v >= lo) & (v <= hi), self.opacity, 0.0)
        half = 0.5 * self.width * g / g_hi
        with np.errstate(divide="ignore", invalid="ignore"):
            tent = np.where(half > 0, 1.0 - np.abs(v - self.value) / half, np.where(v == self.value, 1.0, 0.0))
        return np.where(band, self.opacity * np.clip(tent, 0.0, 1.0), 0.0)


@dataclass(frozen=True, eq=False)
class TransferFunction2D:
    """RGBA over value x gradient magnitude, as nodes (see the module docstring).

    Give ``widgets`` (with ``resolution = (nv, ng)``) or ``table`` (an array
    ``(ng, nv, 4)``; ``path`` is the file it came from, written back by
    :meth:`glvol.Scene.save`).
    """

    value_range: tuple[float, float]
    gradient_range: tuple[float, float]
    widgets: tuple[Widget, ...] = ()
    table: np.ndarray | None = None
    resolution: tuple[int, int] | None = None
    reference_step: float = 1.0
    path: Path | None = None
    _nodes: np.ndarray = field(init=False, repr=False)
    _key: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        where = "[transfer2d]"
        object.__setattr__(self, "value_range", _range(f"{where} value_range", self.value_range))
        object.__setattr__(self, "gradient_range", _range(f"{where} gradient_range", self.gradient_range, 0.0))
        if not (_is_num(self.reference_step) and math.isfinite(self.reference_step) and self.reference_step > 0):
            raise SceneError(f"{where} reference_step: expected a number > 0 (voxels), got {self.reference_step!r}")
        object.__setattr__(self, "reference_step", float(self.reference_step))
        widgets = tuple(self.widgets)
        for index, w in enumerate(widgets):
            if not isinstance(w, Widget):
                raise SceneError(f"[[transfer2d.widget]][{index}]: expected a Widget, got {type(w).__name__}")
        object.__setattr__(self, "widgets", widgets)
        if (self.table is None) == (not widgets):
            raise SceneError(f"{where}: give exactly one of table or [[transfer2d.widget]] entries")
        if self.table is not None:
            if self.resolution is not None:
                raise SceneError(f"{where} resolution: only with widgets (a table's nodes are its shape)")
            nodes = check_table(np.asarray(self.table), str(self.path or "table"))
        else:
            resolution = DEFAULT_RESOLUTION if self.resolution is None else tuple(self.resolution)
            if len(resolution) != 2 or not all(
                    isinstance(n, int) and not isinstance(n, bool) and 2 <= n <= MAX_NODES for n in resolution):
                raise SceneError(f"{where} resolution: expected [nv, ng], integers in 2..{MAX_NODES}, "
                                 f"got {self.resolution!r}")
            object.__setattr__(self, "resolution", resolution)
            nodes = widget_nodes(widgets, self.value_range, self.gradient_range, resolution)
        nodes.setflags(write=False)
        object.__setattr__(self, "_nodes", nodes)
        digest = hashlib.sha1(nodes.tobytes()).hexdigest()
        object.__setattr__(self, "_key", (self.value_range, self.gradient_range, self.reference_step, digest))

    @property
    def nodes(self) -> np.ndarray:
        """(ng, nv, 4) float64 r, g, b, a at the nodes (raw opacity per reference step), read-only."""
        return self._nodes

    @property
    def key(self) -> tuple:
        """Identifies the function (ranges, reference step, node digest): what the GPU table is cached by."""
        return self._key

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TransferFunction2D) and self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    def evaluate(self, values: np.ndarray, gradients: np.ndarray) -> np.ndarray:
        """The TF at values (data units) and gradient magnitudes (data units per world unit): (..., 4) float64.

        Bilinear between the nodes, clamped at the ranges' ends.
        """
        ng, nv, _ = self._nodes.shape
        v0, v1 = self.value_range
        g0, g1 = self.gradient_range
        x = np.clip((np.asarray(values, np.float64) - v0) * ((nv - 1) / (v1 - v0)), 0.0, nv - 1)
        y = np.clip((np.asarray(gradients, np.float64) - g0) * ((ng - 1) / (g1 - g0)), 0.0, ng - 1)
        i = np.minimum(np.floor(x).astype(np.int64), nv - 2)
        j = np.minimum(np.floor(y).astype(np.int64), ng - 2)
        fx = (x - i)[..., None]
        fy = (y - j)[..., None]
        t = self._nodes
        bottom = t[j, i] + (t[j, i + 1] - t[j, i]) * fx
        top = t[j + 1, i] + (t[j + 1, i + 1] - t[j + 1, i]) * fx
        return bottom + (top - bottom) * fy


def widget_nodes(widgets: tuple[Widget, ...], value_range: tuple[float, float],
                 gradient_range: tuple[float, float], resolution: tuple[int, int]) -> np.ndarray:
    """The widgets evaluated at the nodes: (ng, nv, 4) float64 (see the module docstring for the combination)."""
    nv, ng = resolution
    v = np.linspace(value_range[0], value_range[1], nv)[None, :]
    g = np.linspace(gradient_range[0], gradient_range[1], ng)[:, None]
    transmit = np.ones((ng, nv))
    weighted = np.zeros((ng, nv, 3))
    total = np.zeros((ng, nv))
    for w in widgets:
        a = w.opacity_at(v, g)
        transmit *= 1.0 - a
        weighted += a[..., None] * np.asarray(w.color)
        total += a
    out = np.zeros((ng, nv, 4))
    with np.errstate(invalid="ignore", divide="ignore"):
        out[..., :3] = np.where(total[..., None] > 0, weighted / total[..., None], 0.0)
    out[..., 3] = 1.0 - transmit
    return out


def check_table(table: np.ndarray, where: str) -> np.ndarray:
    """A node array ``(ng, nv, 4)`` of finite numbers in [0, 1], as float64 (a copy)."""
    if table.ndim != 3 or table.shape[2] != 4 or not all(2 <= n <= MAX_NODES for n in table.shape[:2]):
        raise SceneError(f"{where}: expected a (ng, nv, 4) array of RGBA nodes with 2..{MAX_NODES} "
                         f"nodes per axis, got shape {list(table.shape)}")
    if table.dtype.kind not in "fiu":
        raise SceneError(f"{where}: expected numbers, got dtype {table.dtype}")
    out = np.array(table, dtype=np.float64)
    bad = ~(np.isfinite(out) & (out >= 0.0) & (out <= 1.0))
    if np.any(bad):
        first = [int(i) for i in np.argwhere(bad)[0]]
        raise SceneError(f"{where}: every entry must be in [0, 1]; entry [g, v, channel] = {first} is "
                         f"{table[tuple(first)]!r}")
    return out


def read_table(path: Path) -> np.ndarray:
    """An ``.npy`` node array (header checked before the body is read)."""
    from .formats.npy_raw import npy_header

    if path.suffix.lower() != ".npy":
        raise SceneError(f"[transfer2d] table: {path}: expected an .npy file of shape (ng, nv, 4)")
    shape, _, dtype, _ = npy_header(path)
    if len(shape) != 3 or shape[2] != 4 or not all(2 <= n <= MAX_NODES for n in shape[:2]):
        raise SceneError(f"[transfer2d] table: {path}: expected shape (ng, nv, 4) with 2..{MAX_NODES} nodes "
                         f"per axis, got {list(shape)}")
    try:
        return np.load(path, allow_pickle=False)
    except Exception as exc:
        raise SceneError(f"[transfer2d] table: {path}: cannot read ({exc})") from None


def load_transfer2d(t: Any, base_dir: Path) -> TransferFunction2D:
    """``[transfer2d]`` from the scene loader's strict table ``t`` (glvol.scene_read._Table)."""
    value_range = t.array("value_range")
    gradient_range = t.array("gradient_range")
    if value_range is None or gradient_range is None:
        raise SceneError("[transfer2d]: value_range and gradient_range are required")
    reference_step = t.number("reference_step", 1.0)
    table_name = t.string("table")
    resolution = t.array("resolution")
    widget_tables = t.array("widget", [])
    t.done()
    widgets = []
    for index, item in enumerate(widget_tables):
        where = f"[[transfer2d.widget]][{index}]"
        if not isinstance(item, dict):
            raise SceneError(f"{where}: expected a table, got {item!r}")
        unknown = sorted(set(item) - {"shape", "value", "gradient", "color", "opacity", "width"})
        if unknown:
            raise SceneError(f"{where}: unknown key {unknown[0]!r}")
        for key in ("shape", "value", "gradient"):
            if key not in item:
                raise SceneError(f"{where} {key}: required key is missing")
        try:
            widgets.append(Widget(**item))
        except SceneError as exc:
            raise SceneError(str(exc).replace("[[transfer2d.widget]]", where, 1)) from None
    table = path = None
    if table_name is not None:
        if not table_name.strip():
            raise SceneError("[transfer2d] table: empty path; expected an .npy file")
        path = Path(table_name).expanduser()
        path = path if path.is_absolute() else base_dir / path
        if not path.is_file():
            raise SceneError(f"[transfer2d] table: file not found: {path}")
        table = read_table(path)
    return TransferFunction2D(
        value_range=value_range, gradient_range=gradient_range, widgets=tuple(widgets), table=table,
        resolution=tuple(resolution) if resolution is not None else None, reference_step=reference_step,
        path=path,
    )


def toml_items(tf: TransferFunction2D, table_path: str | None) -> tuple[list[tuple[str, Any]], list[list]]:
    """``[transfer2d]`` keys and the widget tables' items, as :meth:`glvol.Scene.save` writes them."""
    items: list[tuple[str, Any]] = [("value_range", list(tf.value_range)),
                                    ("gradient_range", list(tf.gradient_range)),
                                    ("reference_step", tf.reference_step)]
    if tf.table is not None:
        items.append(("table", table_path))
        return items, []
    items.append(("resolution", list(tf.resolution)))
    widgets = []
    for w in tf.widgets:
        entry: list[tuple[str, Any]] = [("shape", w.shape),
                                        ("value", list(w.value) if w.shape == "rectangle" else w.value),
                                        ("gradient", list(w.gradient)), ("color", list(w.color)),
                                        ("opacity", w.opacity)]
        if w.width is not None:
            entry.append(("width", w.width))
        widgets.append(entry)
    return items, widgets
