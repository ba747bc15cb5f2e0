"""Empty-space skipping: bricks and occupancy against brute force (no GPU),
then GPU images with every skipping kind against the same image without."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol import reference, skipping
from glvol.camera import Camera
from glvol.errors import UnsupportedError
from glvol.features import AUTO_SEGMENTS_MAX_OCCUPANCY, features_for
from glvol.features import auto_skipping_kind as skipping_kind_for
from glvol.reference import sample_volume
from glvol.scene import IsoSurface, RenderSettings, Scene
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, compare_images

KINDS = ("proxy", "hierarchy", "segments")
SPARSE_TF = TransferFunction(
    ((0.0, 0, 0, 0, 0), (0.2, 0.2, 0.5, 1.0, 0.0), (0.45, 1.0, 0.6, 0.2, 0.4), (1.0, 1, 1, 1, 0.9))
)


# ------------------------------------------------------------ without a GPU


def test_brick_ranges_cover_each_brick_and_its_apron():
    rng = np.random.default_rng(3)
    data = rng.random((13, 10, 17)).astype(np.float32)
    ranges = skipping.brick_ranges(data, brick=4)
    assert ranges.counts_xyz == (5, 3, 4)
    for bk, bj, bi in itertools.product(range(4), range(3), range(5)):
        window = data[max(4 * bk - 1, 0) : 4 * bk + 5, max(4 * bj - 1, 0) : 4 * bj + 5, max(4 * bi - 1, 0) : 4 * bi + 5]
        assert ranges.lo[bk, bj, bi] == window.min()
        assert ranges.hi[bk, bj, bi] == window.max()


@pytest.mark.parametrize("chunk_bytes", [skipping.RANGES_CHUNK_BYTES, 1, 3 * 19 * 2 * 10])
@pytest.mark.parametrize("apron", [1, 2])
@pytest.mark.parametrize("dtype", [np.float32, np.uint8, np.uint16, np.int16])
def test_brick_ranges_match_brute_force_for_every_dtype_and_apron(dtype, apron, chunk_bytes, monkeypatch):
    """The slab-wise reduction against a direct min/max per brick window, in texel units;
    int16 data read as it is (``offset``) gives the ranges of its shifted uint16 texels.
    Also with the slabs reduced one row at a time, or a few rows that straddle bricks
    (``RANGES_CHUNK_BYTES``)."""
    monkeypatch.setattr(skipping, "RANGES_CHUNK_BYTES", chunk_bytes)
    rng = np.random.default_rng(5)
    info = np.iinfo(dtype) if dtype != np.float32 else None
    data = (rng.random((11, 9, 19)) * 2 - 1).astype(np.float32) if info is None else \
        rng.integers(info.min, info.max, (11, 9, 19), endpoint=True).astype(dtype)
    volume = glvol.Volume(data)
    storage = volume.storage
    ranges = skipping.brick_ranges(volume.data, 4, storage.scale, apron=apron, offset=storage.offset)
    texels = volume.texture_data().astype(np.float64) / storage.scale
    assert ranges.counts_xyz == (5, 3, 3)
    for bk, bj, bi in itertools.product(range(3), range(3), range(5)):
        window = texels[max(4 * bk - apron, 0) : 4 * bk + 4 + apron, max(4 * bj - apron, 0) : 4 * bj + 4 + apron,
                        max(4 * bi - apron, 0) : 4 * bi + 4 + apron]
        assert ranges.lo[bk, bj, bi] == window.min()
        assert ranges.hi[bk, bj, bi] == window.max()


@pytest.mark.parametrize("filter", ["linear", "nearest"])
def test_every_sample_lies_in_its_bricks_range(filter):
    """The apron claim: reconstruction anywhere in a brick (and half a voxel past it) reads only its range."""
    rng = np.random.default_rng(4)
    data = rng.random((12, 9, 14)).astype(np.float32)
    volume = glvol.Volume(data)
    ranges = skipping.brick_ranges(data, brick=4)
    size = np.array(volume.size_xyz, dtype=np.float64)
    tc = rng.random((20000, 3))
    # half the points sit within 0.49 voxel of a brick face, on either side
    face = np.round(tc[:10000] * size / 4) * 4 / size
    tc[:10000] = np.clip(face + rng.uniform(-0.49, 0.49, face.shape) / size, 0, 1)
    values = sample_volume(data, np.ones(3), (tc - 0.5) * volume.extent, filter)
    # the brick a point belongs to, shifted by up to half a voxel: every candidate must bound it
    for shift in (-0.49, 0.0, 0.49):
        shifted = np.clip(tc + shift / size, 0, 1 - 1e-12)
        assert skipping.sample_values_bound_check(ranges, values, shifted)


def _lookup_alpha(values: np.ndarray, alpha: np.ndarray, tf_map: tuple[float, float]) -> np.ndarray:
    """Twin of tf_lookup (lib/transfer.glsl): alpha at texel values."""
    n = len(alpha)
    x = np.clip(values * tf_map[0] + tf_map[1], 0, n - 1)
    i0 = np.minimum(np.floor(x).astype(int), n - 2)
    f = x - i0
    return alpha[i0] * (1 - f) + alpha[i0 + 1] * f


@pytest.mark.parametrize("rule", skipping.RULES)
def test_empty_bricks_have_zero_alpha_everywhere_in_their_range(rule):
    data = glvol.synthetic.scattered(24, count=4, radius=1.5)
    if rule == "suffix":
        data = 1.0 - data
    ranges = skipping.brick_ranges(data, brick=4)
    resolution = 256
    tf = SPARSE_TF if rule != "suffix" else TransferFunction(((0.0, 1, 0, 0, 0.8), (0.3, 0, 0, 1, 0.0)))
    alpha = tf.table(resolution)[:, 3]
    v0, v1 = tf.value_range
    scale = (resolution - 1) / (v1 - v0)
    tf_map = (scale, -v0 * scale)
    occupied = skipping.tf_occupancy(ranges, alpha, tf_map, rule)
    assert 0 < occupied.sum() < occupied.size, "the test needs both kinds of brick"
    t = np.linspace(0, 1, 257)
    for index in zip(*np.nonzero(~occupied), strict=True):
        lo, hi = ranges.lo[index], ranges.hi[index]
        if rule == "prefix":
            lo = min(lo, 0.0)
        if rule == "suffix":
            hi = max(hi, 1.0)
        values = lo + (hi - lo) * t
        assert np.all(_lookup_alpha(values, alpha, tf_map) == 0.0), (rule, index)
    # and an occupied brick does touch non-zero alpha somewhere in its range (or margin)
    index = tuple(np.argwhere(occupied)[0])
    lo, hi = ranges.lo[index], ranges.hi[index]
    pad = 2.0 / tf_map[0]
    lo, hi = (min(lo, 0.0) if rule == "prefix" else lo - pad), (max(hi, 1.0) if rule == "suffix" else hi + pad)
    assert np.any(_lookup_alpha(lo + (hi - lo) * t, alpha, tf_map) > 0)


def test_iso_occupancy_is_range_membership():
    ranges = skipping.BrickRanges(
        lo=np.array([[[0.0, 0.2, 0.6]]]), hi=np.array([[[0.1, 0.5, 0.9]]]), brick=8, size_xyz=(24, 8, 8)
    )
    occ = skipping.iso_occupancy(ranges, (0.5,), scale=1.0, offset=0.0)
    np.testing.assert_array_equal(occ, [[[False, True, False]]])
    occ = skipping.iso_occupancy(ranges, (0.05, 0.7), scale=1.0, offset=0.0)
    np.testing.assert_array_equal(occ, [[[True, False, True]]])


def _random_occupancy(shape, fraction, seed):
    return np.random.default_rng(seed).random(shape) < fraction


@pytest.mark.parametrize("shape", [(4, 4, 4), (5, 3, 7), (1, 6, 2)])
def test_occupancy_boxes_tile_the_occupied_bricks_exactly(shape):
    for fraction in (0.0, 0.3, 0.8, 1.0):
        occ = _random_occupancy(shape, fraction, seed=hash((shape, fraction)) % 1000)
        boxes = skipping.occupancy_boxes(occ)
        cover = np.zeros(shape, dtype=int)
        for x0, y0, z0, x1, y1, z1 in boxes:
            cover[z0:z1, y0:y1, x0:x1] += 1
        np.testing.assert_array_equal(cover, occ.astype(int))  # disjoint, and exactly the occupied bricks
    assert len(skipping.occupancy_boxes(np.ones((3, 4, 5), bool))) == 1  # a full grid is one box
    slab = np.zeros((4, 6, 6), bool)
    slab[1:3, 1:5, 2:4] = True
    np.testing.assert_array_equal(skipping.occupancy_boxes(slab), [[2, 1, 1, 4, 5, 3]])


def test_pyramid_levels_are_or_and_and_of_children():
    occ = _random_occupancy((6, 5, 3), 0.4, seed=9)
    pyr = skipping.pyramid(occ)
    assert pyr.any[0].shape == (8, 8, 4)
    assert pyr.any[-1].shape == (1, 1, 1)
    assert pyr.any[-1][0, 0, 0] == occ.any()
    assert pyr.all[-1][0, 0, 0] == occ.all()
    np.testing.assert_array_equal(pyr.any[1][:, :, :], pyr.any[0].reshape(4, 2, 4, 2, 2, 2).any(axis=(1, 3, 5)))


def test_boundary_faces_are_the_faces_between_occupied_and_empty():
    occ = _random_occupancy((3, 4, 5), 0.5, seed=2)
    ranges = skipping.BrickRanges(lo=np.zeros(occ.shape), hi=np.zeros(occ.shape), brick=4, size_xyz=(18, 16, 12))
    faces = skipping.boundary_faces(occ, ranges, (1.0, 1.0, 1.0))
    padded = np.pad(occ, 1)
    expected = sum(int(np.sum(np.diff(padded.astype(int), axis=a) != 0)) for a in range(3))
    assert len(faces) == 6 * expected
    # every vertex lies on the box or on a brick plane, cut to the box
    half = np.array([9.0, 8.0, 6.0])
    assert np.all(np.abs(faces[:, :3]) <= half + 1e-6)


@pytest.mark.parametrize("shape", [(16, 16, 16), (13, 10, 17), (3, 8, 5), (1, 1, 1)])
@pytest.mark.parametrize("dtype", [np.float32, np.uint8, np.int16])
def test_sampled_ranges_lie_inside_the_brick_ranges(shape, dtype):
    """skipping.sampled_ranges (a few voxels per brick) against the full ranges, brick by brick,
    partial bricks included; so the occupancy it gives is a subset for every rule, and
    "auto"'s lower bound never exceeds the occupied fraction."""
    rng = np.random.default_rng(12)
    info = np.iinfo(dtype) if dtype != np.float32 else None
    data = rng.random(shape).astype(np.float32) if info is None else \
        rng.integers(info.min, info.max, shape, endpoint=True).astype(dtype)
    volume = glvol.Volume(data)
    storage = volume.storage
    full = skipping.brick_ranges(volume.data, scale=storage.scale, offset=storage.offset)
    sub = skipping.sampled_ranges(volume.data, scale=storage.scale, offset=storage.offset)
    assert sub.lo.shape == full.lo.shape
    assert np.all(full.lo <= sub.lo) and np.all(sub.lo <= sub.hi) and np.all(sub.hi <= full.hi)
    alpha = np.zeros(64)
    alpha[40:50] = 1.0
    for rule in skipping.RULES:
        occupied = skipping.tf_occupancy(full, alpha, (63.0, 0.0), rule)
        assert not np.any(skipping.tf_occupancy(sub, alpha, (63.0, 0.0), rule) & ~occupied), rule


