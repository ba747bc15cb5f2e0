"""Hard optical cases: extreme opacities, step TFs, tiny steps and long
rays, extreme data ranges, partial pieces, spacing independence, early
termination, and the invariants every output must satisfy."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

from .hard_cases import (
    COLOR,
    blob_tf,
    blob_volume,
    homogeneous,
    homogeneous_closed_form,
    premultiplied_slack,
    ray_lengths,
    scene_of,
)
from .helpers import TOLERANCE, compare_images

pytestmark = pytest.mark.gl

OBLIQUE = Camera(eye=(14.0, 10.0, 30.0), fov=45.0)
ORTHO_Z = Camera(eye=(0.0, 0.0, 100.0), projection="orthographic", ortho_height=20.0)


# ------------------------------------------------------------------ extreme opacities


@pytest.mark.parametrize("step", [0.5, 2.0, 7.3])
@pytest.mark.parametrize("jitter", [False, True])
def test_opacity_exactly_one_is_opaque_on_contact(renderer, step, jitter):
    """a = 1: sigma = inf, so every ray that meets the box shows c with
    alpha 1, and depth is the entry distance (no log(0) NaN anywhere)."""
    scene = homogeneous(
        1.0, OBLIQUE, width=24, height=20, step=step, jitter=jitter, termination=0.99
    )
    image, depth = renderer.render(scene, depth=True)
    lengths = ray_lengths(scene)
    hit = lengths > 0
    assert hit.any() and (~hit).any()
    # A ray may graze the box over a length below the dropped-piece epsilon
    # (1e-5 step): only those may be empty; measured none in this view.
    np.testing.assert_array_equal(
        image[hit], np.broadcast_to([*np.float32(COLOR), 1.0], image[hit].shape)
    )
    assert np.all(image[~hit] == 0)
    ref_depth = glvol.reference.render(scene, depth=True)[1]
    np.testing.assert_array_equal(np.isfinite(depth), hit)
    np.testing.assert_allclose(depth[hit], ref_depth[hit], atol=TOLERANCE["depth"])


@pytest.mark.parametrize("step", [0.5, 2.0, 7.3])
@pytest.mark.parametrize("jitter", [False, True])
def test_opacity_one_minus_1e7(renderer, step, jitter):
    """a = 1 - 1e-7: alpha = 1 - 1e-7^L (closed form).  At step >= 1 the
    full-step opacity 1 - 1e-7^(dt/d_ref) rounds to 1.0 in float32; pieces
    shorter than a step (jitter, rays through corners) must still get
    1 - 1e-7^(dt_i/d_ref) (before the fix: alpha 1, errors up to 0.49).
    Tolerance: sigma = 16 per world unit turns the float32 ray-length error
    at grazing corner rays (~3e-6) into ~5e-5 of alpha."""
    scene = homogeneous(1 - 1e-7, OBLIQUE, width=24, height=20, step=step, jitter=jitter)
    image, depth = renderer.render(scene, depth=True)
    compare_images(image, homogeneous_closed_form(scene), 1e-4)
    ref_depth = glvol.reference.render(scene, depth=True)[1]
    finite = np.isfinite(ref_depth)
    np.testing.assert_array_equal(np.isfinite(depth), finite)
    np.testing.assert_allclose(depth[finite], ref_depth[finite], atol=TOLERANCE["depth"])


@pytest.mark.parametrize("a", [0.5, 0.99, 1 - 1e-7, 1.0])
@pytest.mark.parametrize("step", [0.5, 2.0, 7.3])
def test_one_partial_piece_through_a_thin_slab(renderer, a, step):
    """A slab 0.05 world units thick (nz = 1, sz = 0.05), reference_step
    chosen so that d_ref = 1 world unit, ortho along z (exact geometry):
    the single piece is shorter than any step, alpha = 1 - (1 - a)^0.05.
    For a = 1 - 1e-7 that is 0.5533; before the fix the GPU gave 1.0 at
    steps >= 1 (the table's full-step alpha had rounded to 1), and 1.1 %
    less at every step (a itself was rounded to float32 before the log)."""
    L = 0.05
    tf = TransferFunction(((0.0, *COLOR, a), (1.0, *COLOR, a)), reference_step=1.0 / L)
    scene = Scene(
        volume=glvol.Volume(np.full((1, 4, 4), 0.5, np.float32), spacing=(1.0, 1.0, L)),
        transfer=tf,
        camera=Camera(eye=(0, 0, 10), projection="orthographic", ortho_height=2.0),
        render=RenderSettings(width=2, height=2, step=step / L, termination=1.0),
    )
    assert scene.reference_length == pytest.approx(1.0)
    alpha = 1.0 if a == 1.0 else 1 - (1 - a) ** L
    expected = np.broadcast_to([*(np.array(COLOR) * alpha), alpha], (2, 2, 4))
    np.testing.assert_allclose(renderer.render(scene), expected, atol=TOLERANCE["closed_form"])


def test_near_opaque_path_is_compiled_in_only_when_needed():
    """features.py: the optical-depth fetch (NEAR_OPAQUE) only when the TF's
    full-step opacity can exceed 1 - 1/64; elsewhere -log(1 - alpha) is exact
    enough (4e-6) and the fetch would cost ~25 % on llvmpipe."""
    from glvol.features import features_for

    camera = Camera(eye=(0, 0, 10), projection="orthographic", ortho_height=2.0)
    for a, step, expected in (
        (0.5, 0.5, False),
        (0.99, 0.5, False),
        (0.99, 1.0, True),
        (1 - 1e-7, 0.5, True),
        (1.0, 0.01, True),
        (0.2, 7.3, False),
    ):
        scene = homogeneous(a, camera, step=step)
        assert features_for(scene).near_opaque is expected, (a, step)
        assert not features_for(scene.with_render(mode="mip")).near_opaque


def test_zero_opacity_everywhere_is_exactly_empty(renderer):
    """a = 0 in every mode: the image is exactly 0 (or the background),
    depth +inf everywhere."""
    for mode in ("dvr", "mip", "minip", "average"):
        scene = homogeneous(0.0, OBLIQUE, mode=mode)
        image, depth = renderer.render(scene, depth=True)
        assert np.all(image == 0.0) and np.all(np.isposinf(depth)), mode
        image = renderer.render(scene.with_render(background=(0.25, 0.5, 1.0)))
        assert np.array_equal(
            image, np.broadcast_to(np.float32([0.25, 0.5, 1.0, 1.0]), image.shape)
        ), mode


# ------------------------------------------------------------------ step transfer functions

STEP_TF = TransferFunction(
    (
        (0.0, 1.0, 0.0, 0.0, 0.1),
        (0.5, 1.0, 0.0, 0.0, 0.1),
        (0.5, 0.0, 0.0, 1.0, 0.6),
        (1.0, 0.0, 0.0, 1.0, 0.6),
    )
)


@pytest.mark.parametrize("mode", ["dvr", "mip", "average"])
def test_step_tf_with_coincident_points(renderer, mode):
    """Left half of the volume holds 0.25, right half 0.75, nearest filter,
    ortho along z: columns left of x = 0 see TF(0.25) = red, a = 0.1,
    columns right see TF(0.75) = blue, a = 0.6, through 16 voxels:
    dvr alpha = 1 - (1 - a)^16, mip/average alpha = a, rgb = c * alpha.
    (Values within one table cell, (v1 - v0)/(resolution - 1), of the jump
    are blended by the table's linear filter: none here.)"""
    data = np.full((16, 16, 16), 0.25, np.float32)
    data[:, :, 8:] = 0.75
    scene = Scene(
        volume=glvol.Volume(data),
        transfer=STEP_TF,
        camera=ORTHO_Z.__class__(eye=(0, 0, 100), projection="orthographic", ortho_height=16.0),
        render=RenderSettings(width=16, height=16, mode=mode, filter="nearest", termination=1.0),
    )
    image = renderer.render(scene)
    for columns, (r, g, b, a) in ((slice(0, 8), (1, 0, 0, 0.1)), (slice(8, 16), (0, 0, 1, 0.6))):
        alpha = 1 - (1 - a) ** 16 if mode == "dvr" else a
        expected = np.broadcast_to([r * alpha, g * alpha, b * alpha, alpha], (16, 8, 4))
        np.testing.assert_allclose(image[:, columns], expected, atol=TOLERANCE["closed_form"])
    np.testing.assert_allclose(image, glvol.reference.render(scene), atol=TOLERANCE["closed_form"])


def test_step_tf_is_right_continuous_in_the_reference():
    """At the jump value itself the later point wins (TF docstring)."""
    np.testing.assert_array_equal(STEP_TF.evaluate(np.array([0.5]))[0], [0.0, 0.0, 1.0, 0.6])


# ------------------------------------------------------------------ tiny steps and long rays


def test_forty_thousand_samples_do_not_drift(renderer):
    """A 4x4x4 box with spacing (1, 1, 100), ortho along z: every ray is 400
    long; step 0.01 voxel = 40 000 pieces of alpha ~1e-6.  Closed form
    alpha = 1 - (1 - 1e-4)^400 = 0.0392125.  Plain float32 sums drifted by
    9e-5 here (rounding errs the same way each step); compensated sums
    stay within 1e-6 — as at step 0.1.  Also nothing truncates the ray:
    the steps AOV counts all 40 000 pieces."""
    camera = Camera(eye=(0, 0, 1000), projection="orthographic", ortho_height=2.0)
    errors = {}
    for step in (0.1, 0.01):
        scene = homogeneous(
            1e-4, camera, shape=(4, 4, 4), spacing=(1, 1, 100), width=4, height=4, step=step
        )
        out = renderer.render_outputs(scene, aov=("steps",))
        expected = homogeneous_closed_form(scene)
        assert expected[0, 0, 3] == pytest.approx(1 - (1 - 1e-4) ** 400, rel=1e-12)
        errors[step] = float(np.abs(out.color - expected).max())
        assert np.all(np.abs(out.steps - 400 / step) <= 1), (step, out.steps.min(), out.steps.max())
    assert errors[0.01] <= 1e-6, errors


def test_compensated_sums_are_compiled_in_only_for_long_rays(renderer):
    """features.py: Kahan sums when a ray can have > 1024 pieces (box
    diagonal / step).  Below that, plain float32 sums err by at most about
    n * 2^-25: a 400-long ray at step 0.4 (1000 pieces, plain sums) is within
    3e-5 of the closed form."""
    from glvol.features import features_for

    camera = Camera(eye=(0, 0, 1000), projection="orthographic", ortho_height=2.0)
    long_ray = homogeneous(
        1e-3, camera, shape=(4, 4, 4), spacing=(1, 1, 100), width=4, height=4, step=0.4
    )
    assert not features_for(long_ray).compensation
    assert features_for(long_ray.with_render(step=0.01)).compensation
    assert not features_for(long_ray.with_render(mode="mip", step=0.01)).compensation
    image = renderer.render(long_ray)
    expected = homogeneous_closed_form(long_ray)
    assert float(np.abs(image - expected).max()) <= 3e-5
    compensated = renderer.render(long_ray.with_render(step=0.01))
    assert float(np.abs(compensated - expected).max()) <= 1e-6


def test_very_small_steps_converge_to_the_reference(renderer):
    """Structured volume at step 0.01 voxel (~3000 samples per ray): the GPU
    matches the reference at the same step as tightly as at step 0.5, and
    the step-0.01 image is closer to the converged integral than step 0.1."""
    scene = scene_of(blob_volume(16), Camera(eye=(20, 15, 40), fov=40.0), width=10, height=10)
    fine = scene.with_render(step=0.01)
    gpu = renderer.render(fine)
    compare_images(gpu, glvol.reference.render(fine), TOLERANCE["same_step"])
    exact = glvol.reference.render(scene, step=0.005)
    coarse_error = np.abs(renderer.render(scene.with_render(step=0.1)) - exact).max()
    fine_error = np.abs(gpu - exact).max()
    assert fine_error < coarse_error and fine_error < 5e-5, (fine_error, coarse_error)


# ------------------------------------------------------------------ data ranges


def _range_scene(data: np.ndarray, tf: TransferFunction, **render: object) -> Scene:
    return scene_of(glvol.Volume(data), Camera(eye=(10, 8, 40), fov=40.0), tf, **render)


@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "average"])
def test_float_data_spanning_1e_minus_30_to_1e30(renderer, mode):
    """exp of a smooth field, 1e-30 .. 1e30, TF over [0, 1e30]: float32 end
    to end (texel -> TF coordinate in one multiply-add) must not under- or
    overflow; GPU vs reference at the same step."""
    data = np.exp(glvol.synthetic.blobs(16).astype(np.float64) * 138.0 - 69.0).astype(np.float32)
    assert data.min() < 1e-29 and data.max() > 1e29
    tf = TransferFunction(((0.0, 0, 0, 0, 0.02), (1e30, 1, 1, 1, 0.5)))
    scene = _range_scene(data, tf, mode=mode)
    gpu, ref = renderer.render(scene), glvol.reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"])
    assert ref[..., 3].max() > 0.01


