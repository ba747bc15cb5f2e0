"""The wheel ships glsl/ and an installed copy finds it (no GPU needed)."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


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
        "import glvol.shaders as s, glvol.features as f; d = s.glsl_dir(); "
        "print(d); s.assemble('raycast.frag', f.Features())"
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()).resolve() == (target / "glvol" / "glsl").resolve()