def test_auto_sees_dense_data_from_a_few_voxels_per_brick():
    """Every brick occupied: the lower bound from a few voxels says so and "auto" takes
    none, without the brick ranges (issue 21); the bound is below the exact fraction."""
    from glvol.features import AUTO_NONE_MIN_OCCUPANCY, brick_occupied_fraction, brick_occupied_lower_bound

    dense = sparse_scene("dvr").replace(transfer=TransferFunction(((0.0, 0, 0, 0, 0.1), (1.0, 1, 1, 1, 0.5))))
    assert features_for(dense).skipping == "none"
    for scene in (dense, sparse_scene("dvr"), sparse_scene("mip"), sparse_scene("iso")):
        features = dataclasses.replace(features_for(scene.with_render(skipping="proxy")))
        bound = brick_occupied_lower_bound(scene, features)
        assert bound <= brick_occupied_fraction(scene, features)
    assert brick_occupied_lower_bound(dense, features_for(dense.with_render(skipping="proxy"))) \
        > AUTO_NONE_MIN_OCCUPANCY


# ------------------------------------------------------------------ on the GPU


def sparse_scene(mode: str = "dvr", image: int = 40, **render: object) -> Scene:
    volume = glvol.Volume(glvol.synthetic.scattered(40, count=10, radius=1.8), name="scattered")
    tf = SPARSE_TF
    if mode == "minip":  # dark structures in a bright medium, TF zero at the top
        volume = glvol.Volume(1.0 - volume.data, name="scattered, inverted")
        tf = TransferFunction(((0.0, 1, 0.6, 0.2, 0.9), (0.5, 0.3, 0.4, 1.0, 0.3), (0.8, 0, 0, 0, 0.0)))
    settings = RenderSettings(mode=mode, width=image, height=image, **render)  # type: ignore[arg-type]
    isos = ISOS if mode == "iso" else ()
    return Scene(volume=volume, transfer=tf, camera=Camera(eye=(35, 25, 70), fov=40.0), render=settings,
                 isos=isos)