def test_tf_over_a_tiny_range(renderer):
    """Data and TF both within [0, 1e-30]: the TF map scale is 4e33 per unit."""
    data = (glvol.synthetic.blobs(16) * np.float32(1e-30)).astype(np.float32)
    tf = TransferFunction(((0.0, 0, 0, 0, 0), (0.5e-30, 0.2, 0.5, 1.0, 0.1), (1e-30, 1, 1, 1, 0.4)))
    scene = _range_scene(data, tf)
    gpu, ref = renderer.render(scene), glvol.reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"])
    assert ref[..., 3].max() > 0.3


@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "average"])
def test_negative_float_and_int16_data(renderer, mode):
    """Negative values: float32 with the shader-side trilinear, int16
    (-1000 .. 1000 stored shifted in uint16) with nearest (exact texels)."""
    field = glvol.synthetic.blobs(16) * 2000.0 - 1000.0
    tf = TransferFunction(((-1000.0, 0, 0, 1, 0.3), (-200.0, 0, 1, 0, 0.0), (1000.0, 1, 1, 0, 0.5)))
    for data, flt in (
        (field.astype(np.float32), "linear-exact"),
        (field.astype(np.int16), "nearest"),
    ):
        scene = _range_scene(data, tf, mode=mode, filter=flt)
        gpu, ref = renderer.render(scene), glvol.reference.render(scene)
        compare_images(gpu, ref, TOLERANCE["same_step"])
        assert ref[..., 3].max() > 0.1


