"""glvol.levels: coarser levels of a volume (built by 2x downsampling, or an OME-Zarr pyramid),
each covering the full volume's world box (issue 16, multiresolution)."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import levels
from glvol.stores import LazyVolume, open_npy

from .helpers import TOLERANCE, blob_scene, require_module


def _halve_by_hand(a: np.ndarray) -> np.ndarray:
    """The closed form: pad odd axes with their last plane, average 2x2x2 blocks."""
    a = np.pad(a.astype(np.float64), [(0, n % 2) for n in a.shape], mode="edge")
    nz, ny, nx = a.shape
    return a.reshape(nz // 2, 2, ny // 2, 2, nx // 2, 2).mean(axis=(1, 3, 5))


@pytest.mark.parametrize("shape", [(8, 8, 8), (7, 10, 5), (13, 1, 6)])
def test_halving_is_the_mean_of_2x2x2_blocks(shape):
    a = np.random.default_rng(1).random(shape)
    # the same mean, summed in another order: float64 rounding of 8 terms in [0, 1)
    np.testing.assert_allclose(levels.halve(a), _halve_by_hand(a), rtol=0, atol=1e-15)


@pytest.mark.parametrize("dtype", ["float32", "uint16"])
def test_downsample_slab_by_slab_equals_the_whole_array(tmp_path, dtype):
    """A memory-mapped volume downsampled two levels in slabs of a few planes (bounded memory)
    equals two halvings of the whole array in memory; integers rounded to the nearest."""
    rng = np.random.default_rng(2)
    data = (rng.random((21, 18, 11)) * (1000 if dtype == "uint16" else 1)).astype(dtype)
    np.save(tmp_path / "v.npy", data)
    mapped = open_npy(tmp_path / "v.npy")
    expected = _halve_by_hand(_halve_by_hand(data))
    if dtype == "uint16":
        expected = np.rint(expected)
    small = levels.downsample(mapped, 2, slab_bytes=18 * 11 * 2 * 4)  # one output plane per slab
    assert small.shape == levels.level_shape(data.shape, 2) == (6, 5, 3) and small.dtype == data.dtype
    np.testing.assert_allclose(small, expected.astype(dtype), rtol=0, atol=1e-6)
    np.testing.assert_array_equal(small, levels.downsample(mapped, 2))


def test_levels_cover_the_same_world_box():
    volume = glvol.Volume(glvol.synthetic.blobs(20)[:, :15, :9].copy(), (0.5, 1.0, 2.0))
    found = levels.levels(volume)
    assert [lv.shape for lv in found] == [(20, 15, 9), (10, 8, 5), (5, 4, 3), (3, 2, 2), (2, 1, 1), (1, 1, 1)]
    assert found[0].volume is volume and [lv.origin for lv in found[1:]] == ["built"] * 5
    for level in found:
        np.testing.assert_allclose(level.volume.extent, volume.extent, rtol=1e-12)
    assert found[1].volume.data.shape == (10, 8, 5)
    # the preview: the finest coarse level that fits the texture limit and the byte cap
    assert levels.preview_level(found, 8).index == 2
    assert levels.preview_level(found, 64, max_bytes=5 * 4 * 3 * 4).index == 2
    assert levels.preview_level(found, 1).index == 5  # none fits: the coarsest


def test_a_sparse_zarr_store_is_downsampled_from_its_stored_chunks(tmp_path):
    """Chunk by stored chunk (odd sizes at the far edges included) equals the slabs of the whole array."""
    zarr = require_module("zarr")
    data = np.zeros((20, 18, 17), np.float32)
    data[9:18, 2:7, 4:8] = np.random.default_rng(3).random((9, 5, 4))
    z = zarr.create_array(str(tmp_path / "s.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32",
                          fill_value=0.0)
    z[8:20, 0:8, 0:8] = data[8:20, 0:8, 0:8]  # the two chunks that are not empty
    array = zarr.open_array(str(tmp_path / "s.zarr"), mode="r")
    for index in (1, 2, 3):
        expected = data.astype(np.float64)
        for _ in range(index):
            expected = _halve_by_hand(expected)
        np.testing.assert_allclose(levels.downsample(array, index), expected.astype(np.float32), rtol=0, atol=1e-7)


def test_ome_zarr_pyramid_levels_then_built_ones(tmp_path):
    zarr = require_module("zarr")
    full = glvol.synthetic.blobs(16).astype(np.float32)
    half = _halve_by_hand(full).astype(np.float32) + 0.25  # a dataset of the store's own, not recomputed
    root = zarr.open_group(str(tmp_path / "ome.zarr"), mode="w", zarr_format=2)
    root.create_array("0", shape=full.shape, chunks=(8, 8, 8), dtype="float32")[:] = full
    root.create_array("1", shape=half.shape, chunks=(8, 8, 8), dtype="float32")[:] = half
    scale = [{"type": "scale", "scale": [2.0, 1.0, 1.0]}], [{"type": "scale", "scale": [4.0, 2.0, 2.0]}]
    root.attrs["multiscales"] = [{"version": "0.4", "axes": [{"name": n} for n in "zyx"],
                                  "datasets": [{"path": str(k), "coordinateTransformations": scale[k]}
                                               for k in (0, 1)]}]
    volume = LazyVolume(glvol.stores.open_zarr(tmp_path / "ome.zarr")[0], (1.0, 1.0, 2.0))
    found = levels.levels(volume, tmp_path / "ome.zarr")
    assert [lv.origin for lv in found] == ["full", "pyramid", "built", "built", "built"]
    assert found[1].volume.spacing == (2.0, 2.0, 4.0)
    np.testing.assert_array_equal(np.asarray(found[1].volume.data[:]), half)
    np.testing.assert_array_equal(found[2].volume.data, _halve_by_hand(half).astype(np.float32))  # from level 1
    # without the store's path: built from level 0
    assert [lv.origin for lv in levels.levels(volume)][1:] == ["built"] * 4


@pytest.mark.gl
def test_a_coarse_level_renders_like_the_reference(renderer, tmp_path):
    """What the viewer shows while bricks stream: the level in one texture, against the reference."""
    from glvol import reference
    from glvol.viewer import level_scene

    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(32))
    scene = blob_scene(32, 40, brick_size=8).replace(volume=LazyVolume(open_npy(tmp_path / "v.npy")))
    level = levels.preview_level(levels.levels(scene.volume), 16)
    assert level.shape == (16, 16, 16)
    coarse = level_scene(scene, level)
    image = renderer.render(coarse)
    expected = reference.render(coarse)
    assert float(expected[..., 3].max()) > 0.1
    np.testing.assert_allclose(image, expected, rtol=0, atol=TOLERANCE["same_step"])
    full = renderer.render(scene)
    assert np.abs(full - image).max() > 10 * TOLERANCE["same_step"]  # a coarse image, not the full one


@pytest.mark.gl
def test_a_zarr_level_renders_from_one_texture(renderer, tmp_path):
    """A pyramid's level is a lazy zarr volume drawn in one texture (the viewer's coarse frame):
    uploaded slab by slab from the store, the image of the same voxels in memory."""
    zarr = require_module("zarr")
    data = glvol.synthetic.blobs(24).astype(np.float32)
    zarr.create_array(str(tmp_path / "s.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32")[:] = data
    lazy = LazyVolume(zarr.open_array(str(tmp_path / "s.zarr"), mode="r"), name="s.zarr")
    scene = blob_scene(24, 32)
    image = renderer.render(scene.replace(volume=lazy))
    np.testing.assert_array_equal(image, renderer.render(scene.replace(volume=glvol.Volume(data))))
