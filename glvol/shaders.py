"""Shader assembly: ``glsl/`` files + feature defines -> program source.

- ``#include "path"`` is resolved relative to ``glsl/`` textually (the GLSL
  preprocessor then decides which branches exist), with a depth limit, cycle
  detection and ``#line`` markers so driver errors point at real files and
  lines.  ``lib/`` files carry C-style include guards.
- Feature defines, then the shared constants and binding points of
  :data:`glvol.constants.GLSL_CONSTANTS`, are inserted right after
  ``#version``.
- Compile errors raise :class:`~glvol.errors.ShaderError` with the feature
  set and the numbered source around the failing line.
"""

from __future__ import annotations

import importlib.util
import re
from dataclasses import dataclass
from pathlib import Path

from .constants import GLSL_CONSTANTS, glsl_literal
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
                for key, constant in GLSL_CONSTANTS.items():
                    out.append(f"#define {key} {glsl_literal(constant)}")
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


# ---------------------------------------------------------------- active code only
#
# ``glvol render --print-shader`` shows the program a scene runs: the
# assembled source with every inactive #if branch removed, evaluated here
# from the feature defines (the driver is not asked).  A small, strict
# evaluator of the preprocessor conditions this project uses: integers,
# macro names, defined(NAME), ! ~ * / % + - < > <= >= == != && || and
# parentheses.  An undefined name in a condition is an error, as in GLSL.

_TOKEN = re.compile(r"\s*(?:(\d+)|([A-Za-z_]\w*)|(&&|\|\||==|!=|<=|>=|[-+*/%<>!~()]))")
_BINARY = (
    ("||",), ("&&",), ("==", "!="), ("<", ">", "<=", ">="), ("+", "-"), ("*", "/", "%"),
)


def _tokens(expr: str) -> list[str]:
    out: list[str] = []
    pos = 0
    text = expr.split("//")[0].rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            if text[pos:].strip() == "":
                break
            raise ShaderError(f"glsl: cannot evaluate #if {expr.strip()!r} (at {text[pos:].strip()!r})")
        out.append(next(g for g in m.groups() if g is not None))
        pos = m.end()
    return out


def evaluate_condition(expr: str, defines: dict[str, int | None]) -> int:
    """Value of a preprocessor condition; ``defines`` maps names to integers
    (``None``: defined without an integer value)."""
    tokens = _tokens(expr)
    pos = 0

    def peek() -> str | None:
        return tokens[pos] if pos < len(tokens) else None

    def take() -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise ShaderError(f"glsl: #if {expr.strip()!r}: unexpected end")
        pos += 1
        return tokens[pos - 1]

    def primary() -> int:
        token = take()
        if token == "(":
            value = binary(0)
            if take() != ")":
                raise ShaderError(f"glsl: #if {expr.strip()!r}: expected ')'")
            return value
        if token in ("!", "-", "+", "~"):
            value = primary()
            return {"!": int(not value), "-": -value, "+": value, "~": ~value}[token]
        if token == "defined":
            paren = peek() == "("
            if paren:
                take()
            name = take()
            if paren and take() != ")":
                raise ShaderError(f"glsl: #if {expr.strip()!r}: expected ')'")
            return int(name in defines)
        if token.isdigit():
            return int(token)
        if token in defines:
            value = defines[token]
            if value is None:
                raise ShaderError(f"glsl: #if {expr.strip()!r}: {token} has no integer value")
            return value
        raise ShaderError(f"glsl: #if {expr.strip()!r}: undefined name {token}")

    def binary(level: int) -> int:
        if level == len(_BINARY):
            return primary()
        value = binary(level + 1)
        while peek() in _BINARY[level]:
            op = take()
            rhs = binary(level + 1)
            value = {
                "||": lambda a, b: int(bool(a) or bool(b)), "&&": lambda a, b: int(bool(a) and bool(b)),
                "==": lambda a, b: int(a == b), "!=": lambda a, b: int(a != b),
                "<": lambda a, b: int(a < b), ">": lambda a, b: int(a > b),
                "<=": lambda a, b: int(a <= b), ">=": lambda a, b: int(a >= b),
                "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
                "/": lambda a, b: int(a / b), "%": lambda a, b: a % b,
            }[op](value, rhs)
        return value

    value = binary(0)
    if pos != len(tokens):
        raise ShaderError(f"glsl: #if {expr.strip()!r}: unexpected {tokens[pos]!r}")
    return value


