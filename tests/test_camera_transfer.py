"""Camera rays and transfer functions, pure numpy (no GPU)."""

from __future__ import annotations

import numpy as np
import pytest

from glvol.camera import Camera, intersect_box
from glvol.errors import SceneError
from glvol.transfer import TransferFunction, corrected_alpha


def test_pixel_centres_and_row_zero_at_top():
    cam = Camera(eye=(0, 0, 10), target=(0, 0, 0), up=(0, 1, 0), fov=90.0)
    origin, direction, t_offset = cam.rays(4, 2)
    # top-left pixel: u = (2*0.5/4 - 1)*2 = -1.5, v = 1 - 2*0.5/2 = 0.5
    expected = np.array([-1.5, 0.5, -1.0]) / np.linalg.norm([-1.5, 0.5, -1.0])
    np.testing.assert_allclose(direction[0, 0], expected, atol=1e-12)
    # the ray passes through the eye: origin - t_offset * dir == eye
    start = origin - t_offset[..., None] * direction
    np.testing.assert_allclose(start, np.broadcast_to((0, 0, 10), origin.shape), atol=1e-12)


def test_orthographic_rays_are_parallel_and_start_on_the_image_plane():
    cam = Camera(eye=(0, 0, 10), projection="orthographic", ortho_height=4.0)
    origin, direction, t_offset = cam.rays(2, 2)
    np.testing.assert_allclose(direction, np.broadcast_to((0, 0, -1), direction.shape))
    start = origin - t_offset[..., None] * direction
    np.testing.assert_allclose(start[0, 0], (-1.0, 1.0, 10.0))


def test_far_camera_keeps_ray_origins_near_the_box():
    """The ray parametrization keeps |origin| ~ box size for an eye 1e6 away."""
    cam = Camera(eye=(0, 0, 1e6), fov=0.01)
    origin, _, t_offset = cam.rays(8, 8)
    assert np.abs(origin).max() < 100.0
    np.testing.assert_allclose(t_offset, 1e6, rtol=1e-6)


def test_box_slab_test_with_zero_direction_components():
    half = np.array([1.0, 1.0, 1.0])
    origin = np.array([[0.0, 1.0, 0.0], [0.0, 1.0 + 1e-9, 0.0]])  # on the face, just outside
    direction = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    hit, s0, s1 = intersect_box(origin, direction, half)
    assert hit.tolist() == [True, False]
    assert (s0[0], s1[0]) == (-1.0, 1.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"eye": (0, 0, 0), "target": (0, 0, 0)}, "same point"),
        ({"up": (0, 0, 1)}, "parallel"),
        ({"fov": 0.0}, "fov"),
        ({"fov": 180.0}, "fov"),
        ({"projection": "fisheye"}, "projection"),
    ],
)
def test_bad_cameras(kwargs, match):
    with pytest.raises(SceneError, match=match):
        Camera(**kwargs)


def test_tf_is_piecewise_linear_constant_beyond_ends_and_right_continuous():
    tf = TransferFunction(((0.0, 0, 0, 0, 0), (1.0, 1, 1, 1, 1), (1.0, 0, 0, 0, 0.5), (2.0, 0, 0, 0, 0.5)))
    a = tf.evaluate(np.array([-1.0, 0.25, 0.999999, 1.0, 3.0]))[:, 3]
    np.testing.assert_allclose(a, [0.0, 0.25, 0.999999, 0.5, 0.5])


def test_table_samples_the_tf_at_evenly_spaced_values():
    tf = TransferFunction(((10.0, 0, 0, 0, 0), (20.0, 1, 0.5, 0.25, 1.0)))
    table = tf.table(11)
    np.testing.assert_allclose(table[:, 0], np.linspace(0, 1, 11), atol=1e-7)
    np.testing.assert_allclose(table[:, 1], np.linspace(0, 0.5, 11), atol=1e-7)


def test_opacity_correction_is_exact_at_the_ends():
    assert corrected_alpha(1.0, 1e-9) == 1.0
    assert corrected_alpha(0.0, 5.0) == 0.0
    np.testing.assert_allclose(corrected_alpha(0.5, 2.0), 0.75)
    # tiny opacity and tiny steps keep relative precision (expm1/log1p)
    np.testing.assert_allclose(corrected_alpha(1e-12, 1e-3), 1e-15, rtol=1e-9)


@pytest.mark.parametrize(
    "points, match",
    [
        ((), "at least one"),
        (((1.0, 0, 0, 0, 0), (0.0, 0, 0, 0, 0)), "sorted"),
        (((0.0, 1.5, 0, 0, 0),), "r must be in"),
        (((0.0, 0, 0, 0, -0.1),), "a must be in"),
        (((0.0, 0, 0, 0),), "value, r, g, b, a"),
    ],
)
def test_bad_transfer_functions(points, match):
    with pytest.raises(SceneError, match=match):
        TransferFunction(points)