def test_int16_extremes_map_exactly(renderer):
    """mip of an int16 volume holding -32768 and 32767: TF linear from
    (-32768, a=0) to (32767, a=1): the max voxel 32767 maps to alpha 1,
    a volume of -32768 to alpha 0 exactly (int16 is shifted into uint16, so
    -32768 is the texel 0, not a clamped SNORM -1)."""
    tf = TransferFunction(((-32768.0, 1, 1, 1, 0.0), (32767.0, 1, 1, 1, 1.0)))
    camera = Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=2.0)
    for value, alpha in ((32767, 1.0), (-32768, 0.0), (0, 32768 / 65535)):
        data = np.full((2, 2, 2), value, np.int16)
        scene = Scene(
            volume=glvol.Volume(data),
            transfer=tf,
            camera=camera,
            render=RenderSettings(width=4, height=4, mode="mip", filter="nearest"),
        )
        image = renderer.render(scene)
        np.testing.assert_allclose(image[..., 3], alpha, atol=2e-6)


def test_constant_volumes_every_mode(renderer):
    """A constant volume is a homogeneous medium (dvr closed form) and has
    max = min = mean = the constant (mip/minip/average: TF(v) on every hit)."""
    scene = homogeneous(0.3, OBLIQUE, shape=(5, 6, 7), width=24, height=20)
    compare_images(
        renderer.render(scene), homogeneous_closed_form(scene), TOLERANCE["closed_form_oblique"]
    )
    hit = ray_lengths(scene) > 0
    for mode in ("mip", "minip", "average"):
        image = renderer.render(scene.with_render(mode=mode))
        expected = np.where(hit[..., None], np.array([*(np.array(COLOR) * 0.3), 0.3]), 0.0)
        np.testing.assert_allclose(image, expected, atol=TOLERANCE["closed_form"])


