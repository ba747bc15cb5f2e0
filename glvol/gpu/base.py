"""What every GPU resource shares: the life cycle, one compile helper, strict uniforms.

A resource (volume textures, tables, render targets, skipping structures,
mesh pass, light volume, programs) is created on a context and then:

- ``update(...)`` brings it up to date from the scene (re-uploading in place
  when shapes match, doing nothing when its key did not change);
- ``bind(...)`` attaches it to its units (numbers from :mod:`glvol.constants`);
- ``release()`` frees every GL object it made (safe to call twice);
- ``gl_objects()`` lists the GL objects it holds now (leak checks).

The owner (:class:`glvol.Renderer`) makes the context current around every
call; resources never release a context.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import moderngl
import numpy as np

from ..errors import GlvolError, ShaderError
from ..features import Features
from ..shaders import Source, declared_uniforms, describe_compile_error

GL_OBJECT_TYPES: tuple[type, ...] = tuple(getattr(moderngl, name) for name in (
    "Buffer", "Texture", "Texture3D", "TextureArray", "TextureCube", "Program", "VertexArray",
    "Framebuffer", "Renderbuffer", "ComputeShader", "Sampler", "Query") if hasattr(moderngl, name))


def collect_gl_objects(value: Any) -> list[Any]:
    """Every GL object in ``value`` (dicts, lists, tuples and resources walked)."""
    found: list[Any] = []
    seen: set[int] = set()

    def visit(item: Any) -> None:
        if id(item) in seen:
            return
        seen.add(id(item))
        if isinstance(item, GL_OBJECT_TYPES):
            found.append(item)
        elif isinstance(item, dict):
            for child in item.values():
                visit(child)
        elif isinstance(item, (list, tuple, set, frozenset)):
            for child in item:
                visit(child)
        elif isinstance(item, Resource):
            found.extend(item.gl_objects())
        elif isinstance(item, CompiledProgram):
            visit(item.program)

    visit(value)
    return found


def release_objects(value: Any) -> None:
    """Release every GL object in ``value`` (walked like :func:`collect_gl_objects`)."""
    for obj in collect_gl_objects(value):
        obj.release()


class Resource:
    """Base of the GPU resources: ``release()`` and ``gl_objects()`` from the instance's attributes.

    Subclasses keep their GL objects in attributes (directly, or in dicts
    and tuples); ``ctx`` is the context they were made on.
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx

    def gl_objects(self) -> list[Any]:
        return collect_gl_objects([v for k, v in vars(self).items() if k != "ctx"])

    def release(self) -> None:
        """Release every GL object; the resource is then empty (and may be updated again)."""
        release_objects([v for k, v in vars(self).items() if k != "ctx"])
        self.clear()

    def clear(self) -> None:
        """Forget every object and key (after release)."""


@contextlib.contextmanager
def gl_pass(name: str) -> Iterator[None]:
    """Turn a ``moderngl.Error`` (or a host ``MemoryError``) inside a pass into a one-line error."""
    try:
        yield
    except moderngl.Error as exc:
        message = " ".join(str(exc).split())
        raise GlvolError(f"{name}: OpenGL failed: {message}") from None
    except MemoryError:
        raise GlvolError(f"{name}: out of host memory") from None


@dataclass(frozen=True)
class CompiledProgram:
    """A linked program with what its sources declare.

    ``required``: uniforms its active code declares (what a pass sets, no
    more, no less); ``allowed``: uniforms its files declare under any
    feature set (only for the error message).
    """

    program: Any  # moderngl.Program or moderngl.ComputeShader
    name: str
    features: Features
    required: frozenset[str]
    allowed: frozenset[str]

    def active(self) -> frozenset[str]:
        """Uniforms the driver kept (the GLSL compiler drops unused ones)."""
        return frozenset(name for name in self.program if isinstance(self.program[name], moderngl.Uniform))

    def release(self) -> None:
        self.program.release()


def compile_program(ctx: moderngl.Context, sources: dict[str, Source], features: Features,
                    name: str) -> CompiledProgram:
    """The one compile-and-wrap helper: link ``sources`` (stage -> source) or raise ShaderError.

    Stages: ``vertex`` + ``fragment``, or ``compute``.
    """
    try:
        if "compute" in sources:
            program = ctx.compute_shader(sources["compute"].text)
        else:
            program = ctx.program(vertex_shader=sources["vertex"].text, fragment_shader=sources["fragment"].text)
    except moderngl.Error as exc:
        raise ShaderError(describe_compile_error(str(exc), sources, features)) from None
    required = frozenset().union(*(declared_uniforms(s) for s in sources.values()))
    allowed = frozenset().union(*(declared_uniforms(s, active=False) for s in sources.values()))
    return CompiledProgram(program, name, features, required, allowed)


