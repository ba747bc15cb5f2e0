"""Zarr stores by URL ([volume] url; glvol.stores.open_zarr through fsspec): a scene reads them
lazily, saves the URL back, and sort-last workers open the store themselves and read their own
chunks from it.

``file://`` and fsspec's in-process ``memory://`` filesystem in one process; across the 2 worker
processes (separate processes: ``memory://`` is per process) ``file://`` and ``http://`` from a
local server in this test process (fsspec's http backend, aiohttp: the ``zarr`` extra).
Images are compared with the single-process render of the same array held in memory (the
lazy volume reads the same values: equal within the bricked path's rounding, ``SORT_LAST``).
"""

from __future__ import annotations

import functools
import http.server
import threading

import numpy as np
import pytest

import glvol
from glvol import farm, io, sortlast, synthetic
from glvol.cli import main
from glvol.errors import GlvolError, SceneError, VolumeError
from glvol.stores import LazyVolume, is_url, open_zarr

from .conftest import get_renderer
from .helpers import require_module

SORT_LAST = 1e-5
CHUNK = 8
TF_POINTS = "[[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.5, 1.0, 0.1], [1.0, 1, 0.8, 0.3, 0.8]]"


def write_store(url_or_path: str) -> np.ndarray:
    zarr = require_module("zarr")
    data = synthetic.blobs(32).astype(np.float32)
    z = zarr.create_array(url_or_path, shape=data.shape, chunks=(CHUNK,) * 3, dtype="float32")
    z[:] = data
    return data


def scene_text(url: str, mode: str = "dvr") -> str:
    return (f'[volume]\nurl = "{url}"\nspacing = [1.0, 1.0, 1.25]\n[transfer]\npoints = {TF_POINTS}\n'
            f'[camera]\neye = [50, 20, 60]\n[render]\nwidth = 32\nheight = 28\nmode = "{mode}"\n'
            "termination = 1.0\n")


def in_memory(scene: glvol.Scene, data: np.ndarray) -> np.ndarray:
    renderer = get_renderer("egl")
    renderer.make_current()
    return renderer.render(scene.replace(volume=glvol.Volume(data, spacing=scene.volume.spacing)))


def test_is_url():
    assert is_url("file:///a/v.zarr") and is_url("memory://v.zarr") and is_url("s3+x.y://b/k")
    assert not is_url("/a/v.zarr") and not is_url("v.zarr") and not is_url("C:\\v.zarr") and not is_url(3)


@pytest.mark.parametrize("kind", ["file", "memory"])
def test_a_scene_reads_a_store_by_url_lazily_and_saves_the_url(tmp_path, kind):
    if kind == "file":
        data, url = write_store(str(tmp_path / "v.zarr")), (tmp_path / "v.zarr").as_uri()
    else:
        url = f"memory://glvol-test-{tmp_path.name}/v.zarr"
        data = write_store(url)
    (tmp_path / "s.toml").write_text(scene_text(url))
    scene = glvol.Scene.load(tmp_path / "s.toml")
    assert isinstance(scene.volume, LazyVolume) and scene.volume.name == url and scene.source.url == url
    assert scene.volume.shape == data.shape and scene.volume.spacing == (1.0, 1.0, 1.25)
    np.testing.assert_array_equal(np.asarray(scene.volume.data[3:5, 7, 9:12]), data[3:5, 7, 9:12])
    saved = glvol.Scene.load(scene.save(tmp_path / "t.toml"))
    assert saved.source.url == url and saved.volume.spacing == scene.volume.spacing
    assert f'url = "{url}"' in (tmp_path / "t.toml").read_text()
    renderer = get_renderer("egl")
    renderer.make_current()
    np.testing.assert_array_equal(renderer.render(saved), renderer.render(scene))  # the same store, the same image
    np.testing.assert_allclose(renderer.render(scene), in_memory(scene, data), rtol=0, atol=0)
    array, spacing = open_zarr(url)  # the API: the array, lazily, and the store's spacing (none here)
    assert tuple(array.shape) == data.shape and spacing is None
    got, _ = io.read_volume(url)
    np.testing.assert_array_equal(np.asarray(got[0:2]), data[0:2])


@pytest.mark.parametrize("url,words", [
    ("file:///nonexistent-glvol/v.zarr", "not a readable zarr store"),
    ("memory://glvol-nothing-here/v.zarr", "not a readable zarr store"),
    ("nosuchscheme://x/v.zarr", "fsspec cannot open nosuchscheme:// URLs")])
