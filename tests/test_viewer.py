"""The GLFW viewer: camera maths (no GPU), then real windows under Xvfb.

The Xvfb tests run ``glvol view SCENE --frames N --screenshot out.png
--events events.json`` in a subprocess and compare the window's pixels with
the offscreen EGL render of the view the events should have produced,
computed here independently of the viewer (turntable rotation by the
documented 0.5 degree per pixel, zoom 0.9 per notch, step / 1.25 per "+").
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from glvol import io, navigation, viewer_events
from glvol.camera import Camera
from glvol.errors import GlvolError
from glvol.scene import IsoSurface, Scene

from . import xvfb
from .helpers import require_module
from .xvfb import WINDOW_TOLERANCE, compare, expected_pixels

SCENE = """\
[volume]
synthetic = "blobs"
size = 24

[transfer]
points = [[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.4, 1.0, 0.05], [0.7, 1.0, 0.6, 0.2, 0.3], [1.0, 1, 1, 1, 0.6]]

[render]
width = 48
height = 40
step = 0.5

[camera]
eye = [0.0, 12.0, 60.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov = 35.0
"""


# --------------------------------------------------------------------------- no GPU


def _rotate_y(v: np.ndarray, degrees: float) -> np.ndarray:
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]])


def test_turntable_quarter_turn_about_up():
    """180 px to the right at 0.5 deg/px: the eye turns -90 deg about +y, (0,0,d) -> (-d,0,0)."""
    cam = Camera(eye=(0.0, 0.0, 50.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    out = navigation.orbit(cam, 180.0, 0.0, np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(out.eye, (-50.0, 0.0, 0.0), atol=1e-12)
    assert out.up == (0.0, 1.0, 0.0) and out.target == cam.target


def test_turntable_elevation_stops_short_of_the_pole():
    cam = Camera(eye=(0.0, 0.0, 50.0))
    up = np.array([0.0, 1.0, 0.0])
    out = navigation.orbit(cam, 0.0, 60.0, up)  # drag down 60 px: raise the eye by 30 deg
    np.testing.assert_allclose(out.eye, (0.0, 25.0, 50.0 * math.cos(math.radians(30))), atol=1e-9)
    top = navigation.orbit(cam, 0.0, 10_000.0, up)
    polar = math.degrees(math.acos(top.eye[1] / np.linalg.norm(top.eye)))
    assert polar == pytest.approx(navigation.POLE_MARGIN_DEG, abs=1e-9)
    assert np.linalg.norm(top.eye) == pytest.approx(50.0)


def test_pan_moves_eye_and_target_by_the_image_plane_distance():
    cam = Camera(eye=(0.0, 0.0, 50.0), fov=90.0)
    # window 100 px high spans 2 * 50 * tan(45 deg) = 100 world units: 1 unit / px
    out = navigation.pan(cam, 10.0, -5.0, 100)
    np.testing.assert_allclose(out.eye, (-10.0, -5.0, 50.0), atol=1e-9)
    np.testing.assert_allclose(out.target, (-10.0, -5.0, 0.0), atol=1e-9)


def test_zoom_scales_distance_or_ortho_height():
    cam = Camera(eye=(0.0, 0.0, 50.0), target=(0.0, 0.0, 10.0))
    np.testing.assert_allclose(navigation.zoom(cam, 2).eye, (0.0, 0.0, 10.0 + 40.0 * 0.81))
    ortho = Camera(projection="orthographic", ortho_height=20.0)
    assert navigation.zoom(ortho, -1).ortho_height == pytest.approx(20.0 / 0.9)


@pytest.mark.parametrize(
    "events, message",
    [
        ({"frame": 0}, "list"),
        ([{"frame": 0, "type": "teleport"}], "type"),
        ([{"frame": -1, "type": "key", "key": "M"}], "frame"),
        ([{"frame": 0, "type": "key", "key": "NOT_A_KEY"}], "key"),
        ([{"frame": 0, "type": "drag", "from": [0, 0]}], "to"),
        ([{"frame": 0, "type": "scroll", "dy": 1, "speed": 2}], "speed"),
        ([{"frame": 0, "type": "resize", "size": [0, 10]}], "size"),
    ],
)
def test_bad_event_files_name_the_event_and_key(tmp_path, events, message):
    path = tmp_path / "events.json"
    path.write_text(json.dumps(events))
    with pytest.raises(GlvolError, match=message):
        viewer_events.load_events(path)


def test_no_display_is_one_line_and_exit_code_2(tmp_path):
    (tmp_path / "scene.toml").write_text(SCENE)
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    result = subprocess.run([sys.executable, "-m", "glvol.cli", "view", "scene.toml", "--frames", "1"],
                            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "cannot initialise GLFW" in result.stderr, result.stderr


# --------------------------------------------------------------------------- Xvfb


@pytest.fixture(scope="module")
def display():
    """A private Xvfb server for this module's windows."""
    with xvfb.server() as name:
        yield name


def _view(display: str, folder: Path, events: list[dict], frames: int,
          scene_text: str = SCENE) -> tuple[np.ndarray, str]:
    return xvfb.view(display, folder, events, frames, scene_text)


@pytest.mark.gl
def test_scripted_orbit_zoom_and_step_match_the_offscreen_render(display, tmp_path, renderer, output_dir):
    events = [
        {"frame": 1, "type": "drag", "from": [10, 20], "to": [50, 20]},   # 40 px right
        {"frame": 2, "type": "scroll", "dy": 2},                          # 2 notches closer
        {"frame": 3, "type": "key", "key": "EQUAL"},                      # step / 1.25
        {"frame": 4, "type": "key", "key": "S"},                          # save the view
    ]
    shot, stdout = _view(display, tmp_path, events, frames=12)
    assert "(coarse)" not in stdout  # the last frame is at rest: full quality

    eye = _rotate_y(np.array([0.0, 12.0, 60.0]), -40 * 0.5) * 0.9**2
    base = Scene.load(tmp_path / "scene.toml")
    expected_scene = base.replace(camera=Camera(eye=tuple(eye), fov=35.0)).with_render(step=0.5 / 1.25)
    compare(shot, expected_pixels(renderer, expected_scene), output_dir)

    saved = Scene.load(tmp_path / "glvol-view-001.toml")
    np.testing.assert_allclose(saved.camera.eye, eye, rtol=1e-12)
    assert saved.render == expected_scene.render
    np.testing.assert_array_equal(renderer.render(saved), renderer.render(expected_scene))


@pytest.mark.gl
def test_resize_pan_and_reset(display, tmp_path, renderer, output_dir):
    events = [
        {"frame": 1, "type": "drag", "from": [5, 5], "to": [30, 30], "button": "right"},
        {"frame": 2, "type": "resize", "size": [64, 36]},
        {"frame": 3, "type": "key", "key": "R"},   # reset undoes the pan, keeps the new size
        {"frame": 4, "type": "drag", "from": [5, 5], "to": [15, 5], "mods": ["shift"]},  # pan 10 px
        {"frame": 11, "type": "key", "key": "P"},  # screenshot key, in the last frame
    ]
    shot, _ = _view(display, tmp_path, events, frames=12)
    assert shot.shape == (36, 64, 3)
    key_shot = io.read_image(tmp_path / "glvol-shot-001.png")
    np.testing.assert_array_equal(np.round(key_shot[..., :3] * 255).astype(np.int32), shot)
    base = Scene.load(tmp_path / "scene.toml").with_render(width=64, height=36)
    distance = math.hypot(12.0, 60.0)
    per_pixel = 2 * distance * math.tan(math.radians(35.0 / 2)) / 36
    f, r, t = base.camera.basis()
    shift = -10 * per_pixel * r
    camera = Camera(eye=tuple(np.add(base.camera.eye, shift)), target=tuple(shift), fov=35.0)
    compare(shot, expected_pixels(renderer, base.replace(camera=camera)), output_dir)


@pytest.mark.gl
def test_modes_presets_and_unsupported_settings_keep_running(display, tmp_path, renderer, output_dir):
    from glvol import presets

    cycle = len(presets.NAMES) + 1  # every preset, then back to the scene's own TF
    events = [{"frame": 1, "type": "key", "key": "L"}]  # shading: rendered, or undone with a message
    events += [{"frame": 2 + n, "type": "key", "key": "T"} for n in range(cycle)]
    f = 2 + cycle
    events += [
        {"frame": f, "type": "key", "key": "K"},       # skipping auto -> none
        {"frame": f + 1, "type": "key", "key": "2"},   # mip
        {"frame": f + 2, "type": "key", "key": "M"},   # minip -> average with the next M
        {"frame": f + 3, "type": "key", "key": "M"},
        {"frame": f + 4, "type": "key", "key": "5"},   # iso: rendered, or undone with a message
    ]
    shot, stdout = _view(display, tmp_path, events, frames=f + 8)
    title = stdout.split("title: ", 1)[1]
    assert "skip none" in title
    assert "tf scene" in title
    assert title.startswith("glvol iso") or ("glvol average" in title and "not implemented" in title), title
    base = Scene.load(tmp_path / "scene.toml").with_render(skipping="none", shading="shading on" in title)
    if title.startswith("glvol average"):
        expected = base.with_render(mode="average")
    else:  # iso at mid-range, the viewer's default surface
        lo, hi = base.volume.value_range
        expected = base.replace(isos=(IsoSurface(0.5 * (lo + hi)),)).with_render(mode="iso")
        assert f"iso {0.5 * (lo + hi):.4g}" in title
    compare(shot, expected_pixels(renderer, expected), output_dir)


@pytest.mark.gl
def test_progressive_quality_while_moving(display, tmp_path, renderer, output_dir):
    """A click two frames before the end (2/30 s < 0.2 s settle): the last frame is
    coarse, i.e. half the resolution and twice the step, stretched by the display pass."""
    events = [{"frame": 10, "type": "drag", "from": [10, 10], "to": [10, 10]}]  # a click, no motion
    shot, stdout = _view(display, tmp_path, events, frames=12)
    assert "(coarse)" in stdout.split("title: ", 1)[1]
    base = Scene.load(tmp_path / "scene.toml")
    coarse = renderer.render(base.with_render(width=24, height=20, step=1.0))[..., :3]
    # GL bilinear magnification x2 (clamp to edge): window pixel x samples
    # texel coordinate (x + 0.5) / 2 - 0.5, i.e. weights 3/4, 1/4 (exact).
    def stretch(image: np.ndarray, axis: int) -> np.ndarray:
        n = image.shape[axis]
        pos = (np.arange(2 * n) + 0.5) / 2 - 0.5
        i0 = np.clip(np.floor(pos).astype(int), 0, n - 1)
        i1 = np.clip(i0 + 1, 0, n - 1)
        w = (pos - np.floor(pos)).reshape([-1 if a == axis else 1 for a in range(image.ndim)])
        return np.take(image, i0, axis) * (1 - w) + np.take(image, i1, axis) * w

    stretched = stretch(stretch(coarse, 0), 1)
    expected = np.round(io.linear_to_srgb(stretched) * 255.0).astype(np.int32)
    compare(shot, expected, output_dir)


@pytest.mark.gl
def test_viewer_and_headless_renderer_share_a_process(display, tmp_path):
    """A window after (and beside) a headless EGL renderer, in one process.

    With a GLX window context this aborts the process under Mesa (X error
    BadAccess in glXMakeCurrent), so it runs in a subprocess: the viewer
    makes its window context with EGL.  The headless renderer must still
    render the same image afterwards, once its context is current again
    (``with r.ctx:`` — the window's context was current meanwhile).
    """
    (tmp_path / "scene.toml").write_text(SCENE)
    script = (
        "import numpy as np, glvol\n"
        "from glvol.viewer import Viewer\n"
        "scene = glvol.Scene.load('scene.toml')\n"
        "r = glvol.Renderer(); before = r.render(scene)\n"
        "v = Viewer(scene, scripted=True); v.loop(3); leaked = v.release()\n"
        "with r.ctx:\n    after = r.render(scene)\n"
        "r.release()\n"
        "print('leaked', leaked, 'same', bool(np.array_equal(before, after)))\n"
    )
    stdout = xvfb.run_on(display, tmp_path, ["-c", script])
    assert "leaked 0 same True" in stdout, stdout


@pytest.mark.gl
def test_a_still_jittered_view_refines_to_the_many_pass_render(display, tmp_path, renderer, output_dir):
    """Jitter on, no input: frame 0 is one pass, each later frame adds one; after
    PROGRESSIVE_PASSES passes the window shows exactly the ``samples = 8`` render."""
    from glvol.viewer import PROGRESSIVE_PASSES

    scene_text = SCENE.replace("step = 0.5\n", "step = 2.0\njitter = true\n")
    shot, stdout = _view(display, tmp_path, [], frames=PROGRESSIVE_PASSES + 3, scene_text=scene_text)
    assert f"pass {PROGRESSIVE_PASSES}/{PROGRESSIVE_PASSES}" in stdout, stdout
    base = Scene.load(tmp_path / "scene.toml")
    many = expected_pixels(renderer, base.with_render(samples=PROGRESSIVE_PASSES))
    one = expected_pixels(renderer, base)
    compare(shot, many, output_dir)
    assert np.abs(many - one).max() > 2 * WINDOW_TOLERANCE  # the refinement is visible, not a no-op


@pytest.mark.gl
def test_teach_mode_shows_the_lecture_figure_of_the_viewed_scene(display, tmp_path, renderer, output_dir):
    """F: the window shows glvol teach's ray-setup figure of this scene (drawn by the same code as
    ``glvol teach``); F steps on, V returns to the view."""
    require_module("matplotlib")
    from glvol import teach
    from glvol.viewer import figure_pixels

    events = [{"frame": 0, "type": "resize", "size": [320, 240]}, {"frame": 1, "type": "key", "key": "F"}]
    shot, stdout = _view(display, tmp_path, events, frames=3)
    assert "glvol teach ray-setup" in stdout.split("title: ", 1)[1], stdout
    base = Scene.load(tmp_path / "scene.toml")
    viewed = base.with_render(width=320, height=240)  # the viewer renders at its window's size
    module = teach.figure("ray-setup")
    fig = module.draw(module.compute(renderer, teach.scene_for("ray-setup", viewed, 128)))
    expected = figure_pixels(fig, 320, 240).astype(np.int32)
    assert shot.shape == expected.shape and expected.std() > 20  # a figure, not a blank window
    # sRGB decoded for the float texture and encoded again by the display pass: at most 1 level
    assert np.abs(shot - expected).max() <= 1
    # V: back to the live view
    events = [{"frame": 1, "type": "key", "key": "F"}, {"frame": 2, "type": "key", "key": "V"}]
    shot, _ = _view(display, tmp_path, events, frames=4)  # 48 x 40: the figure's centre, then the view
    compare(shot, expected_pixels(renderer, base), output_dir)


TF2D_SCENE = SCENE.replace(SCENE[SCENE.index("[transfer]"):SCENE.index("[render]")], """[transfer2d]
value_range = [0.0, 1.0]
gradient_range = [0.0, 0.2]
resolution = [64, 16]

[[transfer2d.widget]]
shape = "triangle"
value = 0.45
width = 0.5
gradient = [0.0, 0.2]
color = [1.0, 0.6, 0.2]
opacity = 0.5

""")


@pytest.mark.gl
def test_a_2d_tf_scene_takes_mode_and_preset_keys(display, tmp_path, renderer, output_dir):
    """[transfer2d]: a mode it does not support is refused and undone; T swaps it for a preset."""
    from glvol import presets

    events = [{"frame": 1, "type": "key", "key": "2"},   # mip: refused ([transfer2d] is dvr only), undone
              {"frame": 3, "type": "key", "key": "T"}]   # the first preset after the scene's own TF
    shot, stdout = _view(display, tmp_path, events, frames=12, scene_text=TF2D_SCENE)
    base = Scene.load(tmp_path / "scene.toml")
    assert base.transfer2d is not None
    expected = base.replace(transfer=presets.preset(presets.NAMES[0], base.volume), transfer2d=None)
    compare(shot, expected_pixels(renderer, expected), output_dir)
