"""Scene.save writes TOML that loads back to the same scene and the same render."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.scene import IsoSurface, Light, Scene, _toml_value

from .helpers import blob_scene


def _same(a: Scene, b: Scene) -> None:
    assert a.render == b.render
    assert a.camera == b.camera
    assert a.transfer == b.transfer
    assert (a.isos, a.lights, a.clips) == (b.isos, b.lights, b.clips)
    assert a.volume.spacing == b.volume.spacing
    np.testing.assert_array_equal(a.volume.data, b.volume.data)


def test_file_scene_round_trips(tmp_path):
    data = (np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7) * 3).astype(">u2")
    (tmp_path / "vol").mkdir()
    data.tofile(tmp_path / "vol" / "v.raw")
    (tmp_path / "a.toml").write_text(
        '[volume]\npath = "vol/v.raw"\nshape = [5, 6, 7]\ndtype = "uint16"\nbyte_order = "big"\n'
        "spacing = [0.1, 0.25, 1e-3]\n"
        "[transfer]\npoints = [[0, 0, 0, 0, 0], [0.1, 0.3, 0.2, 0.1, 0.333333333333333314829616256247]]\n"
        'reference_step = 0.7\n[render]\nmode = "mip"\nwidth = 9\nheight = 7\nstep = 0.123456789\n'
        '[camera]\nprojection = "orthographic"\northo_height = 12.5\neye = [1, 2, 3]\nup = [0, 0, 1]\n'
        "[[light]]\ndirection = [1, -1, 0]\nintensity = 2.5\n"
    )
    a = Scene.load(tmp_path / "a.toml")
    out = tmp_path / "sub"
    out.mkdir()
    a.save(out / "b.toml")
    text = (out / "b.toml").read_text()
    assert 'path = "../vol/v.raw"' in text  # relative to the new file's folder
    _same(a, Scene.load(out / "b.toml"))


def test_code_scene_writes_its_array_beside_the_file(tmp_path):
    scene = blob_scene(size=12, image=16).replace(
        isos=(IsoSurface(0.4, (1.0, 0.5, 0.0), 0.75),),
        lights=(Light((0.0, 0.0, -1.0)),),
        camera=Camera(eye=(10.0, 20.0, 30.0), up=(0.0, 1.0, 0.0), fov=47.123),
    )
    scene.save(tmp_path / "s.toml")
    assert (tmp_path / "s.volume.npy").is_file()
    _same(scene, Scene.load(tmp_path / "s.toml"))


@pytest.mark.gl
def test_saved_scene_renders_identically(tmp_path, renderer):
    scene = Scene.load("examples/demo.toml").with_render(width=24, height=20, step=0.8)
    scene.save(tmp_path / "again.toml")
    again = Scene.load(tmp_path / "again.toml")
    np.testing.assert_array_equal(renderer.render(again), renderer.render(scene))


@pytest.mark.parametrize("value", [0.1, 1e-300, 1.7976931348623157e308, -2.5e-7, 3.0, 12345678901234567.0])
def test_floats_read_back_bit_exact(value):
    assert tomllib.loads(f"x = {_toml_value(value)}")["x"] == value


def test_strings_are_escaped():
    text = 'a "quoted" \\ path\twith\nnewline \x01'
    assert tomllib.loads(f"x = {_toml_value(text)}")["x"] == text


def test_non_finite_numbers_are_refused():
    with pytest.raises(glvol.SceneError, match="non-finite"):
        _toml_value(float("nan"))
