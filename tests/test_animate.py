"""glvol animate: turntables and keyframes (issue 14, item 6).

The frames written are the frames single renders give; keyframe
interpolation is linear per property.
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import animate, cli, io
from glvol.scene import Scene

from .helpers import require_module

SCENE = """
[volume]
synthetic = "blobs"
size = 16
[transfer]
points = [[0.0, 0, 0, 0, 0], [0.5, 0.2, 0.5, 1.0, 0.2], [1.0, 1, 1, 1, 0.8]]
[render]
width = 24
height = 20
[camera]
eye = [0, 0, 60]
"""
KEYFRAMES = """
[[clip]]
normal = [1, 0, 0]
offset = 8.0
[[keyframe]]
time = 0.0
eye = [0, 0, 60]
points = [[0.0, 0, 0, 0, 0], [0.5, 0.2, 0.5, 1.0, 0.2], [1.0, 1, 1, 1, 0.8]]
clip = [1, 0, 0, 8]
[[keyframe]]
time = 2.0
eye = [60, 0, 0]
clip = [1, 0, 0, -2]
[[keyframe]]
time = 4.0
points = [[0.2, 0, 0, 0, 0], [0.6, 1.0, 0.5, 0.2, 0.4], [1.0, 1, 1, 1, 1.0]]
"""


def _write(tmp_path, extra: str = "") -> Scene:
    (tmp_path / "a.toml").write_text(SCENE + extra)
    return Scene.load(tmp_path / "a.toml")


def test_turntable_frames_equal_single_renders(tmp_path, renderer):
    scene = _write(tmp_path)
    (tmp_path / "frames").mkdir()
    assert cli.main(["animate", str(tmp_path / "a.toml"), "--turntable", "4",
                     "-o", str(tmp_path / "frames" / "%04d.png")]) == 0
    files = sorted((tmp_path / "frames").iterdir())
    assert [f.name for f in files] == ["0000.png", "0001.png", "0002.png", "0003.png"]
    scenes = animate.turntable(scene, 4)
    np.testing.assert_allclose(scenes[1].camera.eye, (60.0, 0.0, 0.0), atol=1e-9)  # +90 about +y
    np.testing.assert_allclose(scenes[2].camera.eye, (0.0, 0.0, -60.0), atol=1e-9)
    for f, s in zip(files, scenes, strict=True):
        written = np.round(io.read_image(f) * 255).astype(np.uint8)
        np.testing.assert_array_equal(written, io.to_png_pixels(renderer.render(s)))


def test_keyframes_interpolate_linearly_and_round_trip(tmp_path):
    scene = _write(tmp_path, KEYFRAMES)
    assert len(scene.keyframes) == 3
    times = animate.frame_times(scene, 5)
    np.testing.assert_allclose(times, [0, 1, 2, 3, 4])
    scenes = animate.keyframe_scenes(scene, 5)
    np.testing.assert_allclose(scenes[1].camera.eye, (30.0, 0.0, 30.0))  # halfway between keys 0 and 1
    assert scenes[4].camera.eye == (60.0, 0.0, 0.0)  # held after its last key
    assert scenes[1].clips[0].offset == pytest.approx(3.0)
    assert scenes[3].clips[0].offset == pytest.approx(-2.0)
    mid = np.array(scenes[2].transfer.points)  # points: keys at t = 0 and t = 4
    np.testing.assert_allclose(mid, 0.5 * (np.array(scene.keyframes[0].points) + np.array(scene.keyframes[2].points)))
    back = Scene.load(scene.save(tmp_path / "back.toml"))
    assert back.keyframes == scene.keyframes


def test_keyframe_frames_equal_single_renders(tmp_path, renderer):
    _write(tmp_path, KEYFRAMES)
    (tmp_path / "f").mkdir()
    out = str(tmp_path / "f" / "k%02d.png")
    assert cli.main(["animate", str(tmp_path / "a.toml"), "--frames", "3", "-o", out]) == 0
    scenes = animate.keyframe_scenes(Scene.load(tmp_path / "a.toml"), 3)
    for n, s in enumerate(scenes):
        written = np.round(io.read_image(tmp_path / "f" / f"k{n:02d}.png") * 255).astype(np.uint8)
        np.testing.assert_array_equal(written, io.to_png_pixels(renderer.render(s)))


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_video_has_n_frames_close_to_the_renders(tmp_path, renderer, suffix):
    imageio_ffmpeg = require_module("imageio_ffmpeg")
    scene = _write(tmp_path)
    out = tmp_path / f"t{suffix}"
    assert cli.main(["animate", str(tmp_path / "a.toml"), "--turntable", "5", "-o", str(out)]) == 0
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == (24, 20)
    decoded = [np.frombuffer(f, np.uint8).reshape(20, 24, 3) for f in reader]
    assert len(decoded) == 5
    for frame, s in zip(decoded, animate.turntable(scene, 5), strict=True):
        rgba = renderer.render(s)
        expected = np.round(io.linear_to_srgb(rgba[..., :3].astype(np.float64)) * 255)
        # lossy: H.264 at quality 8 / a 256-colour GIF palette; measured mean 1.4 / 2.9 levels
        assert np.mean(np.abs(frame - expected)) < 6.0
    assert not list(tmp_path.glob(".t.*"))


@pytest.mark.parametrize("args, message", [
    (["--turntable", "0", "-o", "x.mp4"], "N >= 1"),
    (["--turntable", "3", "-o", "x.avi"], "expected .mp4, .gif or a numbered .png"),
    (["--turntable", "3", "-o", "f/%04d.exr"], "numbered frames must be .png"),
    (["--turntable", "3", "-o", "nowhere/x.mp4"], "does not exist"),
    (["--frames", "3", "-o", "x.gif"], "no [[keyframe]]"),
])
def test_animate_errors(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "f").mkdir()
    _write(tmp_path)
    assert cli.main(["animate", "a.toml", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("glvol: error: ") and message in err and err.count("\n") == 1, err
    assert not list(tmp_path.glob("x.*"))


@pytest.mark.parametrize("extra, message", [
    ("[[keyframe]]\ntime = 1.0\n[[keyframe]]\ntime = 1.0\n", "increasing order"),
    ("[[keyframe]]\ntime = 0.0\niso = 0.5\n", "no [[iso]]"),
    ("[[keyframe]]\ntime = 0.0\nclip = [0, 0, 0, 1]\n", "non-zero normal"),
    ("[[keyframe]]\ntime = 0.0\npoints = [[0, 0, 0, 0, 0]]\n[[keyframe]]\ntime = 1.0\n"
     "points = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n", "same number of points"),
    ("[[keyframe]]\ntime = -1.0\n", "time: expected a finite number >= 0"),
    ("[[keyframe]]\neye = [0, 0, 1]\n", "time: required"),
    ("[[keyframe]]\ntime = 0\nfov = 3\n", "unknown key 'fov'"),
])
def test_keyframe_errors(tmp_path, extra, message):
    with pytest.raises(glvol.SceneError, match=message.replace("[", "\\[").replace("]", "\\]")):
        _write(tmp_path, extra)
