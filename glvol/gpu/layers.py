"""Several volumes on the GPU (glsl/volumes.frag): one texture per layer and the layers' table image.

Textures are cached by volume identity (volumes are read-only), so a scene
edit that keeps a layer's volume uploads nothing for it; the table is
rebuilt only when its key (TFs, label tables, masks, step, resolution, mode)
changes.
"""

from __future__ import annotations

from typing import Any

import moderngl
import numpy as np

from .. import layers as layer_model
from ..constants import TF_IMAGE_UNIT
from ..errors import VolumeError
from ..features import LAYER_UNIT, Features
from ..scene import Scene
from ..transfer import step_optical_depth_row
from ..volume import Volume
from .base import Resource, table_texture, texture3d

LAYERS_FILES = ("raycast.vert", "volumes.frag")


class LayerStack(Resource):
    """The layers' textures (units LAYER_UNIT + i) and the table image (TF_IMAGE_UNIT, three rows a layer)."""

    def __init__(self, ctx: moderngl.Context) -> None:
        super().__init__(ctx)
        self.max_size = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"])
        self.clear()

    def clear(self) -> None:
        self.volumes: list[Volume | None] = []
        self.textures: list[moderngl.Texture3D | None] = []
        self.table: moderngl.Texture | None = None
        self.key: tuple | None = None
        self.uploads = 0  # volume uploads so far (tests: an edit that keeps the volumes uploads none)
        self.occupied: list | None = None  # per layer glvol.layers.occupied_box, for self.key

    def gl_objects(self) -> list[Any]:
        return [t for t in (*self.textures, self.table) if t is not None]

    def _texture(self, index: int, volume: Volume) -> moderngl.Texture3D:
        while len(self.textures) <= index:
            self.textures.append(None)
            self.volumes.append(None)
        if self.volumes[index] is volume and self.textures[index] is not None:
            return self.textures[index]
        for axis, n in zip("xyz", volume.size_xyz, strict=True):
            if n > self.max_size:
                raise VolumeError(
                    f"{volume.name}: {n} voxels along {axis} exceed GL_MAX_3D_TEXTURE_SIZE = {self.max_size} "
                    "(several volumes are not rendered in bricks)")
        texture = texture3d(self.ctx, self.textures[index], volume.size_xyz, 1, None,
                            volume.storage.moderngl_dtype, moderngl.LINEAR)
        volume.write_texture(texture)
        self.textures[index], self.volumes[index] = texture, volume
        self.uploads += 1
        return texture

    def update(self, scene: Scene, features: Features) -> dict[str, Any]:
        """Upload what changed; returns the layers' uniforms."""
        layers = scene.layers
        linear = (moderngl.LINEAR, moderngl.LINEAR)
        nearest = (moderngl.NEAREST, moderngl.NEAREST)
        for index, layer in enumerate(layers):
            texture = self._texture(index, layer.volume)
            texture.filter = nearest if layer.is_labels or features.filter == "nearest" else linear
        for extra in self.textures[len(layers):]:
            if extra is not None:
                extra.release()
        self.textures, self.volumes = self.textures[:len(layers)], self.volumes[:len(layers)]
        rows, params = layer_tables(scene, features)
        key = (tuple(layer.transfer for layer in layers), tuple(layer.labels for layer in layers),
               tuple(layer.mask for layer in layers), scene.world_step, scene.render.tf_resolution, features.mode,
               tuple(id(layer.volume) for layer in layers))
        if key != self.key or self.table is None:
            self.table = table_texture(self.ctx, self.table, rows)
            self.key = key
            self.occupied = None
        if features.skipping != "none" and self.occupied is None:
            self.occupied = [layer_model.occupied_box(layer, rows[3 * i, :int(params[i, 2]) + 1, 3],
                                                      (params[i, 0], params[i, 1]),
                                                      features.filter) for i, layer in enumerate(layers)]
        uniforms: dict[str, Any] = {
            "u_layers": list(range(LAYER_UNIT, LAYER_UNIT + len(layers))) if len(layers) > 1 else LAYER_UNIT,
            "u_world_to_box": np.stack([layer.world_to_box().T for layer in layers]),
            "u_layer_half": np.array([[*(0.5 * layer.volume.extent), 0.0] for layer in layers]),
            "u_layer_inv_extent": np.array([[*(1.0 / layer.volume.extent), 0.0] for layer in layers]),
            "u_layer_table": params,
            "u_layer_tf": TF_IMAGE_UNIT,
        }
        if features.skipping != "none":
            boxes = [box if box is not None else (np.zeros(3), np.zeros(3)) for box in self.occupied]
            flags = [float(box is not None) for box in self.occupied]
            uniforms["u_occupied_lo"] = np.array([[*lo, f] for (lo, _), f in zip(boxes, flags, strict=True)])
            uniforms["u_occupied_hi"] = np.array([[*hi, f] for (_, hi), f in zip(boxes, flags, strict=True)])
        if features.smooth_labels:
            uniforms["u_layer_size"] = np.array([[*layer.volume.size_xyz, 0.0] for layer in layers], dtype=np.float64)
        if features.mask_layers:
            uniforms["u_layer_mask"] = np.array([[layer.mask.layer if layer.mask else -1, 0, 0, 0]
                                                 for layer in layers], dtype=np.float64)
        return uniforms

    def bind(self) -> None:
        for index, texture in enumerate(self.textures):
            texture.use(LAYER_UNIT + index)
        self.table.bind_to_image(TF_IMAGE_UNIT, read=True, write=False)


def layer_tables(scene: Scene, features: Features) -> tuple[np.ndarray, np.ndarray]:
    """The table image, (3 N, width, 4) float32, and ``u_layer_table`` (N, 4) of a scene's layers.

    Row 3i: layer i's TF (or label table) rgba, alpha corrected for a full
    step in dvr; row 3i + 1: the full step's optical depth; row 3i + 2: the
    kept labels of its mask.  ``u_layer_table[i]``: texel -> index scale and
    offset, last index, visible.
    """
    layers = scene.layers
    dt = scene.world_step
    dvr = features.mode == "dvr"
    resolution = scene.render.tf_resolution
    widths = [layer_model.label_entries(layer) if layer.is_labels else resolution for layer in layers]
    width = max(max(widths), 2)
    rows = np.zeros((3 * len(layers), width, 4), np.float32)
    params = np.zeros((len(layers), 4))
    for i, layer in enumerate(layers):
        storage = layer.volume.storage
        if layer.is_labels:
            rgba, tau = layer_model.label_rows(layer, dt)
            if not dvr:
                rgba = layer.labels.rgba(widths[i])
            rows[3 * i, :widths[i]] = rgba
            rows[3 * i + 1, :widths[i], 0] = tau
            params[i] = (storage.scale, storage.offset, widths[i] - 1, float(layer.visible))
        else:
            ratio = layer_model.step_ratio(layer, dt)
            rows[3 * i, :resolution] = layer.transfer.table(resolution, step_ratio=ratio if dvr else None)
            rows[3 * i + 1, :resolution, 0] = step_optical_depth_row(layer.transfer, resolution, ratio)
            v0, v1 = layer.transfer.value_range
            scale = (resolution - 1) / (v1 - v0)
            params[i] = (storage.scale * scale, (storage.offset - v0) * scale, resolution - 1, float(layer.visible))
        if layer.mask is not None:
            kept = layer_model.mask_row(layer.mask, layers)
            rows[3 * i + 2, :len(kept), 0] = kept
    return rows, params
