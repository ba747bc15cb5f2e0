"""The wheel ships every package and glsl/, and an installed copy finds them (no GPU needed).

pyproject.toml lists the packages by hand (``glvol.glsl`` is mapped from
``glsl/``); a package missing there installs fine in editable mode and is
absent from a wheel as a package (``glvol.gpu`` was: setuptools then
shipped its files only as package data of ``glvol``, depending on what an
earlier build left behind, with a warning).
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from fnmatch import fnmatch
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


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


@pytest.mark.slow
def test_wheel_contains_shaders_and_installed_copy_finds_them(tmp_path):
    wheel_dir = tmp_path / "wheel"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(wheel_dir), str(ROOT)],
        check=True, capture_output=True,
    )
    (wheel,) = wheel_dir.glob("glvol-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    shaders = {f"glvol/glsl/{p.relative_to(ROOT / 'glsl').as_posix()}"
               for p in (ROOT / "glsl").rglob("*") if p.is_file()}
    assert "glvol/glsl/raycast.frag" in shaders and not shaders - set(names)
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True, capture_output=True,
    )
    code = (
        "import glvol.renderer, glvol.formats, glvol.shaders as s, glvol.features as f; d = s.glsl_dir(); "
        "print(d); s.assemble('raycast.frag', f.Features())"
    )
    # -S: no .pth files, so the editable install's finder cannot supply what the wheel lacks
    site = os.pathsep.join([str(target), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    env = dict(os.environ, PYTHONPATH=site)
    result = subprocess.run([sys.executable, "-S", "-c", code], cwd=tmp_path, env=env, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()).resolve() == (target / "glvol" / "glsl").resolve()
