"""The wheel ships every package of the source tree and every shader file.

pyproject.toml lists the packages by hand (``glvol.glsl`` is mapped from
``glsl/``); a package missing there installs fine in editable mode and is
absent from a wheel (``glvol.gpu`` was, until this test).
"""

import tomllib
from fnmatch import fnmatch
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_package_of_the_source_tree_is_listed():
    on_disk = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "glvol").rglob("__init__.py")}
    listed = set(_config()["packages"])
    assert on_disk - listed == set(), "packages missing from pyproject.toml [tool.setuptools] packages"
    assert listed - on_disk == {"glvol.glsl"}, "pyproject.toml lists packages that do not exist"


def test_every_shader_file_is_package_data():
    patterns = _config()["package-data"]["glvol.glsl"]
    shaders = [p.relative_to(ROOT / "glsl").as_posix() for p in (ROOT / "glsl").rglob("*") if p.is_file()]
    assert shaders, "no shader files found"
    unshipped = [s for s in shaders if not any(fnmatch(s, pattern) and s.count("/") == pattern.count("/")
                                                for pattern in patterns)]
    assert unshipped == []
