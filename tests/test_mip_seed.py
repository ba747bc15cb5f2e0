"""MIP / MinIP by value, the seeded march (lib/skipping.glsl: value_march; issue 15).

Each ray first marches the brick of the largest bound along it, then only the
bricks whose bound beats the extreme so far.  Same image as skipping none
(every filter, jitter, uint8 ties, cameras inside), fewer samples, and
nothing of it compiled where it is not used.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import glvol
from glvol import first_frame, reference, skipping
from glvol.camera import Camera
from glvol.features import Features, brick_sampled_occupancy, features_for, sampled_ranges, value_skipping
from glvol.limits import count_gpu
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


def assert_same_as_none(renderer, scene, kind, output_dir):
    """Colour against none (no depth output: skipping by value is compiled without it);
    returns (samples none, samples kind)."""
    expected = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    actual = renderer.render_outputs(scene.with_render(skipping=kind), aov=("steps",))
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
@pytest.mark.parametrize("kind", ["hierarchy", "proxy", "segments"])
@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("filter", FILTERS)
def test_the_seeded_march_gives_the_image_of_none(renderer, output_dir, kind, mode, filter):
    """Jitter on.  The fraction of none's samples taken, measured on this 64^3 scene (every
    kind alike): mip 0.16 with linear, nearest and linear-exact (before the seed:
    proxy 0.21, segments 0.17), 0.24 Catmull-Rom and the smoothing B-spline, 0.69 the
    prefiltered B-spline (its coefficients ring into the background); minip, which has no
    floor and skipped nothing before, 0.19 with linear and nearest, 0.80-0.85 with the
    filters whose constant background of 1 keeps its slack (it never ties)."""
    scene = by_value_scene(mode, filter=filter)
    none, seeded = assert_same_as_none(renderer, scene, kind, output_dir)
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
def test_the_seeded_march_with_uint8_ties(renderer, output_dir, mode):
    """uint8 blobs saturated at 255 (minip: at 0): many voxels and bricks tie with a ray's
    extreme; a brick whose bound only ties is skipped, the image is the same."""
    scene = saturated_scene(mode)
    for kind in ("hierarchy", "proxy", "segments"):
        none, seeded = assert_same_as_none(renderer, scene, kind, output_dir)
        assert seeded < 0.2 * none, (kind, none, seeded)


@pytest.mark.gl
@pytest.mark.parametrize("variant", ["positive minimum", "sparse tf", "inside", "inside a brick", "orthographic",
                                     "axis"])
def test_the_seeded_march_variants(renderer, output_dir, variant):
    """A volume whose minimum is not 0 (no floor: every brick occupied, only the seed skips);
    a TF zero up to 0.2 (its empty bricks get no bound); cameras inside the volume, inside
    an occupied brick, orthographic, and axis-aligned."""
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
    elif variant == "axis":  # rays along brick faces
        scene = scene.replace(camera=Camera(eye=(0, 0, 90), fov=40.0))
    for kind in ("hierarchy", "proxy", "segments"):
        none, seeded = assert_same_as_none(renderer, scene, kind, output_dir)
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
    for kind in ("hierarchy", "proxy", "segments"):
        current = scene.with_render(skipping=kind)
        features = dataclasses.replace(renderer.features_for(current), long_rays=True)
        assert value_skipping(features)
        compare_images(renderer.render_features(current, features).color, expected, TOLERANCE["skipping"], output_dir)


@pytest.mark.gl
def test_tf_edits_between_frames_rebuild_the_bounds(renderer, output_dir):
    """The bounds fold in the occupancy: a TF edit that changes it must re-make them."""
    scene = by_value_scene("mip")
    edited = scene.replace(transfer=SPARSE_TF)
    for current in (scene, edited, scene):
        for kind in ("hierarchy", "proxy"):
            assert_same_as_none(renderer, current, kind, output_dir)