def test_a_bad_url_is_one_line_naming_it(tmp_path, capsys, url, words):
    (tmp_path / "s.toml").write_text(scene_text(url))
    with pytest.raises(VolumeError, match=words) as info:
        glvol.Scene.load(tmp_path / "s.toml")
    assert f"{url}: " in str(info.value) and "\n" not in str(info.value)
    out = tmp_path / "o.png"
    assert main(["render", str(tmp_path / "s.toml"), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("glvol: error:") and url in err[0] and words in err[0], err
    assert not out.exists()


def test_url_keys_are_checked(tmp_path):
    write_store(str(tmp_path / "v.zarr"))
    url = (tmp_path / "v.zarr").as_uri()
    cases = {'[volume]\nurl = "v.zarr"\n': "expected a URL",
             f'[volume]\npath = "{url}"\n': r"is a URL; give it as \[volume\] url",
             f'[volume]\nurl = "{url}"\npath = "v.zarr"\n': r"\(or paths, a time series; or url",
             f'[volume]\nurl = "{url}"\nshape = [1, 2, 3]\n': "shape"}
    for text, words in cases.items():
        (tmp_path / "s.toml").write_text(text)
        with pytest.raises(GlvolError, match=words) as info:
            glvol.Scene.load(tmp_path / "s.toml")
        assert "\n" not in str(info.value) and isinstance(info.value, (SceneError, VolumeError))


# ----------------------------------------------------------------- sort-last: workers open the URL


class _LoggingHandler(http.server.SimpleHTTPRequestHandler):
    requests: list[str] = []

    def do_GET(self) -> None:  # noqa: N802 - the base class's name
        type(self).requests.append(self.path)
        super().do_GET()

    def log_message(self, *args) -> None:  # quiet
        pass


@pytest.fixture
def http_store(tmp_path):
    """A zarr store served over HTTP from this process; yields (url, data, the paths requested)."""
    require_module("aiohttp")
    data = write_store(str(tmp_path / "v.zarr"))
    handler = type("Handler", (_LoggingHandler,), {"requests": []})
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/v.zarr", data, handler.requests
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


def _chunk_requests(paths: list[str]) -> set[str]:
    return {p for p in paths if "/c/" in p}  # zarr v3 chunk keys: v.zarr/c/k/j/i


@pytest.fixture
def client(farm_client):
    farm_client.wait_for_workers(2, timeout=60)
    return farm_client


@pytest.mark.parametrize("kind", ["file", "http"])
def test_sort_last_workers_open_the_url_themselves(client, tmp_path, request, kind):
    """The region tasks carry the URL, not the volume: each worker opens the store and reads its
    region's chunks from it (the driver reads none); the composite equals the single-process
    render of the same array; mip's depth too."""
    if kind == "http":
        url, data, requested = request.getfixturevalue("http_store")
    else:
        data, url, requested = write_store(str(tmp_path / "v.zarr")), (tmp_path / "v.zarr").as_uri(), None
    (tmp_path / "s.toml").write_text(scene_text(url, mode="mip"))
    scene = glvol.Scene.load(tmp_path / "s.toml").with_render(brick_size=14)
    key = farm.volume_key(scene)
    assert key is not None and key.kind == "url" and key.path == url
    if requested is not None:
        assert _chunk_requests(requested) == set()  # loading the scene read metadata only
    result = sortlast.render(scene, client=client, depth=True)
    renderer = get_renderer("egl")
    renderer.make_current()
    color, depth = renderer.render(scene.replace(volume=glvol.Volume(data, spacing=scene.volume.spacing)),
                                   depth=True)
    np.testing.assert_allclose(result.color, color, rtol=0, atol=SORT_LAST)
    np.testing.assert_array_equal(result.depth, depth)
    assert float(color[..., 3].max()) > 0.1 and len({t["pid"] for t in result.tasks.values()}) == 2

    def opened(dask_worker):
        plugin = dask_worker.plugins[farm.PLUGIN_NAME]
        return [v.name for v in plugin._volumes.values() if isinstance(v, LazyVolume)]

    assert all(url in names for names in client.run(opened).values())
    if requested is not None:
        assert _chunk_requests(requested)  # the workers read their chunks over HTTP


def test_a_region_reads_only_its_chunks_over_http(http_store):
    """What a worker does with its region (Region.value_ranges, then the occupied bricks' blocks),
    here in this process so that the server's log is this region's: every chunk requested lies
    within the region's voxel box grown by the one-voxel apron, and not every chunk is."""
    url, data, requested = http_store
    array, _ = open_zarr(url)
    volume = LazyVolume(array, name=url)
    scene = glvol.Scene(volume=volume, transfer=glvol.TransferFunction(((0.0, 0, 0, 0, 0), (1.0, 1, 1, 1, 1))),
                        render=glvol.RenderSettings(width=16, height=16, brick_size=14))
    _, _, grid, tree = sortlast.prepare(scene, 2)
    region = tree.low.box
    requested.clear()
    lo, hi = region.value_ranges(volume.data, grid, volume.storage.scale, volume.storage.offset)
    mask = region.mask(grid)
    assert np.all(hi[mask] >= lo[mask])
    chunks = {tuple(int(c) for c in p.rsplit("/c/", 1)[1].split("/")) for p in _chunk_requests(requested)}
    (x0, x1), (y0, y1), (z0, z1) = region.voxel_box(grid)
    n = 32
    allowed = {(k, j, i) for k in range(max(0, z0 - 1) // CHUNK, -(-min(n, z1 + 1) // CHUNK))
               for j in range(max(0, y0 - 1) // CHUNK, -(-min(n, y1 + 1) // CHUNK))
               for i in range(max(0, x0 - 1) // CHUNK, -(-min(n, x1 + 1) // CHUNK))}
    assert chunks and chunks <= allowed and len(chunks) < (n // CHUNK) ** 3, (sorted(chunks), sorted(allowed))
