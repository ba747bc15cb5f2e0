"""Bricked rendering equals the single texture; the brick cache, the budget and the refusals.

Tolerance: the brick draws run the single pass's code on the same pieces
with the same sample points (glsl/lib/bricks.glsl), each mapped exactly
into the brick's power-of-two texture (linear: up to the compiler's
contraction of that mapping).  1e-5 per channel of premultiplied RGBA is
the issue's bound (measured: 0 for nearest, <= 1.3e-6 for linear).
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import bricks
from glvol.errors import SceneError, UnsupportedError
from glvol.scene import ClipPlane, RenderSettings, parse_bytes
from glvol.transfer import TransferFunction

from .helpers import blob_scene, require_module, sparse_zarr

EXACT = 1e-5


def _pair(renderer, scene, **bricked):
    single = renderer.render_outputs(scene, depth=True)
    tiled = renderer.render_outputs(scene.with_render(**bricked), depth=True)
    return single, tiled


@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "average"])
@pytest.mark.parametrize("filter", ["nearest", "linear"])
@pytest.mark.parametrize("jitter", [False, True])
def test_bricked_equals_single_texture(renderer, mode, filter, jitter):
    scene = blob_scene(30, 40, mode=mode, filter=filter, jitter=jitter)
    single, tiled = _pair(renderer, scene, brick_size=8)
    assert renderer.last_bricks["drawn"] > 8
    assert float(np.abs(single.color).max()) > 1e-3  # something to compare
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    finite = np.isfinite(single.depth)
    assert (np.isfinite(tiled.depth) == finite).all()
    np.testing.assert_allclose(tiled.depth[finite], single.depth[finite], rtol=0, atol=1e-4)


def test_bricked_with_clip_plane_background_and_termination(renderer):
    scene = blob_scene(27, 40, termination=0.6, background=(0.1, 0.2, 0.3))
    tf = TransferFunction(((0.0, 1, 1, 1, 0.0), (0.2, 1, 0.5, 0.2, 0.9), (1.0, 1, 1, 1, 1.0)))
    scene = scene.replace(clips=(ClipPlane(normal=(1.0, 0.3, 0.0), offset=2.0),), transfer=tf)
    single, tiled = _pair(renderer, scene, brick_size=7)
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    steps_single = renderer.render_outputs(scene, aov=("steps",)).steps
    steps_tiled = renderer.render_outputs(scene.with_render(brick_size=7), aov=("steps",)).steps
    # early termination across bricks: exactly the same samples are taken
    np.testing.assert_array_equal(steps_tiled, steps_single)
    assert steps_single.max() < renderer.render_outputs(scene.with_render(termination=1.0), aov=("steps",)).steps.max()


@pytest.mark.parametrize("mode", ["dvr", "mip"])
def test_linear_maps_every_sample_exactly_on_sharp_data(renderer, mode):
    """Sharp blobs (a standard deviation of 0.7 voxel) under a steep TF in 192^3: stepping
    through brick coordinates instead of mapping each sample moved the samples by float32
    rounding (~1e-7 of the volume's size, in voxels) and the image by 1.3e-5 to 1.6e-5,
    over the bound."""
    from glvol.bench.ess import SPARSE_TF, scene_for

    volume = glvol.Volume(glvol.synthetic.scattered(192, radius=0.7), name="sharp blobs")
    scene = scene_for(volume, SPARSE_TF, mode, 64).with_render(skipping="none")
    single = renderer.render(scene)
    assert float(single[..., 3].max()) > 0.3
    np.testing.assert_allclose(renderer.render(scene.with_render(brick_size=30)), single, rtol=0, atol=EXACT)


def test_brick_lookup_scale_and_bias_equal_the_exact_mapping():
    """glsl/lib/volume.glsl computes (tc * n - origin) / P as tc * (n / P) - origin / P, with
    both factors read once per fragment: the same float32 value for P a power of two,
    whether the compiler fuses the multiply-add or not (fused: rounded once, emulated in
    float64, where tc * n - origin is exact for n <= 2^13)."""
    rng = np.random.default_rng(16)
    f32 = np.float32
    for _ in range(200):
        n = int(rng.integers(1, 8193))
        texture = int(rng.integers(1, 14))
        p = f32(2.0**-texture)  # 1 / P
        origin = f32(rng.integers(0, n + 1))
        tc = rng.random(4096, dtype=np.float32) * f32(1.25) - f32(0.125)
        scale, bias = f32(n) * p, origin * p
        unfused = ((tc * f32(n)) - origin) * p
        fused = (tc.astype(np.float64) * n - float(origin)).astype(f32) * p
        np.testing.assert_array_equal(tc * scale - bias, unfused)
        np.testing.assert_array_equal((tc.astype(np.float64) * float(scale) - float(bias)).astype(f32), fused)


def test_jitter_passes_average_alike(renderer):
    scene = blob_scene(24, 24, jitter=True, samples=3)
    single, tiled = _pair(renderer, scene, brick_size=8)
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    assert float(np.abs(single.color - renderer.render(scene.with_render(samples=1))).max()) > 1e-4


def test_compensated_sums_carry_across_bricks(renderer):
    scene = blob_scene(16, 16, step=0.01)  # > 1024 pieces a ray: Kahan-compensated sums
    assert renderer.features_for(scene).compensation
    single, tiled = _pair(renderer, scene, brick_size=6)
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)


def test_orthographic_and_camera_inside(renderer):
    scene = blob_scene(24, 32, mode="dvr")
    ortho = scene.replace(camera=glvol.Camera(eye=(5.0, -30.0, 40.0), target=(0, 0, 0), projection="orthographic",
                                              ortho_height=40.0))
    single, tiled = _pair(renderer, ortho, brick_size=8)
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    inside = scene.replace(camera=glvol.Camera(eye=(2.0, 1.0, 3.0), target=(0, 0, -10), fov=70.0))
    single, tiled = _pair(renderer, inside, brick_size=8)
    assert float(single.color[..., 3].max()) > 1e-3
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)


def test_texture_limit_forces_bricks():
    scene = blob_scene(40, 32, mode="mip")
    with glvol.Renderer() as big, glvol.Renderer(max_texture_size=16) as small:
        single = big.render(scene)
        tiled = small.render(scene)
        assert small.last_bricks["brick_size"] == 14 and small.last_bricks["texture_size"] == (16, 16, 16)
        assert big.last_bricks == {}
        with pytest.raises(UnsupportedError, match="brick_size = 20: its texture of 32 texels"):
            small.render(scene.with_render(brick_size=20))
    np.testing.assert_allclose(tiled, single, rtol=0, atol=EXACT)


def test_tiny_budget_streams_and_evicts(renderer):
    scene = blob_scene(32, 40, mode="dvr")
    single = renderer.render(scene)
    slot = 16**3 * 4  # an 8-voxel brick's 16^3 float32 texture
    tiled = renderer.render(scene.with_render(brick_size=8, memory_budget=f"{3 * slot}B"))
    stats = renderer.last_bricks
    assert stats["resident"] == 3 and stats["resident_bytes"] == 3 * slot
    assert stats["uploaded"] == stats["drawn"] and stats["evicted"] == stats["drawn"] - 3
    np.testing.assert_allclose(tiled, single, rtol=0, atol=EXACT)
    with pytest.raises(UnsupportedError, match="hold no brick"):
        renderer.render(scene.with_render(brick_size=8, memory_budget="1KiB"))


def test_bricks_the_tf_leaves_empty_are_never_uploaded(renderer):
    data = np.zeros((32, 32, 32), np.float32)
    data[4:12, 20:28, 8:16] = 1.0  # one block: a few bricks
    volume = glvol.Volume(data, name="block")
    tf = TransferFunction(((0.0, 0, 0, 0, 0.0), (0.2, 1, 0.5, 0.2, 0.0), (1.0, 1, 1, 1, 0.8)))
    scene = blob_scene(32, 40).replace(volume=volume, transfer=tf)
    single = renderer.render(scene)
    renderer.render(scene.with_render(brick_size=8, memory_budget="1GiB"))  # cache warm
    tiled = renderer.render(scene.with_render(brick_size=8, memory_budget="1GiB"))
    stats = renderer.last_bricks
    assert stats["uploaded"] == 0 and stats["occupied"] < stats["bricks"] // 4
    assert stats["resident"] == stats["occupied"]
    np.testing.assert_allclose(tiled, single, rtol=0, atol=EXACT)
    assert float(single[..., 3].max()) > 0.5


def _variant(scene, isos=None, **render):
    import dataclasses

    render = dataclasses.replace(scene.render, **render)
    return scene.replace(render=render) if isos is None else scene.replace(render=render, isos=isos)


ISO_ONE = (glvol.IsoSurface(value=0.25, color=(1.0, 0.6, 0.3)),)
ISO_TWO = (glvol.IsoSurface(value=0.3, color=(0.2, 0.6, 1.0), opacity=0.4),
           glvol.IsoSurface(value=0.6, color=(1.0, 0.7, 0.2), opacity=0.7))


@pytest.mark.parametrize("render, isos", [
    (dict(shading=True), None),
    (dict(shading=True, filter="nearest", jitter=True), None),
    (dict(filter="cubic"), None),
    (dict(filter="catmull-rom", shading=True), None),
    (dict(filter="linear-exact"), None),
    (dict(filter="bspline", shading=True), None),
    (dict(preintegrated=True), None),
    (dict(preintegrated=True, shading=True), None),
    (dict(preintegrated=True, jitter=True, step=0.7), None),
    (dict(accumulation="log"), None),
    (dict(mode="iso"), ISO_ONE),
    (dict(mode="iso", refine_method="secant", jitter=True), ISO_ONE),
    (dict(mode="iso", filter="cubic"), ISO_ONE),
    (dict(mode="iso", filter="catmull-rom", step=1.3), ISO_ONE),
    (dict(mode="iso", termination=0.7), ISO_TWO),
    (dict(mode="iso", adaptive=True), ISO_TWO),
])
def test_bricked_equals_single_texture_with_wider_aprons_and_carried_state(renderer, render, isos):
    """Shading, the cubic kernels, pre-integration, log accumulation and iso (its
    samples, refinement and normals reach beyond a brick: a wider apron; its
    previous sample, pre-integration's front value carried between bricks)."""
    scene = _variant(blob_scene(30, 40), isos, **render)
    single = renderer.render_outputs(scene, depth=True, aov=("steps",))
    tiled = renderer.render_outputs(scene.with_render(brick_size=6), depth=True, aov=("steps",))
    stats = renderer.last_bricks
    assert stats["drawn"] > 27 and max(stats["texture_size"]) <= 16
    assert float(np.abs(single.color).max()) > 0.1
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    finite = np.isfinite(single.depth)
    assert finite.mean() > 0.1 and (np.isfinite(tiled.depth) == finite).all()
    # iso: the refined hit in float32; 2 ulps at t ~ 64 where the two programs' compilers
    # contract the secant's arithmetic differently (measured: 0 for bisection)
    np.testing.assert_allclose(tiled.depth[finite], single.depth[finite], rtol=0,
                               atol=2e-5 if render.get("mode") == "iso" else 1e-4)
    if isos is None:  # no brick is empty here: the same samples (iso leaves bricks empty, and pads runs)
        np.testing.assert_array_equal(tiled.steps, single.steps)


def test_iso_depths_are_identical_with_bisection(renderer):
    scene = _variant(blob_scene(30, 40), ISO_ONE, mode="iso")
    single = renderer.render_outputs(scene, depth=True, aov=("normal",))
    tiled = renderer.render_outputs(scene.with_render(brick_size=5), depth=True, aov=("normal",))
    finite = np.isfinite(single.depth)
    assert finite.mean() > 0.1
    np.testing.assert_array_equal(tiled.depth, single.depth)
    np.testing.assert_allclose(tiled.normal, single.normal, rtol=0, atol=EXACT)
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)


@pytest.mark.parametrize("render, isos", [
    (dict(mode="iso", step=2.0), ISO_ONE),
    (dict(mode="iso", refine_method="secant", step=2.0, jitter=True), ISO_TWO),
    (dict(preintegrated=True, step=2.0), None),
    (dict(shading=True), None),
])
def test_empty_bricks_between_occupied_ones(renderer, render, isos):
    """Bricks the classification leaves empty are not drawn, though iso pairs a sample
    with the one before it and a pre-integrated piece spans its front: the apron covers
    1.5 steps, so a brick whose sample pairs with a neighbour's across a crossing holds
    both in its range and is not empty (docs/bricks.md).  Steps of 2 voxels: a brick's
    first sample lies beyond a one-voxel apron."""
    z, y, x = np.mgrid[0:48, 0:48, 0:48].astype(np.float32)
    data = np.clip(1.2 - np.sqrt((x - 23.3) ** 2 + (y - 24.7) ** 2 + (z - 22.1) ** 2) / 9.0, 0.0, 1.0)
    scene = _variant(blob_scene(48, 40).replace(volume=glvol.Volume(data, name="ball")), isos, **render)
    if isos is None:
        scene = scene.replace(transfer=TransferFunction(((0.0, 0, 0, 0, 0.0), (0.25, 1, 0.5, 0.2, 0.0),
                                                         (1.0, 1, 1, 1, 0.9))))
    single = renderer.render_outputs(scene, depth=True)
    tiled = renderer.render_outputs(scene.with_render(brick_size=6), depth=True)
    stats = renderer.last_bricks
    assert stats["occupied"] < 0.6 * stats["bricks"] and max(stats["texture_size"]) == 16
    assert float(np.abs(single.color).max()) > 0.1
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    finite = np.isfinite(single.depth)
    assert (np.isfinite(tiled.depth) == finite).all()
    np.testing.assert_allclose(tiled.depth[finite], single.depth[finite], rtol=0, atol=2e-5)


def test_apron_covers_what_the_features_read():
    assert bricks.apron_for("linear", gradient=False, sample_reach=0.0) == 1
    assert bricks.apron_for("cubic", gradient=True, sample_reach=0.0) == 3
    assert bricks.apron_for("linear", gradient=True, sample_reach=0.75) == 3
    assert bricks.apron_for("catmull-rom", gradient=True, sample_reach=1.5) == 5
    from glvol.gpu.bricks import brick_apron

    scene = _variant(blob_scene(16, 8), ISO_ONE, mode="iso", step=0.5)
    assert brick_apron(scene) == 3  # trilinear 1, gradient 1, 1.5 steps of 0.5 voxel: 1


@pytest.mark.parametrize("render, match", [
    (dict(shadows=True), "shadows read the volume beyond a brick"),
    (dict(occlusion=True), "occlusion read the volume beyond a brick"),
])
def test_unsupported_is_refused_in_one_line(renderer, render, match):
    scene = _variant(blob_scene(16, 8, brick_size=8), **render)
    with pytest.raises(UnsupportedError, match=match) as info:
        renderer.render(scene)
    assert "\n" not in str(info.value)


def test_a_mesh_cuts_the_rays_and_is_composited_behind_the_bricks(renderer, tmp_path):
    trimesh = require_module("trimesh")
    from glvol.scene import MeshSpec

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=6.0)
    sphere.apply_translation((4.0, 1.0, -2.0))
    sphere.export(tmp_path / "sphere.ply")
    scene = blob_scene(30, 40).replace(meshes=(MeshSpec(tmp_path / "sphere.ply", color=(0.2, 0.8, 0.4)),))
    single = renderer.render_outputs(scene, depth=True)
    tiled = renderer.render_outputs(scene.with_render(brick_size=8), depth=True)
    assert renderer.last_bricks["drawn"] > 8
    assert float(np.abs(single.color - renderer.render(scene.replace(meshes=()))).max()) > 0.1  # the mesh shows
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    finite = np.isfinite(single.depth)
    assert (np.isfinite(tiled.depth) == finite).all()
    np.testing.assert_allclose(tiled.depth[finite], single.depth[finite], rtol=0, atol=1e-4)