ISOS = (IsoSurface(value=0.3, color=(1.0, 0.8, 0.5), opacity=0.4),
        IsoSurface(value=0.6, color=(0.3, 0.5, 1.0), opacity=0.8))


def assert_same_image(renderer, scene: Scene, kind: str, output_dir: Path) -> tuple[float, float]:
    """The image, depth and sample counts with ``kind`` against none; returns (samples none, samples kind)."""
    expected = renderer.render_outputs(scene.with_render(skipping="none"), depth=True, aov=("steps",))
    actual = renderer.render_outputs(scene.with_render(skipping=kind), depth=True, aov=("steps",))
    assert renderer.last_features.skipping == kind
    compare_images(actual.color, expected.color, TOLERANCE["skipping"], output_dir)
    finite = np.isfinite(expected.depth)
    np.testing.assert_array_equal(np.isfinite(actual.depth), finite)
    if finite.any():
        assert np.max(np.abs(actual.depth[finite] - expected.depth[finite])) <= TOLERANCE["skipping"] * 100
    assert np.all(actual.steps <= expected.steps)
    return float(expected.steps.sum()), float(actual.steps.sum())


@pytest.mark.gl
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "iso"])
def test_skipping_changes_speed_never_the_image(renderer, output_dir, mode, kind):
    scene = sparse_scene(mode, jitter=True, termination=0.95)
    none, skipped = assert_same_image(renderer, scene, kind, output_dir)
    assert renderer.last_skipping["occupied"] < 0.5 * renderer.last_skipping["bricks"]
    assert skipped < (0.8 if kind == "proxy" else 0.5) * none, (none, skipped)
    assert renderer.render(scene)[..., 3].max() > 0.3, "the scene must show something"


@pytest.mark.gl
@pytest.mark.parametrize("filter", ["cubic", "catmull-rom", "bspline"])
@pytest.mark.parametrize("mode", ["dvr", "mip", "iso"])
def test_skipping_is_exact_with_the_cubic_kernels(renderer, output_dir, mode, filter):
    """The cubic kernels read two voxels beyond a brick, the B-spline on its
    prefiltered coefficients, Catmull-Rom overshooting the voxel range:
    the brick ranges widen to match (skipping.reconstruction_ranges)."""
    scene = sparse_scene(mode, filter=filter, jitter=True)
    none, skipped = assert_same_image(renderer, scene, "segments", output_dir)
    # the wider aprons occupy more of this small (40^3, 8^3 bricks) volume:
    # measured 0.61-0.62 of the samples, against < 0.5 with trilinear
    assert skipped < 0.7 * none, (none, skipped)


