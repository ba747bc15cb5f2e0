"""Scenes: one TOML file (or one object built in code) fully describes a render.

The schema is the SPEC's (``../shared/SPEC.md``).  Unknown keys, wrong types
and out-of-range values raise :class:`~glvol.errors.SceneError` naming the
file and the key; nothing is silently defaulted or clamped.

This module holds :class:`Scene` and its loader (:func:`load_scene`,
:func:`scene_from_dict`); the parts it is made of live in
:mod:`glvol.scene_parts`, the per-table readers in :mod:`glvol.scene_read`
and the writer behind :meth:`Scene.save` in :mod:`glvol.scene_write`.  Every
public name is importable from here.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import layers as layer_model
from .camera import Camera, unit_vector
from .constants import MAX_CLIP_PLANES, MAX_ISOS, MAX_LIGHTS
from .errors import GlvolError, SceneError
from .layers import VolumeLayer
from .scene_parts import (
    ACCUMULATIONS,
    AOVS,
    FAR_EYE_DIAGONALS,
    FILTERS,
    IDENTITY,
    MAX_BRICK_SIZE,
    MAX_IMAGE_SIDE,
    MAX_SAMPLES,
    MIN_TF_SPAN,
    MIN_VIEW_FRACTION,
    MODES,
    REFINE_METHODS,
    SHADOW_METHODS,
    SKIPPING,
    ClipPlane,
    CropBox,
    IsoSurface,
    Keyframe,
    Light,
    MeshSpec,
    RenderSettings,
    TableKeys,
    VolumeSource,
    _is_int,
    _length,
    _type,
    _vec3,
    parse_bytes,
)
from .scene_read import (
    _REQUIRED,
    _TOP_LEVEL,
    _camera_volume,
    _check_keyframes,
    _check_layers,
    _entries,
    _kwargs,
    _load_camera,
    _load_keyframes,
    _load_layers,
    _load_transfer,
    _load_volume,
    _nonempty_path,
    _read_file_volume,
    _resolve,
    _Table,
    orientation_axes,
)
from .scene_write import save_scene, scene_to_toml
from .transfer import TransferFunction
from .transfer2d import TransferFunction2D, load_transfer2d
from .volume import Volume

# The scene API: this module's Scene and loader, and the parts it re-exports.
__all__ = [
    "ACCUMULATIONS",
    "AOVS",
    "Camera",
    "ClipPlane",
    "CropBox",
    "FAR_EYE_DIAGONALS",
    "FILTERS",
    "IDENTITY",
    "IsoSurface",
    "Keyframe",
    "Light",
    "MAX_BRICK_SIZE",
    "MAX_IMAGE_SIDE",
    "MAX_SAMPLES",
    "MAX_SCENE_BYTES",
    "MODES",
    "MeshSpec",
    "REFINE_METHODS",
    "RenderSettings",
    "SHADOW_METHODS",
    "SKIPPING",
    "Scene",
    "TableKeys",
    "TransferFunction",
    "VolumeSource",
    "load_scene",
    "orientation_axes",
    "parse_bytes",
    "save_scene",
    "scene_from_dict",
    "scene_to_toml",
]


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


MAX_SCENE_BYTES = 16 * 2**20  # a scene is a few kB of TOML; TF tables of 10^5 points still fit


def load_scene(path: str | Path) -> Scene:
    """Load a scene file (a regular file of at most :data:`MAX_SCENE_BYTES`).  See :class:`Scene`."""
    from .formats import file_kind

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


def scene_from_dict(doc: dict, base_dir: Path = Path("."), path: Path | None = None) -> Scene:
    """Build a :class:`Scene` from a parsed TOML document; relative paths resolve
    against ``base_dir``."""
    from . import formats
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
        kind = formats.file_kind(mesh_path)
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
