"""Orientation and spacing of bare arrays, raw data under any extension (issue 14, item 2)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

import glvol
from glvol import cli
from glvol.scene import Scene

from .helpers import require_module


def _array() -> np.ndarray:
    return np.arange(3 * 4 * 5, dtype=np.float32).reshape(3, 4, 5)  # [k, j, i]


def _load(tmp_path, volume: str) -> Scene:
    (tmp_path / "s.toml").write_text(f'[volume]\n{volume}\n[transfer]\npreset = "ramp"\n')
    return Scene.load(tmp_path / "s.toml")


@pytest.mark.parametrize("orientation, expected", [
    ("RAS", lambda a: a),
    ("LPS", lambda a: a[:, ::-1, ::-1]),         # i points left, j posterior: flip x and y
    ("LAS", lambda a: a[:, :, ::-1]),
    ("RAI", lambda a: a[::-1, :, :]),
    ("ASR", None),  # a permutation: checked voxel by voxel below
])
def test_orientation_maps_index_axes_to_ras(tmp_path, orientation, expected):
    data = _array()
    np.save(tmp_path / "v.npy", data)
    s = _load(tmp_path, f'path = "v.npy"\nspacing = [1, 1, 1]\norientation = "{orientation}"')
    if orientation != "ASR":
        np.testing.assert_array_equal(s.volume.data, expected(data))
        return
    # i -> anterior (+y), j -> superior (+z), k -> right (+x): voxel data[k, j, i]
    # lands at world index (x = k, y = i, z = j), i.e. out[j, i, k].
    out = s.volume.data
    assert out.shape == (4, 5, 3)
    for k, j, i in [(0, 0, 0), (2, 1, 3), (1, 3, 4)]:
        assert out[j, i, k] == data[k, j, i]


def test_orientation_round_trips_and_lps_ct_is_not_mirrored(tmp_path):
    data = np.zeros((3, 4, 5), np.float32)
    data[0, 0, 0] = 1.0  # LPS storage: voxel 0 is the patient's right-anterior-inferior corner
    np.save(tmp_path / "ct.npy", data)
    s = _load(tmp_path, 'path = "ct.npy"\nspacing = [0.5, 0.5, 1.5]\norientation = "LPS"')
    # RAS world: +x is the patient's right (x index 4), +y anterior (3), +z superior (so k = 0).
    assert np.argwhere(s.volume.data == 1.0).tolist() == [[0, 3, 4]]
    back = Scene.load(s.save(tmp_path / "back.toml"))
    np.testing.assert_array_equal(back.volume.data, s.volume.data)
    assert back.volume.spacing == (0.5, 0.5, 1.5)


@pytest.mark.parametrize("value", ["RAR", "XYZ", "RA", "rasi", 3])
def test_bad_orientation(tmp_path, value):
    np.save(tmp_path / "v.npy", _array())
    text = f'"{value}"' if isinstance(value, str) else str(value)
    with pytest.raises(glvol.SceneError, match="orientation"):
        _load(tmp_path, f'path = "v.npy"\norientation = {text}')


def test_orientation_refused_for_files_that_carry_one(tmp_path):
    nib = require_module("nibabel")
    nib.save(nib.Nifti1Image(_array().transpose(2, 1, 0), np.eye(4)), tmp_path / "v.nii.gz")
    with pytest.raises(glvol.SceneError, match="carries its own orientation"):
        _load(tmp_path, 'path = "v.nii.gz"\norientation = "LPS"')


def test_assumptions_are_one_note_on_stderr_and_quiet_in_the_api(tmp_path, capsys, caplog):
    np.save(tmp_path / "v.npy", _array())
    (tmp_path / "s.toml").write_text('[volume]\npath = "v.npy"\n[transfer]\npreset = "ramp"\n')
    with caplog.at_level(logging.WARNING, logger="glvol"):
        Scene.load(tmp_path / "s.toml")
    assert len(caplog.records) == 1
    message = caplog.records[0].getMessage()
    assert "orientation" in message and "spacing = [1, 1, 1]" in message
    assert capsys.readouterr().err == ""  # the API prints nothing by itself
    cli.main(["render", str(tmp_path / "s.toml"), "--print-shader"])
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("glvol: note: v.npy: the file has no orientation or spacing")
    (tmp_path / "t.toml").write_text(
        '[volume]\npath = "v.npy"\norientation = "RAS"\nspacing = [1, 1, 2]\n[transfer]\npreset = "ramp"\n'
    )
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="glvol"):
        Scene.load(tmp_path / "t.toml")
    assert caplog.records == []  # nothing assumed, nothing said


@pytest.mark.parametrize("name", ["head.dat", "head", "head.img"])
def test_raw_under_any_extension(tmp_path, name):
    data = _array().astype(np.int16)
    data.tofile(tmp_path / name)
    s = _load(tmp_path, f'path = "{name}"\nshape = [3, 4, 5]\ndtype = "int16"\nspacing = [1, 1, 1]')
    np.testing.assert_array_equal(s.volume.data, data)


def test_shape_still_refused_for_known_formats(tmp_path):
    np.save(tmp_path / "v.npy", _array())
    with pytest.raises(glvol.SceneError, match="only for raw files"):
        _load(tmp_path, 'path = "v.npy"\nshape = [3, 4, 5]\ndtype = "float32"')


def test_import_glvol_gives_io():
    import glvol as g

    assert g.io.write_image is not None
