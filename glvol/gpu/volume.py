"""The volume on the GPU: its texture, and the float32 B-spline coefficients for filter ``cubic``."""

from __future__ import annotations

import moderngl

from .. import cubic
from ..constants import VOLUME_UNIT
from ..errors import VolumeError
from ..features import Features
from ..volume import Volume
from .base import Resource, texture3d

_HARDWARE_LINEAR = ("linear", "catmull-rom", "bspline")  # filters that read the texture with GL_LINEAR


class VolumeTextures(Resource):
    """One volume texture and one coefficient texture, cached by volume identity
    (volumes are read-only) and re-written in place when the size matches."""

    def __init__(self, ctx: moderngl.Context) -> None:
        super().__init__(ctx)
        self.max_size = int(ctx.info["GL_MAX_3D_TEXTURE_SIZE"])
        self.uploads = 0  # volume texture writes so far (a time series uploads once per step: tests count them)
        self.clear()

    def clear(self) -> None:
        self.volume: Volume | None = None
        self.texture: moderngl.Texture3D | None = None
        self.coefficients_of: Volume | None = None
        self.coefficients: moderngl.Texture3D | None = None

    def check_size(self, volume: Volume) -> None:
        for axis, n in zip("xyz", volume.size_xyz, strict=True):
            if n > self.max_size:
                raise VolumeError(
                    f"{volume.name}: {n} voxels along {axis} exceed GL_MAX_3D_TEXTURE_SIZE "
                    f"= {self.max_size} of this GL implementation"
                )

    def update(self, volume: Volume) -> moderngl.Texture3D:
        """The volume's own texture (the filter is set in :meth:`bind`)."""
        if volume is self.volume and self.texture is not None:
            return self.texture
        self.check_size(volume)
        self.texture = texture3d(self.ctx, self.texture, volume.size_xyz, 1, None,
                                 volume.storage.moderngl_dtype, moderngl.LINEAR)
        volume.write_texture(self.texture)  # in slabs, straight from the array
        self.uploads += 1
        self.volume = volume
        return self.texture

    def update_coefficients(self, volume: Volume) -> moderngl.Texture3D:
        """The float32 B-spline coefficient texture (clamp to edge is the prefilter's boundary too)."""
        if volume is self.coefficients_of and self.coefficients is not None:
            return self.coefficients
        self.check_size(volume)
        self.coefficients = texture3d(self.ctx, self.coefficients, volume.size_xyz, 1,
                                      cubic.texture_coefficients(volume), "f4", moderngl.LINEAR)
        self.coefficients_of = volume
        return self.coefficients

    def for_features(self, volume: Volume, features: Features) -> moderngl.Texture3D:
        """The texture the ray caster samples with ``features.filter``, its filter set."""
        if features.filter == "cubic":
            return self.update_coefficients(volume)
        tex = self.update(volume)
        linear = features.filter in _HARDWARE_LINEAR
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR) if linear else (moderngl.NEAREST, moderngl.NEAREST)
        return tex

    @staticmethod
    def bind(texture: moderngl.Texture3D) -> None:
        texture.use(VOLUME_UNIT)
