"""The GPU renderer against the numpy reference at the same step: every mode,
both projections, anisotropic spacing, every storage type."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, blob_scene, compare_images

pytestmark = pytest.mark.gl


@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "average"])
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_modes_and_projections(renderer, output_dir, mode, projection):
    scene = blob_scene(mode=mode, termination=1.0)
    if projection == "orthographic":
        scene = scene.replace(camera=Camera(eye=(20, 15, 60), projection="orthographic", ortho_height=50.0))
    if mode == "minip":  # minimum of a field that is ~0 outside the blobs: lift it
        scene = scene.replace(transfer=TransferFunction(((0.0, 1, 0.5, 0, 0.9), (0.2, 0, 0, 1, 0.1))))
    gpu, depth = renderer.render(scene, depth=True)
    ref, ref_depth = glvol.reference.render(scene, depth=True)
    compare_images(gpu, ref, TOLERANCE["same_step"], output_dir)
    assert ref[..., 3].max() > 0.05, "the scene must show something"
    finite = np.isfinite(ref_depth)
    np.testing.assert_array_equal(np.isfinite(depth), finite)
    if finite.any():
        assert np.max(np.abs(depth[finite] - ref_depth[finite])) < TOLERANCE["depth"] * 50


def test_dvr_with_early_termination_matches(renderer, output_dir):
    scene = blob_scene(termination=0.9)
    scene = scene.replace(transfer=TransferFunction(((0.0, 0, 0, 0, 0), (0.5, 1, 0.5, 0.2, 0.9), (1.0, 1, 1, 1, 1))))
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    # Both stop after the sample that brings A to >= 0.9; a pixel whose A lands
    # within float32 rounding of the threshold may stop one sample apart,
    # which changes it by at most (1 - 0.9) * alpha_max.
    error = np.abs(gpu - ref).max(axis=-1)
    assert np.mean(error > TOLERANCE["same_step"]) < 0.01
    assert error.max() < 0.1


def test_anisotropic_spacing(renderer, output_dir):
    base = blob_scene(size=24)
    volume = glvol.Volume(glvol.synthetic.blobs(24)[:, :, :20], spacing=(1.0, 0.5, 2.0))
    scene = base.replace(volume=volume, camera=Camera(eye=(30, 25, 60), fov=40.0))
    compare_images(renderer.render(scene), glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)


def _quantized_field() -> np.ndarray:
    return np.round(glvol.synthetic.blobs(24) * 255).astype(np.uint8)


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32"])
def test_storage_types_give_the_same_image(renderer, output_dir, dtype):
    """A TF in data units gives the same image whatever the storage type."""
    u8 = _quantized_field()
    shift = -100 if dtype == "int16" else 0
    data = (u8.astype(np.int32) + shift).astype(dtype)
    tf = TransferFunction(tuple(
        (v + shift, r, g, b, a) for v, r, g, b, a in
        ((0, 0, 0, 0, 0), (60, 0.2, 0.4, 1.0, 0.02), (180, 1.0, 0.6, 0.2, 0.3), (255, 1, 1, 1, 0.6))
    ))
    scene = Scene(
        volume=glvol.Volume(data), transfer=tf,
        render=RenderSettings(width=40, height=40, termination=1.0),
        camera=Camera(eye=(25, 20, 50), fov=40.0),
    )
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    tolerance = TOLERANCE["same_step"] if dtype == "float32" else TOLERANCE["same_step_unorm"]
    compare_images(gpu, ref, tolerance, output_dir)
    exact = scene.with_render(filter="linear-exact")
    # shader-side trilinear removes the hardware's reduced-precision weights
    compare_images(renderer.render(exact), ref, TOLERANCE["same_step"], output_dir)


@pytest.mark.parametrize("filter", ["nearest", "linear-exact"])
def test_filters(renderer, output_dir, filter):
    scene = blob_scene(filter=filter, termination=1.0)
    compare_images(renderer.render(scene), glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)


def test_jitter_matches_the_reference_hash(renderer, output_dir):
    scene = blob_scene(jitter=True, step=1.0, termination=1.0)
    gpu = renderer.render(scene)
    compare_images(gpu, glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)
    assert np.abs(gpu - renderer.render(scene.with_render(jitter=False))).max() > 1e-3


@pytest.mark.parametrize(
    "eye",
    [(3.0, 2.0, 1.0), (0.0, 0.0, 16.0), (16.0, 16.0, 5.0), (16.0, 16.0, 16.0)],
    ids=["inside", "on-face", "on-edge", "on-corner"],
)
def test_camera_inside_and_on_the_box(renderer, output_dir, eye):
    scene = blob_scene(size=32, termination=1.0)
    scene = scene.replace(camera=Camera(eye=eye, target=(0.5, -0.25, 0.0), fov=70.0))
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"], output_dir)
    assert ref[..., 3].max() > 0.05


def test_background_is_composited_last(renderer):
    scene = blob_scene(background=(0.2, 0.4, 0.6), termination=1.0)
    plain = renderer.render(scene.with_render(background=None))
    over = renderer.render(scene)
    np.testing.assert_allclose(over[..., :3], plain[..., :3] + (1 - plain[..., 3:]) * [0.2, 0.4, 0.6], atol=1e-6)
    assert np.all(over[..., 3] == 1.0)


def test_volume_larger_than_the_3d_texture_limit_is_bricked(renderer):
    limit = renderer.max_3d_texture_size
    volume = glvol.Volume(np.zeros((1, 1, limit + 1), np.uint8), name="wide")
    scene = blob_scene(image=4).replace(volume=volume)
    assert np.all(renderer.render(scene) == 0.0)  # docs/bricks.md; tests/test_bricks.py compares images
    assert renderer.last_bricks["bricks"] > 1
    # segment lists skip inside the bricks too (tests/test_bricks_skipping.py compares images)
    assert np.all(renderer.render(scene.with_render(skipping="segments")) == 0.0)
    assert renderer.last_skipping["bricks"] > 1
