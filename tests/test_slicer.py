"""The object-order slice renderer (glvol.slicer) against a closed form and the ray caster."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.scene import RenderSettings, Scene
from glvol.slicer import SliceRenderer, slice_polygons
from glvol.transfer import TransferFunction

from .helpers import blob_scene, compare_images

pytestmark = pytest.mark.gl


def test_constant_volume_gives_the_closed_form_transmittance(renderer, output_dir):
    """16 voxels of constant alpha 0.1 per voxel, orthographic along -z: 32 slices 0.5 apart.

    alpha = 1 - 0.9^16 exactly when the slices tile the depth; float32 and
    the constant TF table (no interpolation error): 1e-5.
    """
    tf = TransferFunction(((0.0, 1.0, 0.5, 0.25, 0.1), (1.0, 1.0, 0.5, 0.25, 0.1)))
    scene = Scene(
        volume=glvol.Volume(np.full((16, 16, 16), 0.5, np.float32)), transfer=tf,
        render=RenderSettings(width=8, height=8, step=0.5),
        camera=Camera(eye=(0.0, 0.0, 200.0), projection="orthographic", ortho_height=10.0),
    )
    assert slice_polygons(scene)[1] == 32
    with SliceRenderer(renderer) as slicer:
        image = slicer.render(scene)
    alpha = 1 - 0.9**16
    expected = np.broadcast_to(np.array([alpha, 0.5 * alpha, 0.25 * alpha, alpha], np.float32), image.shape)
    compare_images(image, expected, 1e-5, output_dir)


def test_slices_agree_with_the_ray_caster_on_a_smooth_volume(renderer, output_dir):
    """Same TF table and camera; the samples sit on planes instead of per-ray midpoints.

    On the smooth blob field at step 0.25 the two sample sets differ by
    under a quarter voxel, which moves the image by at most a few 1e-3
    (measured 5.8e-3 max, at silhouette pixels); 1.5e-2 leaves margin.
    """
    scene = blob_scene(size=24, image=32, step=0.25)
    with SliceRenderer(renderer) as slicer:
        sliced = slicer.render(scene)
        slicer.release()
    compare_images(sliced, renderer.render(scene), 1.5e-2, output_dir)


def test_only_dvr(renderer):
    with SliceRenderer(renderer) as slicer, pytest.raises(glvol.UnsupportedError, match="only mode 'dvr'"):
        slicer.render(blob_scene(size=8, image=8, mode="mip"))