def test_cubic_brick_ranges_bound_the_reconstruction():
    """Sampled densely, the reference's cubic kernels stay inside each brick's widened range."""
    from glvol import cubic

    rng = np.random.default_rng(3)
    data = (rng.random((12, 10, 9)) ** 4).astype(np.float32)  # spiky: Catmull-Rom overshoots
    volume = glvol.Volume(data)
    points = rng.uniform(-0.5, np.array([9, 10, 12]) - 0.5, size=(4000, 3))  # index coords x, y, z
    for filter, coeffs, weights in (
        ("cubic", cubic.texture_coefficients(volume).astype(np.float64), cubic.bspline_weights),
        ("catmull-rom", data.astype(np.float64), cubic.catmull_rom_weights),
        ("bspline", data.astype(np.float64), cubic.bspline_weights),
    ):
        ranges = skipping.reconstruction_ranges(volume, filter, brick=4)
        values = cubic.sample_cubic(coeffs, points, weight_function=weights)
        b = np.floor((points + 0.5) / 4).astype(int)
        lo = ranges.lo[b[:, 2], b[:, 1], b[:, 0]]
        hi = ranges.hi[b[:, 2], b[:, 1], b[:, 0]]
        assert np.all((values >= lo - 1e-9) & (values <= hi + 1e-9)), filter
        if filter == "catmull-rom":
            plain = skipping.brick_ranges(data, 4, apron=2)
            assert np.any(values > plain.hi[b[:, 2], b[:, 1], b[:, 0]]), "the test must exercise the overshoot"


@pytest.mark.gl
@pytest.mark.parametrize("kind", KINDS)
def test_tf_edits_between_frames_update_the_occupancy(renderer, output_dir, kind):
    scene = sparse_scene(jitter=True)
    wide = TransferFunction(
        ((0.0, 0, 0, 0, 0), (0.02, 0.2, 0.5, 1.0, 0.0), (0.3, 1.0, 0.6, 0.2, 0.2), (1.0, 1, 1, 1, 0.5))
    )
    counts, samples = [], []
    for tf in (SPARSE_TF, wide, SPARSE_TF):
        samples.append(assert_same_image(renderer, scene.replace(transfer=tf), kind, output_dir)[1])
        counts.append(renderer.last_skipping["occupied"])
    assert counts[1] > counts[0] == counts[2]
    # back to the first TF: exactly the first frame's work (no stale structure from the second)
    assert samples[1] > samples[0] == samples[2]


@pytest.mark.gl
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("camera", [
    Camera(eye=(2.0, 1.0, 3.0), target=(10, 5, -20), fov=70.0),           # inside the box
    Camera(eye=(10, 8, 60), projection="orthographic", ortho_height=45.0),
    Camera(eye=(0, 0, 80), fov=30.0),                                       # axis-aligned: rays along brick faces
], ids=["inside", "orthographic", "axis"])
def test_cameras_inside_and_orthographic(renderer, output_dir, kind, camera):
    scene = sparse_scene(jitter=False).replace(camera=camera)
    assert_same_image(renderer, scene, kind, output_dir)


@pytest.mark.gl
def test_camera_inside_an_occupied_brick(renderer, output_dir):
    """The eye in an occupied brick, more occupied bricks ahead across an empty gap."""
    data = np.zeros((40, 40, 40), np.float32)
    data[16:24, 16:24, 16:24] = 0.3  # brick (2, 2, 2) around the centre: the eye is in it
    data[1:4, 12:28, 12:28] = 0.35   # bricks at k = 0, behind an empty layer k = 1 (8..15)
    data[28:31, 14:26, 14:26] = 0.35  # and behind the eye, k = 3
    scene = Scene(volume=glvol.Volume(data), transfer=SPARSE_TF,
                  camera=Camera(eye=(0.5, 0.3, 0.2), target=(3, 2, -10), fov=90.0),
                  render=RenderSettings(width=32, height=32))
    for kind in KINDS:
        none, skipped = assert_same_image(renderer, scene, kind, output_dir)
        assert skipped < none
    image = renderer.render(scene)
    assert image[..., 3].min() > 0.3


@pytest.mark.gl
@pytest.mark.parametrize("mode", ["dvr", "mip"])
def test_camera_inside_an_occupied_brick_with_an_occupied_diagonal_neighbour(renderer, output_dir, mode):
    """The eye's brick and the brick across one of its edges occupied, the two beside that edge
    empty: a ray that leaves the eye's brick near the edge enters the other right after.  The
    proxy's faces are grown against tie rules, so there the next brick's grown entry face was
    crossed before the eye brick's exit; read as "the ray starts outside", the interval began
    at that entry and lost the eye's brick (the defect issue 15's seeded march found, 20 of
    1600 px).  Whether the ray starts inside comes from the eye's brick now (u_start_occupied)."""
    data = np.zeros((32, 32, 32), np.float32)
    data[9:15, 9:15, 9:15] = 0.5    # brick (1, 1, 1): the eye's (a voxel in from its faces: the
    data[9:15, 17:23, 17:23] = 0.3  # apron leaves the neighbours empty); brick (1, 2, 2) across
                                    # the edge x = y = 16 voxels
    scene = Scene(volume=glvol.Volume(data), transfer=SPARSE_TF,
                  camera=Camera(eye=(-3.5, -3.5, -4.0), target=(4.0, 4.0, -4.0), fov=80.0),
                  render=RenderSettings(mode=mode, width=40, height=40))
    assert_same_image(renderer, scene, "proxy", output_dir)
    assert renderer.last_skipping["occupied"] == 2


