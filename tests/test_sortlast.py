"""Sort-last rendering (glvol.sortlast, glvol.compose): one frame across the farm's 2 workers.

Every composite is compared with the single-process, single-texture render
of the same scene on the same device.  Tolerance 1e-5 per channel
(``SORT_LAST``): the regions run the bricked path's code (≤ 6e-7 from the
single texture, docs/bricks.md) and the composite re-associates float32
sums (over: ``F + (1 - F.a) B``, average: the region sums added), a few
ulps of values ≤ 1.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import glvol
from glvol import compose, farm, io, regions, sortlast, synthetic
from glvol.bricks import BrickGrid
from glvol.cli import main
from glvol.errors import UnsupportedError
from glvol.stores import LazyVolume

from .conftest import get_renderer
from .helpers import ChunkCounter, HeldChunkServer, require_module

SORT_LAST = 1e-5
# dvr depth against the single texture, relative: the bricked path's own difference (its
# linear-filter weights move T by ulps where it crosses 0.5; measured ≤ 4e-6 of ~143 world units)
DEPTH_RTOL = 1e-5
TF = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.05), (1.0, 1.0, 0.8, 0.3, 0.6)))
# minip: the inverted blobs, seen through the mirrored TF (the minimum is where a blob is)
TF_MINIP = glvol.TransferFunction(((0.0, 1.0, 0.8, 0.3, 0.6), (0.7, 0.2, 0.5, 1.0, 0.05), (1.0, 0, 0, 0, 0)))
OUTSIDE = glvol.Camera(eye=(70, 30, 90), target=(0, 0, 0), fov=30.0)
INSIDE = glvol.Camera(eye=(3, 2, 5), target=(0, 0, -30), fov=60.0)  # the box is 40 x 40 x 60
ORTHO = glvol.Camera(eye=(-70, 30, -90), target=(0, 0, 0), projection="orthographic", ortho_height=80.0)


def base_scene(isos=(), **render) -> glvol.Scene:
    settings = dict(width=48, height=40, step=0.5, termination=1.0)
    settings.update(render)
    return glvol.Scene(volume=glvol.Volume(synthetic.blobs(40), spacing=(1.0, 1.0, 1.5)), transfer=TF,
                       camera=OUTSIDE, isos=isos, render=glvol.RenderSettings(**settings))


def single_process(scene: glvol.Scene, depth: bool = False) -> Any:
    renderer = get_renderer("egl")
    renderer.make_current()
    return renderer.render(scene, depth=depth)


def assert_composite_exact(client, scene: glvol.Scene, parts: int | None = None, hits: int = 0) -> Any:
    """``sortlast.render(scene)`` with depth against the single process: colour within SORT_LAST,
    depths identical, more than ``hits`` pixels with a depth.  Returns (result, colour, depth)."""
    color, depth = single_process(scene, depth=True)
    found = np.isfinite(depth)
    assert found.sum() > hits
    result = sortlast.render(scene, client=client, depth=True, **({} if parts is None else {"parts": parts}))
    np.testing.assert_allclose(result.color, color, rtol=0, atol=SORT_LAST)
    np.testing.assert_array_equal(result.depth, depth)
    return result, color, depth


@pytest.fixture
def client(farm_client):
    farm_client.wait_for_workers(2, timeout=60)
    return farm_client


# ----------------------------------------------------------------- the split and the order (numpy)

@pytest.mark.parametrize("size,brick,parts", [((40, 40, 40), 6, 2), ((64, 20, 33), 6, 5), ((30, 30, 30), 14, 8)])
def test_kd_split_partitions_the_grid_and_balances_voxels(size, brick, parts):
    grid = BrickGrid(size, brick)
    leaves = regions.kd_split(grid, parts).leaves()
    assert [leaf.leaf for leaf in leaves] == list(range(parts))
    owners = sum(leaf.box.mask(grid).astype(int) for leaf in leaves)
    np.testing.assert_array_equal(owners, 1)  # every brick in exactly one region
    voxels = [leaf.box.voxels(grid) for leaf in leaves]
    assert sum(voxels) == math.prod(size)
    if parts == 2:  # one cut: the best brick face; 40 voxels in bricks of 6 cut at 18 | 22
        assert sorted(voxels) == [18 * 40 * 40, 22 * 40 * 40]


def test_too_many_regions_for_the_grid_is_one_line():
    with pytest.raises(UnsupportedError, match="8 regions but the brick grid has only 1 bricks"):
        regions.kd_split(BrickGrid((10, 10, 10), 14), 8)


@pytest.mark.parametrize("camera", [OUTSIDE, INSIDE, ORTHO], ids=["outside", "inside", "ortho"])
def test_visibility_order_holds_along_random_rays(camera):
    """Along every ray the regions of its sample points come in the order the composite uses."""
    scene = base_scene().replace(camera=camera)
    grid = BrickGrid(scene.volume.size_xyz, 6)
    tree = regions.kd_split(grid, 7)
    eye_voxel, direction = regions.view_of(scene)
    rank = {leaf: i for i, leaf in enumerate(regions.visibility_order(tree, grid, eye_voxel, direction))}
    owner = np.zeros(grid.count[::-1], int)
    for leaf in tree.leaves():
        owner[leaf.box.mask(grid)] = leaf.leaf
    rng = np.random.default_rng(3)
    size = np.asarray(grid.size_xyz, float)
    spacing = np.asarray(scene.volume.spacing)
    for _ in range(300):
        if eye_voxel is None:  # parallel rays from a random point of a plane in front of the box
            origin = np.asarray(camera.eye) + rng.uniform(-40, 40, 3)
            d = direction
        else:
            origin = np.asarray(camera.eye, float)
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
        points = origin + np.linspace(0, 250, 4000)[:, None] * d
        u = points / spacing + size / 2
        inside = np.all((u >= 0) & (u < size), axis=1)
        b = np.clip(np.floor(u[inside] / grid.brick).astype(int), 0, np.asarray(grid.count) - 1)
        ranks = [rank[owner[z, y, x]] for x, y, z in b]
        assert ranks == sorted(ranks)


def test_combiners_against_sequential_accumulation():
    """over of two tiles = one front-to-back accumulation; max/min/sum; identity outside a rect."""
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (1, 4, 3, 4)).astype(np.float32)  # (passes, channels, h, w)
    a[:, :3] *= a[:, 3:4]  # premultiplied
    b = rng.uniform(0, 1, (1, 4, 5, 2)).astype(np.float32)
    b[:, :3] *= b[:, 3:4]
    front, back = compose.Tile((1, 0, 5, 3), a), compose.Tile((2, 1, 4, 6), b)
    out = compose.combine("dvr", front, back)
    assert out.rect == (1, 0, 5, 6)
    whole_f = compose.resolve("dvr", front, width=6, height=7, table=None, tf_map=(0, 0), background=None)
    whole_b = compose.resolve("dvr", back, width=6, height=7, table=None, tf_map=(0, 0), background=None)
    want = whole_f + (1 - whole_f[..., 3:4]) * whole_b
    got = compose.resolve("dvr", out, width=6, height=7, table=None, tf_map=(0, 0), background=None)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-7)
    assert np.all(got[6] == 0) and np.all(got[:, 0] == 0)  # nothing outside both rects
    for mode, op in (("mip", np.maximum), ("minip", np.minimum), ("average", np.add)):
        c = compose.CHANNELS[mode]
        f = compose.Tile((0, 0, 2, 2), rng.uniform(0, 1, (1, c, 2, 2)).astype(np.float32))
        k = compose.Tile((0, 0, 2, 2), rng.uniform(0, 1, (1, c, 2, 2)).astype(np.float32))
        np.testing.assert_array_equal(compose.combine(mode, f, k).data, op(f.data, k.data))


# ----------------------------------------------------------------- composites on 2 workers

@pytest.mark.parametrize("mode,camera", [("dvr", OUTSIDE), ("mip", OUTSIDE), ("minip", OUTSIDE),
                                         ("average", OUTSIDE), ("dvr", INSIDE), ("dvr", ORTHO), ("mip", ORTHO)],
                         ids=["dvr", "mip", "minip", "average", "dvr-inside", "dvr-ortho", "mip-ortho"])
def test_composite_equals_single_process(client, mode, camera):
    scene = base_scene(mode=mode).replace(camera=camera)
    if mode == "minip":
        scene = scene.replace(volume=glvol.Volume(1 - synthetic.blobs(40), spacing=(1.0, 1.0, 1.5)), transfer=TF_MINIP)
    want = single_process(scene)
    result = sortlast.render(scene, client=client)
    np.testing.assert_allclose(result.color, want, rtol=0, atol=SORT_LAST)
    assert float(want[..., 3].max()) > 0.1  # the frame is not empty
    assert len(result.tasks) == 2 and len({t["pid"] for t in result.tasks.values()}) == 2  # both workers
    tiles = [t["tile"] for t in result.tasks.values()]
    assert all(not tile.empty for tile in tiles)
    if camera is not INSIDE:  # each tile is cropped to its region's footprint, not the whole frame
        assert all(tile.data.shape[2] * tile.data.shape[3] < 48 * 40 for tile in tiles)
        assert result.tile_bytes < 2 * 48 * 40 * 4 * compose.CHANNELS[mode]


def test_more_regions_than_workers_background_and_jitter_passes(client):
    scene = base_scene(background=(0.2, 0.3, 0.4), jitter=True, samples=2)
    want = single_process(scene)
    result = sortlast.render(scene, client=client, parts=5)
    assert sorted(result.order) == list(range(5))
    np.testing.assert_allclose(result.color, want, rtol=0, atol=SORT_LAST)
    assert all(t["tile"].data.shape[0] == 2 for t in result.tasks.values())  # one state per pass


ISO_OPAQUE = (glvol.IsoSurface(value=0.5, color=(1.0, 0.6, 0.3)),)
ISO_TWO = (glvol.IsoSurface(value=0.35, color=(0.3, 0.6, 1.0)), glvol.IsoSurface(value=0.6, color=(1.0, 0.5, 0.2)))


@pytest.mark.parametrize("camera,parts,isos,render", [(OUTSIDE, 2, ISO_OPAQUE, {}), (INSIDE, 5, ISO_OPAQUE, {}),
                                                      (ORTHO, 5, ISO_TWO, dict(jitter=True, samples=2))],
                         ids=["outside-2", "inside-5", "ortho-5-two-isos-jitter"])
def test_opaque_iso_composite_equals_single_process(client, camera, parts, isos, render):
    """First-hit opaque iso: the nearest region with a hit gives colour and depth (a crossing
    belongs to the region of its later sample, which takes the sample in front as its previous
    one).  Depths identical to the single texture's; colour within SORT_LAST."""
    scene = base_scene(mode="iso", isos=isos, **render).replace(camera=camera, transfer=None)  # iso needs no TF
    result, color, depth = assert_composite_exact(client, scene, parts, hits=50)
    found = np.isfinite(depth)
    # rays with hits in two regions: only the front one counts
    hits = sum(int(np.isfinite(t["tile"].data[0, 4]).sum()) for t in result.tasks.values())
    assert hits > found.sum()


