"""Rays of any length march completely; renders over the sample budget are refused up front."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol import limits
from glvol.camera import Camera
from glvol.errors import SceneError
from glvol.features import features_for
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

OPACITY = 0.01  # per voxel
DEPTH = 8       # voxels along the ray


def slab_scene(pieces: int, **render: object) -> Scene:
    """A homogeneous 8-voxel-deep medium seen along -z, cut into ``pieces`` pieces per ray.

    Thin in x and y (2 voxels) so that the budget's bound, the box diagonal
    over the step, stays within MAX_SAMPLES_PER_RAY at 240 000 pieces.
    """
    tf = TransferFunction(((0.0, 0.9, 0.5, 0.2, OPACITY), (1.0, 0.9, 0.5, 0.2, OPACITY)))
    settings = dict(width=4, height=4, step=DEPTH / pieces, termination=1.0)
    settings.update(render)
    return Scene(
        volume=glvol.Volume(np.full((DEPTH, 2, 2), 0.5, np.float32)), transfer=tf,
        camera=Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=1.0),
        render=RenderSettings(**settings),
    )


EXACT_ALPHA = -np.expm1(DEPTH * np.log1p(-OPACITY))  # 1 - exp(-tau), tau = 8 * -ln(0.99)


@pytest.mark.gl
@pytest.mark.parametrize("pieces", [80_000, 240_000])
def test_rays_beyond_the_driver_loop_limit_march_completely(renderer, pieces):
    """llvmpipe stopped every ray after ~65 530 pieces (alpha 0.0637 at 80 000, exact 0.0773).

    Tolerance: each piece's opacity (~4e-7) is a float32 table entry, good to
    2^-24 relative, the same for every piece, so tau errs by < 6e-8
    relative; the compensated (Kahan) sums leave a few ulps of T.  1e-6 is
    ~16 ulps of alpha; a missing 1 % of the ray (7e-4 in alpha) or plain
    float32 drift (n * 2^-25 = 7e-3 at 240 000 pieces) fails it.
    """
    scene = slab_scene(pieces)
    assert features_for(scene).long_rays
    image = renderer.render(scene)
    np.testing.assert_allclose(image[..., 3], EXACT_ALPHA, rtol=0, atol=1e-6)
    np.testing.assert_allclose(image[..., :3], image[..., 3:] * np.float32([0.9, 0.5, 0.2]), rtol=0, atol=1e-6)


def test_ordinary_rays_keep_the_plain_loop():
    assert not features_for(slab_scene(1000)).long_rays


@pytest.mark.gl
def test_shadow_rays_of_every_sample_march_completely(renderer):
    """Shadow rays per sample share the driver's loop counter with the camera ray.

    400 pieces per ray, each lit sample with a shadow ray of up to 400
    pieces: ~160 000 loop iterations in plain loops (the old shader cut
    them), under the limit with LONG_RAYS.  Against the reference integrator
    (the same pieces in float64); 1e-5 covers float32 products over 400
    pieces.
    """
    scene = slab_scene(400, shadows=True, shadow_method="rays")
    features = features_for(scene)
    assert features.long_rays
    image = renderer.render(scene)
    expected = glvol.reference.render(scene)
    assert float(expected[..., 3].min()) > 0.07
    np.testing.assert_allclose(image, expected, rtol=0, atol=1e-5)


@pytest.mark.gl
def test_the_light_volume_pass_marches_long_shadow_rays_completely(renderer):
    """shadow_method = "volume": one shadow ray per voxel centre in a compute pass,
    160 000 pieces long here.  The pass was compiled without LONG_RAYS (cut at
    65 535 pieces: rgb off by 9e-4), and its plain float32 product of 1 - alpha
    rounded every piece the same way (7e-5).  Both rays now sum with Kahan
    compensation; against the float64 reference, 1e-6 is ~16 ulps of rgb."""
    scene = slab_scene(160_000, shadows=True, shadow_method="volume")
    assert features_for(scene).long_rays
    expected = glvol.reference.render(scene)
    assert float(expected[..., 3].min()) > 0.07
    np.testing.assert_allclose(renderer.render(scene), expected, rtol=0, atol=1e-6)


def test_a_step_too_small_for_the_gpu_is_refused_with_the_sample_count():
    scene = slab_scene(1).with_render(step=1e-30)
    with pytest.raises(SceneError, match=r"^\[render\] step = 1e-30: a ray would take 8\.\d+e\+30 samples, "
                                         r"more than the limit of 2\.62e\+05 \(glvol\.limits\.MAX_SAMPLES_PER_RAY\)"):
        limits.check_gpu(scene, features_for(scene))


@pytest.mark.gl
def test_the_renderer_refuses_before_rendering(renderer):
    with pytest.raises(SceneError, match="MAX_SAMPLES_PER_RAY"):
        renderer.render(slab_scene(1).with_render(step=1e-30))


def test_a_frame_over_the_budget_is_refused():
    scene = slab_scene(1000, width=8192, height=8192)  # 67 M rays x 1061 pieces
    with pytest.raises(SceneError, match=r"a frame would take 7\.\d+e\+10 samples.*MAX_SAMPLES_PER_FRAME"):
        limits.check_gpu(scene, features_for(scene))


def test_secondary_rays_that_would_overrun_the_loop_counter_are_refused():
    """Occlusion: 12 loop iterations per sample; 6000 pieces stay in the sample budget but not the counter."""
    scene = slab_scene(6000, occlusion=True)
    count = limits.count_gpu(scene, features_for(scene))
    assert count.per_ray <= limits.MAX_SAMPLES_PER_RAY
    with pytest.raises(SceneError, match=r"shader loop iterations; the GL driver stops a shader after 65535"):
        limits.check_gpu(scene, features_for(scene))


@pytest.mark.parametrize("step", [1e-9, 1e-30])
def test_the_reference_refuses_a_step_too_small_at_once(step):
    """At 1e-9 it ran for minutes; at 1e-30 its piece indices overflowed into an empty image."""
    scene = slab_scene(16)
    start = time.perf_counter()
    with pytest.raises(SceneError, match=rf"^reference: step = {step:g}: a (ray|frame) would take .* samples, "
                                         r"more than the limit of .* \(glvol\.limits\.REFERENCE_MAX_SAMPLES_PER_"):
        glvol.reference.render(scene, step=step)
    assert time.perf_counter() - start < 1.0


def test_the_reference_renders_within_its_budget():
    image = glvol.reference.render(slab_scene(4000))  # float64 sums, a float32 image
    np.testing.assert_allclose(image[..., 3], EXACT_ALPHA, rtol=0, atol=1e-8)


def test_raised_limits_are_read_at_the_call(monkeypatch):
    scene = slab_scene(16)
    with pytest.raises(SceneError):
        limits.check_reference(scene, max_per_frame=10)
    monkeypatch.setattr(limits, "REFERENCE_MAX_SAMPLES_PER_FRAME", 10)
    with pytest.raises(SceneError, match="REFERENCE_MAX_SAMPLES_PER_FRAME"):
        limits.check_reference(scene)


def test_the_python_mirror_of_the_unrolled_loop_matches_the_glsl():
    text = (Path(glvol.__file__).parent.parent / "glsl" / "lib" / "common.glsl").read_text()
    long_branch = text[text.index("#if LONG_RAYS"):text.index("#else", text.index("#if LONG_RAYS"))]
    assert re.search(r"#define LOOP_UNROLL (\d+)", long_branch).group(1) == str(limits.LOOP_UNROLL)
    assert long_branch.count("if (guard) { body; }") == limits.LOOP_UNROLL
