"""``[render] samples = N``: N jittered passes averaged, GPU = reference, noise falling as 1/sqrt(N)."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import limits, tune
from glvol.reference.lib.hash import pixel_jitter

from .helpers import blob_scene, smooth_tf

pytestmark = pytest.mark.gl


def _scene(image: int = 40, **render):
    return blob_scene(size=32, image=image).replace(transfer=smooth_tf(0.3)).with_render(termination=1.0, **render)


def test_pass_zero_is_the_single_pass_jitter_and_passes_differ():
    one = pixel_jitter(40, 30)
    assert np.array_equal(pixel_jitter(40, 30, 0), one)
    later = pixel_jitter(40, 30, 1)
    assert 0 < later.min() and later.max() <= 1 and np.mean(later == one) < 0.01
    # offsets of one pixel over many passes are uniform in (0, 1]: mean 1/2, variance 1/12
    offsets = np.array([pixel_jitter(8, 8, k)[3, 5] for k in range(4000)])
    assert abs(offsets.mean() - 0.5) < 0.02 and abs(offsets.var() - 1 / 12) < 0.01


def test_gpu_passes_equal_the_reference_passes(renderer):
    scene = _scene(step=2.0, jitter=True, samples=5)
    gpu = renderer.render_outputs(scene, aov=("steps",))
    ref = glvol.reference.render_outputs(scene)
    # the same tolerance as one pass (tests/test_gpu_matches_reference.py: float32 trilinear and table
    # interpolation against float64): a mean of passes cannot be further apart than its worst pass
    np.testing.assert_allclose(gpu.color, ref.color, atol=2e-3)
    np.testing.assert_array_equal(gpu.steps, ref.steps)  # the total over the passes, exactly
    single = renderer.render_outputs(scene.with_render(samples=1), aov=("steps",))
    assert gpu.steps.sum() > 4 * single.steps.sum()


def test_the_jitter_noise_falls_as_one_over_sqrt_n_and_the_error_follows(renderer):
    """error^2 = bias^2 + sigma^2 / N: the bias is the many-pass mean's error, sigma from one pass.

    64^2 pixels at step 2: there one pass's noise estimate varies by ~5 % between pass counts (at 40^2,
    step 4, by ~15 %, too much for the ratios below)."""
    scene = _scene(image=64, step=2.0, jitter=True)
    truth = tune.ground_truth(renderer.render, scene.with_render(jitter=False), 1 / 32).image
    many = 256
    mean = renderer.render(scene.with_render(samples=many)).astype(np.float64)
    noise = {n: float(np.sqrt(np.mean((renderer.render(scene.with_render(samples=n)) - mean) ** 2)))
             for n in (1, 4, 16)}
    for n in (1, 4):  # passes 0..n-1 are part of the 256, hence the 1/many terms
        expected = np.sqrt((1 / n - 1 / many) / (1 / (4 * n) - 1 / many))
        assert noise[n] / noise[4 * n] == pytest.approx(expected, rel=0.25), (noise, n)
    bias = float(np.sqrt(np.mean((mean - truth) ** 2)))
    sigma2 = noise[1] ** 2 / (1 - 1 / many)
    for n in (1, 4, 16):
        error = float(np.sqrt(np.mean((renderer.render(scene.with_render(samples=n)) - truth) ** 2)))
        assert error == pytest.approx(np.sqrt(bias**2 + sigma2 / n), rel=0.2), (n, error, bias, sigma2)


def test_samples_without_jitter_and_out_of_range_are_refused():
    with pytest.raises(glvol.SceneError, match=r"\[render\] samples = 4: the passes differ only by their jitter"):
        _scene(samples=4)
    with pytest.raises(glvol.SceneError, match=r"\[render\] samples: expected an integer in 1\.\.4096"):
        _scene(samples=0, jitter=True)


def test_the_sample_budget_counts_every_pass():
    one = limits.count_gpu(_scene(jitter=True), glvol.features_for(_scene(jitter=True)))
    eight = _scene(jitter=True, samples=8)
    assert limits.count_gpu(eight, glvol.features_for(eight)).per_frame == pytest.approx(8 * one.per_frame)
