"""TF presets: valid, in data units (HU for CT), MRI ones placed on the volume's range."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import presets


@pytest.mark.parametrize("name", [n for n in presets.NAMES if n.startswith("ct-")])
def test_ct_presets_are_in_hounsfield_units(name):
    tf = presets.preset(name)
    assert tf.value_range == (-1000.0, 3000.0)
    rgba = tf.evaluate(np.array([-1000.0, 2000.0]))
    assert rgba[0, 3] == 0.0  # air is transparent
    assert rgba[1, 3] > 0.3  # dense bone shows in every CT preset


def test_range_presets_follow_the_volume_percentiles():
    data = np.linspace(0, 1000, 20**3).reshape(20, 20, 20).astype(np.float32)
    volume = glvol.Volume(data)
    lo, hi = presets.intensity_range(volume)
    assert lo == pytest.approx(10.0, rel=0.05) and hi == pytest.approx(990.0, rel=0.01)
    for name in ("ramp", "mri-head"):
        assert presets.preset(name, volume).value_range == pytest.approx((lo, hi))


def test_constant_volume_and_errors():
    flat = glvol.Volume(np.full((4, 4, 4), 7, np.uint8))
    assert presets.intensity_range(flat) == (7.0, 8.0)
    with pytest.raises(glvol.GlvolError, match="needs the volume"):
        presets.preset("mri-head")
    with pytest.raises(glvol.GlvolError, match="expected one of"):
        presets.preset("ct-lung")