# ------------------------------------------------------------------ partial pieces


@pytest.mark.parametrize("step", [0.73, 3.0, 11.0])
@pytest.mark.parametrize("jitter", [False, True])
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_first_and_last_partial_pieces_count_their_true_length(renderer, step, jitter, projection):
    """Homogeneous, low opacity (so the exit piece is visible), steps that
    do not divide the ray lengths, jitter shifting the entry piece: the
    result is the closed form for every pixel.  A last piece counted as a
    full step would add up to (1 - A) * 0.05 * (1 - f) — a colour fringe."""
    camera = (
        OBLIQUE
        if projection == "perspective"
        else Camera(eye=(14.0, 10.0, 30.0), projection="orthographic", ortho_height=30.0)
    )
    scene = homogeneous(0.05, camera, width=24, height=20, step=step, jitter=jitter)
    compare_images(
        renderer.render(scene), homogeneous_closed_form(scene), TOLERANCE["closed_form_oblique"]
    )


@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "average"])
def test_jittered_partial_pieces_match_the_reference(renderer, mode):
    scene = scene_of(blob_volume(16), OBLIQUE, step=1.7, jitter=True, mode=mode)
    if mode == "minip":
        scene = scene.replace(
            transfer=TransferFunction(((0.0, 1, 0.5, 0, 0.9), (0.2, 0, 0, 1, 0.1)))
        )
    compare_images(renderer.render(scene), glvol.reference.render(scene), TOLERANCE["same_step"])