@pytest.mark.gl
def test_segments_march_little_more_than_the_occupied_bricks(renderer):
    """Segment lists come from rasterized brick boxes grown against tie
    rules; hierarchy walks the bricks themselves.  The growth must stay a
    small fraction of a voxel, so both take about the same samples: 10.3 vs
    9.9 per ray here.  (Growing the boxes by a whole pixel, as the main box
    proxy is, gave 18.1: 1.8x.)"""
    from glvol.bench.ess import SPARSE_TF as BENCH_SPARSE_TF
    from glvol.bench.ess import scene_for, sparse_volume

    scene = scene_for(sparse_volume(128), BENCH_SPARSE_TF, "dvr", 128)
    samples, hit = {}, None
    for kind in ("none", "hierarchy", "segments"):
        features = dataclasses.replace(features_for(scene), skipping=kind, aov_steps=True)
        steps = renderer.render_features(scene, features).steps
        if hit is None:
            hit = steps > 0  # the pixels whose ray meets the volume
        samples[kind] = float(steps[hit].mean())
    assert samples["segments"] <= 1.15 * samples["hierarchy"] < 0.1 * samples["none"], samples


@pytest.mark.gl
def test_segment_buffer_grows_when_the_lists_do_not_fit(renderer, output_dir):
    renderer.skipping.segment_capacity = 1024  # force the grow-and-redo path
    scene = sparse_scene(image=48)
    assert_same_image(renderer, scene, "segments", output_dir)
    assert renderer.last_skipping["segment_nodes"] > 1024


@pytest.mark.gl
def test_nothing_occupied_renders_the_background(renderer):
    scene = sparse_scene(background=(0.2, 0.3, 0.4)).replace(
        transfer=TransferFunction(((0.0, 0, 0, 0, 0), (1.0, 1, 1, 1, 0.0))))
    for kind in KINDS:
        out = renderer.render_outputs(scene.with_render(skipping=kind), aov=("steps",))
        assert renderer.last_skipping["occupied"] == 0
        assert np.array_equal(out.color, np.broadcast_to(np.float32([0.2, 0.3, 0.4, 1.0]), out.color.shape))
        assert out.steps.max() == 0


def test_auto_picks_an_exact_kind_per_mode():
    assert features_for(sparse_scene("dvr")).skipping != "none"
    assert features_for(sparse_scene("mip")).skipping != "none"
    assert features_for(sparse_scene("iso")).skipping != "none"
    assert features_for(sparse_scene("average")).skipping == "none"
    assert features_for(sparse_scene("dvr", preintegrated=True)).skipping == "none"
    assert features_for(sparse_scene("dvr", filter="cubic")).skipping != "none"
    assert features_for(sparse_scene("dvr", skipping="proxy")).skipping == "proxy"
    assert features_for(sparse_scene("dvr", skipping="none")).skipping == "none"


def test_auto_takes_segment_lists_only_on_sparse_occupancy():
    assert skipping_kind_for(0.04) == "segments"
    assert skipping_kind_for(AUTO_SEGMENTS_MAX_OCCUPANCY) == "segments"
    assert skipping_kind_for(0.18) == "proxy"
    assert skipping_kind_for(1.0) == "proxy"


@pytest.mark.gl
def test_the_renderer_resolves_auto_on_the_occupancy(renderer, output_dir):
    """Scattered blobs in 6 % of the bricks: segment lists.  A spherical
    shell (a third of the bricks): the proxy, which there is 1.8x faster than
    none where segments are 1.3x slower (docs/skipping.md).  Either way the
    image is none's."""
    from glvol.bench.ess import SPARSE_TF as BENCH_SPARSE_TF
    from glvol.bench.ess import scene_for, sparse_volume

    sparse = scene_for(sparse_volume(64), BENCH_SPARSE_TF, "dvr", 32)
    assert renderer.occupied_fraction(sparse, features_for(sparse)) <= AUTO_SEGMENTS_MAX_OCCUPANCY
    assert renderer.features_for(sparse).skipping == "segments"
    distance = glvol.synthetic.sphere(48)
    shell_tf = TransferFunction(((float(distance.min()), 0, 0, 0, 0), (-2.0, 0, 0, 0, 0), (0.0, 1.0, 0.7, 0.3, 0.5),
                                 (2.0, 0, 0, 0, 0), (float(distance.max()), 0, 0, 0, 0)))
    shell = Scene(volume=glvol.Volume(distance), transfer=shell_tf, camera=Camera(eye=(40, 30, 90), fov=40.0),
                  render=RenderSettings(width=40, height=40))
    assert renderer.occupied_fraction(shell, features_for(shell)) > AUTO_SEGMENTS_MAX_OCCUPANCY
    assert renderer.features_for(shell).skipping == "proxy"
    image = renderer.render(shell)
    assert renderer.last_features.skipping == "proxy"
    compare_images(image, renderer.render(shell.with_render(skipping="none")), TOLERANCE["skipping"], output_dir)
    assert image[..., 3].max() > 0.3


@pytest.mark.gl
def test_the_first_frame_of_dense_data_builds_no_brick_ranges(renderer):
    """skipping = "auto" on a volume whose every brick is occupied: the renderer resolves it
    to none from the sampled lower bound and never computes the brick ranges (the pass over
    every voxel that made the first image slower than no skipping, issue 21)."""
    volume = glvol.Volume(glvol.synthetic.blobs(32), name="dense blobs")
    scene = Scene(volume=volume, transfer=TransferFunction(((0.0, 0, 0, 0, 0.1), (1.0, 1, 1, 1, 0.5))),
                  camera=Camera(eye=(30, 20, 60), fov=40.0), render=RenderSettings(width=24, height=24))
    calls = []
    original = skipping.reconstruction_ranges
    try:
        skipping.reconstruction_ranges = lambda *a, **k: calls.append(a) or original(*a, **k)
        image = renderer.render(scene)
        assert renderer.last_features.skipping == "none" and calls == []
        renderer.render(scene.with_render(skipping="proxy"))  # an explicit kind does build them
        assert len(calls) == 1 and calls[0][0] is volume
    finally:
        skipping.reconstruction_ranges = original
    assert np.array_equal(image, renderer.render(scene.with_render(skipping="none")))


