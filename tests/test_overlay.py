"""Overlays (issue 14, item 8): the colour bar is the TF, the scale bar is in world units."""

from __future__ import annotations

import math

import numpy as np
import pytest

import glvol
from glvol import cli, io, overlay
from glvol.camera import Camera
from glvol.transfer import srgb_to_linear

from .helpers import blob_scene


def _bar_run(image: np.ndarray, row: int) -> int:
    white = np.all(image[row, :, :3] == 1.0, axis=-1)
    cols = np.nonzero(white)[0]
    return int(cols.max() - cols.min() + 1) if cols.size else 0


def test_scale_bar_orthographic_is_exact():
    scene = blob_scene(8, 10).replace(camera=Camera(eye=(0, 0, 50), projection="orthographic", ortho_height=100.0))
    scene = scene.with_render(width=300, height=200)
    image = overlay.draw(np.zeros((200, 300, 4), np.float32), scene, ["scalebar"])
    # 0.5 units / pixel, at most 75 px = 37.5 units -> 20 units = 40 px
    assert overlay.nice_length(0.5, 75) == 20.0
    margin, thick = 5, 2
    assert _bar_run(image, 200 - margin - thick) == 40
    assert np.all(image[200 - margin - thick:200 - margin, margin:margin + 40] == 1.0)


def test_scale_bar_perspective_at_the_target_depth():
    cam = Camera(eye=(0, 0, 80), fov=40.0)
    scene = blob_scene(8, 10).replace(camera=cam).with_render(width=256, height=256)
    upp = 2 * 80 * math.tan(math.radians(20)) / 256
    assert overlay.units_per_pixel(scene, 256) == pytest.approx(upp)
    length = overlay.nice_length(upp, 64)
    assert length in (10.0, 20.0, 5.0) and length / upp <= 64 < 2.5 * length / upp
    image = overlay.draw(np.zeros((256, 256, 4), np.float32), scene, ["scalebar"])
    assert _bar_run(image, 256 - 6 - 2) == round(length / upp)


def test_colour_bar_is_the_transfer_function():
    scene = blob_scene(8, 10)
    tf = scene.transfer
    image = overlay.draw(np.zeros((120, 160, 4), np.float32), scene, ["colorbar"])
    top, left, rows, cols = overlay.colorbar_geometry(160, 120)
    v0, v1 = tf.value_range
    values = v1 - (v1 - v0) * (np.arange(rows) + 0.5) / rows
    expected = tf.evaluate(values)
    np.testing.assert_allclose(image[top:top + rows, left, :3], expected[:, :3], atol=1e-7)
    np.testing.assert_allclose(image[top:top + rows, left + cols - 1, 0], srgb_to_linear(expected[:, 3]), atol=1e-7)
    png = io.to_png_pixels(image)
    np.testing.assert_array_equal(png[top:top + rows, left + cols - 1, 0], np.round(255 * expected[:, 3]))
    assert image[top:top + rows, left - 30:left - 2, 3].any()  # the end labels are written


def test_overlays_leave_the_rest_of_the_render_alone(renderer):
    scene = blob_scene(16, 64)
    rgba = renderer.render(scene)
    drawn = overlay.draw(rgba, scene)
    changed = np.any(drawn != rgba, axis=-1)
    assert 0 < changed.mean() < 0.1
    assert np.array_equal(drawn[~changed], rgba[~changed])


def test_cli_overlay(tmp_path, capsys):
    (tmp_path / "s.toml").write_text(
        '[volume]\nsynthetic = "blobs"\nsize = 16\n[transfer]\npreset = "ramp"\n'
        '[render]\nwidth = 64\nheight = 64\n'
    )
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "a.png"),
                     "--overlay", "colorbar", "--overlay", "scalebar"]) == 0
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "b.png")]) == 0
    a, b = io.read_image(tmp_path / "a.png"), io.read_image(tmp_path / "b.png")
    assert np.any(a != b)
    assert cli.main(["render", str(tmp_path / "s.toml"), "-o", str(tmp_path / "c.png"), "--overlay", "logo"]) == 2
    assert "invalid choice" in capsys.readouterr().err
    with pytest.raises(glvol.GlvolError, match="expected one of"):
        overlay.draw(a, glvol.Scene.load(tmp_path / "s.toml"), ["logo"])
