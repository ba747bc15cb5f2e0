"""Render targets: the colour texture, the auxiliary outputs and their framebuffers."""

from __future__ import annotations

from typing import Any

import moderngl
import numpy as np

from ..features import Features
from .base import Resource, release_objects

# Auxiliary outputs: components and the value a pixel without a sample keeps.
# AOV error: the differences of the coarser rules (glsl/lib/coarse.glsl).
COARSE_OUTPUTS = ("coarse_2h", "coarse_4h_even", "coarse_4h_odd")
AUX_OUTPUTS = {"depth": (1, np.inf), "steps": (1, 0.0), "normal": (4, 0.0),
               **{name: (4, 0.0) for name in COARSE_OUTPUTS}}


def wanted_outputs(features: Features) -> tuple[str, ...]:
    """The auxiliary outputs ``features`` writes, in attachment order."""
    return tuple(name for name, on in (
        ("depth", features.depth_output), ("steps", features.aov_steps), ("normal", features.aov_normal),
        *((name, features.aov_error) for name in COARSE_OUTPUTS)) if on)


def read_texture(texture: moderngl.Texture, components: int, out: np.ndarray | None = None,
                 staging: bytearray | None = None) -> np.ndarray:
    """Read a float texture (into ``out``, if given); the one place where GL's bottom-up rows are flipped.

    ``staging``: a buffer of at least the texture's bytes to read it through, kept across
    frames (a fresh one per read costs a megabyte image its page faults: ~1 ms at 512²)."""
    width, height = texture.size
    if staging is None:
        raw = np.frombuffer(texture.read(), dtype=np.float32)
    else:
        texture.read_into(staging)
        raw = np.frombuffer(staging, dtype=np.float32, count=width * height * components)
    pixels = raw.reshape(height, width, components)
    if out is None:
        return np.ascontiguousarray(pixels[::-1])
    out[...] = pixels[::-1]
    return out


def target_bytes(width: int, height: int, features: Features) -> int:
    """GPU bytes of the target for ``features`` (colour + outputs + their clear buffers)."""
    components = 4 + sum(2 * AUX_OUTPUTS[name][0] for name in wanted_outputs(features))
    return 4 * width * height * components


class RenderTarget(Resource):
    """Textures of one image size, shared by a framebuffer per output set.

    Alternating outputs (depth on/off) creates nothing; a new size replaces
    them all.
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        super().__init__(ctx)
        self.clear()

    def clear(self) -> None:
        self.size: tuple[int, int] | None = None
        self.objects: dict[str, Any] = {}
        self.fbos: dict[tuple[str, ...], moderngl.Framebuffer] = {}
        self.fbo: moderngl.Framebuffer | None = None
        self.outputs: tuple[str, ...] = ()
        self.staging: bytearray | None = None  # what read() reads through (grown to the largest output)

    def update(self, width: int, height: int, features: Features) -> moderngl.Framebuffer:
        """The framebuffer for ``features``' outputs at ``width`` x ``height`` (bound on return)."""
        ctx = self.ctx
        size = (width, height)
        wanted = wanted_outputs(features)
        old: dict[str, Any] = {}
        if size != self.size:
            old = {**self.objects, **{f"fbo {k}": v for k, v in self.fbos.items()}}
            self.objects = {"color": ctx.texture(size, 4, dtype="f4")}
            self.fbos = {}
            self.size = size
            self.staging = None
        objects = self.objects
        for name in wanted:
            if name not in objects:
                components, fill = AUX_OUTPUTS[name]
                objects[name] = ctx.texture(size, components, dtype="f4")
                objects[name + "_clear"] = ctx.buffer(np.full(width * height * components, fill, np.float32).tobytes())
        if wanted not in self.fbos:
            self.fbos[wanted] = ctx.framebuffer(color_attachments=[objects["color"], *(objects[n] for n in wanted)])
        self.fbo = self.fbos[wanted]
        self.outputs = wanted
        # Release replaced objects only now, with the new framebuffer bound:
        # moderngl re-binds the previously bound framebuffer after creating
        # one, and that must still exist.
        self.fbo.use()
        release_objects(old)
        return self.fbo

    def clear_outputs(self, background: tuple[float, float, float] | None) -> None:
        """Clear colour to the background (alpha 1) or transparent, each output to its own fill."""
        fbo = self.fbo
        assert fbo is not None and self.size is not None
        fbo.use()
        fbo.viewport = (0, 0, *self.size)
        # The clear reaches every attachment, so the auxiliary outputs are
        # then reset from their own buffers (those that fill with 0 need not
        # be without a background).
        if background is not None:
            fbo.clear(*background, 1.0)
        else:
            fbo.clear(0.0, 0.0, 0.0, 0.0)
        for name in self.outputs:
            if background is not None or AUX_OUTPUTS[name][1] != 0.0:
                self.objects[name].write(self.objects[name + "_clear"])

    def read(self, name: str) -> np.ndarray:
        """One output as an (H, W, components) float32 array, row 0 at the top."""
        texture = self.objects[name]
        return read_texture(texture, texture.components, staging=self._staging(texture))

    def _staging(self, texture: moderngl.Texture) -> bytearray:
        """The staging buffer, grown to hold ``texture``."""
        size = 4 * texture.width * texture.height * texture.components
        if self.staging is None or len(self.staging) < size:
            self.staging = bytearray(size)
        return self.staging

    def read_stack(self, names: tuple[str, ...]) -> np.ndarray:
        """Outputs of 4 components as one (len(names), H, W, 4) float32 array, row 0 at the top."""
        assert self.size is not None
        width, height = self.size
        out = np.empty((len(names), height, width, 4), np.float32)
        for index, name in enumerate(names):
            read_texture(self.objects[name], 4, out[index], self._staging(self.objects[name]))
        return out

    def gl_objects(self) -> list[Any]:
        from .base import collect_gl_objects

        return collect_gl_objects([self.objects, self.fbos])
