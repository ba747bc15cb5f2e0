"""Effects together with the lighting and iso code: clip planes cut iso rays
too, and shadows/occlusion compose with dvr shading (GPU vs reference)."""

from __future__ import annotations

import dataclasses

import pytest

import glvol
from glvol.scene import ClipPlane, CropBox, IsoSurface, Light

from .helpers import TOLERANCE, blob_scene, compare_images

pytestmark = pytest.mark.gl

LIGHTS = (Light((-1.0, -0.8, -0.5), (1.0, 0.9, 0.8), 0.9),)


def test_clip_planes_and_crop_cut_iso_rays(renderer, output_dir):
    """Clipped iso surfaces are open (no cap); what remains matches the twin."""
    base = blob_scene(size=24, image=32, jitter=True, filter="linear-exact", refine=8)
    scene = dataclasses.replace(
        base, isos=(IsoSurface(0.5, (0.9, 0.7, 0.4), 1.0),), lights=LIGHTS,
        clips=(ClipPlane((1.0, 0.3, 0.0), 2.0),), crop=CropBox((-12, -8, -12), (12, 12, 12)),
        render=dataclasses.replace(base.render, mode="iso"),
    )
    unclipped = dataclasses.replace(scene, clips=(), crop=None)
    image = renderer.render(scene)
    assert (renderer.render(unclipped)[..., 3] > 0).sum() > (image[..., 3] > 0).sum() > 10
    twin = glvol.reference.render_outputs(scene, refine=8).color
    compare_images(image, twin, TOLERANCE["same_step"], output_dir)


def test_shadows_and_occlusion_compose_with_dvr_shading(renderer, output_dir):
    scene = blob_scene(size=20, image=28, jitter=True, shading=True, shadows=True, occlusion=True).replace(
        lights=LIGHTS, clips=(ClipPlane((0.2, 1.0, 0.0), 4.0),))
    compare_images(renderer.render(scene), glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)
