"""Shader assembly: ``glsl/`` files + feature defines -> program source.

- ``#include "path"`` is resolved relative to ``glsl/`` textually (the GLSL
  preprocessor then decides which branches exist), with a depth limit, cycle
  detection and ``#line`` markers so driver errors point at real files and
  lines.  ``lib/`` files carry C-style include guards.
- Feature defines are inserted right after ``#version``.
- Compile errors raise :class:`~glvol.errors.ShaderError` with the feature
  set and the numbered source around the failing line.
"""

from __future__ import annotations

import importlib.util
import re
from dataclasses import dataclass
from pathlib import Path

from .errors import ShaderError
from .features import Features

MAX_INCLUDE_DEPTH = 16
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_VERSION = re.compile(r"^\s*#\s*version\b")


def glsl_dir() -> Path:
    """The folder holding the shader sources.

    ``glsl/`` at the top of a checkout is shipped as the data package
    ``glvol.glsl`` (``glvol/glsl/`` in an installed wheel); an editable
    install maps the package back to the checkout's ``glsl/``.
    """
    checkout = Path(__file__).resolve().parent.parent / "glsl"
    if (checkout / "raycast.frag").is_file():
        return checkout
    spec = importlib.util.find_spec("glvol.glsl")
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    for candidate in map(Path, locations):
        if (candidate / "raycast.frag").is_file():
            return candidate
    raise ShaderError("glsl: shader sources not found (glvol.glsl package or ./glsl)")


@dataclass(frozen=True)
class Source:
    """An assembled shader: text plus the file behind each ``#line`` source number."""

    text: str
    files: tuple[str, ...]  # index = GLSL source-string number


def _read(name: str, root: Path) -> str:
    path = root / name
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ShaderError(f"glsl: {name}: file not found under {root}") from None


def assemble(stage_file: str, features: Features, root: Path | None = None) -> Source:
    """Assemble ``stage_file`` (e.g. ``"raycast.frag"``) for ``features``."""
    root = glsl_dir() if root is None else root
    files: list[str] = [stage_file]
    out: list[str] = []

    def expand(name: str, number: int, stack: tuple[str, ...]) -> None:
        text = _read(name, root)
        for lineno, line in enumerate(text.splitlines(), start=1):
            m = _INCLUDE.match(line)
            if m:
                child = m.group(1)
                if child in stack or child == name:
                    chain = " -> ".join((*stack, name, child))
                    raise ShaderError(f"glsl: include cycle: {chain}")
                if len(stack) + 1 >= MAX_INCLUDE_DEPTH:
                    raise ShaderError(f"glsl: {name}:{lineno}: includes nested deeper than {MAX_INCLUDE_DEPTH}")
                files.append(child)
                child_number = len(files) - 1
                out.append(f"#line 1 {child_number}")
                expand(child, child_number, (*stack, name))
                out.append(f"#line {lineno + 1} {number}")
                continue
            out.append(line)
            if _VERSION.match(line) and number == 0:
                for key, value in features.defines():
                    out.append(f"#define {key} {value}")
                out.append(f"#line {lineno + 1} 0")

    expand(stage_file, 0, ())
    if not out or not _VERSION.match(out[0]):
        raise ShaderError(f"glsl: {stage_file}: the first line must be #version")
    return Source("\n".join(out) + "\n", tuple(files))


_ERROR_LOCATION = re.compile(r"(\d+):(\d+)\((\d+)\)|(\d+)\((\d+)\)\s*:")


def describe_compile_error(message: str, sources: dict[str, Source], features: Features) -> str:
    """Turn a driver log into a message with file names and numbered source lines."""
    lines = [f"shader compile failed for features [{features.summary()}]"]
    for raw in message.strip().splitlines():
        line = raw.strip()
        if not line:
            continue
        lines.append(line)
        m = _ERROR_LOCATION.search(line)
        if not m:
            continue
        if m.group(1) is not None:
            number, lineno = int(m.group(1)), int(m.group(2))
        else:
            number, lineno = int(m.group(4)), int(m.group(5))
        for stage, src in sources.items():
            if number < len(src.files) and stage in line.lower() or len(sources) == 1:
                filename = src.files[number] if number < len(src.files) else "?"
                lines.append(f"  in {filename}, line {lineno}:")
                lines.extend(_excerpt(src.files[number] if number < len(src.files) else None, lineno))
                break
    return "\n".join(lines)


def _excerpt(filename: str | None, lineno: int, radius: int = 2) -> list[str]:
    if filename is None:
        return []
    try:
        text = (glsl_dir() / filename).read_text(encoding="utf-8").splitlines()
    except OSError:
        return []
    lo, hi = max(1, lineno - radius), min(len(text), lineno + radius)
    return [f"  {'>' if n == lineno else ' '}{n:5d} | {text[n - 1]}" for n in range(lo, hi + 1)]
