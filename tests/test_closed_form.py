"""Analytic answers: homogeneous media, empty volumes, convergence order."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol.camera import Camera, intersect_box
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, blob_scene

pytestmark = pytest.mark.gl

COLOR = (0.9, 0.5, 0.2)


def homogeneous_scene(opacity: float, camera: Camera, shape=(16, 20, 24), spacing=(1.0, 1.0, 1.0), step=0.5) -> Scene:
    tf = TransferFunction(((0.0, *COLOR, opacity), (1.0, *COLOR, opacity)))
    return Scene(
        volume=glvol.Volume(np.full(shape, 0.5, np.float32), spacing=spacing),
        transfer=tf, camera=camera,
        render=RenderSettings(width=32, height=24, step=step, termination=1.0),
    )


def closed_form(scene: Scene) -> np.ndarray:
    """alpha = 1 - exp(-sigma L), rgb = c alpha, with L the ray's length in the box."""
    origin, direction, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    hit, s0, s1 = intersect_box(origin, direction, 0.5 * scene.volume.extent)
    s0 = np.maximum(s0, -t_offset)
    length = np.where(hit & (s1 > s0), s1 - s0, 0.0)
    a = scene.transfer.points[0][4]
    sigma = -np.log1p(-a) / scene.reference_length
    alpha = 1.0 - np.exp(-sigma * length)
    return np.concatenate([alpha[..., None] * COLOR, alpha[..., None]], axis=-1)


@pytest.mark.parametrize("opacity", [0.05, 0.5, 0.95])
@pytest.mark.parametrize("step", [0.5, 0.37, 2.0])
def test_homogeneous_box_along_an_axis(renderer, opacity, step):
    camera = Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=10.0)
    scene = homogeneous_scene(opacity, camera, step=step)
    expected = closed_form(scene)
    assert np.allclose(expected[..., 3], 1 - (1 - opacity) ** 16)  # L = nz = 16 voxels
    np.testing.assert_allclose(renderer.render(scene), expected, atol=TOLERANCE["closed_form"])


@pytest.mark.parametrize("spacing", [(1.0, 1.0, 1.0), (0.5, 2.0, 1.5)])
def test_homogeneous_box_in_perspective_any_step(renderer, spacing):
    """Opacity correction makes a homogeneous medium exact for any step and ray length."""
    camera = Camera(eye=(30, 22, 45), fov=50.0)
    scene = homogeneous_scene(0.2, camera, spacing=spacing, step=0.73)
    np.testing.assert_allclose(renderer.render(scene), closed_form(scene), atol=TOLERANCE["closed_form_oblique"])


def test_empty_volume_gives_the_background_exactly(renderer):
    scene = homogeneous_scene(0.0, Camera(eye=(30, 22, 45))).with_render(background=(0.25, 0.5, 0.75))
    image = renderer.render(scene)
    assert np.array_equal(image, np.broadcast_to(np.float32([0.25, 0.5, 0.75, 1.0]), image.shape))


def test_halving_the_step_shrinks_the_error_at_least_in_proportion(renderer):
    """First-order convergence or better (midpoint sampling is second order)."""
    scene = blob_scene(size=32, image=40, termination=1.0)
    scene = scene.replace(transfer=TransferFunction(
        ((0.0, 0, 0, 0, 0), (0.4, 0.3, 0.5, 1.0, 0.3), (0.8, 1.0, 0.7, 0.3, 0.8), (1.0, 1, 1, 1, 0.9))
    ))
    exact = glvol.reference.render(scene, step=0.03125)
    errors = []
    for step in (2.0, 1.0, 0.5):
        image = renderer.render(scene.with_render(step=step))
        errors.append(float(np.sqrt(np.mean((image.astype(np.float64) - exact) ** 2))))
    assert errors[0] > 1e-3, errors
    assert errors[1] <= 0.5 * errors[0] and errors[2] <= 0.5 * errors[1], errors
