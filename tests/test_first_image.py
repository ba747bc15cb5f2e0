"""The first frame of a volume with skipping "auto" (issue 21, glvol/first_frame.py): the cost
model's sample estimate against the samples the GPU takes, and the decision it makes."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import first_frame, reference, skipping
from glvol.bench.first import ball_fraction, ball_radius, occupancy_data
from glvol.bench.render import BENCH_TF
from glvol.camera import Camera
from glvol.features import auto_skipping_kind, brick_occupied_fraction, brick_sampled_occupancy, features_for
from glvol.scene import RenderSettings, Scene

from .helpers import TOLERANCE, compare_images


def ball_scene(fraction: float, image: int, size: int = 64, **render) -> Scene:
    """The bench's field (glvol.bench.first.occupancy_data): ``fraction`` of the bricks occupied."""
    volume = glvol.Volume(occupancy_data(size, "float32", fraction), name=f"ball {fraction}")
    extent = float(max(volume.extent))
    return Scene(volume=volume, transfer=BENCH_TF,
                 camera=Camera(eye=(0.9 * extent, 0.7 * extent, 1.6 * extent), target=(0, 0, 0), fov=30.0),
                 render=RenderSettings(width=image, height=image, **render))


def estimate(scene: Scene) -> first_frame.FirstFrameEstimate:
    features = features_for(scene.with_render(skipping="proxy"))
    sampled = brick_sampled_occupancy(scene, features)
    return first_frame.first_frame_estimate(scene, sampled, auto_skipping_kind(float(sampled.mean())), 4)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_the_bench_field_occupies_the_bricks_it_is_made_for(fraction):
    """occupancy_data's ball occupies exactly the bricks ball_fraction counts, under the bench's TF."""
    scene = ball_scene(fraction, 8, size=64)
    exact = brick_occupied_fraction(scene, features_for(scene.with_render(skipping="proxy")))
    assert exact == ball_fraction(64, ball_radius(64, fraction))
    assert abs(exact - fraction) < 0.07  # 512 bricks: the ball grows by shells of them


@pytest.mark.gl
@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_march_samples_estimate_the_samples_the_gpu_takes(renderer, fraction):
    """first_frame.march_samples from 16² rays against the ``steps`` AOV of every pixel (96²):
    without skipping, with the proxy and with segment lists, on the exact occupancy.  Measured
    within 0.2 % (none) and 5 % (the kinds, which take a few samples more at brick edges)."""
    scene = ball_scene(fraction, 96, termination=1.0)  # no early termination: every sample counts
    features = features_for(scene.with_render(skipping="proxy"))
    alpha = glvol.features.tf_table_rgba(scene, features)[:, 3].copy()
    occupied = glvol.features.brick_occupancy(scene, features, skipping.reconstruction_ranges(scene.volume, "linear"),
                                              alpha)
    for kind in ("none", "proxy", "segments"):
        steps = float(renderer.render_outputs(scene.with_render(skipping=kind), aov=("steps",)).steps.sum())
        without, with_kind = first_frame.march_samples(scene, occupied, "proxy" if kind == "none" else kind)
        assert (without if kind == "none" else with_kind) == pytest.approx(steps, rel=0.01 if kind == "none" else 0.08)


def test_the_model_weighs_voxels_against_pixels():
    """The same half-occupied volume: a thumbnail's frame cannot earn the pass over every voxel
    back, a 128² frame can (the ranges cost the same, the saving grows with the pixels)."""
    thumbnail, full = estimate(ball_scene(0.5, 12)), estimate(ball_scene(0.5, 128))
    assert thumbnail.cost_s == full.cost_s
    assert not thumbnail.pays and full.pays
    assert full.saving_s > 50 * thumbnail.saving_s


def count_ranges(monkeypatch) -> list:
    calls: list = []
    original = skipping.reconstruction_ranges
    monkeypatch.setattr(skipping, "reconstruction_ranges", lambda *a, **k: calls.append(a[0]) or original(*a, **k))
    return calls


@pytest.mark.gl
def test_a_first_frame_that_skipping_would_not_pay_for_builds_no_ranges(renderer, monkeypatch, output_dir):
    """Where the model says no (a thumbnail of a half-empty volume), "auto" renders the first
    frame without skipping and never computes the brick ranges; the second frame of the same
    volume builds them and skips (a renderer that renders more frames: the viewer, animate);
    every image is the reference's."""
    scene = ball_scene(0.5, 12)
    assert not estimate(scene).pays
    calls = count_ranges(monkeypatch)
    assert features_for(scene).skipping == "none"  # the pure decision (--print-shader) agrees
    first = renderer.render(scene)
    assert renderer.last_features.skipping == "none" and calls == []
    second = renderer.render(scene)
    assert renderer.last_features.skipping == "proxy" and calls == [scene.volume]
    assert np.abs(first - second).max() <= TOLERANCE["skipping"]
    compare_images(first, reference.render(scene), TOLERANCE["same_step"], output_dir)


@pytest.mark.gl
def test_a_first_frame_that_skipping_pays_for_builds_them(renderer, monkeypatch, output_dir):
    scene = ball_scene(0.5, 96)
    assert estimate(scene).pays
    assert features_for(scene).skipping == "proxy"
    calls = count_ranges(monkeypatch)
    image = renderer.render(scene)
    assert renderer.last_features.skipping == "proxy" and calls == [scene.volume]
    compare_images(image, renderer.render(scene.with_render(skipping="none")), TOLERANCE["skipping"], output_dir)
    compare_images(image, reference.render(scene), TOLERANCE["same_step"], output_dir)
