"""Frame farm on Dask distributed (glvol.farm): one local cluster of 2 worker processes.

Every output is compared exactly with the single-process render of the same
scene (same code, same device: the farm must reproduce it bit for bit), and
the frames of a batch differ from each other, so a frame written under
another frame's name fails too.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol import egl_devices, farm, image_files, io, synthetic
from glvol.cli import main

from .conftest import get_renderer
from .helpers import HeldChunkServer, require_module

pytestmark = pytest.mark.gl

TF = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.05), (1.0, 1.0, 0.8, 0.3, 0.6)))


@pytest.fixture
def client(farm_client):
    farm_client.wait_for_workers(2, timeout=60)
    return farm_client


def turntable(volume: glvol.Volume, frames: int, source=None) -> list[glvol.Scene]:
    base = glvol.Scene(volume=volume, transfer=TF, source=source,
                       render=glvol.RenderSettings(width=32, height=32, step=0.5))
    radius = 3.0 * float(max(volume.extent))
    return [base.replace(camera=glvol.Camera(
        eye=(radius * math.sin(2 * math.pi * i / frames), 0.3 * radius, radius * math.cos(2 * math.pi * i / frames)),
        target=(0, 0, 0), fov=30.0)) for i in range(frames)]


def file_scene(tmp_path: Path, size: int = 20) -> glvol.Scene:
    """A scene file whose volume is a .npy file (the worker reads the file itself)."""
    np.save(tmp_path / "vol.npy", synthetic.blobs(size))
    (tmp_path / "base.toml").write_text(
        '[volume]\npath = "vol.npy"\n[transfer]\npoints = [[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.5, 1.0, 0.05], '
        '[1.0, 1.0, 0.8, 0.3, 0.6]]\n[render]\nwidth = 32\nheight = 32\n'
    )
    return glvol.Scene.load(tmp_path / "base.toml")


def single_process(scenes: list[glvol.Scene]) -> list[np.ndarray]:
    renderer = get_renderer("egl")
    renderer.make_current()
    return [renderer.render(s) for s in scenes]


def assert_outputs_equal(outputs: list[Path], expected: list[np.ndarray]) -> None:
    for path, want in zip(outputs, expected, strict=True):
        got = io.read_image(path)
        assert got.shape == want.shape, path
        np.testing.assert_array_equal(got, want, err_msg=str(path))
    # a frame swapped with another would pass only if the frames were alike
    assert all(not np.array_equal(expected[0], e) for e in expected[1:])


def test_batch_equals_single_process_and_loads_each_volume_once_per_worker(client, tmp_path):
    loaded = file_scene(tmp_path)
    in_memory = glvol.Volume(synthetic.blobs(18), spacing=(1.0, 1.0, 1.5))
    scenes = turntable(loaded.volume, 10, source=loaded.source) + turntable(in_memory, 6)
    outputs = [tmp_path / f"f{i:03d}.exr" for i in range(len(scenes))]
    result = farm.render_scenes(scenes, outputs, client=client)
    assert result.rendered == list(range(len(scenes))) and result.skipped == []
    assert_outputs_equal(outputs, single_process(scenes))
    assert sorted(p.name for p in tmp_path.glob("*.exr")) == [p.name for p in outputs]
    assert len({info["pid"] for info in result.tasks.values()}) == 2  # both workers took frames
    # each worker's cache count grows by at most one per distinct volume over the batch
    for pid in {info["pid"] for info in result.tasks.values()}:
        counts = [result.tasks[i]["uploads"] for i in sorted(result.tasks) if result.tasks[i]["pid"] == pid]
        assert counts == sorted(counts) and counts[-1] - counts[0] <= 1, counts


def test_resume_renders_only_missing_frames(client, tmp_path, capsys):
    scenes = turntable(glvol.Volume(synthetic.sphere(16)), 6)
    outputs = [tmp_path / f"t{i}.png" for i in range(6)]
    farm.render_scenes(scenes, outputs, client=client)
    mtimes = {p: p.stat().st_mtime_ns for p in outputs}
    outputs[2].unlink()
    outputs[4].write_bytes(b"not an image")  # an incomplete file is no reason to skip
    result = farm.render_scenes(scenes, outputs, client=client, resume=True)
    assert result.rendered == [2, 4] and result.skipped == [0, 1, 3, 5]
    assert capsys.readouterr().err == ""  # the progress bar stays quiet when stderr is not a terminal
    assert all(outputs[i].stat().st_mtime_ns == mtimes[outputs[i]] for i in (0, 1, 3, 5))
    expected = single_process(scenes)
    for i in (2, 4):
        got = np.round(io.read_image(outputs[i]) * 255).astype(np.uint8)  # PNG: 8-bit sRGB
        np.testing.assert_array_equal(got, io.to_png_pixels(expected[i]))


def test_killed_worker_loses_and_duplicates_no_frame(client, tmp_path):
    """A worker killed mid-frame: its frames are re-run elsewhere, none lost or written twice,
    every output equal to the single-process render.

    The kill is made deterministic: the first frames read their volume (a zarr store by URL)
    from a server in this process that holds every chunk request until the worker is killed,
    so the worker killed is provably inside a frame (a kill chosen when a frame finishes, as
    before, found no busy worker when the driver lagged its workers: 24 small frames can all
    finish first).  The other frames use a volume built in code (scattered once per batch: a
    copy outlives the killed worker)."""
    require_module("aiohttp")
    zarr = require_module("zarr")
    data = synthetic.blobs(24).astype(np.float32)
    zarr.create_array(str(tmp_path / "store" / "v.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32")[:] = data
    out = tmp_path / "out"
    out.mkdir()
    with HeldChunkServer(tmp_path / "store") as server:
        (tmp_path / "u.toml").write_text(f'[volume]\nurl = "{server.url("v.zarr")}"\n'
                                         '[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n')
        by_url = glvol.Scene.load(tmp_path / "u.toml")
        gated = turntable(by_url.volume, 24, source=by_url.source)[:4]  # the first frames submitted
        scenes = gated + turntable(glvol.Volume(data), 24)[4:]
        outputs = [out / f"k{i:02d}.exr" for i in range(len(scenes))]
        frames: set[int] = set()

        def held_frames(addr: str) -> None:
            frames.update(int(str(k).split("-")[2]) for k in client.processing()[addr])

        result, pid = server.kill_holder_during(client, lambda: farm.render_scenes(scenes, outputs, client=client),
                                                held_frames)
        expected = single_process(scenes)  # (the store is read through the server)
    assert frames & set(range(4))  # held inside a frame that reads the store (and any queued behind it)
    assert result.rendered == list(range(len(scenes)))
    assert all(result.tasks[i]["pid"] != pid for i in frames)  # rendered again by another process
    assert sorted(p.name for p in out.iterdir()) == [p.name for p in outputs]  # no temp file left
    assert_outputs_equal(outputs, expected)
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next tests


def test_bad_frame_fails_the_batch_with_its_one_line_error(client, tmp_path, capsys):
    good = tmp_path / "good.toml"
    good.write_text('[volume]\nsynthetic = "sphere"\nsize = 8\n'
                    '[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n[render]\nwidth = 32\nheight = 32\n')
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace('synthetic = "sphere"\nsize = 8', 'path = "missing.npy"'))
    with pytest.raises(glvol.VolumeError) as info:
        farm.render_files([good, bad], [tmp_path / "good.png", tmp_path / "bad.png"], client=client)
    message = str(info.value)
    assert message.startswith(f"{bad}: ") and "missing.npy" in message and "\n" not in message
    assert not (tmp_path / "bad.png").exists()
    # the CLI on the same cluster (--scheduler): one line, exit 2
    address = client.scheduler.address
    code = main(["render-many", str(good), str(bad), "--out", str(tmp_path / "out"), "--scheduler", address])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(f"glvol: error: {bad}: "), err
    code = main(["render-many", str(good), "--out", str(tmp_path / "out"), "--scheduler", address, "--format", "exr"])
    assert code == 0
    np.testing.assert_array_equal(io.read_image(tmp_path / "out" / "good.exr"),
                                  single_process([glvol.Scene.load(good)])[0])
    # the CLI's client leaves the workers' plugin (and its warm renderer) to the cluster
    assert all(client.run(lambda dask_worker: farm.PLUGIN_NAME in dask_worker.plugins).values())


def test_cli_refuses_same_stem_and_both_cluster_flags(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for d in ("a", "b"):
        (tmp_path / d / "s.toml").write_text("")
    code = main(["render-many", str(tmp_path / "a" / "s.toml"), str(tmp_path / "b" / "s.toml"), "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "both would write s.png" in err[0]
    code = main(["render-many", str(tmp_path / "a" / "s.toml"), "--out", str(tmp_path), "--workers", "2",
                 "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "not both" in err[0]


def test_egl_device_enumeration_and_selection():
    devices = egl_devices.query_devices()
    assert devices and [d.index for d in devices] == list(range(len(devices)))
    scene = turntable(glvol.Volume(synthetic.blobs(16)), 3)[1]
    expected = single_process([scene])[0]
    with egl_devices.create_device_context(0) as context, glvol.Renderer(ctx=context.ctx) as renderer:
        np.testing.assert_array_equal(renderer.render(scene), expected)
    with pytest.raises(glvol.ContextError) as info:
        egl_devices.create_device_context(len(devices))
    assert f"device {len(devices)} does not exist" in str(info.value) and "\n" not in str(info.value)


def test_worker_device_choice(monkeypatch):
    from types import SimpleNamespace

    gpus = [egl_devices.EglDevice(index=2, extensions=("EGL_NV_device_cuda",), drm_path=None, cuda_ordinal=0,
                                  renderer=None),
            egl_devices.EglDevice(index=0, extensions=("EGL_NV_device_cuda",), drm_path=None, cuda_ordinal=1,
                                  renderer=None)]
    monkeypatch.setattr(egl_devices, "hardware_devices", lambda devices=None: gpus)
    monkeypatch.delenv(farm.DEVICE_ENV, raising=False)
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES", raising=False)
    plugin = farm.RendererPlugin(devices="auto")
    plugin._worker = SimpleNamespace(name=1)
    assert plugin._choose_device() == 0  # worker 1 -> second GPU in CUDA order (EGL index 0)
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1")
    assert plugin._choose_device() == 2  # its first visible CUDA device, matched by EGL_CUDA_DEVICE_NV
    monkeypatch.setenv(farm.DEVICE_ENV, "5")
    assert plugin._choose_device() == 5
    monkeypatch.setattr(egl_devices, "hardware_devices", lambda devices=None: gpus[:1])
    monkeypatch.delenv(farm.DEVICE_ENV)
    assert plugin._choose_device() is None  # one GPU: EGL's default device
    plugin = farm.RendererPlugin(devices=[3, 4])
    plugin._worker = SimpleNamespace(name=5)
    assert plugin._choose_device() == 4


def test_plugin_renders_on_a_chosen_egl_device():
    from types import SimpleNamespace

    scene = turntable(glvol.Volume(synthetic.blobs(16)), 4)[2]
    plugin = farm.RendererPlugin(devices=[0])
    plugin._worker = SimpleNamespace(name=0)
    try:
        got = plugin.renderer().render(scene)
        assert plugin.device == 0 and plugin._context is not None
    finally:
        plugin._release()
    np.testing.assert_array_equal(got, single_process([scene])[0])


def test_bench_turntable_orbit_and_quick_run(tmp_path):
    from glvol.bench.farm import orbit

    eye = np.array([3.0, 2.0, 0.0])
    np.testing.assert_allclose(orbit(eye, np.zeros(3), np.array([0.0, 1.0, 0.0]), math.pi / 2), [0, 2, -3], atol=1e-12)
    target = np.array([1.0, -1.0, 2.0])
    quarter = orbit(eye, target, np.array([0.0, 0.0, 2.0]), math.pi / 2)  # about +z through target
    np.testing.assert_allclose(quarter, [-2.0, 1.0, 0.0], atol=1e-12)  # (2, 3, -2) -> (-3, 2, -2) from target
    import csv

    assert main(["bench", "farm", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "farm.csv")))
    assert [r["workers"] for r in rows] == ["in-process", "1", "2"]
    assert all(float(r["frames_per_s"]) > 0 and r["frames"] == "16" for r in rows)
    assert float(rows[2]["volume_bytes_per_frame"]) == 2 * float(rows[1]["volume_bytes_per_frame"]) > 0
    # bench farm ends with the sort-last tables (glvol bench farm-sortlast)
    assert len(list(csv.DictReader(open(tmp_path / "farm_composite.csv")))) == 2 * 3  # quick: 64^2; 2, 4 tiles; 3 modes
    frames = list(csv.DictReader(open(tmp_path / "farm_sortlast.csv")))
    assert len(frames) == 4 and all(float(r["max_diff"]) <= 1e-5 for r in frames)


def test_scene_files_sharing_a_volume_file_share_its_upload(client, tmp_path):
    base = file_scene(tmp_path, size=22)
    files, scenes = [], []
    for i, scene in enumerate(turntable(base.volume, 6, source=base.source)):
        files.append(scene.save(tmp_path / f"view{i}.toml"))
        scenes.append(glvol.Scene.load(files[-1]))
    outputs = farm.outputs_for(files, tmp_path / "out", "exr")
    (tmp_path / "out").mkdir()
    result = farm.render_files(files, outputs, client=client)
    assert_outputs_equal(outputs, single_process(scenes))
    for pid in {info["pid"] for info in result.tasks.values()}:
        counts = [result.tasks[i]["uploads"] for i in sorted(result.tasks) if result.tasks[i]["pid"] == pid]
        assert counts[-1] - counts[0] <= 1, counts  # one cached volume object per worker for the 6 files


def test_stale_temporaries_of_the_batch_are_removed(tmp_path):
    import time

    since = time.time()
    fresh = tmp_path / f"{image_files.TEMP_PREFIX}abcdefgh.exr"  # what a worker killed mid-write leaves
    old = tmp_path / f"{image_files.TEMP_PREFIX}ijklmnop.exr"  # older than the batch: not ours
    other = tmp_path / f"{image_files.TEMP_PREFIX}qrstuvwx.png"  # another suffix than the batch writes
    for path in (fresh, old, other):
        path.write_bytes(b"x")
    os.utime(old, (since - 3600, since - 3600))
    farm._remove_stale_temps([tmp_path / "f0.exr", tmp_path / "f1.exr"], since)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([old.name, other.name])


def test_animate_on_workers_writes_the_single_process_frames(client, tmp_path):
    """glvol animate --scheduler: numbered frames equal the in-process animation, byte for byte."""
    scene_file = tmp_path / "turn.toml"
    scene_file.write_text('[volume]\nsynthetic = "blobs"\nsize = 16\n[transfer]\n'
                          'points = [[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.5, 1.0, 0.05], [1.0, 1.0, 0.8, 0.3, 0.6]]\n'
                          '[render]\nwidth = 32\nheight = 24\n')
    (tmp_path / "farm").mkdir()
    (tmp_path / "local").mkdir()
    address = client.scheduler.address
    assert main(["animate", str(scene_file), "--turntable", "5", "-o", str(tmp_path / "farm" / "%03d.png"),
                 "--scheduler", address]) == 0
    # the in-process path in a subprocess: a second Renderer here would take the session's context away
    run = subprocess.run([sys.executable, "-m", "glvol.cli", "animate", str(scene_file), "--turntable", "5",
                          "-o", str(tmp_path / "local" / "%03d.png")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    for i in range(5):
        assert (tmp_path / "farm" / f"{i:03d}.png").read_bytes() == (tmp_path / "local" / f"{i:03d}.png").read_bytes()
    assert main(["animate", str(scene_file), "--turntable", "5", "-o", str(tmp_path / "x.gif"), "--resume"]) == 2