def set_uniforms(compiled: CompiledProgram, values: dict[str, Any]) -> None:
    """Set exactly the uniforms ``compiled``'s active code declares; anything else is an error.

    A name the active code does not declare (a misspelling, or a value set
    for the wrong feature set) or a declared uniform left unset raises
    :class:`GlvolError`.  A declared uniform the driver dropped as unused is
    skipped: that is the compiler's legitimate choice.  Numpy arrays are
    uniform arrays, written as float32 bytes (trimmed to the length the
    driver kept).
    """
    unknown = sorted(set(values) - compiled.required)
    if unknown:
        where = "under other features" if set(unknown) <= compiled.allowed else "in no shader file of it"
        raise GlvolError(f"{compiled.name}: sets uniform {', '.join(unknown)} that the program for features "
                         f"[{compiled.features.summary()}] does not declare (declared {where})")
    unset = sorted(compiled.required - set(values))
    if unset:
        raise GlvolError(f"{compiled.name}: uniform {', '.join(unset)} declared for features "
                         f"[{compiled.features.summary()}] but not set")
    program = compiled.program
    for name, value in values.items():
        if name not in program:
            continue
        member = program[name]
        if isinstance(value, np.ndarray):
            data = value.astype(np.float32)
            length = max(member.array_length, 1)
            if data.ndim > 1 or len(data) > length:
                data = data[:length]
            member.write(data.tobytes())
        else:
            member.value = value


def texture3d(ctx: moderngl.Context, current: moderngl.Texture3D | None, size: tuple[int, int, int],
              components: int, data: np.ndarray | None, dtype: str, filter: int) -> moderngl.Texture3D:
    """``data`` in ``current`` if its size and format match (written in place), else in a
    new clamp-to-edge texture that replaces it (``data=None``: contents undefined)."""
    if current is not None and current.size == size and current.components == components \
            and current.dtype == dtype:
        if data is not None:
            current.write(np.ascontiguousarray(data), alignment=1)  # no bytes copy of a contiguous array
        return current
    if current is not None:
        current.release()
    tex = ctx.texture3d(size, components, None if data is None else np.ascontiguousarray(data), alignment=1,
                        dtype=dtype)
    tex.repeat_x = tex.repeat_y = tex.repeat_z = False
    tex.filter = (filter, filter)
    return tex


def table_texture(ctx: moderngl.Context, current: moderngl.Texture | None, table: np.ndarray) -> moderngl.Texture:
    """A float32 RGBA table ``(rows, columns, 4)`` in ``current`` if its size matches (written in
    place), else in a new nearest-filtered texture that replaces it (the shaders interpolate)."""
    rows, columns = table.shape[:2]
    data = np.ascontiguousarray(table, dtype=np.float32)
    if current is not None and current.size == (columns, rows):
        current.write(data)
        return current
    if current is not None:
        current.release()
    tex = ctx.texture((columns, rows), 4, data, dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    return tex


class TableImage(Resource):
    """A float32 RGBA lookup table read through image unit ``UNIT`` (``imageLoad``, cheaper
    than a sampler on llvmpipe), uploaded again only when its key changes."""

    UNIT: int  # the image unit, from glvol.constants

    def __init__(self, ctx: moderngl.Context) -> None:
        super().__init__(ctx)
        self.builds = 0  # table uploads so far (tests count them)
        self.clear()

    def clear(self) -> None:
        self.key: tuple | None = None
        self.texture: moderngl.Texture | None = None

    def refresh(self, key: tuple, build: Callable[[], np.ndarray]) -> bool:
        """Upload ``build()`` if ``key`` differs from the last upload's (or none was made); True if it did."""
        if key == self.key and self.texture is not None:
            return False
        self.texture = table_texture(self.ctx, self.texture, build())
        self.key = key
        self.builds += 1
        return True

    def bind(self) -> None:
        assert self.texture is not None, f"{type(self).__name__}: bound before its first update"
        self.texture.bind_to_image(self.UNIT, read=True, write=False)
