"""The programs of one context: assembled once per (stage files, features), compiled once."""

from __future__ import annotations

from typing import Any

import moderngl

from ..features import Features
from ..shaders import Source, assemble
from .base import CompiledProgram, Resource, compile_program


class Programs(Resource):
    """Cache of compiled programs, keyed by their stage files and :class:`Features`.

    ``graphics("raycast.vert", "raycast.frag", features)`` or
    ``compute("shadow_volume.comp", features)``; :meth:`sources` gives the
    assembled text (``--print-shader``, tests).
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        super().__init__(ctx)
        self.compiled: dict[tuple[tuple[str, ...], Features], CompiledProgram] = {}
        self._sources: dict[tuple[tuple[str, ...], Features], dict[str, Source]] = {}

    def clear(self) -> None:
        self.compiled = {}

    def sources(self, files: tuple[str, ...], features: Features) -> dict[str, Source]:
        key = (files, features)
        if key not in self._sources:
            stages = ("compute",) if len(files) == 1 else ("vertex", "fragment")
            self._sources[key] = {stage: assemble(name, features) for stage, name in zip(stages, files, strict=True)}
        return self._sources[key]

    def get(self, files: tuple[str, ...], features: Features) -> CompiledProgram:
        key = (files, features)
        if key not in self.compiled:
            name = " + ".join(files)
            self.compiled[key] = compile_program(self.ctx, self.sources(files, features), features, name)
        return self.compiled[key]

    def graphics(self, vertex: str, fragment: str, features: Features) -> CompiledProgram:
        return self.get((vertex, fragment), features)

    def compute(self, name: str, features: Features) -> CompiledProgram:
        return self.get((name,), features)

    def replace(self, files: tuple[str, ...], features: Features, compiled: CompiledProgram) -> CompiledProgram | None:
        """Put ``compiled`` in the cache for ``(files, features)``; returns the one it replaced
        (the caller owns it again).  Tests use this to run a rewritten source."""
        old = self.compiled.get((files, features))
        self.compiled[(files, features)] = compiled
        return old

    def count(self, files: tuple[str, ...]) -> int:
        """How many variants of ``files`` are compiled."""
        return sum(1 for key in self.compiled if key[0] == files)

    def gl_objects(self) -> list[Any]:
        return [c.program for c in self.compiled.values()]
