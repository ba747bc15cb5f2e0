"""Writing a scene as a TOML file that :func:`glvol.scene.load_scene` reads back to the same
render (``Scene.save``): presets, windows and named views are written as the user wrote
them where they still resolve to the same values.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import layers as layer_model
from .errors import SceneError
from .layers import VolumeLayer
from .scene_parts import TableKeys, VolumeSource
from .scene_read import _camera_volume, _load_camera, _load_transfer, _Table
from .transfer import TransferFunction
from .transfer2d import TransferFunction2D
from .volume import Volume

if TYPE_CHECKING:
    from .scene import Scene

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
