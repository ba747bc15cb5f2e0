"""Skipping inside bricks: ``hierarchy`` and ``segments`` in a bricked render equal the
single texture with the same kind, and the reference.

A brick's draw runs the single texture's walk (the pyramid, or the pixel's
segment list) over its own run of pieces (glsl/raycast.frag: march_brick), so
the pieces it marches are the single pass's, minus those whose sample point
lies in a brick that is never drawn (empty): the same image (1e-5 per
channel, the bound of tests/test_bricks.py; measured <= 1.4e-6 here),
identical iso and mip depths, and per pixel never more samples than the single
texture (fewer where a marched piece's midpoint lies in an empty brick).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import glvol
from glvol.errors import UnsupportedError
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, blob_scene, sparse_zarr

EXACT = 1e-5
# dvr's depth (where opacity first reaches 0.5): the bricked linear filter's weights move the
# opacity by ulps, which moves that crossing (tests/test_bricks.py holds the same bound)
DVR_DEPTH = 1e-4

TF = TransferFunction(((0.0, 0, 0, 0, 0.0), (0.15, 1, 0.5, 0.2, 0.0), (0.5, 1, 0.8, 0.3, 0.5), (1.0, 1, 1, 1, 0.9)))
# minip: the inverted volume through the mirrored TF (the minimum is where a blob is)
TF_MINIP = TransferFunction(((0.0, 1, 1, 1, 0.9), (0.5, 1, 0.8, 0.3, 0.5), (0.85, 1, 0.5, 0.2, 0.0),
                             (1.0, 0, 0, 0, 0.0)))
ISO = (glvol.IsoSurface(value=0.4, color=(1.0, 0.6, 0.3)),)
ISO_TWO = (glvol.IsoSurface(value=0.3, color=(0.2, 0.6, 1.0), opacity=0.4),
           glvol.IsoSurface(value=0.6, color=(1.0, 0.7, 0.2), opacity=0.7))
BALLS = ((10.3, 12.1, 9.7, 4.0), (35.2, 30.4, 14.9, 5.0), (20.5, 36.2, 34.1, 3.5), (38.0, 9.0, 37.0, 4.5))


def sparse_scene(mode: str = "dvr", isos=ISO, **render) -> glvol.Scene:
    """Four small balls in 48^3 voxels of zeros: most 8-voxel bricks and most bricks of 16 are empty."""
    z, y, x = np.mgrid[0:48, 0:48, 0:48].astype(np.float32)
    data = np.zeros((48, 48, 48), np.float32)
    for cx, cy, cz, r in BALLS:
        data += np.clip(1.0 - np.sqrt((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / r, 0.0, 1.0)
    data = np.clip(data, 0.0, 1.0)
    scene = blob_scene(48, 40, **render)
    if mode == "minip":
        scene = scene.replace(volume=glvol.Volume(1.0 - data, name="inverted balls"), transfer=TF_MINIP)
    else:
        scene = scene.replace(volume=glvol.Volume(data, name="balls"), transfer=TF)
    return scene.replace(render=dataclasses.replace(scene.render, mode=mode), isos=isos if mode == "iso" else ())


def _outputs(renderer, scene):
    return renderer.render_outputs(scene, depth=True, aov=("steps",))


def _check_equal(scene, single, tiled):
    assert float(np.abs(single.color).max()) > 0.1  # something to compare
    np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
    finite = np.isfinite(single.depth)
    assert (np.isfinite(tiled.depth) == finite).all()
    if scene.render.mode == "dvr":
        np.testing.assert_allclose(tiled.depth[finite], single.depth[finite], rtol=0, atol=DVR_DEPTH)
    elif scene.render.refine_method == "bisection" or scene.render.mode != "iso":
        np.testing.assert_array_equal(tiled.depth, single.depth)
    else:  # secant: 2 ulps of t where the two programs contract its arithmetic differently (test_bricks)
        np.testing.assert_allclose(tiled.depth[finite], single.depth[finite], rtol=0, atol=2e-5)
    # never a sample the single texture does not take: the same walk, restricted to drawn bricks
    assert (tiled.steps <= single.steps).all()


@pytest.mark.parametrize("kind", ["hierarchy", "segments"])
@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "iso"])
@pytest.mark.parametrize("brick, filter, jitter", [(4, "nearest", False), (6, "linear", True),
                                                   (16, "linear", False)])
def test_in_brick_skipping_equals_the_single_texture(renderer, kind, mode, brick, filter, jitter):
    scene = sparse_scene(mode, skipping=kind, filter=filter, jitter=jitter)
    single = _outputs(renderer, scene)
    tiled = _outputs(renderer, scene.with_render(brick_size=brick))
    stats = renderer.last_bricks
    assert 0 < stats["drawn"] == stats["occupied"] < stats["bricks"]
    assert renderer.last_skipping["occupied"] < renderer.last_skipping["bricks"] // 4  # 8-voxel bricks
    _check_equal(scene, single, tiled)
    # bricks larger than the 8-voxel ones skip inside: fewer samples than the bricks marched
    # whole (smaller bricks are skipped whole already, at a finer grain than the walk's)
    whole = _outputs(renderer, scene.with_render(brick_size=brick, skipping="none"))
    np.testing.assert_allclose(whole.color, tiled.color, rtol=0, atol=EXACT)
    assert (tiled.steps <= whole.steps).all()
    if brick > 8:
        assert tiled.steps.sum() < 0.5 * whole.steps.sum()


@pytest.mark.parametrize("kind", ["hierarchy", "segments"])
@pytest.mark.parametrize("render, isos", [
    (dict(filter="cubic"), None),
    (dict(filter="catmull-rom", shading=True), None),
    (dict(shading=True, termination=0.8, samples=2, jitter=True), None),
    (dict(mode="iso", refine_method="secant", jitter=True), ISO_TWO),
    (dict(mode="iso", step=2.0), ISO),
    (dict(mode="iso", adaptive=True, filter="catmull-rom"), ISO_TWO),
])
def test_in_brick_skipping_with_wider_aprons_and_carried_state(renderer, kind, render, isos):
    """The cubic kernels (their own brick ranges), shading, early termination, jitter passes,
    translucent iso surfaces and iso's previous sample carried across skipped sub-blocks."""
    render = dict(render)
    mode = render.pop("mode", "dvr")
    scene = sparse_scene(mode, isos=isos or ISO, skipping=kind, **render)
    single = _outputs(renderer, scene)
    tiled = _outputs(renderer, scene.with_render(brick_size=6))
    _check_equal(scene, single, tiled)