@pytest.mark.gl
def test_explicit_skipping_in_average_is_an_error(renderer):
    with pytest.raises(UnsupportedError, match="not exact for mode 'average'"):
        renderer.render(sparse_scene("average", skipping="hierarchy"))
    with pytest.raises(UnsupportedError, match="preintegrated"):
        renderer.render(sparse_scene("dvr", skipping="segments", preintegrated=True))


@pytest.mark.gl
def test_bench_ess_quick_writes_the_csv(tmp_path):
    # In a child process: the bench makes (and releases) its own EGL context,
    # which would leave this process's session context no longer current.
    import csv
    import subprocess
    import sys

    code = f"from glvol import cli; raise SystemExit(cli.main(['bench', 'ess', '--quick', '--out', {str(tmp_path)!r}]))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "ess.csv")))
    assert {r["skipping"] for r in rows} == {"none", "proxy", "hierarchy", "segments"}
    assert {r["scene"] for r in rows} == {"sparse", "sparse-grey", "sparse-grey-512", "dense"}
    for r in rows:  # auto: segment lists on the sparse scene, none on the fully occupied one;
        # mip: the seeded march by value (the hierarchy kind) wherever it skips at all
        fraction = float(r["auto_occupied_fraction"])
        expected = "segments" if fraction <= 0.10 else "none" if fraction == 1.0 else "proxy"
        if r["mode"] == "mip" and expected != "none":
            expected = "hierarchy"
        assert r["auto_kind"] == expected, r
    for r in rows:
        assert float(r["max_diff"]) <= TOLERANCE["skipping"]
        if r["scene"] == "sparse" and r["skipping"] in ("hierarchy", "segments"):
            assert float(r["sample_reduction"]) > 3.0
        by_value = r["mode"] == "mip" and r["skipping"] != "none"  # every kind skips mip by value
        if r["scene"] == "dense" and not by_value:
            assert float(r["sample_reduction"]) == pytest.approx(1.0)  # every brick occupied
        if r["scene"].startswith("sparse-grey") and by_value:
            assert float(r["sample_reduction"]) > 1.5


@pytest.mark.gl
@pytest.mark.parametrize("variant", ["uint8", "anisotropic", "nearest", "linear-exact"])
def test_storage_spacing_and_filters(renderer, output_dir, variant):
    """Brick edges that are not multiples of 8, anisotropic spacing, integer storage, every filter."""
    data = glvol.synthetic.scattered(40, count=12, radius=1.5)[:37, :29, :22]
    spacing, render = (1.0, 1.0, 1.0), {}
    if variant == "uint8":
        data = np.round(data * 255).astype(np.uint8)
        tf = TransferFunction(tuple((p[0] * 255, *p[1:]) for p in SPARSE_TF.points))
    else:
        tf = SPARSE_TF
    if variant == "anisotropic":
        spacing = (1.0, 0.5, 2.0)
    if variant in ("nearest", "linear-exact"):
        render["filter"] = variant
    scene = sparse_scene(jitter=True, **render).replace(
        volume=glvol.Volume(data, spacing=spacing), transfer=tf, camera=Camera(eye=(30, 25, 70), fov=40.0))
    for kind in KINDS:
        none, skipped = assert_same_image(renderer, scene, kind, output_dir)
        assert skipped < 0.8 * none


@pytest.mark.gl
def test_mip_skips_nothing_when_the_tf_is_transparent_only_in_the_middle(renderer, output_dir):
    """The MIP rule needs a zero *prefix*: a brick whose values are all transparent can
    still hold a ray's maximum over a visible background, so nothing may be skipped."""
    valley = TransferFunction(
        ((0.0, 0.2, 0.4, 1.0, 0.6), (0.1, 0, 0, 0, 0.0), (0.6, 0, 0, 0, 0.0), (1.0, 1, 1, 1, 1.0))
    )
    scene = sparse_scene("mip").replace(transfer=valley)
    # a transparent medium (0.3) with visible cavities (~0): the maximum of a ray
    # through a cavity is the medium's, so the image is black, with or without skipping
    scene = scene.replace(volume=glvol.Volume(0.3 * (1.0 - scene.volume.data)))
    for kind in KINDS:
        none, skipped = assert_same_image(renderer, scene, kind, output_dir)
        assert renderer.last_skipping["occupied"] == renderer.last_skipping["bricks"]
        if kind != "hierarchy":  # the hierarchy also skips by value (the next tests)
            assert skipped == none


@pytest.mark.gl
@pytest.mark.parametrize("kind", KINDS)
def test_iso_value_edits_and_adaptive_steps(renderer, output_dir, kind):
    scene = sparse_scene("iso", jitter=True)
    counts = []
    for isos in (ISOS, (IsoSurface(value=0.15, color=(1, 1, 1), opacity=1.0),), ISOS):
        edited = scene.replace(isos=isos)
        assert_same_image(renderer, edited, kind, output_dir)
        assert_same_image(renderer, edited.with_render(adaptive=True), kind, output_dir)
        counts.append(renderer.last_skipping["occupied"])
    assert counts[1] > counts[0] == counts[2]


# ------------------------------------------------------------ upload