# ------------------------------------------------------------------ spacing independence


def _physical_field(n: int, spacing: float) -> np.ndarray:
    """Two Gaussians (sigma 20 and 12 world units) in a box of side 128."""
    c = (np.arange(n) + 0.5) * spacing - 64.0
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    g = np.exp(-((x - 10) ** 2 + (y + 5) ** 2 + z**2) / 800.0)
    g += 0.6 * np.exp(-((x + 25) ** 2 + (y - 20) ** 2 + (z - 10) ** 2) / 288.0)
    return g.astype(np.float32)


def _physical_scene(n: int, reference_step: float, step: float) -> Scene:
    spacing = 128.0 / n
    tf = TransferFunction(
        ((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1, 0.02), (0.8, 1, 0.6, 0.2, 0.1), (1.2, 1, 1, 1, 0.2)),
        reference_step=reference_step,
    )
    return scene_of(
        glvol.Volume(_physical_field(n, spacing), spacing=(spacing,) * 3),
        Camera(eye=(60, 40, 260), fov=40.0),
        tf,
        width=32,
        height=32,
        step=step,
    )


def test_spacing_independence(renderer):
    """The same object at 32^3 (spacing 4), 64^3 (2) and 128^3 (1), with
    d_ref = reference_step * min(spacing) = 4 world units and dt = 1 world
    unit in all three: the images differ only by reconstruction error,
    which falls with the voxel size h as h^2 (trilinear): measured
    |32 - 128| = 0.011, |64 - 128| = 0.0024 (ratio 0.21, h^2 predicts
    (4 - 1)/(16 - 1) = 0.2).  With the same reference_step = 1 instead,
    the SPEC makes a the opacity per voxel, so 32^3 is 4x as dense per world
    unit: the images differ by ~0.47 — that is the definition, not a bug."""
    img32 = renderer.render(_physical_scene(32, 1.0, 0.25))
    img64 = renderer.render(_physical_scene(64, 2.0, 0.5))
    img128 = renderer.render(_physical_scene(128, 4.0, 1.0))
    assert img128[..., 3].max() > 0.5
    d32 = float(np.abs(img32 - img128).max())
    d64 = float(np.abs(img64 - img128).max())
    assert d32 < 0.02 and d64 < 0.3 * d32, (d32, d64)
    per_voxel = renderer.render(_physical_scene(128, 1.0, 1.0))
    assert np.abs(per_voxel - img32).max() > 0.3