def test_skipping_proxy_and_none_render_the_same_bricks(renderer):
    scene = blob_scene(24, 32)
    single = renderer.render(scene)
    for kind in ("proxy", "none"):
        tiled = renderer.render(scene.with_render(brick_size=8, skipping=kind))
        np.testing.assert_allclose(tiled, single, rtol=0, atol=EXACT)


def test_render_keys_are_validated():
    assert parse_bytes("x", "512MiB") == 512 << 20 and parse_bytes("x", "1.5 GiB") == 3 << 29
    assert parse_bytes("x", "800MB") == 800_000_000
    for bad in ("512", "12 parsecs", "-1MiB", "0B", 512):
        with pytest.raises(SceneError, match="memory_budget"):
            RenderSettings(memory_budget=bad)
    for bad in (0, -3, 2.5, True):
        with pytest.raises(SceneError, match="brick_size"):
            RenderSettings(brick_size=bad)


def test_brick_grid_and_visibility_order():
    grid = bricks.BrickGrid((20, 9, 8), 8)
    assert grid.count == (3, 2, 1) and grid.texture == (16, 16, 16)
    data = np.arange(8 * 9 * 20, dtype=np.float32).reshape(8, 9, 20)
    tex = grid.texels(data, (2, 1, 0), lambda a: a)
    # core voxels x 16..19, y 8; apron x 15 and the edge repeated at x 20, y 9
    assert tex[1, 1, 1] == data[0, 8, 16] and tex[1, 0, 0] == data[0, 7, 15]
    assert tex[1, 1, 5] == data[0, 8, 19] and tex[1, 2, 5] == data[0, 8, 19]
    assert auto_ok(bricks.auto_brick_size(2048), 254) and auto_ok(bricks.auto_brick_size(16), 14)
    assert bricks.auto_brick_size(2048, apron=3) == 250
    # every ray from the eye meets its bricks in order: check along random rays
    rng = np.random.default_rng(1)
    grid = bricks.BrickGrid((40, 24, 32), 8)
    spacing = (1.0, 1.0, 1.0)
    for eye in ((100.0, 3.0, -7.0), (1.0, 2.0, 3.0), None):
        d0 = np.array([0.3, -0.5, 0.8])
        order = {b: i for i, b in enumerate(grid.visibility_order(None if eye is None else np.array(eye), d0,
                                                                  spacing))}
        groups = grid.visibility_groups(None if eye is None else np.array(eye), d0, spacing)
        group_of = {b: g for g, members in enumerate(groups) for b in members}
        assert len(groups) < grid.total and sorted(group_of) == sorted(order)
        for _ in range(200):
            d = d0 if eye is None else rng.normal(size=3)
            o = rng.uniform(-20, 20, 3) - 60 * d0 if eye is None else np.array(eye)
            s = np.linspace(0, 200, 4000)[:, None]
            p = o + s * (d / np.linalg.norm(d))
            u = p + np.array(grid.size_xyz) / 2
            inside = ((u >= 0) & (u < np.array(grid.size_xyz))).all(axis=1)
            idx = [tuple(int(v) for v in x) for x in np.floor(u[inside] / 8)]
            ranks = [order[b] for b in idx]
            assert ranks == sorted(ranks)
            # no ray meets two bricks of one group (their draws share no barrier)
            met = list(dict.fromkeys(idx))
            assert len({group_of[b] for b in met}) == len(met)