@pytest.mark.parametrize("dtype", [np.float32, np.uint8, np.uint16, np.int16])
def test_slab_upload_reads_back_the_texels(renderer, dtype):
    """Volume.write_texture in slabs of a few slices: the texture holds exactly texture_data()."""
    rng = np.random.default_rng(6)
    shape = (7, 5, 6)
    if dtype == np.float32:
        data = rng.standard_normal(shape).astype(np.float32)
    else:
        info = np.iinfo(dtype)
        data = rng.integers(info.min, info.max, shape, endpoint=True).astype(dtype)
    volume = glvol.Volume(data)
    if dtype == np.int16:
        assert np.array_equal(volume.texture_data().astype(np.int32), data.astype(np.int32) + 32768)
    with renderer.current():  # direct use of the renderer's context
        tex = renderer.ctx.texture3d(volume.size_xyz, 1, None, dtype=volume.storage.moderngl_dtype)
        try:
            volume.write_texture(tex, max_bytes=2 * 5 * 6 * data.itemsize)  # 2 slices a write, 4 writes
            texels = volume.texture_data()
            back = np.frombuffer(tex.read(alignment=1), dtype=texels.dtype).reshape(shape)
            assert np.array_equal(back, texels)
        finally:
            tex.release()


def test_volume_copies_the_callers_array():
    """Volume skips the copy only for an array it converted itself; the caller's is never aliased."""
    source = np.zeros((4, 4, 4), np.float32)
    volume = glvol.Volume(source)
    source[0, 0, 0] = 1.0
    assert volume.data[0, 0, 0] == 0.0


# ------------------------------------------------------------ MIP / MinIP by value

GREY_FROM_ZERO = TransferFunction(((0.0, 0, 0, 0, 0.05), (1.0, 1, 1, 1, 1.0)))


def test_value_pyramid_bounds_every_node_from_above():
    """Channel 0 of each node is >= the hi (mip) or -lo (minip) of every brick under it,
    channel 1 >= the smallest of them, each within VALUE_SLACK of the exact value
    (brute force per node)."""
    rng = np.random.default_rng(8)
    data = rng.random((20, 13, 27)).astype(np.float32)
    ranges = skipping.brick_ranges(data, brick=4)
    pyr = skipping.pyramid(np.ones(ranges.lo.shape, dtype=bool))
    _, offsets = pyr.packed()
    magnitude = max(np.abs(ranges.lo).max(), np.abs(ranges.hi).max())  # the slack is relative to the brick's values
    for (mode, brick_bound), channel in itertools.product((("mip", ranges.hi), ("minip", -ranges.lo)), (0, 1)):
        packed = skipping.value_pyramid(ranges, mode)[..., channel]
        for level, offset in enumerate(offsets):
            w = 2**level
            lz, ly, lx = pyr.any[level].shape
            for k, j, i in itertools.product(range(lz), range(ly), range(lx)):
                under = brick_bound[k * w : (k + 1) * w, j * w : (j + 1) * w, i * w : (i + 1) * w]
                node = float(packed[k, j, offset + i])
                if under.size == 0:
                    assert node == np.float32(skipping.NO_VALUE if channel == 0 else -skipping.NO_VALUE)
                    continue
                exact = float(under.max() if channel == 0 else under.min())
                assert exact <= node <= exact + 2 * skipping.VALUE_SLACK * magnitude, (mode, level)


def by_value_scene(mode: str, **render: object) -> Scene:
    """Sparse structures under a TF that is visible from the first value on: every brick
    is occupied, so only skipping by value can skip (issue 15)."""
    scene = sparse_scene(mode, jitter=True, **render)
    data = glvol.synthetic.scattered(64, count=8, radius=1.8)
    data[data < 0.02] = 0.0  # the blobs' tails cut: a background of exact zeros, like air in a CT
    scene = scene.replace(volume=glvol.Volume(1.0 - data if mode == "minip" else data, name="scattered, cut"))
    tf = GREY_FROM_ZERO
    if mode == "minip":
        tf = TransferFunction(((0.0, 1, 1, 1, 1.0), (1.0, 0, 0, 0, 0.05)))
    return scene.replace(transfer=tf)


@pytest.mark.gl
@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("filter", ["linear", "nearest", "cubic", "catmull-rom"])
def test_hierarchy_skips_by_value_with_the_same_image_and_depth(renderer, output_dir, mode, filter):
    scene = by_value_scene(mode, filter=filter)
    none, skipped = assert_same_image(renderer, scene, "hierarchy", output_dir)
    assert renderer.last_skipping["occupied"] == renderer.last_skipping["bricks"], "occupancy alone skips nothing"
    # measured on this 64^3 scene: linear and nearest 0.26 of the samples, catmull-rom mip 0.31.
    # The B-spline's prefiltered coefficients ring into the background, nowhere exactly 0
    # (0.89); Catmull-Rom's weights may round on minip's constant background of 1, so it
    # keeps its slack and does not tie (0.93).
    limit = 0.4 if filter in ("linear", "nearest") else 0.5 if (filter, mode) == ("catmull-rom", "mip") else 0.95
    assert skipped < limit * none, (none, skipped)
    if filter == "linear":
        expected = reference.render(scene.with_render(skipping="none", jitter=False))
        actual = renderer.render(scene.with_render(skipping="hierarchy", jitter=False))
        compare_images(actual, expected, TOLERANCE["same_step"], output_dir)


def saturated_scene(mode: str) -> Scene:
    """by_value_scene's blobs as uint8 saturated at 255 (minip: at 0), its TF in uint8 units:
    many voxels and bricks tie with a ray's extreme."""
    scene = by_value_scene(mode)
    data = scene.volume.data if mode == "mip" else 1.0 - scene.volume.data
    data = np.clip(np.round(data * 1000.0), 0, 255).astype(np.uint8)
    if mode == "minip":
        data = 255 - data
    assert (data == (255 if mode == "mip" else 0)).sum() > 50
    tf = scene.transfer
    return scene.replace(volume=glvol.Volume(data, name="saturated"),
                         transfer=TransferFunction(tuple((p[0] * 255.0,) + tuple(p[1:]) for p in tf.points)))


