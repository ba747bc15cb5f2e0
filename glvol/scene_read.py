"""Reading a scene file's tables: the strict table reader (every key asked for, unknown
keys refused) and one loader per table (``[camera]``, ``[[keyframe]]``, ``[transfer]``,
``[volume]`` and its files, ``[[volume]]`` layers and labels).

:func:`glvol.scene.scene_from_dict` assembles a :class:`~glvol.scene.Scene` from them.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import layers as layer_model
from . import synthetic
from .camera import PROJECTIONS, Camera
from .errors import SceneError
from .layers import VolumeLayer
from .scene_parts import (
    Keyframe,
    RenderSettings,
    TableKeys,
    VolumeSource,
    _choice,
    _is_int,
    _is_num,
    _type,
    _vec3,
)
from .transfer import TransferFunction, validate_points, window_points
from .volume import _STORAGE, NONFINITE_POLICIES, Volume

if TYPE_CHECKING:
    from .scene import Scene

_log = logging.getLogger("glvol")  # the package adds a NullHandler; the CLI prints to stderr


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


def _entries(doc: dict, key: str) -> list[_Table]:
    value = doc.get(key, [])
    if isinstance(value, dict):
        raise SceneError(f"[[{key}]]: expected an array of tables ([[{key}]]), got a single [{key}] table")
    if not isinstance(value, list):
        raise SceneError(f"[[{key}]]: expected an array of tables, got {value!r}")
    return [_Table(item, f"[[{key}]][{i}]") for i, item in enumerate(value)]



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
    from . import formats  # formats imports scene-free helpers only; import here to keep modules light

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
    options = formats.read_options_from_table(v)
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
    from . import formats

    steps = None
    if paths is not None:
        steps = len(paths)
        if time is None:
            raise SceneError(f"[volume] time: required with paths (a series of {steps} steps: 0..{steps - 1})")
        if not 0 <= time < steps:
            raise SceneError(f"[volume] time = {time}: the series has {steps} steps (0..{steps - 1})")
        file_path = paths[time]
        if formats.file_kind(file_path) == "not found":
            raise SceneError(f"[volume] paths[{time}]: file not found: {file_path}")
    else:
        steps = formats.time_steps(file_path)
        if steps is not None and time is None:
            raise SceneError(f"[volume] time: {file_path.name} is a time series of {steps} steps; "
                             f"set time = 0..{steps - 1}")
    oriented = formats.carries_orientation(file_path)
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
    data, file_spacing = formats.read_volume(file_path, **{**read, "lazy": read.get("lazy", auto_lazy)})
    if "lazy" not in options and auto_lazy and np.dtype(data.dtype) not in _STORAGE:
        data, file_spacing = formats.read_volume(file_path, **read)  # a type the GPU converts in memory
    if orientation is not None:
        data, _ = formats.orient(np.transpose(data, (2, 1, 0)), axes, str(file_path))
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
