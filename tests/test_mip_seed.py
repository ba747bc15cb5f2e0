"""MIP / MinIP by value, the seeded march (lib/skipping.glsl: value_march; issue 15).

Each ray marches only the bricks whose bound beats the extreme so far: by brick
walks (first the brick of the largest bound along it) or by per-tile lists in
decreasing order of bound (VALUE_LISTS).  Same image as skipping none (every
filter, jitter, uint8 ties, cameras inside), fewer samples, and nothing of it
compiled where it is not used.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

import glvol
from glvol import first_frame, reference, skipping, tile_lists
from glvol.camera import Camera, intersect_box
from glvol.features import Features, brick_sampled_occupancy, features_for, sampled_ranges, value_skipping
from glvol.limits import count_gpu
from glvol.reference import sample_volume
from glvol.shaders import active_source, assemble
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, compare_images
from .test_skipping import SPARSE_TF, by_value_scene, saturated_scene

FILTERS = ("linear", "nearest", "linear-exact", "cubic", "catmull-rom", "bspline")


# ------------------------------------------------------------ without a GPU


@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_brick_bounds_are_the_value_bounds_where_occupied_and_minus_infinity_elsewhere(mode):
    rng = np.random.default_rng(5)
    data = rng.random((20, 24, 28)).astype(np.float32)
    ranges = skipping.brick_ranges(data)
    occupancy = rng.random(ranges.lo.shape) < 0.5
    bounds = skipping.value_brick_bounds(ranges, occupancy, mode)
    assert bounds.dtype == np.float32 and bounds.shape == ranges.lo.shape
    assert np.all(np.isneginf(bounds[~occupancy]))
    expected = ranges.hi if mode == "mip" else -ranges.lo
    assert np.all(bounds[occupancy] >= expected[occupancy])  # an upper bound of every sample ...
    assert np.all(bounds[occupancy] <= expected[occupancy] + 2 * skipping.VALUE_SLACK)  # ... and a tight one


LIST_CAMERAS = {
    "outside": Camera(eye=(60.0, 35.0, 80.0), target=(0.0, 0.0, 0.0), fov=35.0),
    "inside": Camera(eye=(3.0, -2.0, 5.0), target=(20.0, 10.0, -30.0), fov=70.0),
    "orthographic": Camera(eye=(10.0, 8.0, 60.0), projection="orthographic", ortho_height=70.0),
    "orthographic inside": Camera(eye=(3.0, -2.0, 5.0), target=(20.0, 10.0, -30.0), projection="orthographic",
                                  ortho_height=40.0),
    "axis": Camera(eye=(0.0, 0.0, 90.0), fov=40.0),
}


def brick_hits(bounds, camera, size_xyz, width, height):
    """Per pixel (H, W), the bricks with a bound whose box its ray crosses inside the volume's
    box after its start (numpy slab tests of every pixel against every brick)."""
    gz, gy, gx = bounds.shape
    extent = np.asarray(size_xyz, np.float64)  # spacing 1
    origin, direction, t_offset = camera.rays(width, height)
    hit_box, s0, s1 = intersect_box(origin, direction, extent / 2)
    s0 = np.maximum(s0, -t_offset)
    hits = np.zeros((height, width, gz, gy, gx), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k, j, i in zip(*np.nonzero(bounds > -np.inf), strict=True):
            lo = np.array([i, j, k]) * skipping.BRICK - extent / 2
            near, far = s0.copy(), s1.copy()
            for axis in range(3):
                a = (lo[axis] - origin[..., axis]) / direction[..., axis]
                b = (lo[axis] + skipping.BRICK - origin[..., axis]) / direction[..., axis]
                near = np.maximum(near, np.fmin(a, b))
                far = np.minimum(far, np.fmax(a, b))
            hits[..., k, j, i] = hit_box & (far > near + 1e-6)
    return hits


@pytest.mark.parametrize("camera", LIST_CAMERAS)
def test_the_tile_lists_hold_every_brick_a_ray_crosses_in_decreasing_bound(camera):
    """tile_lists.tile_lists against a slab test of every pixel's ray against every brick box: a
    list holds each brick a ray of its tile crosses, in decreasing order of bound, with its
    bound's bits (an image and a grid that tiles and bricks do not divide)."""
    from glvol.constants import VALUE_TILE
    from glvol.gpu.uniforms import camera_uniforms

    rng = np.random.default_rng(3)
    size = (44, 35, 51)
    bounds = rng.random((7, 5, 6)).astype(np.float32)
    bounds[rng.random(bounds.shape) < 0.6] = -np.inf
    bounds[0, 0, :2] = 0.5  # a tie
    scene = by_value_scene("mip").replace(volume=glvol.Volume(np.zeros(size[::-1], np.float32)),
                                          camera=LIST_CAMERAS[camera]).with_render(width=37, height=29)
    ray = camera_uniforms(scene).ray
    texels = tile_lists.tile_lists(bounds, ray, size, scene.volume.extent, 37, 29)
    tiles_x, tiles_y = -(-37 // VALUE_TILE), -(-29 // VALUE_TILE)
    tiles = tiles_x * tiles_y
    spans = texels[:tiles, :2].astype(np.int64)
    assert spans[0, 0] == tiles and np.array_equal(spans[1:, 0], spans[:-1, 1]) and spans[-1, 1] == len(texels)
    assert not texels[:tiles, 2:].any()
    hits = brick_hits(bounds, scene.camera, size, 37, 29)
    assert hits.any(axis=(2, 3, 4)).mean() > 0.2, "the rays must cross bricks"
    for ty, tx in itertools.product(range(tiles_y), range(tiles_x)):
        tile = texels[slice(*spans[ty * tiles_x + tx])]
        listed = tile[:, 1].view(np.float32)
        assert np.all(np.diff(listed) <= 0), (ty, tx)
        cells = [(int(c) >> 20 & 1023, int(c) >> 10 & 1023, int(c) & 1023) for c in tile[:, 0]]
        assert all(listed[n] == bounds[cell] for n, cell in enumerate(cells))
        cells = set(cells)
        # gl_FragCoord rows count from the bottom, the image's from the top
        rows = slice(max(29 - (ty + 1) * VALUE_TILE, 0), 29 - ty * VALUE_TILE)
        crossed = hits[rows, tx * VALUE_TILE:(tx + 1) * VALUE_TILE].any(axis=(0, 1))
        assert {tuple(c) for c in np.argwhere(crossed)} <= cells, (ty, tx)


def test_a_tile_list_longer_than_the_limit_becomes_every_piece_under_its_largest_bound():
    """Longer than ``limit``: one entry, VALUE_LIST_ALL under the list's first (largest)
    bound; shorter lists are whole."""
    from glvol.constants import VALUE_LIST_ALL
    from glvol.gpu.uniforms import camera_uniforms

    rng = np.random.default_rng(4)
    bounds = rng.random((4, 4, 4)).astype(np.float32)
    size = (32, 32, 32)
    scene = by_value_scene("mip").replace(volume=glvol.Volume(np.zeros(size, np.float32)),
                                          camera=LIST_CAMERAS["outside"]).with_render(width=16, height=16)
    ray = camera_uniforms(scene).ray
    whole = tile_lists.tile_lists(bounds, ray, size, scene.volume.extent, 16, 16)
    cut = tile_lists.tile_lists(bounds, ray, size, scene.volume.extent, 16, 16, limit=5)
    tiles = 4  # 2 x 2 of 8^2 pixels
    assert np.diff(whole[:tiles, :2].astype(np.int64)).max() > 5, "some list must be longer than the limit"
    for t in range(tiles):
        full = whole[slice(*whole[t, :2].astype(np.int64))]
        short = cut[slice(*cut[t, :2].astype(np.int64))]
        if len(full) <= 5:
            assert np.array_equal(full, short)
        else:
            assert len(short) == 1 and short[0, 0] == VALUE_LIST_ALL and np.array_equal(short[0, 1:], full[0, 1:])


@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("filter", ["linear", "nearest", "catmull-rom"])
def test_a_half_bound_holds_every_sample_of_its_half(mode, filter):
    """skipping.half_bounds: no sample in a brick's half along an axis exceeds the half's
    bound, nor one up to half a voxel across the mid-plane or the brick's face (the shader
    cuts a ray's pieces there in float32); on a grid that neither 8 nor 4 divides, whose last
    upper halves lie partly or wholly past the volume.  The halves are tighter than the brick."""
    rng = np.random.default_rng(11)
    data = rng.random((21, 26, 35)) ** 6  # contrasty: a few high values (minip: low)
    data = (data if mode == "mip" else 1.0 - data).astype(np.float32)
    volume = glvol.Volume(data)
    ranges = skipping.reconstruction_ranges(volume, filter)
    bounds = skipping.value_brick_bounds(ranges, np.ones(ranges.lo.shape, bool), mode)
    raw = skipping.half_bounds(skipping.reconstruction_ranges(volume, filter, brick=skipping.BRICK // 2), mode)
    assert raw.shape == (3, *bounds.shape, 2) and raw.dtype == np.float32
    halves = skipping.value_half_bounds(bounds, raw)  # what the lists take
    size = np.array(volume.size_xyz, np.float64)
    centres = (np.stack(np.meshgrid(*(np.arange(n) for n in volume.size_xyz), indexing="ij"), -1).reshape(-1, 3)
               + 0.5) / size  # every voxel centre (there a sample is the voxel's value) ...
    tc = rng.random((40000, 3))
    planes = np.round(tc * size / 4) * 4 / size  # ... and points within 0.49 voxel of a half's face
    tc = np.concatenate([centres, np.clip(planes + rng.uniform(-0.49, 0.49, tc.shape) / size, 0, 1)])
    signed = skipping.VALUE_SIGN[mode] * sample_volume(data, np.ones(3), (tc - 0.5) * volume.extent, filter)
    voxel = tc * size
    counts = np.array(ranges.counts_xyz)
    for axis in range(3):
        for shift in (-0.49, 0.0, 0.49):  # the half a rounding may take the point to
            moved = voxel.copy()
            moved[:, axis] = np.clip(moved[:, axis] + shift, 0.0, size[axis] - 1e-9)
            brick = np.minimum(np.floor(moved / skipping.BRICK).astype(np.int64), counts - 1)
            side = (np.floor(moved[:, axis] / (skipping.BRICK // 2)).astype(np.int64) % 2)
            bound = halves[axis, brick[:, 2], brick[:, 1], brick[:, 0], side]
            assert np.all(signed <= bound), (axis, shift, float((signed - bound).max()))
    assert np.all(halves <= bounds[None, ..., None])
    assert np.mean(halves < bounds[None, ..., None]) > 0.2, "the halves must be tighter than their bricks"
    occupancy = rng.random(bounds.shape) < 0.5
    masked = skipping.value_half_bounds(skipping.value_brick_bounds(ranges, occupancy, mode), raw)
    assert np.all(np.isneginf(masked[:, ~occupancy])) and np.array_equal(masked[:, occupancy], halves[:, occupancy])
    whole = skipping.value_half_bounds(bounds, None)  # no half ranges: nothing is cut
    assert np.array_equal(whole, np.broadcast_to(bounds[None, ..., None], whole.shape))


def test_a_half_offset_reads_as_no_less_than_the_half_and_leaves_it_out_only_below_the_extreme():
    """tile_lists.half_offsets, read as lib/skipping.glsl reads them: the brick's bound's
    ordered bits less the offset's steps bound the half's from above; a half goes only where
    that is <= the extreme's (so half <= extreme), for a spread of float32 values, their
    neighbours, both signs and the infinities; within the offsets' resolution (2^-9 of the
    bound) a half below the extreme goes; one at most the floor reads as the largest offset."""
    from glvol.constants import HALF_OFFSET_BITS, HALF_OFFSET_SHIFT

    base = np.array([0.0, 1e-38, 1e-30, 2.0**-30, 1e-3, 0.1, 0.3, 0.9, 0.99, 1.0, 1.0 + 2.0**-12, 3.0, 65504.0,
                     1e9, 3e38], np.float32)
    values = np.concatenate([base, -base])
    values = np.unique(np.concatenate([values, np.nextafter(values, np.float32(np.inf)),
                                       np.nextafter(values, np.float32(-np.inf)), np.float32([np.inf, -np.inf])]))
    pairs = np.array([(h, b) for h in values for b in values if h <= b], np.float32)  # (half, bound)
    halves = np.zeros((3, 1, 1, len(pairs), 2), np.float32)
    halves[..., 0] = pairs[:, 0]
    halves[..., 1] = pairs[:, 0]
    bounds = pairs[:, 1].reshape(1, 1, -1)
    mask = (1 << HALF_OFFSET_BITS) - 1
    for floor in (-np.inf, 0.0):
        words = tile_lists.half_offsets(halves, bounds, floor)
        assert words.shape == (2, len(pairs)) and words.dtype == np.uint32
        q = np.stack([words[0] & mask, words[0] >> HALF_OFFSET_BITS & mask, words[0] >> 2 * HALF_OFFSET_BITS,
                      words[1] & mask, words[1] >> HALF_OFFSET_BITS & mask, words[1] >> 2 * HALF_OFFSET_BITS])
        assert np.all(q == q[0]) and q.max() <= mask
        q = q[0].astype(np.int64)
        floored = q == mask
        assert np.array_equal(floored, pairs[:, 0] <= floor)
        kb, kh = tile_lists.ordered_bits(pairs[:, 1]), tile_lists.ordered_bits(pairs[:, 0])
        read = kb - (q << HALF_OFFSET_SHIFT)
        assert np.all(read[~floored] >= kh[~floored])
        for extreme in values[(values < np.inf) & (values >= floor)]:
            # the shader: the half goes where its offset reaches the steps between bound and extreme
            beaten = np.minimum(((kb - tile_lists.ordered_bits(np.float32(extreme))) - 1 >> HALF_OFFSET_SHIFT) + 1,
                                mask)
            live = pairs[:, 1] > extreme  # a bound <= the extreme stops the list before its halves
            gone = live & (q >= beaten)
            assert not np.any(gone & (pairs[:, 0] > extreme)), extreme
            near = live & (pairs[:, 0] < extreme) & (kb - kh < mask << HALF_OFFSET_SHIFT)
            near &= (kh + (2 << HALF_OFFSET_SHIFT) <= tile_lists.ordered_bits(np.float32(extreme)))
            assert np.all(gone[near]), extreme


def test_the_tile_lists_carry_the_half_offsets_of_their_bricks():
    """Entry words 1 to 3: the brick's bound's bits and its two words of half offsets; without
    halves, zeros (each half its brick's bound: nothing is cut)."""
    from glvol.gpu.uniforms import camera_uniforms

    rng = np.random.default_rng(6)
    bounds = rng.random((5, 4, 6)).astype(np.float32)
    words = rng.integers(0, 2**32, (2, bounds.size), dtype=np.uint32)
    scene = by_value_scene("mip").replace(volume=glvol.Volume(np.zeros((40, 32, 48), np.float32)),
                                          camera=LIST_CAMERAS["outside"]).with_render(width=24, height=24)
    ray = camera_uniforms(scene).ray
    for halves in (words, None):
        texels = tile_lists.tile_lists(bounds, ray, (48, 32, 40), scene.volume.extent, 24, 24, halves=halves)
        entries = texels[9:]
        assert len(entries) > 20
        cells = entries[:, 0].astype(np.int64)
        flat = np.ravel_multi_index((cells >> 20 & 1023, cells >> 10 & 1023, cells & 1023), bounds.shape)
        assert np.array_equal(entries[:, 1].view(np.float32), bounds.ravel()[flat])
        expected = np.zeros((2, len(flat)), np.uint32) if halves is None else halves[:, flat]
        assert np.array_equal(entries[:, 2:], expected.T)


def test_the_seeded_march_is_compiled_only_where_it_is_used():
    """value_march only in mip / minip programs of the hierarchy, proxy and segment kinds
    without depth output (with it the hierarchy keeps its pyramid walk by value); the loop
    budget counts its two brick walks."""
    def source(features: Features) -> str:
        return active_source(assemble("raycast.frag", features))

    for kind in ("hierarchy", "proxy", "segments"):
        used = Features(mode="minip", skipping=kind)
        assert value_skipping(used) and "value_march" in source(used), kind
    pyramid = Features(mode="mip", skipping="hierarchy", depth_output=True)
    assert "value_march" not in source(pyramid) and "u_node_bound" in source(pyramid)
    assert "u_node_bound" not in source(Features(mode="mip", skipping="hierarchy"))
    for features in (Features(mode="dvr", skipping="proxy"), Features(mode="dvr", skipping="hierarchy"),
                     Features(mode="mip", skipping="none"), Features(mode="mip", skipping="proxy", depth_output=True),
                     Features(mode="average")):
        assert "value_march" not in source(features), features
    used = Features(mode="mip", skipping="proxy")
    scene = by_value_scene("mip")
    plain = count_gpu(scene, Features(mode="mip", skipping="proxy", depth_output=True))
    seeded = count_gpu(scene, used)
    bricks_per_axis_summed = sum(-(-n // skipping.BRICK) for n in scene.volume.size_xyz)
    assert seeded.loop_iterations - plain.loop_iterations >= 2 * bricks_per_axis_summed


def test_auto_takes_the_seeded_march_along_the_whole_ray_for_mip_by_value():
    """The seeded march's brick walk skips between the structures itself, so "auto" takes
    it in the hierarchy kind (no proxy or list pass) where it would take segment lists or
    the proxy; with depth output (no skipping by value) what it took before.  MinIP without
    a floor under a TF visible everywhere occupies every brick: the dense rule would take
    none, but by value the seeded march's own cost model decides (glvol.first_frame:
    value_march_estimate, from the sampled ranges, no pass over the volume): on these sparse
    structures it skips (0.19 of the samples) and is taken on later frames."""
    sparse = by_value_scene("mip").replace(transfer=SPARSE_TF)
    grey = by_value_scene("mip")
    assert features_for(sparse).skipping == features_for(grey).skipping == "hierarchy"
    assert features_for(sparse, depth=True).skipping == "segments"
    assert features_for(grey, depth=True).skipping == "none"  # the TF occupies every brick
    assert features_for(by_value_scene("minip"), structures_wanted=lambda s, f: True).skipping == "hierarchy"
    assert features_for(by_value_scene("minip"), depth=True).skipping == "none"  # the dense rule
    # by per-tile lists up to VALUE_LISTS_MAX_OCCUPANCY of the bricks occupied, by walks above
    assert features_for(grey).value_lists and features_for(sparse).value_lists
    assert not features_for(grey, occupied_fraction=lambda s, f: 0.6).value_lists
    assert features_for(grey, occupied_fraction=lambda s, f: 0.4).value_lists
    inside = grey.replace(camera=Camera(eye=(3.0, -2.0, 5.0), target=(20.0, 10.0, -30.0), fov=70.0))
    later = {"structures_wanted": lambda s, f: True}
    assert features_for(inside, **later).skipping == "hierarchy" and not features_for(inside, **later).value_lists
    orthographic = grey.replace(camera=Camera(eye=(3.0, -2.0, 5.0), projection="orthographic", ortho_height=70.0))
    assert features_for(orthographic, **later).value_lists
    # bricked rendering skips with the proxy only (glvol/gpu/bricks.py): mip by value keeps it
    assert features_for(grey.with_render(brick_size=16)).skipping == "proxy"
    assert features_for(grey, bricked=True, occupied_fraction=lambda s, f: 1.0).skipping == "proxy"


def dense_mip_scene(kind: str, n: int = 128, image: int = 128) -> glvol.Scene:
    """mip under a TF visible from 0 (every brick occupied) on smooth dense data ("blobs",
    where the brick of the largest bound holds much of the ray's maximum) or on uniform
    noise (every brick's bound is near the global maximum: nothing to skip)."""
    if kind == "blobs":
        data = glvol.synthetic.blobs(n)
    else:
        data = np.random.default_rng(3).random((n, n, n), dtype=np.float32)
    scene = by_value_scene("mip").with_render(width=image, height=image)
    return scene.replace(volume=glvol.Volume(data, name=kind), camera=Camera(eye=(0.9 * n, 0.7 * n, 1.6 * n), fov=30.0),
                         transfer=TransferFunction(((0.0, 0, 0, 0, 0.2), (1.0, 1, 1, 1, 1.0))))


def test_auto_asks_the_seeded_march_cost_model_where_occupancy_says_none():
    """Every brick occupied: the dense rule takes none, but by value the seeded march's own
    estimate decides (glvol.first_frame.value_march_estimate, from the sampled ranges, no
    pass over the volume): on the smooth blobs the seeded march on later frames, and on the
    first frame where the image is large enough to earn the brick ranges back; none on
    noise (it would march every sample and walk the bricks too), also on later frames."""
    later = {"structures_wanted": lambda s, f: True}
    blobs, noise = dense_mip_scene("blobs"), dense_mip_scene("noise", n=48, image=40)
    assert features_for(blobs).skipping == "none"
    assert features_for(blobs, **later).skipping == "hierarchy"
    assert not features_for(blobs, **later).value_lists  # dense: every tile would list every brick it sees
    assert features_for(blobs.with_render(width=512, height=512)).skipping == "hierarchy"
    assert features_for(blobs, depth=True, **later).skipping == "none"  # no skipping by value: the dense rule
    assert features_for(noise).skipping == features_for(noise, **later).skipping == "none"

    def estimate(scene: glvol.Scene) -> first_frame.FirstFrameEstimate:
        ranges = sampled_ranges(scene)
        occupied = brick_sampled_occupancy(scene, features_for(scene.with_render(skipping="hierarchy")))
        assert occupied.all()
        return first_frame.value_march_estimate(scene, ranges, occupied, "mip", None, 4)

    assert estimate(noise).samples_skipping > 0.95 * estimate(noise).samples
    assert estimate(blobs).samples_skipping < 0.35 * estimate(blobs).samples


# ------------------------------------------------------------------ on the GPU


MARCHES = ("walks", "lists")


def assert_same_as_none(renderer, scene, kind, output_dir, march="walks"):
    """Colour against none (no depth output: skipping by value is compiled without it) by
    brick walks or per-tile lists; returns (samples none, samples kind)."""
    expected = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    current = scene.with_render(skipping=kind)
    features = dataclasses.replace(renderer.features_for(current), aov_steps=True, value_lists=march == "lists")
    actual = renderer.render_features(current, features)
    assert renderer.last_features.skipping == kind and value_skipping(renderer.last_features)
    compare_images(actual.color, expected.color, TOLERANCE["skipping"], output_dir)
    assert np.all(actual.steps <= expected.steps)
    assert expected.color[..., 3].max() > 0.3, "the scene must show something"
    return float(expected.steps.sum()), float(actual.steps.sum())


@pytest.mark.gl
def test_the_seeded_march_cost_model_decides_as_the_gpu_samples_say(renderer, output_dir):
    """The cost model's two dense scenes on the GPU, same image as none: on the smooth blobs
    the seeded march takes 0.47 of none's samples, on noise all of them (then its
    walks only cost); "auto" takes none for the blobs' first frame, the seeded march for
    the second, none for noise."""
    blobs = dense_mip_scene("blobs")
    renderer.render(blobs)
    assert renderer.last_features.skipping == "none"
    none, seeded = assert_same_as_none(renderer, blobs, "hierarchy", output_dir)
    assert seeded < 0.5 * none, (none, seeded)
    renderer.render(blobs)
    assert renderer.last_features.skipping == "hierarchy"
    noise = dense_mip_scene("noise", n=48, image=40)
    none, seeded = assert_same_as_none(renderer, noise, "hierarchy", output_dir)
    assert seeded > 0.95 * none, (none, seeded)
    renderer.render(noise)
    assert renderer.last_features.skipping == "none"


@pytest.mark.gl
@pytest.mark.parametrize("march", MARCHES)
@pytest.mark.parametrize("kind", ["hierarchy", "proxy", "segments"])
@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("filter", FILTERS)
def test_the_seeded_march_gives_the_image_of_none(renderer, output_dir, kind, mode, filter, march):
    """Jitter on.  The fraction of none's samples taken by the walks, measured on this 64^3
    scene (every kind alike): mip 0.16 with linear, nearest and linear-exact (before the
    seed: proxy 0.21, segments 0.17), 0.24 Catmull-Rom and the smoothing B-spline, 0.69 the
    prefiltered B-spline (its coefficients ring into the background); minip, which has no
    floor and skipped nothing before, 0.19 with linear and nearest, 0.80-0.85 with the
    filters whose constant background of 1 keeps its slack (it never ties).  The lists take
    at most as many (measured 0.11 mip, 0.15 minip with linear)."""
    scene = by_value_scene(mode, filter=filter)
    none, seeded = assert_same_as_none(renderer, scene, kind, output_dir, march)
    measured = {("mip", "cubic"): 0.69, ("mip", "catmull-rom"): 0.24, ("mip", "bspline"): 0.24}
    if mode == "mip":
        limit = 1.25 * measured.get((mode, filter), 0.16)
    else:
        limit = 1.25 * (0.19 if filter in skipping.EXACT_TIE_FILTERS else 0.72)
    assert seeded < min(limit, 0.95) * none, (none, seeded)


@pytest.mark.gl
@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_the_seeded_march_equals_the_reference(renderer, output_dir, mode):
    scene = by_value_scene(mode).with_render(jitter=False)
    expected = reference.render(scene.with_render(skipping="none"))
    for kind in ("hierarchy", "proxy"):
        compare_images(renderer.render(scene.with_render(skipping=kind)), expected, TOLERANCE["same_step"], output_dir)


@pytest.mark.gl
@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("march", MARCHES)
def test_the_seeded_march_with_uint8_ties(renderer, output_dir, mode, march):
    """uint8 blobs saturated at 255 (minip: at 0): many voxels and bricks tie with a ray's
    extreme; a brick whose bound only ties is skipped, the image is the same."""
    scene = saturated_scene(mode)
    for kind in ("hierarchy", "proxy", "segments"):
        none, seeded = assert_same_as_none(renderer, scene, kind, output_dir, march)
        assert seeded < 0.2 * none, (kind, none, seeded)


@pytest.mark.gl
@pytest.mark.parametrize("variant", ["positive minimum", "sparse tf", "inside", "inside a brick", "orthographic",
                                     "orthographic inside", "axis"])
@pytest.mark.parametrize("march", MARCHES)
def test_the_seeded_march_variants(renderer, output_dir, variant, march):
    """A volume whose minimum is not 0 (no floor: every brick occupied, only the seed skips);
    a TF zero up to 0.2 (its empty bricks get no bound); cameras inside the volume, inside
    an occupied brick, orthographic (outside and inside), and axis-aligned."""
    scene = by_value_scene("mip")
    if variant == "positive minimum":
        scene = scene.replace(volume=glvol.Volume(scene.volume.data + 0.125, name="shifted"))
    elif variant == "sparse tf":
        scene = scene.replace(transfer=SPARSE_TF)
    elif variant == "inside":
        scene = scene.replace(camera=Camera(eye=(3.0, -2.0, 5.0), target=(20.0, 10.0, -30.0), fov=70.0))
    elif variant == "inside a brick":
        data = scene.volume.data
        k, j, i = np.unravel_index(np.argmax(data), data.shape)
        eye = tuple(float(c) for c in (np.array([i, j, k]) - np.array(data.shape[::-1]) / 2 + 0.5))
        scene = scene.replace(camera=Camera(eye=eye, target=(0.0, 0.0, 0.0), fov=80.0))
    elif variant == "orthographic":
        scene = scene.replace(camera=Camera(eye=(10, 8, 60), projection="orthographic", ortho_height=70.0))
    elif variant == "orthographic inside":  # rays start on a plane through the volume
        scene = scene.replace(camera=Camera(eye=(3.0, -2.0, 5.0), target=(20.0, 10.0, -30.0),
                                            projection="orthographic", ortho_height=40.0))
    elif variant == "axis":  # rays along brick faces
        scene = scene.replace(camera=Camera(eye=(0, 0, 90), fov=40.0))
    for kind in ("hierarchy", "proxy", "segments"):
        none, seeded = assert_same_as_none(renderer, scene, kind, output_dir, march)
    if variant in ("positive minimum", "sparse tf"):
        occupied, bricks = renderer.last_skipping["occupied"], renderer.last_skipping["bricks"]
        assert (occupied == bricks) == (variant == "positive minimum")
        # measured: 0.19 (before the seed nothing was skipped: 1.0), 0.11
        assert seeded < (0.25 if variant == "positive minimum" else 0.14) * none, (none, seeded)


@pytest.mark.gl
def test_the_seeded_march_with_long_rays(renderer, output_dir):
    """LONG_RAYS (glvol/limits.py) writes the flat loop's body out eight times per iteration."""
    scene = by_value_scene("mip")
    expected = renderer.render(scene.with_render(skipping="none"))
    for kind, lists in itertools.product(("hierarchy", "proxy", "segments"), (False, True)):
        current = scene.with_render(skipping=kind)
        features = dataclasses.replace(renderer.features_for(current), long_rays=True, value_lists=lists)
        assert value_skipping(features)
        compare_images(renderer.render_features(current, features).color, expected, TOLERANCE["skipping"], output_dir)


@pytest.mark.gl
@pytest.mark.parametrize("kind", ["hierarchy", "proxy"])
def test_the_lists_cut_at_their_limit_march_the_rest_of_the_ray(renderer, output_dir, monkeypatch, kind):
    """Lists longer than 3 entries (VALUE_LIST_LIMIT, 4096 here) become one entry for every
    piece: same image as none, and no more samples than it."""
    import glvol.gpu.skipping

    scene = by_value_scene("mip")
    _, whole = assert_same_as_none(renderer, scene, kind, output_dir, "lists")
    monkeypatch.setattr(glvol.gpu.skipping, "VALUE_LIST_LIMIT", 3)
    none, cut = assert_same_as_none(renderer, scene, kind, output_dir, "lists")
    assert whole < cut <= none, (whole, cut, none)


@pytest.mark.gl
@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_the_lists_leave_out_the_halves_of_a_brick_that_cannot_beat_the_extreme(output_dir, mode):
    """The half bounds along x, y and z cut a listed brick's pieces at its mid-planes,
    from the second frame of a volume on (the first, like a first frame's brick ranges, does
    without their pass over the volume): the image of none on both, and on the second fewer
    samples than the first (measured on this scene: mip 0.63, minip 0.94 of them, hierarchy
    and proxy alike).  Another scene (its own volume and mode) starts over."""
    scene = by_value_scene(mode)
    with glvol.Renderer() as fresh:
        for kind in ("hierarchy", "proxy"):
            none, whole = assert_same_as_none(fresh, scene, kind, output_dir, "lists")
            _, cut = assert_same_as_none(fresh, scene, kind, output_dir, "lists")
            assert cut < 0.95 * whole <= none if kind == "hierarchy" else cut <= whole, (kind, cut, whole, none)
            assert fresh.skipping.half_bounds is not None
            cut_again = assert_same_as_none(fresh, scene, kind, output_dir, "lists")[1]
            assert cut_again == cut
        other = by_value_scene("minip" if mode == "mip" else "mip")
        _, whole_other = assert_same_as_none(fresh, other, "hierarchy", output_dir, "lists")
        _, cut_other = assert_same_as_none(fresh, other, "hierarchy", output_dir, "lists")
        assert cut_other < 0.95 * whole_other, (cut_other, whole_other)


@pytest.mark.gl
@pytest.mark.parametrize("thickness", [1, 2])
def test_rays_of_one_or_two_pieces_start_at_the_floor_only_where_none_samples(renderer, output_dir, thickness):
    """A slab one or two voxels thick seen along its normal (and tilted): every ray takes one
    to three pieces, the end pieces partial by the jitter, some too thin to sample.  The
    seeded march starts such a ray at the floor where "none" takes a sample, else leaves it
    empty, and marches no more of it (lib/skipping.glsl: value_floor_begin; it once marched
    every short ray whole): the image of none, by walks and lists, hierarchy and proxy."""
    blobs = glvol.synthetic.scattered(48, count=8, radius=2.5)
    top = int(np.argmax(blobs.max(axis=(1, 2))))  # through a blob's centre
    data = blobs[top:top + thickness].copy()
    data[data < 0.05] = 0.0  # zeros around the blobs: the floor
    scene = by_value_scene("mip").replace(volume=glvol.Volume(np.ascontiguousarray(data), name="slab"))
    for camera in (Camera(eye=(0.0, 0.0, 80.0), projection="orthographic", ortho_height=60.0),
                   Camera(eye=(12.0, -9.0, 70.0), fov=45.0)):
        current = scene.replace(camera=camera).with_render(width=40, height=40)
        for kind, march in itertools.product(("hierarchy", "proxy"), MARCHES):
            assert_same_as_none(renderer, current, kind, output_dir, march)


@pytest.mark.gl
def test_lists_larger_than_their_image_can_hold_are_an_error_before_any_allocation(monkeypatch):
    """The lists' image holds VALUE_LIST_WIDTH x GL_MAX_TEXTURE_SIZE texels: more is a one-line
    error naming both, raised before the image is made (here with the limit forced to one row,
    at 256^2: 1024 tiles and their entries)."""
    from glvol.errors import GlvolError

    scene = by_value_scene("mip").with_render(skipping="hierarchy", width=256, height=256)
    with glvol.Renderer() as fresh:
        fresh.skipping.max_texture_size = 1
        with pytest.raises(GlvolError, match=r"lists take [\d,]+ texels, more than 4096 x GL_MAX_TEXTURE_SIZE = 1"):
            fresh.render_features(scene, dataclasses.replace(fresh.features_for(scene), value_lists=True))
        assert fresh.skipping.value_lists is None


@pytest.mark.gl
def test_a_lazily_read_volume_takes_the_lists_without_cuts(renderer, output_dir, tmp_path):
    """A volume read lazily gets no half bounds (one more pass over its store): its lists cut
    nothing, on any frame, and the image is none's."""
    from glvol.stores import LazyVolume, open_npy

    scene = by_value_scene("mip")
    np.save(tmp_path / "v.npy", scene.volume.data)
    lazy = scene.replace(volume=LazyVolume(open_npy(tmp_path / "v.npy"), name="v.npy"))
    for _ in range(2):
        none, seeded = assert_same_as_none(renderer, lazy, "hierarchy", output_dir, "lists")
        assert seeded < 0.5 * none
        bounds = renderer.skipping.brick_bounds
        listed = bounds.ravel() > 0.0  # above the floor: each half is the brick's own bound, no offset
        assert listed.any() and not renderer.skipping.brick_halves[:, listed].any()


@pytest.mark.gl
def test_tf_edits_between_frames_rebuild_the_bounds(renderer, output_dir):
    """The bounds fold in the occupancy: a TF edit that changes it must re-make them."""
    scene = by_value_scene("mip")
    edited = scene.replace(transfer=SPARSE_TF)
    for current in (scene, edited, scene):
        for kind, march in itertools.product(("hierarchy", "proxy"), MARCHES):
            assert_same_as_none(renderer, current, kind, output_dir, march)
