"""The shader composer, without a GPU: flags, includes, #line markers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from glvol.errors import ShaderError
from glvol.features import ENUMS, Features, all_identifiers, volumes_identifiers
from glvol.shaders import assemble, glsl_dir

_PREPROCESSOR_CONDITION = re.compile(r"^\s*#\s*(?:if|elif)\b(.*)$")
_IDENTIFIER = re.compile(r"\b[A-Z][A-Z0-9_]*\b")


def _glsl_files() -> list[Path]:
    return sorted(glsl_dir().rglob("*.glsl")) + sorted(glsl_dir().glob("*.frag")) + sorted(glsl_dir().glob("*.vert"))


def test_flags_used_in_glsl_are_exactly_the_python_features():
    """A typo in a flag name cannot silently disable a feature."""
    used: set[str] = set()
    for path in _glsl_files():
        for line in path.read_text().splitlines():
            m = _PREPROCESSOR_CONDITION.match(line)
            if m:
                used |= set(_IDENTIFIER.findall(m.group(1)))
    unknown = used - all_identifiers()
    assert not unknown, f"identifiers in #if not defined by glvol.features: {sorted(unknown)}"
    # every top-level feature is tested somewhere
    top_level = set(ENUMS) | {f.upper() for f in Features.__dataclass_fields__}
    unused = {name for name in top_level if name not in used}
    assert not unused, f"features no shader tests with #if: {sorted(unused)}"


def test_no_ifdef_except_include_guards():
    for path in _glsl_files():
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if re.match(r"^\s*#\s*ifdef\b", line):
                pytest.fail(f"{path.name}:{number}: use #if, not #ifdef")
            m = re.match(r"^\s*#\s*ifndef\s+(\w+)", line)
            if m:
                assert m.group(1).startswith("GLVOL_LIB_"), f"{path.name}:{number}: only include guards may use #ifndef"


def test_lib_files_have_include_guards():
    for path in sorted((glsl_dir() / "lib").glob("*.glsl")):
        first = path.read_text().lstrip().splitlines()[0]
        assert first.startswith("#ifndef GLVOL_LIB_"), path.name


def test_defines_follow_version_and_every_flag_is_defined():
    features = Features(mode="mip", filter="nearest", jitter=True)
    text = assemble("raycast.frag", features).text
    lines = text.splitlines()
    assert lines[0].startswith("#version 450")
    defines = dict(re.findall(r"^#define (\w+) (-?\d+)$", text, re.M))
    assert defines["MODE"] == defines["MODE_MIP"]
    assert defines["FILTER"] == defines["FILTER_NEAREST"]
    assert defines["JITTER"] == "1"
    assert defines["DEPTH_OUTPUT"] == "0"
    # a single-volume program has every identifier but those of several volumes (glsl/volumes.frag)
    for name in all_identifiers() - volumes_identifiers():
        assert name in defines, name
    assert not set(defines) & volumes_identifiers()
    several_text = assemble("volumes.frag", Features(volume_count=2)).text
    several = dict(re.findall(r"^#define (\w+) (-?\d+)$", several_text, re.M))
    for name in all_identifiers():
        assert name in several, name


def test_line_markers_name_included_files():
    src = assemble("raycast.frag", Features())
    assert "lib/camera.glsl" in src.files
    index = src.files.index("lib/camera.glsl")
    assert f"#line 1 {index}" in src.text


def test_include_cycle_and_missing_file_are_errors(tmp_path: Path):
    (tmp_path / "a.frag").write_text('#version 450 core\n#include "b.glsl"\n')
    (tmp_path / "b.glsl").write_text('#include "a.frag"\n')
    with pytest.raises(ShaderError, match="cycle"):
        assemble("a.frag", Features(), root=tmp_path)
    (tmp_path / "c.frag").write_text('#version 450 core\n#include "missing.glsl"\n')
    with pytest.raises(ShaderError, match="missing.glsl"):
        assemble("c.frag", Features(), root=tmp_path)


def test_unknown_feature_value_is_an_error():
    with pytest.raises(ValueError, match="mode"):
        Features(mode="volumetric")
