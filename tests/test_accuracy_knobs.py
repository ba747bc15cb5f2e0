"""Quality knobs (issue 4): each one compared against an exact answer.

Reconstruction (prefiltered tricubic B-spline, full-precision trilinear),
pre-integrated transfer functions, jittered ray starts and the accumulation
precision.  GPU-free tests of the maths first, then GPU against reference
or a closed form.  The numbers quoted were measured on llvmpipe.
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import cubic, preintegration, reference, synthetic
from glvol.camera import Camera
from glvol.errors import SceneError
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction, corrected_alpha

from .helpers import TOLERANCE, blob_scene, compare_images

# A TF with a narrow peak: zero except a tent of half-width 0.05 around 0.5.
PEAK_TF = TransferFunction(
    ((0.0, 0, 0, 0, 0), (0.45, 0.2, 0.3, 1.0, 0.0), (0.5, 1.0, 0.5, 0.2, 0.9),
     (0.55, 0.2, 0.3, 1.0, 0.0), (1.0, 0, 0, 0, 0))
)


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - b) ** 2)))


# ---------------------------------------------------------------- GPU-free: cubic


def test_prefiltered_bspline_interpolates_the_voxels_and_clamps_outside():
    rng = np.random.default_rng(3)
    data = rng.uniform(-1, 1, size=(5, 7, 9))
    coeffs = cubic.bspline_coefficients(data)
    k, j, i = np.meshgrid(np.arange(5), np.arange(7), np.arange(9), indexing="ij")
    x = np.stack([i, j, k], axis=-1).astype(np.float64)
    np.testing.assert_allclose(cubic.sample_bspline(coeffs, x), data, atol=1e-12)
    # the outer half voxel repeats the edge value, like trilinear (SPEC)
    outside = x.copy()
    outside[..., 0] = np.where(i == 0, -0.5, np.where(i == 8, 8.5, outside[..., 0]))
    np.testing.assert_allclose(cubic.sample_bspline(coeffs, outside), data, atol=1e-12)
    # without the prefilter the B-spline smooths: it does not interpolate
    assert np.abs(cubic.sample_bspline(data, x) - data).max() > 0.1


def test_marschner_lobb_reconstruction_error_by_filter():
    """Point-sampled RMS error against the analytic signal, 41^3 (issue: 0.048 / 0.035 / 0.018)."""
    n = 41
    ml = synthetic.marschner_lobb(n)
    x = np.random.default_rng(1).uniform(0, n - 1, size=(40000, 3))  # between the outer centres
    world = x + 0.5 - n / 2
    truth = synthetic.marschner_lobb_function(*(world / (n / 2)).T)
    errors = {
        "linear": rmse(reference.sample_volume(ml, np.ones(3), world, "linear"), truth),
        "unfiltered": rmse(cubic.sample_bspline(ml.astype(np.float64), x), truth),
        "cubic": rmse(reference.sample_volume(ml, np.ones(3), world, "cubic"), truth),
        "catmull-rom": rmse(reference.sample_volume(ml, np.ones(3), world, "catmull-rom"), truth),
    }
    # measured: linear 0.033, unfiltered B-spline 0.046, prefiltered cubic 0.016, Catmull-Rom 0.024
    assert 0.030 < errors["linear"] < 0.037, errors
    assert 0.042 < errors["unfiltered"] < 0.050, errors
    assert errors["cubic"] < 0.55 * errors["linear"], errors
    assert errors["cubic"] < errors["catmull-rom"] < 0.8 * errors["linear"], errors


def test_catmull_rom_interpolates_the_voxels():
    data = np.random.default_rng(4).uniform(-1, 1, size=(4, 5, 6))
    k, j, i = np.meshgrid(np.arange(4), np.arange(5), np.arange(6), indexing="ij")
    x = np.stack([i, j, k], axis=-1).astype(np.float64)
    np.testing.assert_allclose(cubic.sample_cubic(data, x, cubic.catmull_rom_weights), data, atol=1e-12)


# ------------------------------------------------------- GPU-free: pre-integration


def _fine_segment(tf: TransferFunction, front: float, back: float, ratio: float, m: int = 20000) -> np.ndarray:
    """The piece's integral by plain compositing of m sub-pieces along the value ramp."""
    v = front + (back - front) * (np.arange(m) + 0.5) / m
    rgba = tf.evaluate(v)
    a = corrected_alpha(rgba[:, 3], ratio / m)
    t = np.cumprod(np.concatenate([[1.0], 1.0 - a[:-1]]))
    return np.concatenate([((t * a)[:, None] * rgba[:, :3]).sum(axis=0), [1.0 - t[-1] * (1.0 - a[-1])]])