def test_iso_crossings_straddling_a_region_face(client, monkeypatch):
    """A ramp whose iso surface is the k-d split face: every hit's two samples lie in the two
    regions.  The composite equals the single texture; without the region's sample in front
    (``BrickPass.region_previous`` off, in one process) most of those hits are lost."""
    scene = base_scene(mode="iso", isos=ISO_OPAQUE)
    _, _, grid, tree = sortlast.prepare(scene, 2)
    n = scene.volume.size_xyz[tree.axis]
    face = tree.split * grid.brick  # texel coordinate of the face; texel i's centre is at i + 0.5
    ramp = ((np.arange(n, dtype=np.float32) + 0.5) / n).reshape([-1 if a == tree.axis else 1 for a in (2, 1, 0)])
    data = np.broadcast_to(ramp, scene.volume.data.shape).astype(np.float32)
    iso = (glvol.IsoSurface(value=float(face / n), color=(1.0, 0.6, 0.3)),)
    scene = scene.replace(volume=glvol.Volume(data, spacing=(1.0, 1.0, 1.5)), isos=iso)
    _, _, depth = assert_composite_exact(client, scene, hits=300)
    found = np.isfinite(depth)
    renderer = get_renderer("egl")
    renderer.make_current()
    monkeypatch.setattr(renderer.bricks, "region_previous", False)
    without = sortlast.render_local(renderer, scene, 2, depth=True)
    lost = found & ~np.isfinite(without.depth)
    assert lost.sum() > 0.5 * found.sum()


ISO_TRANSLUCENT = (glvol.IsoSurface(value=0.35, color=(0.3, 0.6, 1.0), opacity=0.4),
                   glvol.IsoSurface(value=0.6, color=(1.0, 0.5, 0.2), opacity=0.7))


