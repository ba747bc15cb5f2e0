"""Time series: a 4-D .npy / NIfTI or a list of files, [volume] time = k, glvol animate --time,
and a renderer that re-uploads only the volume when the step changes."""

from __future__ import annotations

import re

import numpy as np
import pytest

from glvol import animate, cli, io
from glvol.errors import GlvolError, SceneError, VolumeError
from glvol.scene import Scene

from .helpers import require_module

STEPS = 4
SCENE = """
[volume]
{volume}
[transfer]
points = [[0.0, 0, 0, 0, 0], [0.5, 0.2, 0.5, 1.0, 0.2], [1.0, 1, 0.8, 0.6, 0.8]]
[render]
width = 24
height = 20
skipping = "none"
[camera]
eye = [0, 0, 50]
"""


def series() -> np.ndarray:
    """(t, z, y, x): a blob moving along x, one voxel per step, a different dtype-exact field each step."""
    z, y, x = np.mgrid[0:10, 0:12, 0:14].astype(np.float64)
    return np.stack([np.exp(-((x - 4 - 2 * t) ** 2 + (y - 6) ** 2 + (z - 5) ** 2) / 6) for t in range(STEPS)]
                    ).astype(np.float32)


def write_scene(tmp_path, volume: str) -> Scene:
    (tmp_path / "s.toml").write_text(SCENE.format(volume=volume))
    return Scene.load(tmp_path / "s.toml")


def test_a_4d_npy_step_is_the_array_at_that_time(tmp_path):
    data = series()
    np.save(tmp_path / "series.npy", data)
    for k in (0, 2, 3):
        scene = write_scene(tmp_path, f'path = "series.npy"\ntime = {k}')
        np.testing.assert_array_equal(scene.volume.data, data[k])
        assert (scene.source.time, scene.source.steps) == (k, STEPS)


def test_a_list_of_files_step_is_that_file(tmp_path):
    data = series()
    for k in range(STEPS):
        np.save(tmp_path / f"t{k}.npy", data[k])
    scene = write_scene(tmp_path, 'paths = ["t0.npy", "t1.npy", "t2.npy", "t3.npy"]\ntime = 2')
    np.testing.assert_array_equal(scene.volume.data, data[2])
    assert scene.source.steps == STEPS
    np.testing.assert_array_equal(scene.at_time(3).volume.data, data[3])


def test_a_4d_nifti_step_is_oriented_as_a_3d_nifti_of_it(tmp_path):
    nibabel = require_module("nibabel")
    data = series()
    affine = np.diag([-0.5, 0.75, 1.25, 1.0])  # x flipped: the step must be flipped as a 3-D file is
    ijkt = data.transpose(3, 2, 1, 0)  # (t, z, y, x) -> (i, j, k, t)
    nibabel.save(nibabel.Nifti1Image(ijkt, affine), tmp_path / "series.nii.gz")
    nibabel.save(nibabel.Nifti1Image(np.ascontiguousarray(ijkt[..., 2]), affine), tmp_path / "step2.nii.gz")
    assert io.time_steps(tmp_path / "series.nii.gz") == STEPS
    assert io.time_steps(tmp_path / "step2.nii.gz") is None
    step = write_scene(tmp_path, 'path = "series.nii.gz"\ntime = 2')
    single = write_scene(tmp_path, 'path = "step2.nii.gz"')
    np.testing.assert_array_equal(step.volume.data, single.volume.data)
    assert step.volume.spacing == single.volume.spacing == (0.5, 0.75, 1.25)
    np.testing.assert_array_equal(step.volume.data, data[2][:, :, ::-1])
    with pytest.raises(SceneError, match=re.escape("time = 4: series.nii.gz has 4 time steps (0..3)")):
        write_scene(tmp_path, 'path = "series.nii.gz"\ntime = 4')


@pytest.mark.parametrize(("volume", "message"), [
    ('path = "series.npy"\ntime = 4', "[volume] time = 4: series.npy has 4 time steps (0..3)"),
    ('path = "series.npy"\ntime = -1', "[volume] time = -1: series.npy has 4 time steps (0..3)"),
    ('path = "series.npy"', "[volume] time: series.npy is a time series of 4 steps; set time = 0..3"),
    ('path = "t0.npy"\ntime = 0', "[volume] time: t0.npy is not a time series"),
    ('paths = ["t0.npy", "t1.npy"]', "[volume] time: required with paths (a series of 2 steps: 0..1)"),
    ('paths = ["t0.npy", "t1.npy"]\ntime = 2', "[volume] time = 2: the series has 2 steps (0..1)"),
    ('paths = ["t0.npy", "gone.npy"]\ntime = 1', "[volume] paths[1]: file not found"),
    ('paths = []\ntime = 0', "[volume] paths: expected a non-empty list"),
    ('paths = ["t0.npy"]\npath = "t0.npy"\ntime = 0', "exactly one of path or synthetic (or paths"),
    ('synthetic = "blobs"\ntime = 0', "unknown key 'time'"),
])
def test_bad_time_keys_are_one_line_errors(tmp_path, volume, message):
    np.save(tmp_path / "series.npy", series())
    np.save(tmp_path / "t0.npy", series()[0])
    np.save(tmp_path / "t1.npy", series()[1])
    with pytest.raises(SceneError, match=re.escape(message)) as info:
        write_scene(tmp_path, volume)
    assert "\n" not in str(info.value)


