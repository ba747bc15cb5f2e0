"""Presets and window/level in scene files (issue 14, item 1).

Window values are checked against the radiology formula on the PNG bytes
the writer produces; the dvr window against its closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import cli, io, presets
from glvol.scene import Scene
from glvol.transfer import srgb_to_linear, window_value

LEVEL, WIDTH = 800.0, 2000.0  # the bone window of the issue


def _scene_file(tmp_path, transfer: str, render: str = "", volume: str | None = None) -> Scene:
    if volume is None:
        np.save(tmp_path / "v.npy", np.linspace(-1000, 3000, 8**3, dtype=np.float32).reshape(8, 8, 8))
        volume = 'path = "v.npy"\nspacing = [1, 1, 1]\n'
    text = f"[volume]\n{volume}\n[transfer]\n{transfer}\n[render]\nwidth = 8\nheight = 8\n{render}\n"
    (tmp_path / "s.toml").write_text(text)
    return Scene.load(tmp_path / "s.toml")


def test_preset_by_name_with_render_hints(tmp_path):
    s = _scene_file(tmp_path, 'preset = "ct-bone"')
    assert s.transfer == presets.preset("ct-bone")
    assert s.render.shading is True and s.render.jitter is True  # the preset's look
    explicit = _scene_file(tmp_path, 'preset = "ct-bone"\nreference_step = 2.5', "shading = false")
    assert explicit.render.shading is False and explicit.render.jitter is True  # explicit keys win
    assert explicit.transfer.reference_step == 2.5
    assert explicit.transfer.points == presets.preset("ct-bone").points
    pre = _scene_file(tmp_path, 'preset = "ct-bone"', "preintegrated = true")
    assert pre.render.shading is True and pre.render.jitter is True  # pre-integration is shaded too
    mip = _scene_file(tmp_path, 'preset = "ct-bone"', 'mode = "mip"')
    assert mip.render.shading is False and mip.render.jitter is False  # hints are for dvr only


@pytest.mark.parametrize("name", ["mri-head", "mri-brain", "ramp"])
def test_relative_presets_on_the_volume_range_or_a_given_one(tmp_path, name):
    s = _scene_file(tmp_path, f'preset = "{name}"')
    lo, hi = presets.intensity_range(s.volume)
    assert s.transfer.value_range == pytest.approx((lo, hi))
    given = _scene_file(tmp_path, f'preset = "{name}"\nrange = [100, 500]')
    assert given.transfer.value_range == (100.0, 500.0)


def test_every_preset_loads_and_round_trips(tmp_path):
    for name in presets.NAMES:
        s = _scene_file(tmp_path, f'preset = "{name}"')
        back = Scene.load(s.save(tmp_path / "back.toml"))  # saved as the points it resolved to
        assert back.transfer == s.transfer and back.render == s.render


@pytest.mark.parametrize("transfer, message", [
    ('preset = "ct-lung"', "preset: expected one of"),
    ('preset = "ct-bone"\npoints = [[0, 0, 0, 0, 0]]', "exactly one of points, preset or window"),
    ('preset = "ct-bone"\nrange = [0, 1]', "range: only for MRI"),
    ('preset = "mri-head"\nrange = [5, 1]', "range: expected"),
    ('points = [[0, 0, 0, 0, 0]]\nrange = [0, 1]', "range: only with preset"),
    ("window = [800]", "window: expected"),
    ("window = [800, 0]", "window: expected"),
    ("reference_step = 1.0", "exactly one of points, preset or window"),
])
def test_transfer_errors(tmp_path, transfer, message):
    with pytest.raises(glvol.SceneError, match=message):
        _scene_file(tmp_path, transfer)


def test_cli_lists_presets(capsys):
    assert cli.main(["presets"]) == 0
    out = capsys.readouterr().out
    for name in ("ct-bone", "ct-skin", "ct-skin-bone", "ct-soft-tissue", "mri-head", "mri-brain"):
        assert name in out
    assert "HU" in out


def _window_scene(tmp_path, mode: str, dtype: str = "float32") -> tuple[Scene, np.ndarray]:
    """16 x 16 x 4 float field constant along z, seen orthographically down -z
    with one pixel per voxel column: pixel (px, py) shows f(i = px, j = 15 - py)."""
    n = 16
    f = np.random.default_rng(14).uniform(LEVEL - WIDTH, LEVEL + WIDTH, (n, n)).astype(np.float32)  # [j, i]
    f[0, :2] = LEVEL - WIDTH, LEVEL + WIDTH  # both clamps
    f = np.round(f).astype(dtype) if dtype != "float32" else f  # int16: HU, as a CT stores them
    np.save(tmp_path / "w.npy", np.broadcast_to(f, (4, n, n)).copy())
    text = (
        '[volume]\npath = "w.npy"\nspacing = [1, 1, 1]\n'
        f"[transfer]\nwindow = [{LEVEL}, {WIDTH}]\n"
        f'[render]\nmode = "{mode}"\nwidth = {n}\nheight = {n}\ntermination = 1.0\nbackground = [0, 0, 0]\n'
        '[camera]\nprojection = "orthographic"\northo_height = 16\neye = [0, 0, 100]\n'
    )
    (tmp_path / "w.toml").write_text(text)
    return Scene.load(tmp_path / "w.toml"), f[::-1, :].astype(np.float64)  # [py, px]


@pytest.mark.parametrize("dtype", ["float32", "int16"])
@pytest.mark.parametrize("mode", ["mip", "minip", "average"])
def test_window_png_grey_is_the_window_formula(tmp_path, renderer, mode, dtype):
    scene, values = _window_scene(tmp_path, mode, dtype)
    assert scene.volume.data.dtype == np.dtype(dtype)
    expected = np.round(255.0 * window_value(values, LEVEL, WIDTH))
    io.write_image(tmp_path / "w.png", renderer.render(scene))
    png = np.round(io.read_image(tmp_path / "w.png") * 255.0)  # the bytes back
    # Exact, except +-1 where 255 w(v) is within 0.01 of n + 0.5: the float32
    # table lookup may land on either side of the rounding boundary there.
    near_half = np.abs(255.0 * window_value(values, LEVEL, WIDTH) % 1.0 - 0.5) < 0.01
    for channel in range(3):
        assert np.array_equal(png[..., channel][~near_half], expected[~near_half])
        assert np.max(np.abs(png[..., channel] - expected)) <= 1.0
    assert np.all(png[..., 3] == 255.0)
    assert expected.min() == 0 and expected.max() == 255  # the field spans both clamps
    ref = io.to_png_pixels(glvol.reference.render(scene)).astype(np.float64)
    assert np.array_equal(ref[..., 0][~near_half], expected[~near_half])


def test_window_dvr_against_its_closed_form(tmp_path, renderer):
    """dvr: grey sRGB-decoded window colour, opacity = window(v) per voxel; a
    constant path of L = 4 voxels gives alpha = 1 - (1 - w)^4 over black."""
    scene, values = _window_scene(tmp_path, "dvr")
    w = window_value(values, LEVEL, WIDTH)
    alpha = 1.0 - (1.0 - w) ** 4
    expected = np.round(255.0 * io.linear_to_srgb(srgb_to_linear(w) * alpha))
    png = io.to_png_pixels(renderer.render(scene)).astype(np.float64)
    assert np.max(np.abs(png[..., 0] - expected)) <= 1.0
    ref = io.to_png_pixels(glvol.reference.render(scene)).astype(np.float64)
    assert np.max(np.abs(ref[..., 0] - expected)) <= 1.0