@pytest.mark.parametrize("camera,parts,isos,render,continued", [
    (OUTSIDE, 2, ISO_TRANSLUCENT, {}, 0),
    (OUTSIDE, 2, ISO_TRANSLUCENT, dict(termination=0.9), 10),
    (INSIDE, 5, ISO_TRANSLUCENT, dict(termination=0.9), 20),
    (ORTHO, 5, ISO_TRANSLUCENT, dict(termination=0.9, jitter=True, samples=2), 10),
    (OUTSIDE, 2, ISO_TWO, dict(adaptive=True, refine=6), 0),
    (INSIDE, 5, ISO_TRANSLUCENT, dict(adaptive=True, termination=0.9), 20),
    (ORTHO, 5, ISO_TRANSLUCENT, dict(adaptive=True, step=1.5, termination=0.9), 10)],
    ids=["translucent-2", "translucent-2-termination", "translucent-inside-5", "translucent-ortho-5-jitter",
         "adaptive-opaque-2", "adaptive-translucent-inside-5", "adaptive-translucent-ortho-5-coarse"])
def test_translucent_and_adaptive_iso_composite_equals_single_process(client, camera, parts, isos, render,
                                                                      continued):
    """Translucent iso composites its hits front to back (dvr's over; the depth is the front-most
    region's first hit), and early termination pauses and re-renders a ray as dvr's does.
    Adaptive sub-sampling depends only on the pair of samples it refines (and the volume's
    Lipschitz bound), which belongs to the region of its later sample: exact too.  Colour
    within SORT_LAST, depths identical."""
    scene = base_scene(mode="iso", isos=isos, **render).replace(camera=camera, transfer=None)
    result, color, depth = assert_composite_exact(client, scene, parts, hits=50)
    assert result.second.pixels >= continued and (result.second.rounds >= 1) == (continued > 0)
    if continued:  # the first round's tiles alone (each region's hits from T = 1) are not the image
        width, height = scene.render.width, scene.render.height
        tiles = [result.tasks[i]["tile"] for i in result.order]
        plain = compose.fold("dvr", [compose.Tile(t.rect, t.data[:, :4]) for t in tiles], width, height)
        plain = compose.resolve("dvr", plain, width=width, height=height, table=None, tf_map=(0.0, 0.0),
                                background=None)
        assert float(np.abs(plain - color).max()) > 1e-3


def test_adaptive_iso_sub_samples_in_the_test_scenes():
    """The adaptive rows above do sub-sample: adaptive finds hits that the plain march misses
    (or moves them), so the two differ."""
    scene = base_scene(mode="iso", isos=ISO_TRANSLUCENT, step=1.5).replace(camera=ORTHO, transfer=None)
    plain = single_process(scene)
    adaptive = single_process(scene.with_render(adaptive=True))
    assert float(np.abs(plain - adaptive).max()) > 1e-3


def test_translucent_iso_crossings_straddling_a_region_face(client):
    """The ramp of the opaque test with a translucent surface on the split face and termination:
    every hit's samples lie in the two regions; colour and depths equal the single texture's."""
    scene = base_scene(mode="iso", isos=ISO_OPAQUE, termination=0.9)
    _, _, grid, tree = sortlast.prepare(scene, 2)
    n = scene.volume.size_xyz[tree.axis]
    face = tree.split * grid.brick
    ramp = ((np.arange(n, dtype=np.float32) + 0.5) / n).reshape([-1 if a == tree.axis else 1 for a in (2, 1, 0)])
    data = np.broadcast_to(ramp, scene.volume.data.shape).astype(np.float32)
    isos = (glvol.IsoSurface(value=float(face / n), color=(1.0, 0.6, 0.3), opacity=0.5),
            glvol.IsoSurface(value=float((face + 3) / n), color=(0.2, 0.6, 1.0), opacity=0.5))
    scene = scene.replace(volume=glvol.Volume(data, spacing=(1.0, 1.0, 1.5)), isos=isos, transfer=None)
    for adaptive in (False, True):
        assert_composite_exact(client, scene.with_render(adaptive=adaptive), hits=300)


# denser than TF: most rays reach termination = 0.99, many of them inside the region behind the first
TF_DENSE = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.3), (1.0, 1.0, 0.8, 0.3, 1.0)))


@pytest.mark.parametrize("parts,render,continued", [
    (2, {}, 100), (5, dict(jitter=True, samples=2, background=(0.2, 0.3, 0.4)), 100),
    (2, dict(step=0.06, width=24, height=20), 20)], ids=["2-regions", "5-regions-jitter", "compensation"])
def test_early_termination_composite_equals_single_process(client, parts, render, continued):
    """With termination = 0.99 the rays whose threshold falls inside a region behind the first
    are continued from the state in front (the second round) and end where the single pass's
    do: the composite equals it, where folding the first round's tiles alone is off by up to
    1 - termination."""
    scene = base_scene(termination=0.99, **render).replace(transfer=TF_DENSE)
    bricked, features, grid, tree = sortlast.prepare(scene, parts)
    assert features.termination and features.compensation == ("step" in render)
    want = single_process(scene)
    result = sortlast.render(scene, client=client, parts=parts)
    np.testing.assert_allclose(result.color, want, rtol=0, atol=SORT_LAST)
    assert result.second.pixels >= continued and result.second.rounds >= 1
    assert result.second.rays >= result.second.pixels * scene.render.samples // 2
    width, height = scene.render.width, scene.render.height
    plain = compose.resolve("dvr", compose.fold("dvr", [result.tasks[i]["tile"] for i in result.order], width, height),
                            width=width, height=height, table=None, tf_map=(0.0, 0.0),
                            background=scene.render.background)
    assert float(np.abs(plain - want).max()) > 1e-3


def test_second_round_draws_only_the_continued_pixels_rect():
    """A seeded region drawn with the seed's rect as scissor (what the second round does) gives
    the same states over the rect as one drawn over the whole frame, and leaves every pixel
    outside it as uploaded."""
    renderer = get_renderer("egl")
    renderer.make_current()
    scene = base_scene(termination=0.99).replace(transfer=TF_DENSE)
    bricked, features, grid, tree = sortlast.prepare(scene, 2)
    local = sortlast.render_local(renderer, scene, 2)
    assert local.second.pixels > 50
    width, height = scene.render.width, scene.render.height
    fold = compose.TerminatingFold.start(1, width, height, 1.0 - 0.99)
    fold.sweep([local.tasks[i]["tile"] for i in local.order])
    k, mask = next(iter(fold.paused().items()))
    seed = fold.seed(mask)
    x0, y0, x1, y1 = seed.rect
    assert (x1 - x0) * (y1 - y0) < width * height
    region = next(leaf.box for leaf in tree.leaves() if leaf.leaf == local.order[k])
    seeds = sortlast.seed_states(features, seed, width, height)
    outside = np.ones((height, width), bool)
    outside[y0:y1, x0:x1] = False
    seeds[0][0][..., 0][outside] = 0.0  # outside the rect, fresh rays (flag 0) that a draw would march
    _, whole = renderer.render_region_states(bricked, region, seeds)
    _, cropped = renderer.render_region_states(bricked, region, seeds, rect=seed.rect)
    for a, b in zip(whole[0], cropped[0], strict=True):
        np.testing.assert_array_equal(a[y0:y1, x0:x1], b[y0:y1, x0:x1])
    for b, uploaded in zip(cropped[0], seeds[0], strict=True):
        np.testing.assert_array_equal(b[outside], uploaded[outside])
    assert int((whole[0][0][..., 0][outside] != 0.0).sum()) > 100  # the full draw marched them