def auto_ok(value, expected):
    return value == expected


def test_brick_value_ranges_from_the_stored_chunks_of_a_sparse_store(tmp_path):
    from glvol.stores import chunk_presence

    data = np.zeros((20, 24, 28), np.float32)
    data[3:9, 10:13, 14:25] = np.random.default_rng(4).random((6, 3, 11), dtype=np.float32) + 0.5
    data[15, 2, 3] = -1.0
    z = sparse_zarr(tmp_path / "s.zarr", data, 4)
    presence = chunk_presence(z)
    assert presence is not None and 0 < presence.present.sum() < 0.2 * presence.present.size
    for b in (3, 5, 8):
        grid = bricks.BrickGrid((28, 24, 20), b)
        expected = bricks.brick_value_ranges(data, grid, 1.0, 0.0)
        actual = bricks.brick_value_ranges(z, grid, 1.0, 0.0, presence=presence)
        np.testing.assert_array_equal(actual[0], expected[0])
        np.testing.assert_array_equal(actual[1], expected[1])
    assert chunk_presence(data) is None
    # blocks assembled from the stored chunks, each chunk read once while it is held
    from glvol.stores import StoredChunks

    reader = StoredChunks(z, presence)
    rng = np.random.default_rng(6)
    for _ in range(30):
        lo = [int(rng.integers(0, n - 1)) for n in data.shape]
        hi = [int(rng.integers(a + 1, n + 1)) for a, n in zip(lo, data.shape, strict=True)]
        np.testing.assert_array_equal(reader[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]],
                                      data[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
    np.testing.assert_array_equal(reader[0:20, 0:24, 0:28], data)
    assert reader.chunks_read == presence.present.sum()  # each once: all held (25 KiB of chunks)


def test_brick_value_ranges_match_the_skipping_ranges():
    from glvol.skipping import brick_ranges

    data = np.random.default_rng(5).random((19, 23, 17), dtype=np.float32)
    for b in (4, 7, 8):
        grid = bricks.BrickGrid((17, 23, 19), b)
        lo, hi = bricks.brick_value_ranges(data, grid, 1.0, 0.0)
        ref = brick_ranges(data, b, 1.0, apron=1)
        np.testing.assert_array_equal(lo, ref.lo)
        np.testing.assert_array_equal(hi, ref.hi)
        # a slab over the byte bound is cut into columns of bricks: the same ranges
        for bound in (1, 4 * b * b * b * 4):
            lo_c, hi_c = bricks.brick_value_ranges(data, grid, 1.0, 0.0, slab_bytes=bound)
            np.testing.assert_array_equal(lo_c, ref.lo)
            np.testing.assert_array_equal(hi_c, ref.hi)


def test_lru_cache():
    made, filled, released = [], [], []
    cache = bricks.BrickCache(2, lambda: made.append(1) or [None], lambda s, k: (s.__setitem__(0, k),
                                                                                  filled.append(k)),
                              lambda s: released.append(s[0]))
    for key in ("a", "b", "a", "c", "b"):
        cache.get(key)
    # c evicts b (a was used later), then b evicts a
    assert filled == ["a", "b", "c", "b"] and cache.evicted == 2 and len(made) == 2
    assert list(cache.slots) == ["c", "b"]
    cache.release()
    assert sorted(released) == ["b", "c"]


# ----------------------------------------------------------------- lazy stores

class _CountingStore:
    """A zarr LocalStore that records the chunk keys it is asked for."""

    def __new__(cls, root):
        require_module("zarr")
        from zarr.storage import LocalStore

        class Counting(LocalStore):
            reads: list = []

            async def get(self, key, prototype=None, byte_range=None):
                if key.startswith("c/"):  # v3 chunk keys
                    Counting.reads.append(key)
                return await super().get(key, prototype, byte_range)

        Counting.reads = []
        return Counting(root)


def _block_store(tmp_path, zarr_format=3):
    """A 32^3 float32 store in 8^3 chunks, written chunk by chunk; only the block's chunks exist."""
    data = np.zeros((32, 32, 32), np.float32)
    data[9:15, 17:23, 1:7] = np.linspace(0.5, 1.0, 6, dtype=np.float32)[None, None, :]  # within chunk (1, 2, 0)
    sparse_zarr(tmp_path / "s.zarr", data, 8, zarr_format=zarr_format)
    return data


def test_zarr_store_reads_only_the_chunks_a_render_needs(renderer, tmp_path):
    zarr = require_module("zarr")
    from glvol.stores import LazyVolume

    data = _block_store(tmp_path)
    present = sorted(p.relative_to(tmp_path / "s.zarr").as_posix() for p in (tmp_path / "s.zarr").rglob("c/*/*/*"))
    assert len(present) == 1  # empty chunks are absent
    store = _CountingStore(tmp_path / "s.zarr")
    array = zarr.open_array(store=store, mode="r")
    volume = LazyVolume(array, name="s.zarr")
    tf = TransferFunction(((0.0, 0, 0, 0, 0.0), (0.2, 1, 0.5, 0.2, 0.0), (1.0, 1, 1, 1, 0.8)))
    lazy = blob_scene(32, 40, brick_size=8).replace(volume=volume, transfer=tf)
    assert type(store).reads == []  # making the volume and the scene reads nothing
    image = renderer.render(lazy)
    expected = renderer.render(blob_scene(32, 40).replace(volume=glvol.Volume(data), transfer=tf))
    np.testing.assert_allclose(image, expected, rtol=0, atol=EXACT)
    stats = renderer.last_bricks
    assert stats["occupied"] < 8 and stats["uploaded"] == stats["occupied"]
    # the store's listing says which chunks are stored: the one stored chunk is read
    # once, for the range pass and for the upload of the one occupied brick (0, 2, 1),
    # whose block with its apron (x 0..8, y 15..24, z 7..16) touches 2 x 3 x 3 chunks,
    # the others absent (the fill value, unread).  Empty bricks are never read.
    reads = type(store).reads
    assert stats["occupied"] == 1 and reads == ["c/1/2/0"]
    type(store).reads = []
    renderer.render(lazy)
    assert type(store).reads == []  # warm: ranges and bricks cached


def test_ome_zarr_spacing_and_scene_path(renderer, tmp_path):
    zarr = require_module("zarr")
    data = np.random.default_rng(3).random((12, 10, 16), dtype=np.float32)
    root = zarr.open_group(str(tmp_path / "ome.zarr"), mode="w", zarr_format=2)
    root.create_array("0", shape=(1, 12, 10, 16), chunks=(1, 4, 4, 4), dtype="float32")[:] = data[None]
    root.attrs["multiscales"] = [{
        "version": "0.4", "axes": [{"name": n} for n in "czyx"],
        "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1.0, 2.0, 0.5, 0.25]}]}],
    }]
    (tmp_path / "s.toml").write_text('[volume]\npath = "ome.zarr"\n'
                                     '[transfer]\npoints = [[0, 1, 1, 1, 0], [1, 1, 1, 1, 0.5]]\n'
                                     '[render]\nmode = "mip"\nwidth = 24\nheight = 24\nbrick_size = 6\n')
    scene = glvol.Scene.load(tmp_path / "s.toml")
    assert scene.volume.spacing == (0.25, 0.5, 2.0) and scene.volume.shape == (12, 10, 16)
    from glvol.stores import LazyVolume

    assert isinstance(scene.volume, LazyVolume)
    image = renderer.render(scene)
    expected = renderer.render(scene.replace(volume=glvol.Volume(data, (0.25, 0.5, 2.0))).with_render(brick_size=None))
    np.testing.assert_allclose(image, expected, rtol=0, atol=EXACT)
    assert float(image[..., 3].max()) > 0.1


def test_lazy_volume_with_nan_is_an_error_in_both_paths(renderer, tmp_path):
    from glvol.errors import VolumeError
    from glvol.stores import LazyVolume, open_npy

    data = glvol.synthetic.blobs(16)
    data[3, 4, 5] = np.nan
    np.save(tmp_path / "v.npy", data)
    scene = blob_scene(16, 8).replace(volume=LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy"))
    with pytest.raises(VolumeError, match=r"v.npy: non-finite voxels .* brick \[bx, by, bz\] = \[0, 0, 0\]"):
        renderer.render(scene.with_render(brick_size=8))
    with pytest.raises(VolumeError, match=r"v.npy: non-finite voxel .* \[k, j, i\] = \[3, 4, 5\]"):
        renderer.render(scene.with_render(skipping="none"))


def test_memmap_npy_renders_bricked(renderer, tmp_path):
    from glvol.stores import LazyVolume, open_npy

    data = glvol.synthetic.blobs(24)
    np.save(tmp_path / "v.npy", data)
    volume = LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy")
    scene = blob_scene(24, 32, brick_size=8)
    image = renderer.render(scene.replace(volume=volume))
    np.testing.assert_allclose(image, renderer.render(scene.with_render(brick_size=None)), rtol=0, atol=EXACT)


def test_bench_bricks_quick_writes_csv(tmp_path, renderer):
    import csv

    from glvol import cli

    require_module("zarr")
    assert cli.main(["bench", "bricks", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "bricks.csv")))
    bricked = [r for r in rows if r["variant"] == "bricked"]
    assert len(bricked) == 6 and all(float(r["max_diff"]) <= EXACT for r in bricked)
    store = [r for r in rows if r["variant"] == "bricked lazy"][0]
    assert 0 < int(store["occupied"]) < int(store["bricks"]) and int(store["chunk_bytes_read"]) > 0


# ----------------------------------------------------------------- the reference on lazy volumes

@pytest.mark.parametrize("render, isos", [
    (dict(), None),
    (dict(filter="nearest", mode="mip"), None),
    (dict(filter="catmull-rom", shading=True), None),
    (dict(mode="iso"), ISO_ONE),
])
def test_reference_reads_a_lazy_volume_block_by_block(tmp_path, render, isos):
    """The reference on a memory-mapped volume, read in blocks of brick_size within the
    memory budget, gives the in-memory reference's values to the last bit."""
    from glvol import reference
    from glvol.reference.lib.volume import BlockReader
    from glvol.reference.raycast import volume_sampler
    from glvol.stores import LazyVolume, open_npy

    data = glvol.synthetic.blobs(40)[:, :32, :36].copy()
    np.save(tmp_path / "v.npy", data)
    scene = _variant(blob_scene(40, 24).replace(volume=glvol.Volume(data)), isos, **render)
    lazy = scene.replace(volume=LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy")).with_render(
        brick_size=8, memory_budget="40KiB")
    expected = reference.render_outputs(scene)
    actual = reference.render_outputs(lazy)
    assert float(np.abs(expected.color).max()) > 0.1
    np.testing.assert_array_equal(actual.color, expected.color)
    np.testing.assert_array_equal(actual.depth, expected.depth)
    reader = volume_sampler(lazy)
    assert isinstance(reader, BlockReader)
    reader(np.random.default_rng(2).uniform(-20, 20, (5000, 3)))
    block = 12 ** 3 * 4  # 8 + 2 aprons a side, float32
    assert reader.bytes_read > 40 << 10 and block <= reader.peak_bytes <= 40 << 10  # evicted, within the budget


def test_gpu_bricks_match_the_reference_on_a_lazy_volume_beyond_the_texture_limit(tmp_path):
    """A volume over the (forced) texture limit, memory-mapped: the GPU in bricks against the
    reference reading it block by block."""
    from glvol import reference
    from glvol.stores import LazyVolume, open_npy

    from .helpers import TOLERANCE

    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(40)[:, :32, :36].copy())
    scene = blob_scene(40, 32).replace(volume=LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy"))
    scene = scene.with_render(memory_budget="64KiB")
    with glvol.Renderer(max_texture_size=16) as small:
        for render, isos in ((dict(), None), (dict(mode="iso"), ISO_ONE), (dict(shading=True), None)):
            variant = _variant(scene, isos, **render)
            image = small.render(variant)
            stats = small.last_bricks
            assert stats["texture_size"] == (16, 16, 16) and stats["evicted"] > 0
            expected = reference.render(variant, refine=variant.render.refine)
            assert float(np.abs(expected).max()) > 0.1
            np.testing.assert_allclose(image, expected, rtol=0, atol=TOLERANCE["same_step"])


# ----------------------------------------------------------------- [volume] lazy

_TF_LINES = '[transfer]\npoints = [[0, 1, 1, 1, 0], [0.3, 1, 0.6, 0.2, 0.3], [1, 1, 1, 1, 0.9]]\n'


def _scene_file(tmp_path, volume_lines, render_lines=""):
    text = f'[volume]\n{volume_lines}\n{_TF_LINES}[render]\nwidth = 24\nheight = 24\n{render_lines}\n'
    text += '[camera]\neye = [20.0, 14.0, 44.0]\ntarget = [0.0, 0.0, 0.0]\n'
    (tmp_path / "s.toml").write_text(text)
    return glvol.Scene.load(tmp_path / "s.toml")


def test_scene_npy_and_raw_are_memory_mapped_when_bricked_or_asked(renderer, tmp_path):
    from glvol.stores import LazyVolume

    data = glvol.synthetic.blobs(20)
    np.save(tmp_path / "v.npy", data)
    data.tofile(tmp_path / "v.raw")
    raw = 'path = "v.raw"\nshape = [20, 20, 20]\ndtype = "float32"'
    expected = renderer.render(_scene_file(tmp_path, 'path = "v.npy"'))
    assert float(expected[..., 3].max()) > 0.1
    for volume_lines, render_lines, lazy in (
        ('path = "v.npy"', "brick_size = 8", True), (raw, "brick_size = 8", True),
        ('path = "v.npy"\nlazy = true', "", True), (raw + "\nlazy = true", "", True),
        ('path = "v.npy"\nlazy = false', "brick_size = 8", False), ('path = "v.npy"', "", False),
    ):
        scene = _scene_file(tmp_path, volume_lines, render_lines)
        assert isinstance(scene.volume, LazyVolume) == lazy, (volume_lines, render_lines)
        assert isinstance(scene.volume.data, np.memmap) == lazy
        np.testing.assert_allclose(renderer.render(scene), expected, rtol=0, atol=EXACT)
        scene.save(tmp_path / "again.toml")  # the key round-trips
        assert isinstance(glvol.Scene.load(tmp_path / "again.toml").volume, LazyVolume) == lazy


def test_scene_lazy_refusals_are_one_line(tmp_path):
    np.save(tmp_path / "v.npy", glvol.synthetic.blobs(8))
    (tmp_path / "v.tif").write_bytes(b"II*\0" + bytes(16))
    for volume_lines, match in (
        ('path = "v.tif"\nlazy = true', "only .npy and .raw files are memory-mapped"),
        ('path = "v.npy"\nlazy = true\norientation = "LPS"', "orientation and nonfinite need the whole array"),
        ('path = "v.npy"\nlazy = 1', "lazy"),
    ):
        with pytest.raises(SceneError, match=match) as info:
            _scene_file(tmp_path, volume_lines)
        assert "\n" not in str(info.value)


def test_the_benchmark_store_writer_writes_the_blobs_chunk_by_chunk_and_nothing_else(tmp_path):
    """synthetic.write_sparse_blobs (glvol bench bricks' 8 GiB store): into a zarr array the
    blobs' closed form (uint16 of 60000 exp(-r^2 / 2 sigma^2), the largest blob per voxel) inside
    the chunks within ``reach`` of a centre; every other chunk absent from the store."""
    import zarr

    shape, chunk, reach, sigma, margin = (112, 128, 112), 16, 24, 6.0, 40
    z = zarr.create_array(str(tmp_path / "s.zarr"), shape=shape, chunks=(chunk,) * 3, dtype="uint16", fill_value=0)
    written = glvol.synthetic.write_sparse_blobs(z, chunk, count=3, seed=5, sigma=sigma, reach=reach, margin=margin)
    rng = np.random.default_rng(5)
    centres = [np.array([rng.integers(margin, n - margin) for n in shape], dtype=np.float64) for _ in range(3)]
    expected = np.zeros(shape, np.uint16)
    for c in centres:
        lo = np.maximum(((c - reach) // chunk).astype(int), 0) * chunk
        hi = np.minimum(((c + reach) // chunk).astype(int) + 1, np.array(shape) // chunk) * chunk
        kk, jj, ii = np.ogrid[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]]
        r2 = ((kk - c[0]) ** 2 + (jj - c[1]) ** 2 + (ii - c[2]) ** 2).astype(np.float32)
        box = (slice(lo[0], hi[0]), slice(lo[1], hi[1]), slice(lo[2], hi[2]))
        expected[box] = np.maximum(expected[box], (60000.0 * np.exp(-r2 / np.float32(2 * sigma**2))).astype(np.uint16))
    np.testing.assert_array_equal(z[:], expected)
    chunks_with_data = int((expected.reshape(7, chunk, 8, chunk, 7, chunk).max(axis=(1, 3, 5)) > 0).sum())  # 16^3
    stored = sum(1 for p in (tmp_path / "s.zarr" / "c").rglob("*") if p.is_file())
    assert stored == chunks_with_data and chunks_with_data < 7 * 8 * 7 // 2
    assert written >= stored  # overlapping blobs write a chunk once each
