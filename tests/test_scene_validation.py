"""Scene files and CLI flags: bad input is a one-line error naming the key or file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from glvol import cli
from glvol.errors import SceneError, VolumeError
from glvol.scene import Scene
from glvol.volume import Volume

from .helpers import TINY_SCENE

BASE = TINY_SCENE


def write(tmp_path: Path, text: str, name: str = "scene.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def run_cli(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    err = capsys.readouterr().err
    return code, err


def test_minimal_scene_loads_with_spec_defaults(tmp_path):
    scene = Scene.load(write(tmp_path, BASE))
    assert scene.render.mode == "dvr" and scene.render.step == 0.5 and scene.render.termination == 0.99
    # No [camera]: the anterior view framing the volume (issue 14), not the SPEC's eye (0, 0, 200).
    from glvol.camera import fit_camera

    aspect = scene.render.width / scene.render.height
    assert scene.camera == fit_camera(scene.volume.extent, aspect, view="anterior")
    assert scene.camera.fov == 30.0 and scene.camera.up == (0.0, 0.0, 1.0)
    assert scene.volume.shape == (8, 8, 8)


@pytest.mark.parametrize(
    "extra, expected",
    [
        ("[render]\nstepp = 1.0\n", "unknown key 'stepp'"),
        ('[render]\nstep = "fine"\n', "[render] step: expected a finite number"),
        ("[render]\nstep = 0.0\n", "[render] step: expected a number > 0"),
        ("[render]\nrefine = -1\n", "[render] refine"),
        ("[render]\ntermination = 1.5\n", "[render] termination"),
        ('[render]\nmode = "xray"\n', "[render] mode"),
        ("[render]\nbackground = [2, 0, 0]\n", "[render] background"),
        ("[camera]\neye = [0, 0, 0]\ntarget = [0, 0, 0]\n", "same point"),
        ("[camera]\nfov = 180\n", "[camera] fov"),
        ("[camera]\neye = [0, 0, 200]\nup = [0, 0, 1]\n", "parallel"),
        ("[sky]\ncolor = 1\n", "unknown table [sky]"),
        ("[volume]\nspacing = [1, -1, 1]\n", "[volume] spacing"),
    ],
)
def test_bad_scene_fields_name_the_key_and_file(tmp_path, capsys, extra, expected):
    text = BASE
    # replace an existing table or add a new one
    table = extra.split("]")[0] + "]"
    if table in text:
        text = text.replace(table, extra.rstrip("\n"), 1)
    else:
        text += "\n" + extra
    path = write(tmp_path, text)
    with pytest.raises(SceneError) as info:
        Scene.load(path)
    message = str(info.value)
    assert expected in message and str(path) in message and "\n" not in message
    code, err = run_cli(capsys, "render", str(path), "-o", str(tmp_path / "out.png"))
    assert code == 2 and expected in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "out.png").exists()


def test_missing_scene_and_volume_files(tmp_path, capsys):
    code, err = run_cli(capsys, "render", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "o.png"))
    assert code == 2 and "nope.toml" in err and "not found" in err
    path = write(tmp_path, BASE.replace('synthetic = "sphere"\nsize = 8', 'path = "head.npy"'))
    code, err = run_cli(capsys, "render", str(path), "-o", str(tmp_path / "o.png"))
    assert code == 2 and "head.npy" in err and "not found" in err


def test_nan_voxels_are_an_error_naming_count_and_first_index(tmp_path, capsys):
    data = np.zeros((4, 5, 6), np.float32)
    data[1, 2, 3] = np.nan
    data[3, 0, 0] = np.inf
    np.save(tmp_path / "v.npy", data)
    path = write(tmp_path, BASE.replace('synthetic = "sphere"\nsize = 8', 'path = "v.npy"'))
    code, err = run_cli(capsys, "render", str(path), "-o", str(tmp_path / "o.png"))
    assert code == 2 and "2 non-finite" in err and "[1, 2, 3]" in err
    # an explicit policy makes it valid
    path = write(tmp_path, BASE.replace('synthetic = "sphere"\nsize = 8', 'path = "v.npy"\nnonfinite = "zero"'))
    assert float(Scene.load(path).volume.data.max()) == 0.0


@pytest.mark.parametrize("dtype", [np.complex64, np.bool_, np.int64, np.uint32])
def test_unsupported_dtypes(dtype):
    with pytest.raises(VolumeError, match="dtype"):
        Volume(np.zeros((2, 2, 2), dtype=dtype))


def test_zero_size_and_wrong_rank_arrays():
    with pytest.raises(VolumeError, match="empty"):
        Volume(np.zeros((0, 4, 4), np.float32))
    with pytest.raises(VolumeError, match="3-D"):
        Volume(np.zeros((4, 4), np.float32))


def test_bad_cli_flags_are_one_line(capsys, tmp_path):
    code, err = run_cli(capsys, "render")
    assert code == 2 and err.count("\n") == 1
    code, err = run_cli(capsys, "render", "x.toml", "-o", "out.jpg")
    assert code == 2 and err.count("\n") == 1
    path = write(tmp_path, BASE)
    code, err = run_cli(capsys, "render", str(path), "-o", str(tmp_path / "out.jpg"))
    assert code == 2 and "out.jpg" in err and ".png or .exr" in err


def test_volume_is_a_private_read_only_copy():
    data = np.zeros((2, 2, 2), np.float32)
    volume = Volume(data)
    data[0, 0, 0] = 5.0
    assert volume.data[0, 0, 0] == 0.0
    with pytest.raises(ValueError):
        volume.data[0, 0, 0] = 1.0


def test_zero_size_image_is_an_error(tmp_path, capsys):
    path = write(tmp_path, BASE.replace("width = 8", "width = 0"))
    code, err = run_cli(capsys, "render", str(path), "-o", str(tmp_path / "o.png"))
    assert code == 2 and "[render] width" in err and str(path) in err