def test_preintegrated_table_is_the_segment_integral():
    n, ratio = 64, 2.0
    tab = preintegration.table(PEAK_TF, n, ratio)
    values = preintegration.table_values(PEAK_TF, n)
    # Sub-pieces sample the TF at their midpoints: near the TF's kinks that
    # is first order in the sub-cell width (1/8 cell); measured 3e-4 at this
    # coarse N = 64, 8e-5 at the default N = 256.
    for i, j in [(20, 40), (40, 20), (31, 32), (32, 31), (0, 63), (28, 36)]:
        np.testing.assert_allclose(tab[j, i], _fine_segment(PEAK_TF, values[i], values[j], ratio), atol=5e-4)
    # homogeneous pieces are the closed form
    node = PEAK_TF.evaluate(values)
    alpha = corrected_alpha(node[:, 3], ratio)
    np.testing.assert_allclose(np.diagonal(tab, axis1=0, axis2=1).T[:, 3], alpha, atol=1e-12)
    np.testing.assert_allclose(np.diagonal(tab, axis1=0, axis2=1).T[:, :3], node[:, :3] * alpha[:, None], atol=1e-12)


def test_fast_colour_approximation_is_off_by_more_than_2x_when_opaque():
    n, ratio = 64, 2.0
    exact = preintegration.table(PEAK_TF, n, ratio)
    fast = preintegration.table_fast(PEAK_TF, n, ratio)
    np.testing.assert_allclose(fast[..., 3], exact[..., 3], atol=1e-3)  # opacity is exact for the ramp
    opaque = exact[..., 3] > 0.9
    assert opaque.any()
    over = fast[..., 0][opaque] / exact[..., 0][opaque]
    assert over.max() > 2.0, over.max()  # measured 4.4 at N = 256


# ----------------------------------------------------------- scene keys


def test_accumulation_and_preintegration_keys_are_validated(tmp_path):
    with pytest.raises(SceneError, match=r"\[render\] accumulation"):
        RenderSettings(accumulation="kahan")
    with pytest.raises(SceneError, match=r"\[render\] preintegrated: only mode"):
        RenderSettings(mode="mip", preintegrated=True)
    with pytest.raises(SceneError, match=r"\[render\] accumulation: only mode"):
        RenderSettings(mode="mip", accumulation="log")
    path = tmp_path / "s.toml"
    path.write_text('[volume]\nsynthetic = "blobs"\nsize = 8\n[transfer]\npoints = [[0,0,0,0,0],[1,1,1,1,1]]\n'
                    '[render]\naccumulation = "log"\npreintegrated = true\nfilter = "cubic"\n')
    settings = Scene.load(path).render
    assert (settings.accumulation, settings.preintegrated, settings.filter) == ("log", True, "cubic")
    path.write_text(path.read_text().replace('"log"', "1"))
    with pytest.raises(SceneError, match="accumulation"):
        Scene.load(path)


# ------------------------------------------------------------------ GPU

gl = pytest.mark.gl


@gl
@pytest.mark.parametrize("mode, filter", [("dvr", "cubic"), ("mip", "cubic"), ("dvr", "catmull-rom"),
                                          ("dvr", "bspline")])
def test_cubic_filters_match_their_exact_twins(renderer, mode, filter, output_dir):
    scene = blob_scene(size=24, image=40, termination=1.0, filter=filter, mode=mode)
    compare_images(renderer.render(scene), reference.render(scene), TOLERANCE["cubic"], output_dir)