def test_terminating_fold_pauses_ends_and_drops():
    """One pixel per case, three tiles front to back (transmittance T of each tile alone):
    a ray whose first coloured tile reaches the threshold ends there and takes no later tile;
    one that holds colour and crosses it in a later tile pauses there; one that never
    reaches it is folded as compose.fold folds it; a resumed ray goes on or ends."""
    def tile(ts):  # premultiplied grey of alpha 1 - T per pixel
        a = 1.0 - np.asarray(ts, np.float32)
        return compose.Tile((0, 0, 3, 1), np.stack([a * 0.5, a * 0.5, a * 0.5, a])[None, :, None, :])
    tiles = [tile([0.005, 0.5, 0.9]), tile([0.5, 0.01, 0.9]), tile([0.5, 0.5, 0.9])]
    fold = compose.TerminatingFold.start(1, 3, 1, 0.01)
    fold.sweep(tiles)
    assert fold.status[0, 0].tolist() == [compose.DONE, compose.PAUSED, compose.ACTIVE]
    assert fold.position[0, 0].tolist() == [1, 1, 3]
    np.testing.assert_allclose(fold.frame.data[0, 3, 0, 0], 0.995, atol=1e-7)  # tiles 2 and 3 dropped
    np.testing.assert_allclose(fold.frame.data[0, :, 0, 2],
                               compose.fold("dvr", tiles, 3, 1).data[0, :, 0, 2], atol=1e-7)
    paused = fold.paused()
    assert list(paused) == [1] and paused[1][0, 0].tolist() == [False, True, False]
    seed = fold.seed(paused[1])
    assert seed.rect == (1, 0, 2, 1) and seed.rays == 1
    np.testing.assert_allclose(seed.data[0, 3, 0, 0], 0.5, atol=1e-7)  # the state in front: tile 1's
    fold.resume(1, seed, np.full((1, 4, 1, 1), 0.995, np.float32), np.array([[[True]]]))
    fold.sweep(tiles)
    assert fold.status[0, 0].tolist() == [compose.DONE] * 2 + [compose.ACTIVE] and fold.paused() == {}
    np.testing.assert_allclose(fold.frame.data[0, 3, 0, 1], 0.995, atol=1e-7)  # tile 3 dropped


def test_running_depth_fold_pauses_where_the_front_has_samples_but_no_depth():
    """mip, one pixel per case, two tiles (value, own depth): a depth in front stays; a front with
    samples but no depth pauses at a tile with a depth of its own, and goes on after its
    re-render; a front without samples takes the tile's depth; a tile without a depth of its
    own cannot hold the ray's.  average: any tile with samples behind an open front pauses."""
    inf = np.inf
    def tile(values, depths):
        return compose.Tile((0, 0, len(values), 1), np.array([[values], [depths]], np.float32)[None])
    tiles = [tile([0.8, 0.3, -inf, 0.3], [10.0, inf, inf, inf]), tile([0.9, 0.9, 0.9, 0.4], [20.0] * 3 + [inf])]
    fold = compose.RunningDepthFold.start("mip", 1, 4, 1)
    fold.sweep(tiles)
    assert fold.status[0, 0].tolist() == [compose.ACTIVE, compose.PAUSED, compose.ACTIVE, compose.ACTIVE]
    np.testing.assert_array_equal(fold.frame.data[0, :, 0], np.array([[0.9, 0.3, 0.9, 0.4], [10.0, inf, 20.0, inf]],
                                                                      np.float32))
    paused = fold.paused()
    assert list(paused) == [1]
    seed = fold.seed(paused[1])
    assert seed.rect == (1, 0, 2, 1) and seed.data[0, :, 0, 0].tolist() == [np.float32(0.3), inf]
    fold.resume(1, seed, np.array([[[[0.9]], [[25.0]]]], np.float32))  # the seeded region's answer
    fold.sweep(tiles)
    assert fold.paused() == {} and fold.frame.data[0, 1, 0, 1] == 25.0
    average = compose.RunningDepthFold.start("average", 1, 2, 1)
    average.sweep([compose.Tile((0, 0, 2, 1), np.array([[[[0.1, 0.0]], [[1.0, 0.0]], [[inf, inf]]]], np.float32)),
                   compose.Tile((0, 0, 2, 1), np.array([[[[0.5, 0.5]], [[1.0, 1.0]], [[30.0, 30.0]]]], np.float32))])
    assert average.status[0, 0].tolist() == [compose.PAUSED, compose.ACTIVE]
    assert average.frame.data[0, 2, 0, 1] == 30.0  # nothing in front: the tile's depth is the ray's