_DIRECTIVE = re.compile(r"^\s*#\s*(\w+)\s*(.*)$")


def active_source(source: Source) -> str:
    """``source`` with only the code the preprocessor keeps.

    Inactive ``#if`` branches, conditionals, include guards and ``#line``
    markers are removed; an included file's code starts with a
    ``// ---- file`` comment; runs of blank lines collapse to one.  The
    result compiles to the same program.
    """
    defines: dict[str, int | None] = {}
    # each frame: (enclosing active, this branch active, a branch was taken)
    stack: list[tuple[bool, bool, bool]] = []
    active = True
    out: list[str] = []
    for line in source.text.splitlines():
        m = _DIRECTIVE.match(line)
        directive, rest = (m.group(1), m.group(2)) if m else (None, "")
        if directive in ("if", "ifdef", "ifndef"):
            if not active:
                cond = False
            elif directive == "if":
                cond = bool(evaluate_condition(rest, defines))
            else:
                name = rest.split()[0]
                cond = (name in defines) == (directive == "ifdef")
            stack.append((active, cond, cond))
            active = active and cond
            continue
        if directive in ("elif", "else", "endif"):
            if not stack:
                raise ShaderError(f"glsl: #{directive} without #if")
            outer, _, taken = stack.pop()
            if directive == "endif":
                active = outer
                continue
            if directive == "elif":
                cond = outer and not taken and bool(evaluate_condition(rest, defines))
            else:
                cond = outer and not taken
            stack.append((outer, cond, taken or cond))
            active = cond
            continue
        if not active:
            continue
        if directive == "line":
            parts = rest.split()
            if len(parts) == 2 and parts[0] == "1" and int(parts[1]) < len(source.files):
                out.append(f"// ---- {source.files[int(parts[1])]}")
            continue
        if directive == "define":
            parts = rest.split(None, 1)
            name = parts[0]
            value = parts[1].strip() if len(parts) > 1 else ""
            defines[name] = int(value) if re.fullmatch(r"-?\d+", value) else None
            if name.startswith("GLVOL_LIB_") and not value:
                continue  # an include guard: meaningless once resolved
        elif directive == "undef":
            defines.pop(rest.split()[0], None)
        elif directive == "error":
            raise ShaderError(f"glsl: #error {rest}")
        if line.strip() == "" and out and out[-1].strip() == "":
            continue
        out.append(line)
    if stack:
        raise ShaderError("glsl: unterminated #if")
    return "\n".join(out) + "\n"


_UNIFORM = re.compile(
    r"^\s*(?:layout\s*\([^)]*\)\s*)?(?:(?:readonly|writeonly|coherent|restrict|volatile|highp|mediump|lowp)\s+)*"
    r"uniform\s+(?:(?:readonly|writeonly|coherent|restrict|volatile|highp|mediump|lowp)\s+)*\w+\s+(\w+)\s*(?:\[[^\]]*\])?\s*;"
)


def declared_uniforms(source: Source, *, active: bool = True) -> frozenset[str]:
    """Names of the uniforms ``source`` declares.

    ``active=True``: in the code the feature defines keep (what a pass must
    set); ``active=False``: anywhere in the assembled files, whatever the
    ``#if`` (what a pass may set for some feature set).  See
    :func:`glvol.gpu.base.set_uniforms`.
    """
    text = active_source(source) if active else source.text
    return frozenset(m.group(1) for line in text.splitlines() if (m := _UNIFORM.match(line)))