@gl
def test_cubic_reduces_the_marschner_lobb_image_error(renderer):
    """DVR of ML 41^3 against the same integrator run on the analytic signal at the same step."""
    n = 41
    volume = glvol.Volume(synthetic.marschner_lobb(n), name="ml")
    tf = TransferFunction(((0.0, 0, 0, 0, 0), (0.4, 0.2, 0.4, 1.0, 0.0), (0.5, 1.0, 0.8, 0.3, 0.3),
                           (0.6, 0.2, 0.4, 1.0, 0.0), (1.0, 0, 0, 0, 0)))
    camera = Camera(eye=(0.0, -1.6 * n, 1.2 * n), fov=35.0)
    scene = Scene(volume=volume, transfer=tf, camera=camera,
                  render=RenderSettings(width=32, height=32, step=1.0, termination=1.0))
    truth = reference.render(scene, field=lambda p: synthetic.marschner_lobb_function(*np.moveaxis(p / (n / 2), -1, 0)))
    errors = {f: rmse(renderer.render(scene.with_render(filter=f)), truth) for f in ("linear", "cubic", "catmull-rom")}
    assert errors["cubic"] < 0.7 * errors["linear"], errors
    assert errors["catmull-rom"] < 0.9 * errors["linear"], errors  # measured 0.051 vs 0.062


@gl
def test_full_precision_trilinear_where_hardware_weights_are_coarse(renderer):
    """uint8 textures: llvmpipe filters with 8-bit weights; float32: at full precision.

    Measured on llvmpipe: uint8 hardware 2.3e-3, linear-exact 4.4e-6;
    float32 both 8.4e-6 (the TF table and float32 accumulation).
    """
    base = blob_scene(size=32, image=40, termination=1.0)
    data = synthetic.blobs(32)
    u8 = base.replace(volume=glvol.Volume(np.round(data * 255).astype(np.uint8)),
                      transfer=TransferFunction(tuple((p[0] * 255, *p[1:]) for p in base.transfer.points)))
    for scene, dtype in ((u8, "uint8"), (base, "float32")):
        expected = reference.render(scene)
        hw = float(np.abs(renderer.render(scene.with_render(filter="linear")) - expected).max())
        exact = float(np.abs(renderer.render(scene.with_render(filter="linear-exact")) - expected).max())
        assert exact < TOLERANCE["same_step"], (dtype, exact)
        if dtype == "uint8":
            assert exact < hw / 20, (hw, exact)
        else:  # nothing to gain where the hardware is exact already
            assert exact <= hw + 1e-6, (hw, exact)


@gl
def test_preintegrated_matches_reference_and_rebuilds_on_step_change(renderer, output_dir):
    scene = blob_scene(size=24, image=32, termination=1.0, tf_resolution=64).replace(transfer=PEAK_TF)
    for step, accumulation in ((2.0, "plain"), (0.7, "plain"), (0.7, "log")):
        s = scene.with_render(preintegrated=True, step=step, accumulation=accumulation)
        compare_images(renderer.render(s), reference.render(s), TOLERANCE["preintegrated"], output_dir)
    assert renderer.last_preintegration_ms is not None


@gl
@pytest.mark.parametrize("changes", [{"preintegrated": True}, {"accumulation": "log"},
                                     {"preintegrated": True, "accumulation": "log", "jitter": True}])
def test_depth_with_preintegration_and_log_accumulation(renderer, changes):
    # a 64-entry table keeps the 2D table cheap; the reference shares it, not the 1D table
    resolution = 64 if changes.get("preintegrated") else 4096
    scene = blob_scene(size=24, image=32, termination=1.0, tf_resolution=resolution, **changes)
    _, depth = renderer.render(scene, depth=True)
    _, expected = reference.render(scene, depth=True)
    assert np.array_equal(np.isfinite(depth), np.isfinite(expected))
    assert np.isfinite(depth).sum() > 50
    hit = np.isfinite(depth)
    np.testing.assert_allclose(depth[hit], expected[hit], atol=TOLERANCE["depth"])


