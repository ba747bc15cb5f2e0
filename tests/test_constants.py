"""One table of the constants and binding points Python and GLSL share (issue 13).

GPU-free: every entry of ``glvol.constants.GLSL_CONSTANTS`` reaches the
assembled shader as a ``#define``, every one is used in ``glsl/``, no GLSL
file defines or spells one of them itself, and the Python modules of the
GPU side keep no literal copy.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from glvol.constants import GLSL_CONSTANTS, glsl_literal
from glvol.features import Features
from glvol.shaders import assemble, glsl_dir

ROOT = Path(__file__).resolve().parent.parent
# glsl/bench/ holds stand-alone benchmark shaders read raw (scripts/tf_read_cost.py), not assembled
SHADERS = {p: p.read_text() for p in glsl_dir().rglob("*") if p.is_file() and "bench" not in p.parts}
# Spellings of the shared numbers that are specific enough to search for
LITERALS = {
    "BIG": ("3.0e38", "3e38", "3e+38"),
    "PIECE_EPSILON": ("1.0e-5", "1e-5", "0.00001"),
    "TAU_OPAQUE": ("64.0",),
    "NEAR_OPAQUE_ALPHA": ("0.984375",),
    "SEGMENT_ROW": ("4096",),
    "SEGMENT_END": ("0xFFFFFFFF", "4294967295"),
}
# The GPU side's Python (the reference twin is another package's; glvol/scene.py's
# tf_resolution limits are not these numbers)
PYTHON = [ROOT / "glvol" / name for name in ("renderer.py", "features.py", "slicer.py", "transfer.py",
                                             "preintegration.py", "shaders.py")]
PYTHON += sorted((ROOT / "glvol" / "gpu").glob("*.py"))


def _code(text: str) -> str:
    """GLSL without comments."""
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def test_every_constant_is_emitted_as_a_define_after_the_features():
    text = assemble("raycast.frag", Features()).text.splitlines()
    for name, value in GLSL_CONSTANTS.items():
        assert f"#define {name} {glsl_literal(value)}" in text, name
    assert text.index(f"#define {next(iter(GLSL_CONSTANTS))} {glsl_literal(next(iter(GLSL_CONSTANTS.values())))}") \
        > text.index("#define UBER 0")


@pytest.mark.parametrize("name", sorted(GLSL_CONSTANTS))
def test_every_constant_is_used_in_glsl(name):
    users = [p.name for p, text in SHADERS.items() if re.search(rf"\b{name}\b", _code(text))]
    assert users, f"{name} is emitted but no shader uses it"


@pytest.mark.parametrize("name", sorted(GLSL_CONSTANTS))
def test_no_shader_defines_a_shared_constant_itself(name):
    for path, text in SHADERS.items():
        code = _code(text)
        assert not re.search(rf"#\s*define\s+{name}\b", code), f"{path.name} defines {name}"
        assert not re.search(rf"\bconst\s+\w+\s+{name}\b", code), f"{path.name} declares const {name}"


def test_no_shader_keeps_a_literal_copy():
    for path, text in SHADERS.items():
        code = _code(text)
        for name, spellings in LITERALS.items():
            for spelling in spellings:
                assert not re.search(rf"(?<![\w.]){re.escape(spelling)}(?![\w.])", code), \
                    f"{path.name}: literal {spelling} (use {name})"
        # binding points and work-group sizes come from glvol.constants
        assert not re.search(r"binding\s*=\s*\d", code), f"{path.name}: a numeric binding point"
        assert not re.search(r"local_size_\w\s*=\s*\d", code), f"{path.name}: a numeric work-group size"
        assert not re.search(r"u_level_offset\[\d", code), f"{path.name}: a numeric pyramid level count"


@pytest.mark.parametrize("path", PYTHON, ids=lambda p: p.name)
def test_no_python_module_of_the_gpu_side_keeps_a_copy(path):
    code = "\n".join(line.split("#")[0] for line in path.read_text().splitlines())
    for name, spellings in LITERALS.items():
        if name == "SEGMENT_ROW":  # 4096 is also the default TF resolution, another number
            continue
        for spelling in spellings:
            assert not re.search(rf"(?<![\w.]){re.escape(spelling)}(?![\w.])", code), \
                f"{path.name}: literal {spelling} (use glvol.constants.{name})"
