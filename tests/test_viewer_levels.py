"""The viewer on a bricked, memory-mapped volume: a coarse level while the bricks stream in,
said in the title, then the full level (issue 16).  Real windows under Xvfb, as tests/test_viewer.py."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import levels
from glvol.scene import Scene
from glvol.viewer import STREAM_BRICKS, level_scene

from . import xvfb
from .helpers import require_module
from .xvfb import compare, expected_pixels, view

SCENE = """\
[volume]
path = "v.npy"

[transfer]
points = [[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.4, 1.0, 0.05], [0.7, 1.0, 0.6, 0.2, 0.3], [1.0, 1, 1, 1, 0.6]]

[render]
width = 48
height = 40
step = 0.5
brick_size = 8
{budget}

[camera]
eye = [0.0, 12.0, 60.0]
target = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov = 35.0
"""


@pytest.fixture(scope="module")
def display():
    """A private Xvfb server for this module's windows."""
    with xvfb.server() as name:
        yield name


def _title(stdout: str) -> str:
    return stdout.split("title: ", 1)[1].rsplit(", leaked", 1)[0]


@pytest.mark.gl
def test_first_frame_is_the_coarse_level_then_the_full_one(display, tmp_path, renderer, output_dir):
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(32))
    text = SCENE.format(budget="")
    (tmp_path / "scene.toml").write_text(text)
    scene = Scene.load(tmp_path / "scene.toml")
    assert isinstance(scene.volume, glvol.stores.LazyVolume)  # bricked: memory-mapped
    renderer.render(scene)
    occupied = renderer.last_bricks["occupied"]
    assert occupied > 2 * STREAM_BRICKS  # streaming takes several frames
    level = levels.preview_level(levels.levels(scene.volume), renderer.max_3d_texture_size)
    assert level.index == 1 and level.shape == (16, 16, 16)

    shot, stdout = view(display, tmp_path, [], frames=1, scene_text=text)
    assert "coarse level 1 (16x16x16), bricks streaming" in _title(stdout), stdout
    compare(shot, expected_pixels(renderer, level_scene(scene, level)), output_dir)

    frames = -(-occupied // STREAM_BRICKS) + 2  # every brick streamed, then the full level drawn
    shot, stdout = view(display, tmp_path, [], frames=frames, scene_text=text)
    assert "coarse level" not in _title(stdout), stdout
    compare(shot, expected_pixels(renderer, scene), output_dir)

    shot, stdout = view(display, tmp_path, [], frames=3, scene_text=text)  # still streaming: says how far
    assert f"bricks {2 * STREAM_BRICKS}/{occupied} resident" in _title(stdout), stdout
    compare(shot, expected_pixels(renderer, level_scene(scene, level)), output_dir)


@pytest.mark.gl
def test_a_budget_that_holds_fewer_bricks_streams_until_full(display, tmp_path, renderer, output_dir):
    """The budget holds 2 bricks of the many occupied: once 2 are resident the full level is drawn
    (its frames stream the rest through the cache), exactly."""
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(32))
    text = SCENE.format(budget='memory_budget = "40KiB"')  # 16^3 float32 texels = 16 KiB a brick: 2 slots
    shot, stdout = view(display, tmp_path, [], frames=3, scene_text=text)
    assert "coarse level" not in _title(stdout), stdout
    compare(shot, expected_pixels(renderer, Scene.load(tmp_path / "scene.toml")), output_dir)


@pytest.mark.gl
def test_a_budget_that_holds_no_brick_keeps_the_coarse_level_and_says_why(display, tmp_path, renderer,
                                                                         output_dir):
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(32))
    text = SCENE.format(budget='memory_budget = "1KiB"')
    shot, stdout = view(display, tmp_path, [], frames=3, scene_text=text)
    title = _title(stdout)
    assert "coarse level 1 (16x16x16), bricks not streamed" in title and "hold no brick" in title, title
    scene = Scene.load(tmp_path / "scene.toml")
    level = levels.preview_level(levels.levels(scene.volume), renderer.max_3d_texture_size)
    compare(shot, expected_pixels(renderer, level_scene(scene, level)), output_dir)


