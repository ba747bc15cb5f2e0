"""The import graph of glvol: no circles, and no import from a lower layer back up (GPU-free).

Every ``import`` in every module counts, at module level or inside a
function (an import inside a function is still a dependency; it only hides
a circle).  Imports under ``if TYPE_CHECKING:`` do not run and do not
count.  Importing a submodule runs its parent packages' ``__init__``; that
implicit edge is left out (otherwise every module would reach ``glvol``).

Layers:

- ``glvol.constants`` is the lowest: it imports nothing from glvol.
- The GPU side (``glvol.renderer``, ``glvol.gpu.*``, ``glvol.slicer``) never
  needs the numpy twin ``glvol.reference``.  The applications above both
  (``glvol.cli``, ``glvol.viewer`` with its teach mode, ``glvol.teach``,
  ``glvol.tune``, ``glvol.bench``) may use either.
- The reference (``glvol.reference.*``) never needs moderngl or the GPU side.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "glvol"
GPU_SIDE = ("glvol.renderer", "glvol.gpu", "glvol.slicer")
GL_MODULES = ("moderngl", "moderngl_window", "glcontext")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def in_layer(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:``."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If):
            test = node.test
            name = test.id if isinstance(test, ast.Name) else getattr(test, "attr", None)
            if name == "TYPE_CHECKING":
                for child in node.body:
                    skip |= {id(n) for n in ast.walk(child)}
    return skip


def imports_of(name: str) -> tuple[set[str], set[str]]:
    """(glvol modules, other top-level modules) that module ``name`` imports anywhere in its code."""
    path = MODULES[name]
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_checking_nodes(tree)
    internal: set[str] = set()
    external: set[str] = set()

    def add(target: str) -> None:
        if target == "glvol" or target.startswith("glvol."):
            # the deepest module that exists (``from glvol.x import y``: y may be a name in x)
            while target not in MODULES and "." in target:
                target = target.rsplit(".", 1)[0]
            internal.add(target)
        else:
            external.add(target.split(".")[0])

    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                full = f"{module}.{alias.name}"
                add(full if full in MODULES else module)
    internal.discard(name)
    return internal, external


GRAPH = {name: imports_of(name)[0] for name in MODULES}
EXTERNAL = {name: imports_of(name)[1] for name in MODULES}


def reachable(start: str) -> set[str]:
    seen: set[str] = set()
    todo = [start]
    while todo:
        for nxt in GRAPH[todo.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def find_cycle() -> list[str] | None:
    """One import circle as a list of modules, or None."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(GRAPH):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_graph_is_read():
    # a parser that found nothing would pass every rule below
    assert {"glvol.reference", "glvol.reference.march", "glvol.renderer", "glvol.constants"} <= set(MODULES)
    assert "glvol.reference.raycast" in GRAPH["glvol.reference"]
    assert "glvol.support" in GRAPH["glvol.renderer"]
    assert "moderngl" in EXTERNAL["glvol.renderer"]


def test_no_import_circles():
    cycle = find_cycle()
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_constants_is_the_lowest_layer():
    assert not GRAPH["glvol.constants"], f"glvol.constants imports {sorted(GRAPH['glvol.constants'])}"


@pytest.mark.parametrize("name", [n for n in MODULES if in_layer(n, GPU_SIDE)])
def test_the_gpu_side_does_not_need_the_reference(name):
    needed = sorted(m for m in reachable(name) | {name} if in_layer(m, ("glvol.reference",)))
    assert not needed, f"{name} reaches the numpy twin: {needed}"


@pytest.mark.parametrize("name", [n for n in MODULES if in_layer(n, ("glvol.reference",))])
def test_the_reference_does_not_need_gl(name):
    closure = reachable(name) | {name}
    gpu = sorted(m for m in closure if in_layer(m, GPU_SIDE))
    assert not gpu, f"{name} reaches the GPU side: {gpu}"
    gl = sorted({ext for m in closure for ext in EXTERNAL[m]} & set(GL_MODULES))
    assert not gl, f"{name} reaches {gl}"


def test_the_checker_finds_a_circle(monkeypatch):
    # the cycle finder itself, on a made-up graph
    monkeypatch.setitem(GRAPH, "glvol.constants", {"glvol.scene"})
    monkeypatch.setitem(GRAPH, "glvol.scene", GRAPH["glvol.scene"] | {"glvol.constants"})
    cycle = find_cycle()
    assert cycle is not None and cycle[0] == cycle[-1]


@pytest.mark.parametrize("name", [n for n in MODULES if in_layer(n, ("glvol.reference.lib",))])
def test_reference_lib_is_below_the_march_and_the_modes(name):
    # glvol.reference.lib mirrors glsl/lib: it needs nothing of the march, the modes or raycast
    above = sorted(m for m in reachable(name) if in_layer(m, ("glvol.reference",))
                   and not in_layer(m, ("glvol.reference.lib",)))
    assert not above, f"{name} reaches {above}"


@pytest.mark.parametrize("name", [n for n in MODULES if in_layer(n, ("glvol.reference.modes",))])
def test_reference_modes_do_not_reach_raycast(name):
    assert "glvol.reference.raycast" not in reachable(name)
