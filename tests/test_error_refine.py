"""AOV ``error`` in dvr: what makes the refined march re-sample a piece (glsl/modes/dvr.glsl:
refine_trigger).  Two samples a step apart can both miss what lies between them: a feature of
the TF that the data crosses between their values, or a feature of the data narrower than the
step.  Each case is built so that the samples see nothing of it; the estimate must still bound
the true error, against the reference at step 1/32 (the limit: the same filter on the same
voxels), and the GPU's estimate must equal the reference's."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import reference
from glvol.bench.error import FLOOR, true_error
from glvol.reference.lib.error_refine import tf_variation
from glvol.transfer import variation_sums

N = 32
COLOR = (1.0, 0.7, 0.3)
ORTHO = glvol.Camera(eye=(0.0, 0.0, 3.0 * N), target=(0.0, 0.0, 0.0), projection="orthographic",
                     ortho_height=float(N))


STEP = 3.0  # voxels: the samples of these rays fall on voxel centres 3 apart (0, 3, ... or 1, 4, ... along z)
PLACES = (14, 17)  # voxel centres 1 and 2 voxels from the samples of either grid


def ramp_scene(data: np.ndarray, tf: glvol.TransferFunction) -> glvol.Scene:
    return glvol.Scene(volume=glvol.Volume(data.astype(np.float32)), transfer=tf, camera=ORTHO,
                       render=glvol.RenderSettings(width=16, height=16, step=STEP, termination=1.0,
                                                   skipping="none"))


def narrow_tf_peak(place: int) -> tuple[np.ndarray, glvol.TransferFunction]:
    """Data rising 1/N per voxel along z; a TF peak one voxel's rise wide at the value of voxel
    ``place``: the nearest sample is a voxel away, where the peak is 0."""
    values = (np.arange(N) + 0.5) / N
    data = np.broadcast_to(values[:, None, None], (N, N, N)).copy()
    c, w = values[place], 0.5 / N
    tf = glvol.TransferFunction(((0.0, *COLOR, 0.0), (c - w, *COLOR, 0.0), (c, *COLOR, 0.9), (c + w, *COLOR, 0.0),
                                 (1.0, *COLOR, 0.0)))
    return data, tf


def thin_sheet(place: int) -> tuple[np.ndarray, glvol.TransferFunction]:
    """A sheet of data one voxel thick at z = ``place``, under a TF ramp: a voxel away, where the
    samples are, it is 0."""
    data = np.zeros((N, N, N))
    data[place] = 1.0
    tf = glvol.TransferFunction(((0.0, *COLOR, 0.0), (1.0, *COLOR, 0.6)))
    return data, tf


@pytest.mark.parametrize("place", PLACES)
@pytest.mark.parametrize("case", [narrow_tf_peak, thin_sheet], ids=["tf-peak", "data-sheet"])
def test_the_estimate_bounds_what_both_samples_miss(renderer, case, place):
    scene = ramp_scene(*case(place))
    truth = reference.render(scene, step=1.0 / 32).astype(np.float64)
    out = renderer.render_features(scene, renderer.features_for(scene, aov=("error",)))
    true = true_error(out.color, truth)
    assert float(np.abs(out.color).max()) < FLOOR  # the samples see nothing of it
    assert np.all(true > 1e2 * FLOOR)  # an error to find on every ray
    assert np.all(out.error >= true), float((out.error / true).min())
    assert float(out.error.mean()) <= 3.0 * float(true.mean())
    expected = reference.render_outputs(scene, aov=("error",)).error
    np.testing.assert_allclose(out.error, expected, rtol=0.05, atol=3.3e-4)


def test_tf_variation_is_the_tables_total_variation_between_two_values():
    """reference.lib.error_refine.tf_variation (twin of the shader's, on the TF table's row 2) against
    the total variation summed entry by entry over the entries a lookup of [lo, hi] reads."""
    _, tf = narrow_tf_peak(17)
    n, ratio = 256, 0.5
    sums = variation_sums(tf, n, ratio).astype(np.float64)
    table = tf.table(n, step_ratio=ratio).astype(np.float64)
    premultiplied = np.concatenate([table[:, :3] * table[:, 3:], table[:, 3:]], axis=1)
    rng = np.random.default_rng(3)
    lo = rng.random(200)
    hi = np.minimum(lo + rng.random(200) * 0.05, 1.0)
    got = tf_variation(sums, tf.value_range, lo, hi)
    for k in range(200):
        first, last = int(lo[k] * (n - 1)), min(int(hi[k] * (n - 1)) + 1, n - 1)
        steps = np.abs(np.diff(premultiplied[first:last + 1], axis=0)).sum(axis=0)
        assert got[k] == pytest.approx(float(steps.max()), abs=1e-6)
    assert got.max() > 1.0 and got.min() == 0.0  # the peak's rise and fall, and flat stretches
