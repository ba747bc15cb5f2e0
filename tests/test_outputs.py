"""Outputs are all or nothing (issue 12): every image is rendered first,
encoded to a short hidden temporary in its folder, and renamed only when all
of them were written.  A failure, a duplicate output or a SIGTERM leaves the
folder exactly as it was; messages name the output the user gave."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from glvol import cli, image_files
from glvol.errors import GlvolError

from .helpers import TINY_SCENE

SCENE = TINY_SCENE + """[camera]
eye = [0, 0, 40]
"""


def _scene(tmp_path: Path) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


def _run(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(["render", *argv, "--reference"])
    return code, capsys.readouterr().err


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def test_a_failing_depth_write_keeps_the_old_image_and_leaves_nothing(tmp_path, capsys, monkeypatch):
    scene = _scene(tmp_path)
    (tmp_path / "out.exr").write_bytes(b"old image")
    before = _listing(tmp_path)
    real = image_files._encode

    def fail_on_depth(pixels, names, tmp, path):
        real(pixels, names, tmp, path)  # the temporary is fully written, then the write "fails"
        if names == ["Z"]:
            raise GlvolError(f"{path}: cannot write image (disk full, simulated)")

    monkeypatch.setattr(image_files, "_encode", fail_on_depth)
    code, err = _run(capsys, str(scene), "-o", str(tmp_path / "out.exr"), "--depth", str(tmp_path / "d.exr"))
    assert code == 2 and err.count("\n") == 1 and "d.exr" in err and "disk full" in err, err
    assert _listing(tmp_path) == before  # old image untouched, no depth, no temporary


def test_aov_normal_on_a_dvr_scene_is_refused_before_anything_is_written(tmp_path, capsys):
    scene = _scene(tmp_path)
    code, err = _run(capsys, str(scene), "-o", str(tmp_path / "o.exr"), "--aov", f"normal={tmp_path / 'n.exr'}")
    assert code == 2 and "--aov normal: only mode iso" in err, err
    assert sorted(_listing(tmp_path)) == ["scene.toml"]


def test_all_outputs_written_on_success(tmp_path, capsys):
    scene = _scene(tmp_path)
    code, err = _run(capsys, str(scene), "-o", str(tmp_path / "o.png"), "--depth", str(tmp_path / "d.exr"),
                     "--aov", f"steps={tmp_path / 's.exr'}")
    assert code == 0, err
    assert sorted(_listing(tmp_path)) == ["d.exr", "o.png", "s.exr", "scene.toml"]
    depth = image_files.read_image(tmp_path / "d.exr")[..., 0]
    assert np.isfinite(depth).any() and np.isinf(depth).any()  # the sphere and the background


@pytest.mark.parametrize("spelling", ["same", "relative", "dotdot", "symlink", "hardlink"])
def test_two_outputs_naming_one_file_are_refused(tmp_path, capsys, monkeypatch, spelling):
    scene = _scene(tmp_path)
    (tmp_path / "sub").mkdir()
    out = tmp_path / "out.exr"
    out.write_bytes(b"old")
    monkeypatch.chdir(tmp_path)
    depth = {
        "same": str(out),
        "relative": "out.exr",
        "dotdot": "sub/../out.exr",
        "symlink": "link.exr",
        "hardlink": "hard.exr",
    }[spelling]
    if spelling == "symlink":
        os.symlink(out, tmp_path / "link.exr")
    if spelling == "hardlink":
        os.link(out, tmp_path / "hard.exr")
    before = _listing(tmp_path)
    code, err = _run(capsys, str(scene), "-o", str(out), "--depth", depth)
    assert code == 2 and err.count("\n") == 1 and "name the same file" in err and "--depth" in err, err
    assert _listing(tmp_path) == before
    code, err = _run(capsys, str(scene), "-o", str(out), "--aov", f"steps={depth}")
    assert code == 2 and "name the same file" in err, err
    assert _listing(tmp_path) == before


def test_an_aov_given_twice_is_refused(tmp_path, capsys):
    scene = _scene(tmp_path)
    code, err = _run(capsys, str(scene), "-o", str(tmp_path / "o.exr"),
                     "--aov", f"steps={tmp_path / 'a.exr'}", "--aov", f"steps={tmp_path / 'b.exr'}")
    assert code == 2 and "--aov steps: given twice" in err, err
    assert sorted(_listing(tmp_path)) == ["scene.toml"]


def test_an_output_name_of_255_bytes_works(tmp_path, capsys):
    """The temporary (``.glvol-XXXXXXXX.exr``, 19 bytes) is shorter than any
    legal output name, so a name at NAME_MAX still renders."""
    scene = _scene(tmp_path)
    name_max = os.pathconf(tmp_path, "PC_NAME_MAX")
    out = tmp_path / ("n" * (name_max - 4) + ".exr")
    depth = tmp_path / ("d" * (name_max - 4) + ".exr")
    code, err = _run(capsys, str(scene), "-o", str(out), "--depth", str(depth))
    assert code == 0, err
    assert image_files.read_image(out).shape == (8, 8, 4) and image_files.read_image(depth).shape == (8, 8, 1)
    code, err = _run(capsys, str(scene), "-o", str(tmp_path / ("n" * (name_max - 3) + ".exr")))
    assert code == 2 and err.count("\n") == 1 and f"longer than this file system allows ({name_max})" in err, err


def test_output_errors_name_the_output_not_the_temporary(tmp_path, capsys, monkeypatch):
    import OpenImageIO as oiio

    scene = _scene(tmp_path)

    class Refusing:
        def open(self, name, spec):
            self.name = name
            return False

    def create(name):
        return Refusing()

    monkeypatch.setattr(oiio.ImageOutput, "create", create)
    fake_error = f"could not open \"{tmp_path}/{image_files.TEMP_PREFIX}abcdefgh.exr\""
    monkeypatch.setattr(oiio, "geterror", lambda: fake_error)
    real_mkstemp = image_files.tempfile.mkstemp

    def mkstemp(**kwargs):  # a known temporary name, so the message can be checked for it
        fd, tmp = real_mkstemp(**kwargs)
        os.rename(tmp, tmp_path / f"{image_files.TEMP_PREFIX}abcdefgh.exr")
        return fd, str(tmp_path / f"{image_files.TEMP_PREFIX}abcdefgh.exr")

    monkeypatch.setattr(image_files.tempfile, "mkstemp", mkstemp)
    code, err = _run(capsys, str(scene), "-o", str(tmp_path / "o.exr"))
    assert code == 2 and err.count("\n") == 1, err
    assert "abcdefgh" not in err and image_files.TEMP_PREFIX not in err and str(tmp_path / "o.exr") in err, err
    assert sorted(_listing(tmp_path)) == ["scene.toml"]


@pytest.mark.parametrize("kind", ["folder", "device"])
def test_an_output_that_is_not_a_file_is_refused_before_rendering(tmp_path, capsys, kind):
    scene = _scene(tmp_path)
    if kind == "folder":
        target = tmp_path / "o.exr"
        target.mkdir()
        needle = "output is a folder"
    else:
        target = tmp_path / "o.exr"
        os.symlink("/dev/null", target)
        needle = "not a regular file"
    code, err = _run(capsys, str(scene), "-o", str(target))
    assert code == 2 and err.count("\n") == 1 and needle in err, err


SLOW_WRITER = textwrap.dedent("""
    import sys, time
    from glvol import cli, image_files
    real = image_files._encode
    def slow(pixels, names, tmp, path):
        real(pixels, names, tmp, path)
        print("staged", tmp, flush=True)
        time.sleep(120)
    image_files._encode = slow
    sys.exit(cli.main(sys.argv[1:]))
""")


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_mid_write_leaves_no_temporary_and_no_output(tmp_path, signum, code):
    scene = _scene(tmp_path)
    (tmp_path / "o.exr").write_bytes(b"old image")
    # A shell starts background jobs with SIGINT ignored, and Python then installs no
    # KeyboardInterrupt handler: give the child the default a user's terminal gives it.
    proc = subprocess.Popen(
        [sys.executable, "-c", SLOW_WRITER, "render", str(scene), "-o", str(tmp_path / "o.exr"), "--reference"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        line = proc.stdout.readline()
        assert line.startswith("staged"), (line, proc.stderr.read())
        tmp = Path(line.split()[1])
        assert tmp.exists() and tmp.name.startswith(image_files.TEMP_PREFIX) and len(tmp.name) <= 20
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert "Traceback" not in err, err
    assert _listing(tmp_path) == {"o.exr": b"old image", "scene.toml": SCENE.encode()}
