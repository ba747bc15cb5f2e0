"""Every "Twin:" pointer in glvol/ and glsl/ resolves (GPU-free).

A pointer reads ``Twin: <path>[:<name>[, <name>...]]`` with ``path``
relative to the repository root; the file must exist and define every
named function (a GLSL function definition; a Python function, class,
``Class.method`` or module-level name).
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(
    [p for p in (ROOT / "glvol").rglob("*.py")]
    + [p for p in (ROOT / "glsl").rglob("*") if p.suffix in (".glsl", ".frag", ".vert", ".comp")]
)
POINTER = re.compile(r"Twin:\s*(?P<path>(?:glvol|glsl)/[\w./-]+?\.(?:py|glsl|frag|vert|comp))"
                     r"(?::\s*(?P<names>[\w.]+(?:,\s*[\w.]+)*))?")


def pointers() -> list[tuple[str, str, list[str]]]:
    """(where, path, names) for every "Twin:" in the sources; path "" where it does not parse."""
    found = []
    for source in SOURCES:
        text = source.read_text()
        for match in re.finditer(r"Twin:", text):
            line = text.count("\n", 0, match.start()) + 1
            where = f"{source.relative_to(ROOT)}:{line}"
            parsed = POINTER.match(text, match.start())
            if parsed is None:
                found.append((where, "", []))
                continue
            names = [n.rstrip(".") for n in re.split(r",\s*", parsed["names"])] if parsed["names"] else []
            found.append((where, parsed["path"], [n for n in names if n]))
    return found


def python_names(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
            if isinstance(node, ast.ClassDef):
                names |= {f"{node.name}.{item.name}" for item in node.body
                          if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef))}
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
    return names


def glsl_defines(path: Path, name: str) -> bool:
    """Whether the GLSL file defines function ``name`` (a return type, the name, a parameter list, a body)."""
    pattern = re.compile(rf"^[ \t]*[A-Za-z_]\w*[ \t]+{re.escape(name)}[ \t]*\([^;{{]*\)\s*\{{", re.M)
    return pattern.search(path.read_text()) is not None


POINTERS = pointers()


def test_there_are_pointers_to_check():
    # the reference mirrors every lib file and mode: dozens of pointers in both directions
    assert sum(1 for where, _, _ in POINTERS if where.startswith("glsl/")) >= 15
    assert sum(1 for where, _, _ in POINTERS if where.startswith("glvol/")) >= 20


@pytest.mark.parametrize(("where", "path", "names"), POINTERS, ids=[p[0] for p in POINTERS])
def test_twin_pointer_resolves(where, path, names):
    assert path, f"{where}: a Twin: pointer must read 'Twin: <glvol|glsl>/<file>[:<name>, ...]'"
    target = ROOT / path
    assert target.is_file(), f"{where}: {path} does not exist"
    if target.suffix == ".py":
        defined = python_names(target)
        missing = [n for n in names if n not in defined]
    else:
        missing = [n for n in names if not glsl_defines(target, n)]
    assert not missing, f"{where}: {path} defines no {missing}"


def test_the_checker_catches_a_wrong_pointer(tmp_path):
    # the checker itself: a name that is not defined is not found
    shader = tmp_path / "x.glsl"
    shader.write_text("float real_one(vec3 p) {\n    return 1.0;\n}\nfloat declared_only(vec3 p);\n")
    assert glsl_defines(shader, "real_one")
    assert not glsl_defines(shader, "declared_only")
    assert not glsl_defines(shader, "dvr_step")
    module = tmp_path / "x.py"
    module.write_text("class A:\n    def m(self):\n        pass\n\ndef f():\n    pass\n")
    assert python_names(module) >= {"A", "A.m", "f"}
    assert "dvr_step" not in python_names(module)