def test_in_brick_hierarchy_takes_the_single_texture_samples_where_no_piece_is_in_an_empty_brick(renderer):
    """Every brick occupied (the blobs fill the volume) and aligned with the 8-voxel bricks:
    the walk marches exactly the single pass's pieces, so the steps are identical."""
    for mode in ("dvr", "minip"):
        scene = blob_scene(32, 40, mode=mode, skipping="hierarchy")
        single = _outputs(renderer, scene)
        tiled = _outputs(renderer, scene.with_render(brick_size=8))
        assert renderer.last_bricks["drawn"] == renderer.last_bricks["bricks"]
        np.testing.assert_allclose(tiled.color, single.color, rtol=0, atol=EXACT)
        np.testing.assert_array_equal(tiled.steps, single.steps)
        if mode == "minip":  # the walk skips by value there: fewer samples than none
            assert single.steps.sum() < 0.9 * _outputs(renderer, scene.with_render(skipping="none")).steps.sum()


@pytest.mark.parametrize("kind", ["hierarchy", "segments"])
@pytest.mark.parametrize("mode", ["dvr", "mip", "iso"])
def test_in_brick_skipping_beyond_the_texture_limit_matches_the_reference(kind, mode):
    scene = sparse_scene(mode, skipping=kind)
    with glvol.Renderer(max_texture_size=16) as small:
        image = small.render(scene)
        assert small.last_bricks["texture_size"] == (16, 16, 16)
        assert small.last_skipping["occupied"] < small.last_skipping["bricks"] // 4
    expected = glvol.reference.render(scene, refine=scene.render.refine)
    assert float(np.abs(expected).max()) > 0.1
    np.testing.assert_allclose(image, expected, rtol=0, atol=TOLERANCE["same_step"])


@pytest.mark.parametrize("kind", ["hierarchy", "segments"])
@pytest.mark.parametrize("mode, filter", [("dvr", "linear"), ("mip", "nearest"), ("iso", "linear"),
                                          ("dvr", "catmull-rom")])