def test_sizes_are_checked_before_a_step_is_read(tmp_path):
    # a header declaring 2 steps of 2^40 voxels, on a file of a few bytes: refused from the header
    header = {"descr": "<f4", "fortran_order": False, "shape": (2, 1024, 1024, 1024 * 1024)}
    with open(tmp_path / "huge.npy", "wb") as fh:
        np.lib.format.write_array_header_2_0(fh, header)
        fh.write(b"\0" * 64)
    with pytest.raises(VolumeError, match="more than half the memory"):
        write_scene(tmp_path, 'path = "huge.npy"\ntime = 1')
    # a series whose last steps are missing from the file
    data = series()
    np.save(tmp_path / "cut.npy", data)
    raw = (tmp_path / "cut.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(raw[: len(raw) - data[0].nbytes])
    with pytest.raises(VolumeError, match="truncated .npy"):
        write_scene(tmp_path, 'path = "cut.npy"\ntime = 0')


def test_time_round_trips_through_save(tmp_path):
    data = series()
    np.save(tmp_path / "series.npy", data)
    for k in range(STEPS):
        np.save(tmp_path / f"t{k}.npy", data[k])
    (tmp_path / "sub").mkdir()
    for volume in ('path = "series.npy"\ntime = 3', 'paths = ["t0.npy", "t1.npy", "t2.npy", "t3.npy"]\ntime = 1'):
        scene = write_scene(tmp_path, volume)
        saved = scene.save(tmp_path / "sub" / "again.toml")
        text = saved.read_text()
        assert f"time = {scene.source.time}" in text and "../" in text
        again = Scene.load(saved)
        np.testing.assert_array_equal(again.volume.data, scene.volume.data)
        assert (again.source.paths is None) == (scene.source.paths is None)
        assert again.source.steps == STEPS


# ------------------------------------------------------------------ animate --time and what the renderer swaps

@pytest.mark.gl
def test_an_animation_of_n_steps_equals_n_single_renders(tmp_path, renderer):
    np.save(tmp_path / "series.npy", series())
    scene = write_scene(tmp_path, 'path = "series.npy"\ntime = 0')
    (tmp_path / "frames").mkdir()
    assert cli.main(["animate", str(tmp_path / "s.toml"), "--time", "-o", str(tmp_path / "frames" / "%02d.png")]) == 0
    files = sorted((tmp_path / "frames").iterdir())
    assert [f.name for f in files] == [f"{k:02d}.png" for k in range(STEPS)]
    previous = None
    for k, f in enumerate(files):
        single = write_scene(tmp_path, f'path = "series.npy"\ntime = {k}')
        expected = io.to_png_pixels(renderer.render(single))
        written = np.round(io.read_image(f) * 255).astype(np.uint8)
        np.testing.assert_array_equal(written, expected)
        assert previous is None or not np.array_equal(written, previous)  # the blob moved
        previous = written
    assert len(animate.time_scenes(scene)) == STEPS


@pytest.mark.gl
def test_stepping_through_time_uploads_only_the_volume(tmp_path, renderer):
    np.save(tmp_path / "series.npy", series())
    scene = write_scene(tmp_path, 'path = "series.npy"\ntime = 0')
    renderer.render(scene)  # programs, TF table, targets made
    uploads, builds, programs = renderer.volume.uploads, renderer.transfer.builds, renderer.program_count
    texture, table = renderer.volume.texture, renderer.transfer.texture
    steps = animate.time_scenes(scene)
    frames = list(animate.render_animation(steps, renderer))
    # step 0 was resident already: one upload for each of the other steps, nothing else rebuilt
    assert renderer.volume.uploads - uploads == STEPS - 1
    assert renderer.transfer.builds == builds and renderer.program_count == programs
    assert renderer.volume.texture is texture and renderer.transfer.texture is table  # written in place
    last = steps[STEPS - 1]  # the sequence keeps the step it read last: the same volume
    renderer.render(last)
    assert renderer.volume.uploads - uploads == STEPS - 1  # the same step again: no upload
    renderer.render(steps[0])  # back to step 0: read again, uploaded again
    assert renderer.volume.uploads - uploads == STEPS
    assert len(frames) == STEPS


def test_animate_time_refuses_a_volume_without_time_steps(tmp_path, capsys):
    np.save(tmp_path / "v.npy", series()[0])
    write_scene(tmp_path, 'path = "v.npy"')
    code = cli.main(["animate", str(tmp_path / "s.toml"), "--time", "-o", str(tmp_path / "%02d.png")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err[-1].startswith("glvol: error:") and "not a time series" in err[-1]
    with pytest.raises(GlvolError, match="not a time series"):
        Scene.load(tmp_path / "s.toml").at_time(0)