def test_cli_render_with_scheduler(client, tmp_path, capsys):
    scene_file = tmp_path / "s.toml"
    scene_file.write_text('[volume]\nsynthetic = "blobs"\nsize = 24\n'
                          '[transfer]\npoints = [[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.5, 1.0, 0.05], '
                          '[1.0, 1, 0.8, 0.3, 0.6]]\n'
                          '[camera]\neye = [50, 20, 60]\n'
                          '[render]\nwidth = 32\nheight = 32\nmode = "mip"\n')
    out = tmp_path / "out.exr"
    assert main(["render", str(scene_file), "-o", str(out), "--scheduler", client.scheduler.address]) == 0
    np.testing.assert_allclose(io.read_image(out), single_process(glvol.Scene.load(scene_file)),
                               rtol=0, atol=SORT_LAST)
    # what does not decompose: one line, exit 2, before any cluster starts
    for extra, words in ((["--aov", f"steps={tmp_path / 's.exr'}"], "AOVs"),):
        code = main(["render", str(scene_file), "-o", str(tmp_path / "x.png"), "--workers", "2", *extra])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and err[0].startswith("glvol: error: sort-last") and words in err[0], err
    assert not (tmp_path / "x.png").exists()
    # mip's depth output is composited (the seeded second round): identical depths
    depth_file = tmp_path / "d.exr"
    mip_file = tmp_path / "mip.toml"  # a denser TF: more rays reach opacity 0.5
    mip_file.write_text(scene_file.read_text().replace("[1.0, 1, 0.8, 0.3, 0.6]", "[1.0, 1, 0.8, 0.3, 1.0]"))
    assert main(["render", str(mip_file), "-o", str(out), "--depth", str(depth_file),
                 "--scheduler", client.scheduler.address]) == 0
    color, depth = get_renderer("egl").render(glvol.Scene.load(mip_file), depth=True)
    np.testing.assert_allclose(io.read_image(out), color, rtol=0, atol=SORT_LAST)
    np.testing.assert_array_equal(io.read_image(depth_file).reshape(depth.shape), depth)
    assert np.isfinite(depth).sum() > 10
    # dvr's depth output is composited
    scene_file.write_text(scene_file.read_text().replace('mode = "mip"', 'mode = "dvr"'))
    assert main(["render", str(scene_file), "-o", str(out), "--depth", str(depth_file),
                 "--scheduler", client.scheduler.address]) == 0
    color, depth = get_renderer("egl").render(glvol.Scene.load(scene_file), depth=True)
    np.testing.assert_allclose(io.read_image(out), color, rtol=0, atol=SORT_LAST)
    got = io.read_image(depth_file).reshape(depth.shape)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(depth))
    assert np.isfinite(depth).sum() > 50
    np.testing.assert_allclose(got[np.isfinite(depth)], depth[np.isfinite(depth)], rtol=DEPTH_RTOL, atol=0)
    # opaque iso, a scene without [transfer]: colour and identical depths
    iso_file = tmp_path / "iso.toml"
    iso_file.write_text('[volume]\nsynthetic = "blobs"\nsize = 24\n'
                        '[render]\nwidth = 32\nheight = 32\nmode = "iso"\n[[iso]]\nvalue = 0.5\n')
    assert main(["render", str(iso_file), "-o", str(out), "--depth", str(depth_file),
                 "--scheduler", client.scheduler.address]) == 0
    color, depth = get_renderer("egl").render(glvol.Scene.load(iso_file), depth=True)
    np.testing.assert_allclose(io.read_image(out), color, rtol=0, atol=SORT_LAST)
    np.testing.assert_array_equal(io.read_image(depth_file).reshape(depth.shape), depth)
    assert np.isfinite(depth).sum() > 50


@pytest.mark.parametrize("parts,render", [(2, {}), (5, dict(jitter=True, samples=2)), (2, dict(termination=1.0))],
                         ids=["2-regions", "5-regions-jitter", "no-termination"])
def test_dvr_depth_equals_single_process(client, parts, render):
    """dvr's depth (where opacity first reaches 0.5) is found by the same second round: the rays
    whose crossing falls inside a region behind the first that colours them are continued from
    the state in front.  Within DEPTH_RTOL of the single texture's (the bricked path's own
    difference: its linear-filter weights, docs/bricks.md, and the seed's T, some ulps from the
    single pass's); every pixel has a depth in both or in neither."""
    scene = base_scene(**{"termination": 0.99, **render}).replace(transfer=TF_DENSE)
    result = sortlast.render(scene, client=client, parts=parts, depth=True)
    color, depth = single_process(scene, depth=True)
    np.testing.assert_allclose(result.color, color, rtol=0, atol=SORT_LAST)
    found = np.isfinite(depth)
    np.testing.assert_array_equal(np.isfinite(result.depth), found)
    assert found.sum() > 200 and result.second.pixels >= 50
    np.testing.assert_allclose(result.depth[found], depth[found], rtol=DEPTH_RTOL, atol=0)
    # the first round's tiles alone: each region's own crossing, not the ray's
    first = np.stack([np.where(np.isfinite(t["tile"].data[0, 4]), 1, 0).sum() for t in result.tasks.values()])
    assert first.sum() > found.sum()  # rays with a crossing in two regions: only the front one counts


# TF_PEAK's opacity is not monotone: 0.5 or more only in a narrow band around 0.41 and above 0.93
TF_PEAK = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.38, 0.2, 0.5, 1.0, 0.0), (0.41, 0.9, 0.5, 0.2, 1.0),
                                  (0.44, 1.0, 0.8, 0.3, 0.0), (0.86, 1.0, 1.0, 1.0, 0.0), (1.0, 1.0, 1.0, 1.0, 1.0)))
# minip of the inverted blobs: opacity >= 0.5 below ~0.57; average: above a mean of ~0.08 (~0.25)
TF_MINIP_DENSE = glvol.TransferFunction(((0.0, 1.0, 0.8, 0.3, 1.0), (0.8, 0.2, 0.5, 1.0, 0.3), (1.0, 0, 0, 0, 0)))
TF_MEAN = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.1, 0.2, 0.5, 1.0, 0.6), (1.0, 1.0, 0.8, 0.3, 1.0)))
TF_MEAN_HIGH = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.25, 0.2, 0.5, 1.0, 0.5), (1.0, 1.0, 0.8, 0.3, 1.0)))


@pytest.mark.parametrize("mode,camera,parts,tf,render", [
    ("mip", OUTSIDE, 2, TF_DENSE, {}), ("mip", INSIDE, 5, TF_DENSE, {}),
    ("mip", ORTHO, 5, TF_DENSE, dict(jitter=True, samples=2)),
    ("minip", OUTSIDE, 2, TF_MINIP_DENSE, {}), ("minip", ORTHO, 5, TF_MINIP_DENSE, {}),
    ("average", OUTSIDE, 2, TF_MEAN, {}), ("average", INSIDE, 5, TF_MEAN_HIGH, {}),
    ("average", ORTHO, 5, TF_MEAN_HIGH, dict(jitter=True, samples=2))],
    ids=["mip-2", "mip-inside-5", "mip-ortho-5-jitter", "minip-2", "minip-ortho-5", "average-2",
         "average-inside-5", "average-ortho-5-jitter"])