def test_spacing_independence_is_exact_for_a_homogeneous_medium(renderer):
    """Constant field, same box (side 32) at 8^3 spacing 4 and 32^3 spacing 1,
    d_ref = 4 world units in both: identical closed form, any step."""
    images = []
    for n, ref_step, step in ((8, 1.0, 0.3), (32, 4.0, 1.7)):
        spacing = 32.0 / n
        tf = TransferFunction(((0.0, *COLOR, 0.2), (1.0, *COLOR, 0.2)), reference_step=ref_step)
        scene = Scene(
            volume=glvol.Volume(np.full((n, n, n), 0.5, np.float32), spacing=(spacing,) * 3),
            transfer=tf,
            camera=Camera(eye=(28, 20, 60), fov=45.0),
            render=RenderSettings(width=24, height=20, step=step, termination=1.0),
        )
        assert scene.reference_length == 4.0
        images.append(renderer.render(scene))
        compare_images(images[-1], homogeneous_closed_form(scene), TOLERANCE["closed_form_oblique"])
    compare_images(images[0], images[1], 2 * TOLERANCE["closed_form_oblique"])


# ------------------------------------------------------------------ early termination


@pytest.mark.parametrize("termination", [0.9, 0.99, 0.999])
def test_early_termination_changes_no_pixel_by_more_than_its_bound(renderer, termination):
    """Stopping at A >= 1 - eps leaves out at most the rest, (1 - A) * c <=
    eps per channel (colours <= 1, remaining opacity <= 1 - A)."""
    scene = scene_of(
        blob_volume(16),
        OBLIQUE,
        tf=TransferFunction(((0.0, 0, 0, 0, 0), (0.4, 1, 0.5, 0.2, 0.5), (1.0, 1, 1, 1, 1.0))),
    )
    full = renderer.render(scene)
    early = renderer.render(scene.with_render(termination=termination))
    eps = 1 - termination
    difference = np.abs(early.astype(np.float64) - full)
    assert difference.max() <= eps + 1e-6, difference.max()
    assert full[..., 3].max() > termination, "some rays must terminate"
    stopped = renderer.render_outputs(
        scene.with_render(termination=termination), aov=("steps",)
    ).steps
    assert stopped.sum() < renderer.render_outputs(scene, aov=("steps",)).steps.sum()


# ------------------------------------------------------------------ output invariants

INVARIANT_TFS = {
    "opaque": TransferFunction(((0.0, 1, 1, 1, 1.0), (1.0, 1, 1, 1, 1.0))),
    "nearly opaque": TransferFunction(((0.0, 1, 0, 0, 1 - 1e-7), (1.0, 0, 1, 1, 1 - 1e-7))),
    "white ramp": TransferFunction(((0.0, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 1.0))),
    "blob": blob_tf(0.5),
}


@pytest.mark.parametrize("tf_name", list(INVARIANT_TFS))
@pytest.mark.parametrize("mode", ["dvr", "mip", "minip", "average"])
def test_outputs_are_finite_and_premultiplied(renderer, tf_name, mode):
    """Every value finite; alpha in [0, 1]; rgb <= alpha (premultiplied,
    colours in [0, 1]) up to the rounding of the two float32 sums (rgb and T,
    hard_cases.premultiplied_slack: 1 ulp of 1 with compensated sums, n ulps
    with plain sums of n pieces); with a background alpha = 1 and rgb <= 1."""
    for step, jitter in ((0.5, False), (2.3, True)):
        scene = scene_of(
            blob_volume(16),
            OBLIQUE,
            INVARIANT_TFS[tf_name],
            mode=mode,
            step=step,
            jitter=jitter,
            termination=0.99,
        )
        image, depth = renderer.render(scene, depth=True)
        assert np.all(np.isfinite(image))
        assert not np.any(np.isnan(depth)) and np.all(depth > 0)
        alpha = image[..., 3]
        assert alpha.min() >= 0.0 and alpha.max() <= 1.0
        assert np.all(image[..., :3] >= 0.0)
        slack = premultiplied_slack(scene)
        assert np.all(image[..., :3] <= alpha[..., None] + slack), (
            image[..., :3] - alpha[..., None]
        ).max()
        with_bg = renderer.render(scene.with_render(background=(1.0, 1.0, 1.0)))
        assert np.all(with_bg[..., 3] == 1.0) and np.all(with_bg[..., :3] <= 1.0 + slack)
