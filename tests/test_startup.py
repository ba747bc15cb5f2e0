"""Start-up: what ``import glvol`` and the CLI load, and ``glvol render --timings``.

Each check runs in a fresh interpreter (sys.modules of this one is full)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("matplotlib", "dask", "scipy", "OpenImageIO")


def loaded_after(code: str) -> set[str]:
    """Top-level module names in sys.modules after running ``code`` in a fresh interpreter."""
    probe = code + "\nimport sys, json\nprint('MODULES ' + json.dumps(sorted(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    line = [ln for ln in done.stdout.splitlines() if ln.startswith("MODULES ")][-1]
    return set(json.loads(line[len("MODULES "):]))


def test_import_glvol_loads_no_optional_or_gl_module():
    loaded = loaded_after("import glvol")
    tops = {m.split(".")[0] for m in loaded}
    assert not tops & {*HEAVY, "moderngl", "numpy"}, tops & {*HEAVY, "moderngl", "numpy"}
    assert {m for m in loaded if m.startswith("glvol")} == {"glvol"}


def test_the_cli_module_loads_nothing_heavy_before_a_command():
    tops = {m.split(".")[0] for m in loaded_after("import glvol.cli")}
    assert not tops & {*HEAVY, "moderngl", "numpy"}


def test_public_names_still_resolve_on_first_use():
    import glvol

    for name in glvol.__all__:
        assert getattr(glvol, name) is not None, name
    assert glvol.Renderer.__module__ == "glvol.renderer"
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        glvol.nonsense  # noqa: B018


@pytest.mark.gl
def test_render_loads_neither_the_reference_nor_heavy_extras(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text('[volume]\nsynthetic = "sphere"\nsize = 16\n[render]\nmode = "iso"\nwidth = 16\nheight = 16\n'
                     '[[iso]]\nvalue = 0.0\ncolor = [1, 0.5, 0.2]\n')
    out = tmp_path / "o.png"
    loaded = loaded_after(
        f"from glvol import cli\nassert cli.main(['render', {str(scene)!r}, '-o', {str(out)!r}]) == 0")
    tops = {m.split(".")[0] for m in loaded}
    assert not tops & {"matplotlib", "dask", "scipy"}
    assert not {m for m in loaded if m.startswith("glvol.reference")}
    assert "OpenImageIO" in tops  # the PNG writer: loaded because the output needs it
    assert out.stat().st_size > 0


@pytest.mark.gl
def test_render_timings_prints_every_stage(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text('[volume]\nsynthetic = "sphere"\nsize = 16\n'
                     '[transfer]\npoints = [[-8, 0, 0, 0, 0], [8, 1, 1, 1, 1]]\n'
                     '[render]\nwidth = 16\nheight = 16\nskipping = "proxy"\n')
    done = subprocess.run([sys.executable, "-m", "glvol.cli", "render", str(scene), "-o", str(tmp_path / "o.png"),
                           "--timings"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    seconds = {m.group(1): float(m.group(2)) for line in done.stderr.splitlines()
               if (m := re.match(r"(\S+(?: \S+)?)\s+([0-9.]+)", line))}
    expected = {"import", "scene load", "context", "features", "compile", "upload", "skipping", "frame",
                "frame again", "write", "total"}
    assert set(seconds) == expected, done.stderr
    assert 0 < seconds["import"] < seconds["total"]
    assert Path(tmp_path / "o.png").stat().st_size > 0


def test_help_loads_nothing_heavy():
    tops = {m.split(".")[0] for m in loaded_after(
        "import contextlib, io\nfrom glvol import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n    cli.main(['--help'])")}
    assert not tops & {*HEAVY, "moderngl", "numpy"}, tops & {*HEAVY, "moderngl", "numpy"}