def test_running_value_depth_equals_single_process(client, mode, camera, parts, tf, render):
    """The depth of mip / minip / average (the first sample where the running extreme / mean has
    opacity >= 0.5) across regions: a ray with samples in front but no depth pauses at a region
    that could hold it and is re-rendered seeded with the running value in front (the second
    round).  Depths identical to the single texture's; colour within SORT_LAST."""
    volume = synthetic.blobs(40)
    if mode == "minip":
        volume = 1 - volume
    scene = base_scene(mode=mode, **render).replace(camera=camera, transfer=tf,
                                                    volume=glvol.Volume(volume, spacing=(1.0, 1.0, 1.5)))
    result, color, depth = assert_composite_exact(client, scene, parts, hits=50)
    assert result.second.pixels > 0 and result.second.rounds >= 1
    # the first round's tiles alone: each region's own first qualifying sample, not the ray's
    c = compose.CHANNELS[mode]
    nearest = np.full(depth.shape, np.inf, np.float32)
    for leaf in reversed(result.order):
        tile = result.tasks[leaf]["tile"]
        x0, y0, x1, y1 = tile.rect
        own = tile.data[0, c]
        nearest[y0:y1, x0:x1][np.isfinite(own)] = own[np.isfinite(own)]
    if mode == "average":  # the running mean mixes the front's samples: most regions' own depths are wrong
        assert int((nearest != depth).sum()) > 50


@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_extreme_depth_with_a_non_monotone_tf(client, mode):
    """A TF whose opacity reaches 0.5 only in a narrow band (TF_PEAK): the front region steps
    over the band to a plateau above it (no depth: the plateau's opacity is 0), the region
    behind ramps up through the band from 0 (its own running max qualifies there, the ray's
    does not: its max is the plateau's).  The regions' own depths would put a surface on the
    ramp; the seeded second round finds none, as the single pass.  minip: the same, mirrored."""
    scene = base_scene(mode="mip").replace(transfer=TF_PEAK)
    _, _, grid, tree = sortlast.prepare(scene, 2)
    eye_voxel, direction = regions.view_of(scene)
    axis, face = tree.axis, tree.split * grid.brick
    n = scene.volume.size_xyz[axis]
    i = np.arange(n, dtype=np.float32)
    low_front = regions.near_first(tree, grid, eye_voxel, direction)
    into_front = (face - 1 - i) if low_front else (i - face)  # 0: the front voxel at the face
    into_back = (i - face) if low_front else (face - 1 - i)
    profile = np.where((into_front >= 3) & (into_front <= 8), 0.6, 0.0)
    profile = np.where(into_back >= 4, np.clip((into_back - 4) / 20.0, 0.0, 0.5), profile).astype(np.float32)
    data = np.broadcast_to(profile.reshape([-1 if a == axis else 1 for a in (2, 1, 0)]),
                           scene.volume.data.shape).astype(np.float32)
    tf = TF_PEAK
    if mode == "minip":
        data = 1.0 - data
        tf = glvol.TransferFunction(tuple((1.0 - p[0], *p[1:]) for p in reversed(TF_PEAK.points)))
    scene = scene.replace(volume=glvol.Volume(data, spacing=(1.0, 1.0, 1.5)), transfer=tf).with_render(mode=mode)
    result, _, depth = assert_composite_exact(client, scene)
    nearest = np.full(depth.shape, np.inf, np.float32)  # the front-most region's own depth
    for leaf in reversed(result.order):
        tile = result.tasks[leaf]["tile"]
        x0, y0, x1, y1 = tile.rect
        own = tile.data[0, 1]
        nearest[y0:y1, x0:x1][np.isfinite(own)] = own[np.isfinite(own)]
    assert int((np.isfinite(nearest) & ~np.isfinite(depth)).sum()) > 100  # a surface on the ramp, wrongly


@pytest.mark.parametrize("render,words", [(dict(shadows=True), "shadows read the volume beyond"),
                                          (dict(occlusion=True), "occlusion read the volume beyond"),
                                          (dict(preintegrated=True), "preintegrated = true"),
                                          (dict(accumulation="log"), 'accumulation = "log"')])
def test_what_does_not_decompose_is_refused(render, words):
    scene = base_scene(**render)
    with pytest.raises(UnsupportedError, match=words) as info:
        sortlast.render(scene, workers=2)  # refused before a cluster starts
    assert "\n" not in str(info.value)


def region_reads(client, counted: ChunkCounter) -> dict[int, set[tuple[int, int, int]]]:
    """Per region (its leaf), the chunks of ``counted``'s store that the tasks of that region read
    on the workers, every round together (the task keys name the region: sortlast.render_on), so
    that wherever Dask ran a task its reads count for its region; no other task read any."""
    token = counted.token

    def worker_reads(dask_worker):
        found: dict[str | None, set] = {}
        for volume in dask_worker.plugins[farm.PLUGIN_NAME]._volumes.values():
            if isinstance(volume.data, ChunkCounter) and volume.data.token == token:
                for key, chunks in volume.data.task_reads.items():
                    found.setdefault(key, set()).update(chunks)
        return found

    by_region: dict[int, set[tuple[int, int, int]]] = {}
    for found in client.run(worker_reads).values():
        for key, chunks in found.items():
            assert key is not None and key.startswith("glvol-region-"), key
            by_region.setdefault(int(key.split("-")[2]), set()).update(chunks)
    return by_region


