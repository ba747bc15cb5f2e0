"""Volume's copies and checks: what the CLI's peak memory depends on
(``glvol bench memory``, docs/performance.md).  GPU-free."""

from __future__ import annotations

import numpy as np
import pytest

from glvol.errors import VolumeError
from glvol.volume import Volume


def test_default_keeps_a_private_copy_and_copy_false_takes_the_array_over():
    data = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    private = Volume(data)
    assert not np.may_share_memory(private.data, data) and data.flags.writeable
    taken = Volume(data, copy=False)
    assert np.shares_memory(taken.data, data)
    assert not data.flags.writeable  # nobody writes it behind the renderer's upload cache
    assert taken.value_range == (0.0, 23.0)


def test_copy_false_still_converts_what_glvol_cannot_store():
    data = np.arange(8, dtype=np.float64).reshape(2, 2, 2)
    vol = Volume(data, copy=False)
    assert vol.data.dtype == np.float32 and not np.may_share_memory(vol.data, data)
    swapped = np.arange(8, dtype=">u2").reshape(2, 2, 2)
    assert Volume(swapped, copy=False).data.dtype.isnative


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nonfinite_voxels_are_found_by_the_range_check(bad):
    """The check is min/max (which propagate NaN and show inf), not a full-size mask."""
    data = np.zeros((3, 4, 5), dtype=np.float32)
    data[2, 1, 3] = bad
    with pytest.raises(VolumeError, match=r"1 non-finite voxel\(s\).*\[2, 1, 3\]"):
        Volume(data, copy=False)
    fixed = Volume(data, nonfinite="max")
    assert np.isfinite(fixed.data).all() and fixed.value_range == (0.0, 0.0)


def test_range_is_the_data_range_after_replacement():
    data = np.array([1.0, 5.0, np.nan, -2.0] * 2, dtype=np.float32).reshape(2, 2, 2)
    assert Volume(data, nonfinite="zero").value_range == (-2.0, 5.0)
    assert Volume(data, nonfinite="min").value_range == (-2.0, 5.0)