@pytest.mark.gl
def test_an_ome_zarr_pyramid_gives_the_coarse_level(display, tmp_path, renderer, output_dir):
    """The scene's store has a multiscales pyramid: its second dataset (not a downsampling of the
    first: a different volume, so that the window tells them apart) is what the first frame shows."""
    zarr = require_module("zarr")
    full = glvol.synthetic.blobs(32).astype(np.float32)
    own = glvol.synthetic.blobs(16, seed=3).astype(np.float32)
    root = zarr.open_group(str(tmp_path / "ome.zarr"), mode="w", zarr_format=2)
    root.create_array("0", shape=full.shape, chunks=(8, 8, 8), dtype="float32")[:] = full
    root.create_array("1", shape=own.shape, chunks=(8, 8, 8), dtype="float32")[:] = own
    root.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": n} for n in "zyx"], "datasets": [
        {"path": str(k), "coordinateTransformations": [{"type": "scale", "scale": [2.0 ** k] * 3}]} for k in (0, 1)]}]
    text = SCENE.format(budget="").replace('path = "v.npy"', 'path = "ome.zarr"')
    shot, stdout = view(display, tmp_path, [], frames=1, scene_text=text)
    assert "coarse level 1 (16x16x16), bricks streaming" in _title(stdout), stdout
    scene = Scene.load(tmp_path / "scene.toml")
    level = levels.levels(scene.volume, tmp_path / "ome.zarr")[1]
    assert level.origin == "pyramid"
    np.testing.assert_array_equal(np.asarray(level.volume.data[:]), own)
    expected = expected_pixels(renderer, level_scene(scene, level))
    compare(shot, expected, output_dir)
    built = expected_pixels(renderer, level_scene(scene, levels.levels(scene.volume)[1]))
    assert np.abs(expected - built).max() > 10  # the store's own level, not one built from level 0


@pytest.mark.gl
def test_the_coarse_texture_is_released_once_the_full_level_shows(display, tmp_path):
    """On the GPU the coarse level is a texture beside the bricks' budget only while it is shown."""
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(32))
    (tmp_path / "scene.toml").write_text(SCENE.format(budget=""))
    script = (
        "import glvol\n"
        "from glvol.viewer import Viewer\n"
        "v = Viewer(glvol.Scene.load('scene.toml'), scripted=True)\n"
        "v.loop(1); held = v.renderer.volume.texture is not None\n"
        "v.loop(16); print('coarse held', held, 'after', v.renderer.volume.texture is not None,\n"
        "                  'level', v.shown_level, 'leaked', v.release())\n"
    )
    stdout = xvfb.run_on(display, tmp_path, ["-c", script])
    assert "coarse held True after False level None leaked 0" in stdout, stdout


@pytest.mark.gl
def test_the_range_pass_runs_between_frames_and_says_how_far(display, tmp_path, renderer, output_dir):
    """A sparse store's range pass reads every stored chunk before any brick can be chosen; the
    viewer runs it a few reads per frame (SCRIPT_RANGE_STEPS in scripted runs, STREAM_SECONDS
    interactively) so the window keeps drawing the coarse level, and the title counts the pass.
    Once it ends the bricks stream as before and the full level is drawn, exactly."""
    zarr = require_module("zarr")
    data = glvol.synthetic.blobs(32).astype(np.float32)
    z = zarr.create_array(str(tmp_path / "s.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32",
                          fill_value=0.0)
    stored = 0
    for k, j, i in np.ndindex(4, 4, 4):  # a checkerboard of stored chunks: sparse (< half stored)
        if (k + j + i) % 2 == 0 and (k, j, i) != (0, 0, 0):
            box = np.s_[8 * k:8 * k + 8, 8 * j:8 * j + 8, 8 * i:8 * i + 8]
            z[box] = data[box]
            stored += 1
    text = SCENE.format(budget="").replace('path = "v.npy"', 'path = "s.zarr"')
    titles = []
    for frames in (2, 4):  # the first frame's title comes before any stream step
        shot, stdout = view(display, tmp_path, [], frames=frames, scene_text=text)
        titles.append(_title(stdout))
    scene = Scene.load(tmp_path / "scene.toml")
    level = levels.preview_level(levels.levels(scene.volume), renderer.max_3d_texture_size)
    compare(shot, expected_pixels(renderer, level_scene(scene, level)), output_dir)
    assert all("reading brick ranges " in t for t in titles), titles
    done = [int(t.split("reading brick ranges ")[1].split(" %")[0]) for t in titles]
    assert 0 < done[0] < done[1] < 100, titles
    assert all(f"coarse level {level.index}" in t for t in titles), titles
    shot, stdout = view(display, tmp_path, [], frames=40, scene_text=text)
    assert "coarse level" not in _title(stdout), stdout
    compare(shot, expected_pixels(renderer, scene), output_dir)
    assert stored == 31