def assert_regions_read_only_their_chunks(client, counted: ChunkCounter, result: Any, brick: int,
                                          apron: int) -> None:
    """Each region's tasks read only the chunks its bricks' cores and ``apron`` voxels meet (and
    none reads them all); the driver read none."""
    assert counted.reads == []
    reads = region_reads(client, counted)
    leaves = result.tree.leaves()
    assert sorted(reads) == [leaf.leaf for leaf in leaves]
    size = counted.shape[::-1]  # x, y, z
    grid = BrickGrid(size, brick)
    c = counted.chunks[0]
    every = math.prod(-(-n // c) for n in size)
    for leaf in leaves:
        (x0, x1), (y0, y1), (z0, z1) = leaf.box.voxel_box(grid)
        allowed = {(k, j, i) for k in range(max(0, z0 - apron) // c, -(-min(size[2], z1 + apron) // c))
                   for j in range(max(0, y0 - apron) // c, -(-min(size[1], y1 + apron) // c))
                   for i in range(max(0, x0 - apron) // c, -(-min(size[0], x1 + apron) // c))}
        assert reads[leaf.leaf] <= allowed and len(reads[leaf.leaf]) < every, \
            (leaf.leaf, sorted(reads[leaf.leaf] - allowed), len(reads[leaf.leaf]))


@pytest.mark.parametrize("skipping", ["auto", "hierarchy", "segments"])
def test_workers_read_only_their_bricks_from_a_chunked_store(client, tmp_path, skipping):
    """Each region's tasks read, from a zarr store, only the chunks its bricks (and their
    one-voxel apron) overlap, also for the skipping inside bricks, whose 8-voxel ranges a region
    gathers from its own voxels (a defect: they were the whole volume's, read by every worker);
    the driver reads none (a sparse store: test_bricks_skipping)."""
    zarr = require_module("zarr")
    data = synthetic.blobs(40).astype(np.float32)
    z = zarr.create_array(str(tmp_path / "v.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32")
    z[:] = data
    counted = ChunkCounter(zarr.open_array(str(tmp_path / "v.zarr"), mode="r"), (8, 8, 8))
    lazy = LazyVolume(counted, name="v.zarr")
    scene = base_scene(brick_size=6, skipping=skipping).replace(volume=lazy)
    result = sortlast.render(scene, client=client)
    np.testing.assert_allclose(result.color, single_process(base_scene().replace(volume=glvol.Volume(data))),
                               rtol=0, atol=SORT_LAST)
    assert_regions_read_only_their_chunks(client, counted, result, 6, apron=1)


def test_adaptive_iso_on_a_chunked_store_reads_only_each_regions_chunks(client, tmp_path):
    """Iso needs the whole volume's value range (its gradient threshold) and adaptive iso its
    Lipschitz bounds: on a lazily read volume the workers gather them from their own regions
    first (region_statistics: the same voxels and neighbour pairs, so the same numbers), so each
    region's tasks still read only its chunks and the apron; the composite equals the single
    process, depths identical."""
    zarr = require_module("zarr")
    data = synthetic.blobs(40).astype(np.float32)
    z = zarr.create_array(str(tmp_path / "v.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32")
    z[:] = data
    counted = ChunkCounter(zarr.open_array(str(tmp_path / "v.zarr"), mode="r"), (8, 8, 8))
    lazy = LazyVolume(counted, name="v.zarr", spacing=(1.0, 1.0, 1.5))
    from glvol.gpu.bricks import brick_apron

    render = dict(mode="iso", isos=ISO_TRANSLUCENT, adaptive=True, termination=0.9)
    scene = base_scene(**render).replace(volume=lazy, transfer=None, camera=ORTHO)
    apron = brick_apron(scene)  # iso's: gradients and samples up to 1.5 steps beyond a brick
    brick = 16 - 2 * apron  # a brick's texture of 16 texels: no padding read beyond the apron
    scene = scene.with_render(brick_size=brick)
    result = sortlast.render(scene, client=client, depth=True)
    color, depth = single_process(scene.replace(volume=glvol.Volume(data, spacing=(1.0, 1.0, 1.5))), depth=True)
    np.testing.assert_allclose(result.color, color, rtol=0, atol=SORT_LAST)
    np.testing.assert_array_equal(result.depth, depth)
    assert np.isfinite(depth).sum() > 50
    assert_regions_read_only_their_chunks(client, counted, result, brick, apron)


def test_region_statistics_give_the_volumes_range_and_lipschitz_bounds():
    """The regions' min, max and neighbour differences, combined, are the whole volume's value
    range and glvol.iso.lipschitz_bounds, exactly; a non-finite voxel is one line."""
    from glvol.errors import VolumeError
    from glvol.iso import lipschitz_bounds

    data = synthetic.blobs(30).astype(np.float32) ** 3
    volume = glvol.Volume(data, spacing=(1.0, 2.0, 0.5))
    grid = BrickGrid(volume.size_xyz, 6)
    stats = [sortlast.region_statistics(data, leaf.box.voxel_box(grid)) for leaf in regions.kd_split(grid, 5).leaves()]
    worst = np.max([s["differences"] for s in stats], axis=0)
    got = worst / volume.storage.scale / np.asarray(volume.spacing, np.float64)
    np.testing.assert_array_equal(got, lipschitz_bounds(volume))
    assert np.all(got > 0)
    assert (min(s["lo"] for s in stats), max(s["hi"] for s in stats)) == (float(data.min()), float(data.max()))
    bad = data.copy()
    bad[3, 4, 5] = np.nan
    with pytest.raises(VolumeError, match=r"v: non-finite voxel .* \[3, 4, 5\]"):
        sortlast.region_statistics(bad, ((0, 30), (0, 30), (0, 30)), "v")


def test_tiles_lie_within_the_projected_footprint(client):
    """The benchmark's model of a tile (the region box projected) bounds what workers return."""
    for camera in (OUTSIDE, ORTHO):
        scene = base_scene().replace(camera=camera)
        result = sortlast.render(scene, client=client)
        grid = BrickGrid(scene.volume.size_xyz, result.brick_size)
        for leaf in result.tree.leaves():
            x0, y0, x1, y1 = result.tasks[leaf.leaf]["tile"].rect
            fx0, fy0, fx1, fy1 = sortlast.footprint(scene, grid, leaf.box)
            assert fx0 <= x0 and fy0 <= y0 and x1 <= fx1 and y1 <= fy1, ((x0, y0, x1, y1), (fx0, fy0, fx1, fy1))
            assert (fx1 - fx0) * (fy1 - fy0) < 48 * 40


def test_bench_rows_quick(client):
    """``glvol bench farm-sortlast``'s three tables at quick sizes: bytes from the tile sizes, and
    every sort-last frame within the tolerance of the in-process single texture."""
    from glvol.bench import farm_sortlast

    rows = farm_sortlast.composite_rows((64,), (2, 4), ("dvr", "mip"), 64, 1)
    assert [(r["tiles"], r["mode"]) for r in rows] == [(2, "dvr"), (2, "mip"), (4, "dvr"), (4, "mip")]
    for row in rows:
        assert row["tile_bytes"] == row["tile_pixels_over_frame"] * row["frame_state_bytes"]
        assert row["composite_ms"] > 0 and row["resolve_ms"] > 0
    scene = farm_sortlast.turntable(glvol.Volume(synthetic.blobs(24)), 1, 32)[0].with_render(termination=1.0)
    frames = farm_sortlast.frame_rows({2: client}, get_renderer("egl"), scene, rounds=1)
    assert [r["variant"] for r in frames][2:] == ["sort-last, 2 worker(s)"]
    assert all(r["max_diff"] <= SORT_LAST for r in frames)
    assert frames[2]["received_bytes"] > frames[2]["sent_bytes"] > 0
    terminated = farm_sortlast.termination_rows({2: client}, get_renderer("egl"), scene.replace(transfer=TF_DENSE),
                                                rounds=1)
    assert [(r["regions"], r["termination"]) for r in terminated] == [(2, 0.99), (4, 0.99), (2, 1.0), (4, 1.0)]
    assert all(r["max_diff"] <= SORT_LAST for r in terminated)
    assert all((r["continued_pixels"] > 0) == (r["termination"] < 1) for r in terminated)


def test_fold_and_tree_give_the_same_composite():
    """The driver's front-to-back fold and the pairwise tree along the k-d split: one order."""
    scene = base_scene()
    grid = BrickGrid(scene.volume.size_xyz, 6)
    tree = regions.kd_split(grid, 6)
    eye_voxel, direction = regions.view_of(scene)
    rng = np.random.default_rng(1)
    tiles = []
    for leaf in tree.leaves():
        x0, y0, x1, y1 = sortlast.footprint(scene, grid, leaf.box)
        data = rng.uniform(0, 1, (1, 4, y1 - y0, x1 - x0)).astype(np.float32)
        data[:, :3] *= data[:, 3:4]
        tiles.append(compose.Tile((x0, y0, x1, y1), data))
    order = regions.visibility_order(tree, grid, eye_voxel, direction)
    folded = compose.fold("dvr", [tiles[i] for i in order], 48, 40)
    paired = regions.composite_tree("dvr", tree, tiles, grid, eye_voxel, direction)
    resolve = dict(width=48, height=40, table=None, tf_map=(0, 0), background=None)
    np.testing.assert_allclose(compose.resolve("dvr", paired, **resolve), compose.resolve("dvr", folded, **resolve),
                               rtol=0, atol=1e-6)
    # over is not commutative: the reverse order is another image (so the comparison above can fail)
    backwards = compose.fold("dvr", [tiles[i] for i in order[::-1]], 48, 40)
    assert float(np.abs(compose.resolve("dvr", backwards, **resolve)
                        - compose.resolve("dvr", folded, **resolve)).max()) > 1e-2


def test_a_scene_file_naming_a_zarr_store_is_opened_lazily_by_each_worker(client, tmp_path):
    zarr = require_module("zarr")
    data = synthetic.blobs(40).astype(np.float32)
    zarr.create_array(str(tmp_path / "v.zarr"), shape=data.shape, chunks=(8, 8, 8), dtype="float32")[:] = data
    (tmp_path / "s.toml").write_text(
        '[volume]\npath = "v.zarr"\n[transfer]\npoints = [[0.0, 0, 0, 0, 0], [0.3, 0.2, 0.5, 1.0, 0.05], '
        '[1.0, 1.0, 0.8, 0.3, 0.6]]\n[camera]\neye = [70, 30, 90]\n[render]\nwidth = 48\nheight = 40\n'
        'step = 0.5\ntermination = 1.0\n')
    scene = glvol.Scene.load(tmp_path / "s.toml")
    assert isinstance(scene.volume, LazyVolume) and farm.volume_key(scene).kind == "file"
    result = sortlast.render(scene, client=client)
    np.testing.assert_allclose(result.color, single_process(scene.replace(volume=glvol.Volume(data))),
                               rtol=0, atol=SORT_LAST)

    def cached_kinds(dask_worker):
        plugin = dask_worker.plugins[farm.PLUGIN_NAME]
        return [type(v).__name__ for key, v in plugin._volumes.items()
                if getattr(key, "path", None) == str((tmp_path / "v.zarr").resolve())]

    assert sorted(client.run(cached_kinds).values()) == [["LazyVolume"], ["LazyVolume"]]


def test_bad_input_found_on_a_worker_fails_the_frame_with_one_line(client, tmp_path):
    """A budget that holds no brick is found by the worker's BrickPass, not by the driver."""
    (tmp_path / "s.toml").write_text('[volume]\nsynthetic = "blobs"\nsize = 20\n'
                                     '[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n'
                                     '[render]\nwidth = 16\nheight = 16\nmemory_budget = "1KiB"\n')
    with pytest.raises(UnsupportedError) as info:
        sortlast.render(glvol.Scene.load(tmp_path / "s.toml"), client=client)
    message = str(info.value)
    assert message.startswith(f"{tmp_path / 's.toml'}: [render] memory_budget: 1,024 bytes hold no brick")
    assert "\n" not in message and "Traceback" not in message


def test_a_volume_fetched_again_by_a_worker_is_not_loaded_again(client):
    """A volume built in code is scattered to every worker, but Dask's active memory manager
    drops the copies no task waits for (ReduceReplicas), and a worker without one fetches the
    volume from a peer for its next task: a new object of the same volume.  The worker's cache
    knows a scattered volume by its Dask key, so nothing is loaded again (a defect: it was known
    by the object's identity, and the worker read and uploaded its bricks again)."""
    import time

    scene = base_scene(brick_size=6)
    first = sortlast.render(scene, client=client)
    (_, future), = sortlast._SCATTERED[scene.volume].values()
    client.amm.run_once()
    deadline = time.monotonic() + 30
    while len(client.who_has(future)[future.key]) > 1:  # the drop is asynchronous
        assert time.monotonic() < deadline, "the memory manager dropped no copy of the volume"
        time.sleep(0.05)
    second = sortlast.render(scene, client=client)
    np.testing.assert_array_equal(second.color, first.color)
    assert len({t["pid"] for t in second.tasks.values()}) == 2  # the worker without a copy drew a region
    before = {t["pid"]: t["uploads"] for t in first.tasks.values()}
    assert {t["pid"]: t["uploads"] for t in second.tasks.values()} == before


def test_a_worker_killed_mid_frame_loses_no_region(client, tmp_path):
    """The killed worker's region is re-run on the other worker; the composite is unchanged.
    The worker is killed while provably inside its region's task: the volume is a zarr store by
    URL whose chunk requests an HTTP server in this process holds until the kill (a worker
    chosen from the scheduler's processing list could finish, and hand over, its region first)."""

    require_module("aiohttp")
    zarr = require_module("zarr")
    data = synthetic.blobs(40).astype(np.float32)
    # large chunks and bricks: few requests to this process's small server
    zarr.create_array(str(tmp_path / "v.zarr"), shape=data.shape, chunks=(20, 20, 20), dtype="float32")[:] = data
    with HeldChunkServer(tmp_path) as server:
        (tmp_path / "s.toml").write_text(f'[volume]\nurl = "{server.url("v.zarr")}"\nspacing = [1.0, 1.0, 1.5]\n'
                                         '[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]\n')
        loaded = glvol.Scene.load(tmp_path / "s.toml")
        scene = base_scene(width=80, height=64, brick_size=14).replace(volume=loaded.volume, source=loaded.source)
        result, pid = server.kill_holder_during(client, lambda: sortlast.render(scene, client=client))
    want = single_process(base_scene(width=80, height=64).replace(volume=glvol.Volume(data, spacing=(1.0, 1.0, 1.5))))
    np.testing.assert_allclose(result.color, want, rtol=0, atol=SORT_LAST)
    assert len(result.tasks) == 2 and pid not in {t["pid"] for t in result.tasks.values()}
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next tests