@pytest.mark.gl
@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_skipping_by_value_keeps_the_first_of_tied_maxima(renderer, output_dir, mode):
    """uint8 blobs saturated at 255 (minip: at 0): many voxels tie with a ray's maximum
    and the depth output is the first of them; bricks whose bound only ties are skipped."""
    scene = saturated_scene(mode)
    none, skipped = assert_same_image(renderer, scene, "hierarchy", output_dir)
    assert skipped < 0.5 * none, (none, skipped)


# ------------------------------------------------- MIP by value in the proxy and segment lists


def test_value_floor_is_zero_only_where_no_sample_can_round_below_it():
    """mip's floor (skipping.value_floor): 0 where the data's minimum is 0 and the filter's
    weights are non-negative; none for a positive minimum, Catmull-Rom, or minip.  The
    bricks value_occupancy leaves out are exactly the all-zero ones (apron included)."""
    data = np.zeros((16, 16, 24), dtype=np.float32)
    data[3, 4, 5] = 0.5  # brick (0, 0, 0) and, through the apron, none other
    data[12, 12, 20] = 1.0  # brick (1, 1, 2)
    ranges = skipping.brick_ranges(data)
    assert skipping.value_floor(ranges, "mip", "linear") == 0.0
    assert skipping.value_floor(ranges, "mip", "cubic") == 0.0
    assert skipping.value_floor(ranges, "mip", "catmull-rom") is None
    assert skipping.value_floor(ranges, "minip", "linear") is None
    assert skipping.value_floor(skipping.brick_ranges(data + 0.25), "mip", "linear") is None
    occupied = skipping.value_occupancy(ranges, "mip", "linear")
    np.testing.assert_array_equal(occupied, ranges.hi > 0)
    assert occupied.sum() == 2 and occupied[0, 0, 0] and occupied[1, 1, 2]
    assert skipping.value_occupancy(ranges, "mip", "catmull-rom").all()


@pytest.mark.gl
@pytest.mark.parametrize("kind", ["proxy", "segments"])
@pytest.mark.parametrize("filter", ["linear", "nearest", "cubic", "catmull-rom"])
def test_proxy_and_segments_skip_mip_by_value_with_the_same_image(renderer, output_dir, kind, filter):
    """A grey TF visible from 0 occupies every brick; skipping by value leaves out the bricks
    of exact zeros and starts each ray's maximum at 0 (issue 15).  Same image as none
    (jitter on), far fewer samples; with depth output it is not compiled in and the
    occupancy skips nothing, still exact.  Catmull-Rom (no floor: its weights go negative)
    and the B-spline (its prefiltered coefficients ring below 0 around the blobs) skip nothing."""
    scene = by_value_scene("mip", filter=filter)
    expected = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    actual = renderer.render_outputs(scene.with_render(skipping=kind), aov=("steps",))
    assert renderer.last_features.skipping == kind
    compare_images(actual.color, expected.color, TOLERANCE["skipping"], output_dir)
    occupied, bricks = renderer.last_skipping["occupied"], renderer.last_skipping["bricks"]
    if filter in ("catmull-rom", "cubic"):
        assert occupied == bricks
    else:
        assert occupied < 0.3 * bricks
        # measured with linear: segments 0.17 of the samples, proxy 0.21
        assert actual.steps.sum() < 0.35 * expected.steps.sum()
    none, skipped = assert_same_image(renderer, scene, kind, output_dir)  # with depth: no skipping by value
    assert renderer.last_skipping["occupied"] == renderer.last_skipping["bricks"]
    if filter == "linear":
        reference_image = reference.render(scene.with_render(skipping="none", jitter=False))
        compare_images(renderer.render(scene.with_render(skipping=kind, jitter=False)), reference_image,
                       TOLERANCE["same_step"], output_dir)


@pytest.mark.gl
@pytest.mark.parametrize("variant", ["uint8", "positive minimum", "minip", "sparse tf"])
def test_segments_by_value_variants(renderer, output_dir, variant):
    """uint8 data (the floor is texel 0); a volume whose minimum is not 0 (no floor: nothing
    skipped by value); minip (no floor); a TF that is zero up to 0.2 (occupancy and value
    together).  Each the image of none."""
    scene = by_value_scene("minip" if variant == "minip" else "mip")
    if variant == "uint8":
        data = np.round(scene.volume.data * 255).astype(np.uint8)
        scene = scene.replace(volume=glvol.Volume(data, name="uint8"), transfer=TransferFunction(
            tuple((p[0] * 255.0,) + tuple(p[1:]) for p in scene.transfer.points)))
    elif variant == "positive minimum":
        scene = scene.replace(volume=glvol.Volume(scene.volume.data + 0.125, name="shifted"))
    elif variant == "sparse tf":
        scene = scene.replace(transfer=SPARSE_TF)
    expected = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    actual = renderer.render_outputs(scene.with_render(skipping="segments"), aov=("steps",))
    compare_images(actual.color, expected.color, TOLERANCE["skipping"], output_dir)
    occupied, bricks = renderer.last_skipping["occupied"], renderer.last_skipping["bricks"]
    assert (occupied == bricks) == (variant in ("positive minimum", "minip")), (occupied, bricks)
    assert expected.color[..., 3].max() > 0.3
