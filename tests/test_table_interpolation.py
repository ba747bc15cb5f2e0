"""A step much longer than the TF's reference_step: GPU and reference still agree (issue 12).

The GPU table holds the opacity corrected for a full step, 1 - (1 - a)^(dt/d_ref),
interpolated linearly between entries.  At dt/d_ref = 1e3 that opacity
climbs from 0 to 1 within one entry of the table, so interpolating it
gave 4.3e-3 at ratio 1e-3 and 0.89 at 1e-6 against the reference (which
corrects the exact a at every sample).  The optical depth -ratio ln(1 - a)
stays linear there: dvr reads it instead when that is more accurate
(features.LERP_OPTICAL_DEPTH).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import glvol
from glvol.features import features_for
from glvol.transfer import interpolation_errors

from .helpers import TOLERANCE, blob_scene


def scene_at(reference_over_step: float):
    base = blob_scene(size=32, image=48, termination=1.0)
    tf = dataclasses.replace(base.transfer, reference_step=base.render.step * reference_over_step)
    return base.replace(transfer=tf)


@pytest.mark.gl
def test_reference_step_a_thousandth_of_the_step(renderer):
    scene = scene_at(1e-3)
    assert features_for(scene).lerp_optical_depth
    expected = glvol.reference.render(scene)
    np.testing.assert_allclose(renderer.render(scene), expected, rtol=0, atol=TOLERANCE["same_step"])


@pytest.mark.gl
def test_reference_step_a_millionth_of_the_step(renderer):
    """Here a piece's opacity goes from 0 to 1 while the sample value moves by 3e-5
    (d tau / dv = 1.7e5 on the TF's first ramp): the float32 sample values alone
    (trilinear weights, ~1e-8 absolute) move alpha by ~1e-3 at the edge of the
    blobs, so the tolerance is 2e-3 (it was 0.89)."""
    scene = scene_at(1e-6)
    expected = glvol.reference.render(scene)
    np.testing.assert_allclose(renderer.render(scene), expected, rtol=0, atol=2e-3)


def test_ordinary_steps_keep_the_one_read_path():
    for step in (0.25, 0.5, 1.0, 2.0):
        scene = blob_scene(size=32, image=48).with_render(step=step)
        assert not features_for(scene).lerp_optical_depth


def test_interpolation_errors_of_a_linear_opacity_at_ratio_one_are_zero():
    tf = glvol.TransferFunction(((0.0, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 0.5)))
    from_alpha, from_tau = interpolation_errors(tf, 4097, 1.0)
    assert from_alpha < 1e-15  # alpha = a is linear: the table is exact
    assert from_tau > 1e-9     # -ln(1 - a) is not
    from_alpha, from_tau = interpolation_errors(tf, 4097, 1e3)
    assert from_alpha > 1e-3 and from_tau < 1e-5  # ratio 1e3: alpha bends, tau stays linear