@gl
def test_preintegration_beats_plain_sampling_at_step_2_on_a_narrow_peak(renderer):
    scene = blob_scene(size=32, image=40, termination=1.0, step=2.0).replace(transfer=PEAK_TF)
    exact = reference.render(scene, step=1 / 16)
    plain = rmse(renderer.render(scene), exact)
    pre = rmse(renderer.render(scene.with_render(preintegrated=True)), exact)
    # measured: plain 0.063, pre-integrated 0.025 (2.5x)
    assert pre < plain / 2, (plain, pre)


@gl
def test_jitter_removes_the_banded_error(renderer):
    """Homogeneous sphere (SDF, step TF), orthographic along z, step 2 voxels.

    Without jitter every ray's samples sit on the same planes, so the error
    depends only on the chord: rings.  The structured part is the error
    averaged over rings of equal radius; jitter makes each ray's estimate
    unbiased, so that part falls (measured 0.0091 -> 0.0016) and so does the
    energy of the error image's dominant frequency (1.2e-6 -> 4.5e-7).
    """
    n, w = 32, 64
    tf = TransferFunction(((-20, 1, 0.6, 0.3, 0), (0, 1, 0.6, 0.3, 0), (0, 1, 0.6, 0.3, 0.15), (20, 1, 0.6, 0.3, 0.15)))
    scene = Scene(volume=glvol.Volume(synthetic.sphere(n)), transfer=tf,
                  camera=Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=float(n)),
                  render=RenderSettings(width=w, height=w, step=2.0, termination=1.0))
    truth = reference.render(scene, step=1 / 16)
    yy, xx = np.mgrid[0:w, 0:w]
    ring = np.round(np.hypot(xx + 0.5 - w / 2, yy + 0.5 - w / 2)).astype(int).ravel()
    result = {}
    for jitter in (False, True):
        e = (renderer.render(scene.with_render(jitter=jitter)) - truth)[..., 3].astype(np.float64)
        profile = np.bincount(ring, e.ravel()) / np.maximum(np.bincount(ring), 1)
        spectrum = np.abs(np.fft.fft2(e)) ** 2
        spectrum[0, 0] = 0.0
        result[jitter] = (float(np.sqrt(np.mean(profile[ring] ** 2))), float(spectrum.max()))
    assert result[True][0] < 0.3 * result[False][0], result
    assert result[True][1] < 0.6 * result[False][1], result


@gl
def test_log_accumulation_keeps_tiny_steps_exact(renderer):
    """64 voxels of opacity 0.001 per voxel at step 1/256: 16384 pieces of alpha 4e-6.

    Plain float32 T -= T*alpha rounds every piece (measured max error
    8.1e-6); the log form with compensated sums stays at 8.6e-8.
    """
    tf = TransferFunction(((0.0, 0.9, 0.5, 0.2, 0.001), (1.0, 0.9, 0.5, 0.2, 0.001)))
    scene = Scene(volume=glvol.Volume(np.full((64, 4, 4), 0.5, np.float32)), transfer=tf,
                  camera=Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=3.0),
                  render=RenderSettings(width=4, height=4, step=1 / 256, termination=1.0))
    import dataclasses

    from glvol.features import features_for

    exact = 1.0 - (1.0 - 0.001) ** 64
    errors = {}
    for accumulation in ("plain", "log", "plain, compensated"):
        variant = scene.with_render(accumulation=accumulation.split(",")[0])
        # (merge with hard) plain sums get Kahan compensation by themselves
        # on rays of > 1024 pieces; "plain" here is the uncompensated form
        features = dataclasses.replace(features_for(variant), compensation=accumulation != "plain"
                                       and features_for(variant).compensation)
        image = renderer.render_features(variant, features).color.astype(np.float64)
        errors[accumulation] = max(np.abs(image[..., 3] - exact).max(), np.abs(image[..., 0] - 0.9 * exact).max())
    assert errors["log"] < 3e-7, errors
    assert errors["log"] < errors["plain"] / 10, errors
    assert errors["plain, compensated"] < 3e-7, errors