def test_lazy_volumes_skip_inside_bricks_as_the_single_texture(renderer, tmp_path, kind, mode, filter):
    """A memory-mapped volume gets the single texture's 8-voxel ranges from a pass over its
    slabs (glvol.bricks.brick_value_ranges, bounded memory) instead of being refused: the
    bricked, lazily read render equals the in-memory single texture with the same kind."""
    from glvol.stores import LazyVolume, open_npy

    scene = sparse_scene(mode, skipping=kind, filter=filter)
    np.save(tmp_path / "v.npy", scene.volume.data)
    lazy = scene.replace(volume=LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy")).with_render(brick_size=16)
    single = _outputs(renderer, scene)
    _check_equal(scene, single, _outputs(renderer, lazy))
    assert renderer.last_skipping["occupied"] < 0.5 * renderer.last_skipping["bricks"]


@pytest.mark.parametrize("kind", ["hierarchy", "segments"])
def test_a_sparse_store_skips_inside_bricks_reading_only_its_stored_chunks(renderer, tmp_path, kind):
    """A sparse zarr store: the 8-voxel ranges come from its stored chunks only (absent chunks
    are the fill value, unread); the image equals the in-memory single texture's."""
    from glvol import stores

    scene = sparse_scene("dvr", skipping=kind)
    z = sparse_zarr(tmp_path / "s.zarr", scene.volume.data, 16)
    presence = stores.chunk_presence(z)
    assert presence is not None and presence.present.mean() < 0.5  # the sparse path
    lazy = scene.replace(volume=stores.LazyVolume(z, name="s.zarr")).with_render(brick_size=16)
    _check_equal(scene, _outputs(renderer, scene), _outputs(renderer, lazy))


@pytest.mark.parametrize("kind", ["none", "hierarchy"])
def test_a_lazy_volume_refuses_cubic_in_one_line(renderer, tmp_path, kind):
    """The cubic prefilter needs the whole volume in memory (cubic.texture_coefficients refuses a
    lazy one, for the bricks' textures and the skipping ranges alike)."""
    from glvol.stores import LazyVolume, open_npy

    scene = sparse_scene("dvr", skipping=kind, filter="cubic")
    np.save(tmp_path / "v.npy", scene.volume.data)
    lazy = scene.replace(volume=LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy")).with_render(brick_size=16)
    with pytest.raises(UnsupportedError, match="v.npy: filter \"cubic\" prefilters the whole volume") as info:
        renderer.render(lazy)
    assert "\n" not in str(info.value)


def test_lazy_reconstruction_ranges_equal_the_in_memory_ones(tmp_path):
    """skipping.reconstruction_ranges of a lazily read volume (slab by slab) against the whole
    array's, for every filter a lazy volume allows; cubic prefilters the whole volume: refused."""
    from glvol import skipping
    from glvol.stores import LazyVolume, open_npy

    data = (np.random.default_rng(2).random((21, 18, 27)) ** 3).astype(np.float32)
    np.save(tmp_path / "v.npy", data)
    lazy = LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy")
    for filter in ("nearest", "linear", "linear-exact", "catmull-rom", "bspline"):
        expected = skipping.reconstruction_ranges(glvol.Volume(data), filter)
        actual = skipping.reconstruction_ranges(lazy, filter)
        np.testing.assert_array_equal(actual.lo, expected.lo)
        np.testing.assert_array_equal(actual.hi, expected.hi)
        assert actual.size_xyz == expected.size_xyz and actual.brick == expected.brick
    with pytest.raises(UnsupportedError, match="cubic"):
        skipping.reconstruction_ranges(lazy, "cubic")


@pytest.mark.parametrize("sparse", [False, True])
def test_lazy_ranges_within_a_box_read_only_the_box(tmp_path, monkeypatch, sparse):
    """skipping.reconstruction_ranges of a lazily read volume with a ``box`` (a sort-last region's
    bricks and apron) read no voxel outside it (a sparse store: no stored chunk that misses it);
    a brick whose footprint meets the box has a range that holds its voxels in the box and lies
    within its whole-volume range (a fill value may widen it); the others are ``unread``, and
    occupied for every classification rule."""
    from glvol import skipping, stores

    rng = np.random.default_rng(5)
    data = (rng.random((30, 26, 35)) ** 3).astype(np.float32)
    if sparse:  # most chunks absent (fill 0)
        data[:, 13:, :] = 0.0
        data[:, :, 14:21] = 0.0
    z = sparse_zarr(tmp_path / "v.zarr", data, 7)
    presence = stores.chunk_presence(z)
    assert presence is not None and (presence.present.mean() < 0.5) == sparse
    read = []
    if sparse:
        original = stores.StoredChunks.read_chunk
        monkeypatch.setattr(stores.StoredChunks, "read_chunk",
                            lambda self, coords: read.append(coords) or original(self, coords))
    else:
        original = stores.BoxReads.__getitem__

        def recorded(self, key):
            block = original(self, key)
            read.append(None)
            return block
        monkeypatch.setattr(stores.BoxReads, "__getitem__", recorded)
    lazy = stores.LazyVolume(z, name="v.zarr")
    box = ((9, 27), (3, 17), (12, 30))  # x, y, z
    (x0, x1), (y0, y1), (z0, z1) = box
    for filter, apron in (("linear", 1), ("bspline", 2)):
        read.clear()
        whole = skipping.reconstruction_ranges(glvol.Volume(data), filter)
        ranges = skipping.reconstruction_ranges(lazy, filter, box=box)
        assert read  # through the box's reader
        if sparse:
            for c in read:
                lo = np.asarray(c) * 7
                assert presence.present[c] and np.all(lo < (z1, y1, x1)) and np.all((z0, y0, x0) < lo + 7), c
        inside = np.full(data.shape, np.nan, np.float32)
        inside[z0:z1, y0:y1, x0:x1] = data[z0:z1, y0:y1, x0:x1]
        assert ranges.unread is not None and ranges.unread.any() and not ranges.unread.all()
        for bz, by, bx in np.ndindex(ranges.lo.shape):
            block = inside[max(0, 8 * bz - apron):8 * bz + 8 + apron, max(0, 8 * by - apron):8 * by + 8 + apron,
                           max(0, 8 * bx - apron):8 * bx + 8 + apron]
            meets = bool(np.isfinite(block).any())
            assert ranges.unread[bz, by, bx] == (not meets), (filter, bz, by, bx)
            if meets:
                assert ranges.lo[bz, by, bx] <= np.nanmin(block) and np.nanmax(block) <= ranges.hi[bz, by, bx]
                assert whole.lo[bz, by, bx] <= ranges.lo[bz, by, bx] or ranges.lo[bz, by, bx] == 0.0
                assert ranges.hi[bz, by, bx] <= whole.hi[bz, by, bx]
        alpha = np.zeros(256)  # a TF that occupies nothing: only the unread bricks are occupied
        for rule in skipping.RULES:
            np.testing.assert_array_equal(skipping.tf_occupancy(ranges, alpha, (255.0, 0.0), rule), ranges.unread)
        np.testing.assert_array_equal(skipping.iso_occupancy(ranges, (5.0,), 1.0, 0.0), ranges.unread)
        assert np.all(skipping.brick_value_bounds(ranges, "mip")[ranges.unread] == np.inf)


def test_box_reads_fill_outside_with_the_nearest_voxel_inside():
    """stores.BoxReads: a block's part in the box is read, the rest is its nearest voxel in the box
    (so a block's min and max are those of its part inside); a block that misses it is zeros, unread."""
    from glvol.stores import BoxReads

    data = np.arange(6 * 5 * 4, dtype=np.float32).reshape(6, 5, 4)
    reads = []

    class Recorded:
        shape, dtype = data.shape, data.dtype

        def __getitem__(self, key):
            reads.append(key)
            return data[key]

    view = BoxReads(Recorded(), ((1, 3), (2, 5), (0, 4)))  # x, y, z
    block = view[0:6, 0:5, 0:4]
    assert reads == [(slice(0, 4), slice(2, 5), slice(1, 3))]
    np.testing.assert_array_equal(block, data[np.clip(np.arange(6), 0, 3)][:, np.clip(np.arange(5), 2, 4)]
                                  [:, :, np.clip(np.arange(4), 1, 2)])
    reads.clear()
    np.testing.assert_array_equal(view[4:6, 0:2, 0:1], np.zeros((2, 2, 1)))
    assert reads == []


def test_auto_stays_whole_bricks_only(renderer):
    """``auto`` in bricks needs no pass over the volume: it resolves to proxy (empty bricks)."""
    scene = sparse_scene("dvr", skipping="auto", brick_size=8)
    assert renderer.features_for(scene).skipping == "proxy"


@pytest.mark.parametrize("kind, mode", [("hierarchy", "dvr"), ("segments", "mip"), ("hierarchy", "iso")])
def test_sort_last_regions_skip_inside_their_bricks(farm_client, kind, mode):
    """Sort-last's regions are drawn by the same brick draws: with the in-brick walk the
    composite still equals the single process's single texture."""
    from glvol import sortlast

    from .conftest import get_renderer

    farm_client.wait_for_workers(2, timeout=60)
    scene = sparse_scene(mode, skipping=kind, brick_size=8, termination=1.0)
    renderer = get_renderer("egl")
    renderer.make_current()
    want = renderer.render(scene)
    result = sortlast.render(scene, client=farm_client)
    assert float(want[..., 3].max()) > 0.1
    np.testing.assert_allclose(result.color, want, rtol=0, atol=EXACT)


def test_bench_bricks_skipping_quick_writes_csv(tmp_path, renderer):
    import csv

    from glvol import cli

    assert cli.main(["bench", "bricks-skipping", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "bricks-skipping.csv")))
    assert len(rows) == 16 and all(float(r["max_diff"]) <= EXACT for r in rows)
    samples = {(r["mode"], r["layout"], r["skipping"]): int(r["samples"]) for r in rows}
    for mode in ("dvr", "mip"):
        for kind in ("hierarchy", "segments"):
            assert samples[(mode, "bricked", kind)] <= samples[(mode, "single", kind)]
            assert samples[(mode, "bricked", kind)] < 0.5 * samples[(mode, "bricked", "proxy")]


@pytest.mark.parametrize("kind", ["proxy", "segments", "hierarchy"])
def test_mip_with_a_tf_visible_at_zero_draws_the_bricks_of_zeros(renderer, kind):
    """The single texture's proxy and segment lists leave out the bricks whose every sample is
    0 and start the running maximum of a ray that has a sample at 0 (glvol.skipping.value_floor).
    A brick draw cannot know whether its ray has a sample elsewhere, so bricks of zeros are
    drawn: a ray through them alone shows tf(0) (alpha 0.05 here), as in the single texture."""
    grey = TransferFunction(((0.0, 0, 0, 0, 0.05), (1.0, 1, 1, 1, 1.0)))
    scene = sparse_scene("mip", skipping=kind).replace(transfer=grey)
    single = renderer.render(scene)
    assert (np.abs(single[..., 3] - 0.05) < 1e-3).mean() > 0.1  # rays that meet only zeros
    for brick in (6, 16):
        np.testing.assert_allclose(renderer.render(scene.with_render(brick_size=brick)), single, rtol=0, atol=EXACT)


ORTHO = glvol.Camera(eye=(5.0, -30.0, 40.0), target=(0, 0, 0), projection="orthographic", ortho_height=60.0)
INSIDE = glvol.Camera(eye=(2.0, 1.0, 3.0), target=(0, 0, -10), fov=70.0)


@pytest.mark.parametrize("kind", ["hierarchy", "segments"])
@pytest.mark.parametrize("mode", ["dvr", "iso"])
@pytest.mark.parametrize("camera", [ORTHO, INSIDE], ids=["orthographic", "inside"])
def test_in_brick_skipping_with_a_clip_plane_orthographic_and_from_inside(renderer, kind, mode, camera):
    """Rays that start inside the volume (segment lists: boxes holding the start show only
    their exits) and intervals cut by a clip plane: the walk in each brick uses the ray's
    interval, cut where the single pass cuts it."""
    from glvol.scene import ClipPlane

    scene = sparse_scene(mode, skipping=kind).replace(camera=camera,
                                                       clips=(ClipPlane(normal=(1.0, 0.3, 0.0), offset=2.0),))
    single = _outputs(renderer, scene)
    tiled = _outputs(renderer, scene.with_render(brick_size=16))
    _check_equal(scene, single, tiled)
