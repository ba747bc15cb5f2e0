"""The light volume (``shadow_method = "volume"``): T_light at every voxel centre."""

from __future__ import annotations

from typing import Any

import moderngl

from ..constants import LIGHT_OUT_IMAGE_UNIT, LIGHT_VOLUME_GROUP, LIGHT_VOLUME_UNIT, VOLUME_UNIT
from ..features import Features
from ..scene import Scene
from .base import Resource, gl_pass, set_uniforms, texture3d
from .programs import Programs

LIGHT_VOLUME_FILE = "shadow_volume.comp"


class LightVolume(Resource):
    """An r32f 3D texture filled by ``shadow_volume.comp``, recomputed only when the
    volume, TF, light, shadow bias, step, filter or clip planes change."""

    def __init__(self, ctx: moderngl.Context, programs: Programs) -> None:
        super().__init__(ctx)
        self._programs = programs  # shared, not owned
        self.clear()

    def clear(self) -> None:
        self.key: tuple | None = None
        self.texture: moderngl.Texture3D | None = None

    def forget(self) -> None:
        """Make the next update recompute it (benchmarks time the pass)."""
        self.key = None

    def gl_objects(self) -> list[Any]:
        return [self.texture] if self.texture is not None else []

    def release(self) -> None:
        if self.texture is not None:
            self.texture.release()
        self.clear()

    def update(self, scene: Scene, features: Features, volume_texture: moderngl.Texture3D,
               tf_key: tuple | None, uniforms: dict[str, Any]) -> moderngl.Texture3D:
        """``uniforms``: the ray caster's (camera, volume, TF, step, light); the pass takes what it
        declares.  The TF table must be bound."""
        planes = scene.clip_plane_array()
        key = (id(scene.volume), id(volume_texture), tf_key, uniforms["u_shadow_light"], uniforms["u_shadow_bias"],
               scene.world_step, features.filter, features.opacity_correction, planes.tobytes())
        if key == self.key and self.texture is not None:
            return self.texture
        with gl_pass("light volume pass"):
            compute_features = Features(filter=features.filter, opacity_correction=features.opacity_correction,
                                        clip_planes=len(planes), shadows=True, long_rays=features.long_rays)
            compiled = self._programs.compute(LIGHT_VOLUME_FILE, compute_features)
            size = tuple(scene.volume.size_xyz)
            self.texture = texture3d(self.ctx, self.texture, size, 1, None, "f4", moderngl.LINEAR)
            values = {name: value for name, value in uniforms.items() if name in compiled.required}
            values["u_shadow_out"] = LIGHT_OUT_IMAGE_UNIT
            if len(planes):
                values["u_clip_planes"] = planes
            set_uniforms(compiled, values)
            volume_texture.use(VOLUME_UNIT)
            self.texture.bind_to_image(LIGHT_OUT_IMAGE_UNIT, read=False, write=True)
            nx, ny, nz = size
            g = LIGHT_VOLUME_GROUP
            compiled.program.run(-(-nx // g), -(-ny // g), -(-nz // g))
            self.ctx.memory_barrier()
        self.key = key
        return self.texture

    def bind(self) -> None:
        assert self.texture is not None
        self.texture.use(LIGHT_VOLUME_UNIT)

