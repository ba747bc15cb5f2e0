"""Mode iso: hit depth against the analytic sphere, refinement convergence,
adaptive sampling of thin sheets, normals against the analytic Marschner-Lobb
gradient, closed-form Blinn-Phong, silhouettes, and translucent surfaces
against the numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import iso as params
from glvol.camera import Camera
from glvol.scene import IsoSurface, Light, RenderSettings, Scene

from .helpers import TOLERANCE, compare_images

pytestmark = pytest.mark.gl

SPHERE_N = 32


def sphere_scene(step: float, refine: int, image: int = 48, **render: object) -> Scene:
    volume = glvol.Volume(glvol.synthetic.sphere(SPHERE_N), name="sphere")
    camera = Camera(eye=(50, 35, 70), projection="orthographic", ortho_height=30.0)
    settings = RenderSettings(mode="iso", width=image, height=image, step=step, refine=refine, **render)
    return Scene(volume=volume, render=settings, camera=camera, isos=(IsoSurface(0.0, (1.0, 0.6, 0.3)),))


def analytic_sphere_depth(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Depth to the sphere of radius sphere_radius(n) and the mask of pixels whose
    ray passes within 0.9 R of the centre (away from the silhouette)."""
    radius = glvol.synthetic.sphere_radius(SPHERE_N)
    o, d, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    od = np.sum(o * d, axis=-1)
    oo = np.sum(o * o, axis=-1)
    interior = oo - od**2 < (0.9 * radius) ** 2
    depth = t_offset - od - np.sqrt(np.maximum(od**2 - (oo - radius**2), 0.0))
    return depth, interior


# ------------------------------------------------------------------ refinement


@pytest.mark.parametrize("method", ["bisection", "secant"])
def test_sphere_depth_error_falls_with_refinement(renderer, method):
    """Base step 4 voxels.  Refinement error (against the converged surface of the
    same field) is bounded by dt / 2^(k+1) for bisection; the error against the
    analytic sphere falls about geometrically until the trilinear reconstruction
    limit (~0.04 voxel at R = 12)."""
    step = 4.0
    scene = sphere_scene(step, 0, refine_method=method)
    true_depth, interior = analytic_sphere_depth(scene)
    converged = glvol.reference.render(scene, depth=True)[1]
    interior &= np.isfinite(converged)
    limit = float(np.abs(converged - true_depth)[interior].max())
    assert 0.01 < limit < 0.06, limit  # the reconstruction limit itself
    analytic, refinement = [], []
    for k in range(9):
        _, depth = renderer.render(scene.with_render(refine=k), depth=True)
        assert np.array_equal(np.isfinite(depth), np.isfinite(converged))
        analytic.append(float(np.abs(depth[interior] - true_depth[interior]).max()))
        refinement.append(float(np.abs(depth[interior] - converged[interior]).max()))
    if method == "bisection":
        for k, error in enumerate(refinement):
            assert error <= step / 2 ** (k + 1) + 1e-4, (k, refinement)
        # each halving halves the analytic error while it is well above the limit
        for k in range(8):
            if analytic[k] > 4 * limit:
                assert analytic[k + 1] <= 0.6 * analytic[k], (k, analytic)
        assert analytic[0] > 1.5, analytic  # ~ dt / 2 before any refinement
    else:
        # regula falsi (Illinois) is never worse than the bisection bound, and
        # 4 steps reach what bisection needs 11 for
        for k, error in enumerate(refinement):
            assert error <= step / 2 ** (k + 1) + 1e-4, (k, refinement)
        assert refinement[4] < 2e-3, refinement
    # final: the reconstruction limit plus at most the last bracket's half-width
    assert analytic[8] <= limit + step / 2**9 + 1e-4 and analytic[8] < 0.06, (analytic, limit)
    assert refinement[8] < 0.02, refinement


def test_refine_zero_bisection_takes_the_bracket_midpoint(renderer):
    scene = sphere_scene(2.0, 0)
    _, gpu = renderer.render(scene, depth=True)
    _, twin = glvol.reference.render(scene, depth=True, refine=0)
    finite = np.isfinite(twin)
    assert np.array_equal(np.isfinite(gpu), finite)
    assert np.abs(gpu[finite] - twin[finite]).max() < TOLERANCE["depth"]


# ------------------------------------------------------------------ adaptive sampling


def sheet_scene(adaptive: bool) -> Scene:
    data = np.zeros((32, 32, 32), np.float32)
    data[16] = 1.0  # one voxel thick: the iso 0.5 region is 1 voxel along z
    return Scene(
        volume=glvol.Volume(data, name="sheet"),
        render=RenderSettings(mode="iso", width=40, height=40, step=4.0, refine=8, adaptive=adaptive),
        camera=Camera(eye=(20, 14, 60), fov=40.0),
        isos=(IsoSurface(0.5, (1.0, 0.6, 0.3)),),
    )


def test_thin_sheet_is_found_with_adaptive_sampling_and_missed_without(renderer):
    truth = glvol.reference.render(sheet_scene(False), depth=True, step=0.1)[1]
    seen = np.isfinite(truth)
    assert seen.mean() > 0.3
    _, plain = renderer.render(sheet_scene(False), depth=True)
    _, adaptive = renderer.render(sheet_scene(True), depth=True)
    assert not np.any(np.isfinite(plain) & ~seen) and not np.any(np.isfinite(adaptive) & ~seen)
    found_plain = np.isfinite(plain)[seen].mean()
    assert found_plain < 0.5, found_plain  # base step 4 jumps over most of it
    assert np.all(np.isfinite(adaptive)[seen])  # every ray finds it
    assert np.abs(adaptive[seen] - truth[seen]).max() < 0.01


def test_adaptive_sampling_leaves_a_smooth_surface_unchanged(renderer, output_dir):
    """On the sphere at base step 1 the field is far from the iso value except
    near the surface; adaptive sampling must find the same surface."""
    scene = sphere_scene(1.0, 8)
    plain = renderer.render(scene)
    compare_images(renderer.render(scene.with_render(adaptive=True)), plain, 2e-3, output_dir)


def test_lipschitz_bounds_bound_the_trilinear_derivative():
    rng = np.random.default_rng(3)
    data = rng.random((6, 7, 8)).astype(np.float32)
    volume = glvol.Volume(data, spacing=(0.5, 1.0, 2.0))
    bounds = params.lipschitz_bounds(volume)
    spacing = np.array(volume.spacing)
    p = (rng.random((4000, 3)) - 0.5) * volume.extent
    h = 1e-4
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        deriv = (glvol.reference.sample_volume(data, spacing, p + e, "linear")
                 - glvol.reference.sample_volume(data, spacing, p - e, "linear")) / (2 * h)
        assert np.abs(deriv).max() <= bounds[axis] * (1 + 1e-6)
        assert np.abs(deriv).max() > 0.5 * bounds[axis]  # and is not loose


# ------------------------------------------------------------------ normals


def ml_normal_errors(renderer, n: int, filter: str, image: int = 64) -> np.ndarray:
    """Angle (degrees) between the GPU normal and the analytic ML normal at each hit."""
    scene = Scene(
        volume=glvol.Volume(glvol.synthetic.marschner_lobb(n), name="ml"),
        render=RenderSettings(mode="iso", width=image, height=image, step=0.5, refine=8, filter=filter,
                              aov=("normal",)),
        camera=Camera(eye=(n, -1.5 * n, 1.25 * n), up=(0, 0, 1), fov=35.0),
        isos=(IsoSurface(0.5),),
    )
    out = renderer.render_outputs(scene, depth=True)
    o, d, t_offset = scene.camera.rays(image, image)
    hit = np.isfinite(out.depth)
    assert hit.mean() > 0.2
    p = o[hit] + (out.depth[hit] - t_offset[hit])[:, None] * d[hit]
    q = p / (n / 2.0)  # world -> the ML domain [-1, 1]^3
    g = glvol.synthetic.marschner_lobb_gradient(q[:, 0], q[:, 1], q[:, 2])
    true_n = -g / np.linalg.norm(g, axis=-1, keepdims=True)
    cos = np.clip(np.sum(true_n * out.normal[hit], axis=-1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


# Filters compared on ML: trilinear against the best available (prefiltered cubic B-spline).
NORMAL_FILTERS = ("nearest", "linear", "linear-exact", "cubic")


def test_marschner_lobb_normals_against_the_analytic_gradient(renderer):
    """ML at 41^3 is near the grid's Nyquist limit: trilinear + central
    differences err by ~35 degrees on average (measured: nearest 49/132,
    linear 34/75 mean/p95).  At 121^3 the same code is within a few degrees,
    which shows the error is the reconstruction's, not the normal's."""
    stats = {}
    for filter in NORMAL_FILTERS:
        angles = ml_normal_errors(renderer, 41, filter)
        stats[filter] = (float(angles.mean()), float(np.quantile(angles, 0.95)))
    assert stats["linear"][0] < 40 and stats["linear"][1] < 85, stats
    assert stats["nearest"][0] > stats["linear"][0] + 5, stats
    assert abs(stats["linear"][0] - stats["linear-exact"][0]) < 1.0, stats
    # the prefiltered cubic B-spline: measured 27.5 / 67.2 against 35.0 / 76.9
    assert stats["cubic"][0] < stats["linear-exact"][0] - 3.0, stats
    assert stats["cubic"][1] < stats["linear-exact"][1], stats
    fine = ml_normal_errors(renderer, 121, "linear-exact", image=40)
    assert fine.mean() < 4.0 and np.quantile(fine, 0.95) < 9.0, (fine.mean(), np.quantile(fine, 0.95))


# ------------------------------------------------------------------ shading


def ramp_scene(lights: tuple[Light, ...], color=(1.0, 0.5, 0.2)) -> Scene:
    """v = z (index), so n = -grad v = (0, 0, -1) everywhere; seen from +z."""
    k = np.arange(16, dtype=np.float32)
    data = np.broadcast_to(k[:, None, None], (16, 16, 16)).copy()
    return Scene(
        volume=glvol.Volume(data, name="ramp"),
        render=RenderSettings(mode="iso", width=8, height=8, step=0.5, refine=6),
        camera=Camera(eye=(0, 0, 50), projection="orthographic", ortho_height=8.0),
        isos=(IsoSurface(7.3, color),), lights=lights,
    )


def blinn_phong_closed_form(color, n, view, lights) -> np.ndarray:
    color = np.asarray(color)
    n = n if n @ view >= 0 else -n
    out = params.K_AMBIENT * color
    for to_light, light in lights:
        to_light = to_light / np.linalg.norm(to_light)
        ndl = n @ to_light
        if ndl > 0:
            h = (to_light + view) / np.linalg.norm(to_light + view)
            out = out + np.asarray(light) * (params.K_DIFFUSE * ndl * color
                                             + params.K_SPECULAR * max(n @ h, 0.0) ** params.SHININESS)
    return out


@pytest.mark.parametrize("case", ["head", "lights"])
def test_blinn_phong_matches_the_closed_form(renderer, case):
    view = np.array([0.0, 0.0, 1.0])
    n = np.array([0.0, 0.0, -1.0])  # seen from its back: two-sided shading flips it
    if case == "head":
        lights, pairs = (), [(view, (1.0, 1.0, 1.0))]
    else:
        lights = (Light((0.0, -1.0, -1.0), (1.0, 0.9, 0.8), 0.8), Light((-1.0, 0.0, -0.3), (0.2, 0.4, 1.0), 0.5),
                  Light((0.0, 0.0, 1.0), (1.0, 1.0, 1.0), 3.0))  # the last one lights the far side only
        pairs = [(-np.asarray(light.direction), np.multiply(light.color, light.intensity)) for light in lights]
    scene = ramp_scene(lights)
    expected = blinn_phong_closed_form((1.0, 0.5, 0.2), n, view, pairs)
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    np.testing.assert_allclose(gpu[..., :3], np.broadcast_to(expected, (8, 8, 3)), atol=1e-5)
    np.testing.assert_allclose(ref[..., :3], np.broadcast_to(expected, (8, 8, 3)), atol=1e-9)
    assert np.all(gpu[..., 3] == 1.0)


def test_degenerate_gradient_gives_a_defined_colour(renderer):
    """Layers alternating 0/1 along z: at every crossing the central
    difference over +-1 voxel is exactly 0.  The normal is then the view
    direction: ambient + diffuse + specular of the head light.  The image
    plane sits inside the box (z = 0.3) so that the first crossing is away
    from the border, where differences turn one-sided."""
    k = np.arange(16)
    data = np.broadcast_to((k % 2).astype(np.float32)[:, None, None], (16, 16, 16)).copy()
    color = (1.0, 0.5, 0.2)
    camera = Camera(eye=(0, 0, 0.3), target=(0, 0, -1), projection="orthographic", ortho_height=8.0)
    scene = Scene(
        volume=glvol.Volume(data), camera=camera,
        # shader-side trilinear: the hardware's 8-bit weights would differ
        # between the two probes and fake a gradient of ~1/256
        render=RenderSettings(mode="iso", width=8, height=8, step=0.5, refine=8, filter="linear-exact",
                              aov=("normal",)),
        isos=(IsoSurface(0.5, color),),
    )
    out = renderer.render_outputs(scene)
    expected = params.K_AMBIENT * np.array(color) + params.K_DIFFUSE * np.array(color) + params.K_SPECULAR
    assert np.all(np.isfinite(out.color))
    np.testing.assert_allclose(out.color[..., :3], np.broadcast_to(expected, (8, 8, 3)), atol=1e-5)
    assert np.all(out.normal == 0.0)
    ref = glvol.reference.render_outputs(scene)
    np.testing.assert_allclose(ref.color[..., :3], np.broadcast_to(expected, (8, 8, 3)), atol=1e-9)
    assert np.all(ref.normal == 0.0)


@pytest.mark.parametrize(("step", "method", "adaptive"), [
    (1.0, "bisection", False), (3.0, "secant", False), (3.0, "bisection", True),
])
def test_silhouettes_have_no_nan_and_no_speckles(renderer, step, method, adaptive):
    """Grazing rays at the sphere's rim: finite everywhere, and no pixel differs
    from all eight neighbours by more than 0.25 (a lone black/white speckle)."""
    scene = sphere_scene(step, 4, image=64, refine_method=method, adaptive=adaptive)
    scene = scene.replace(camera=Camera(eye=(30, 20, 45), fov=40.0))
    scene = scene.with_render(background=(0.0, 0.0, 0.0))
    image = renderer.render(scene)
    assert np.all(np.isfinite(image))
    luminance = image[..., :3].mean(axis=-1)
    padded = np.pad(luminance, 1, mode="edge")
    centre = padded[1:-1, 1:-1]
    differs = np.ones_like(centre, dtype=bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                neighbour = padded[1 + dy:padded.shape[0] - 1 + dy, 1 + dx:padded.shape[1] - 1 + dx]
                differs &= np.abs(centre - neighbour) > 0.25
    assert differs.sum() == 0, np.argwhere(differs)
    assert (luminance > 0).mean() > 0.2


# ------------------------------------------------------------------ against the reference


def translucent_scene(**render: object) -> Scene:
    n = 32
    settings = {"mode": "iso", "width": 48, "height": 48, "step": 0.5, "refine": 8, **render}
    return Scene(
        volume=glvol.Volume(glvol.synthetic.blobs(n), name="blobs"),
        render=RenderSettings(**settings),  # type: ignore[arg-type]
        camera=Camera(eye=(40, 30, 80), fov=30.0),
        isos=(IsoSurface(0.2, (0.2, 0.5, 1.0), 0.3), IsoSurface(0.5, (1.0, 0.5, 0.2), 0.6),
              IsoSurface(0.8, (1.0, 1.0, 1.0), 1.0)),
        lights=(Light((-1, -1, -1), (1.0, 0.9, 0.8), 0.8), Light((1, 0, 0), (0.3, 0.3, 1.0), 0.5)),
    )


# GPU at refine 8 (bracket 0.5 / 2^9 voxel) against the converged reference:
# positions differ by < 1e-3 voxel, which moves normals and so colours by
# < 1e-3 (measured 6e-4).  The exact twin (same refine count) agrees to float32.
TRANSLUCENT_TOLERANCE = 2e-3


@pytest.mark.parametrize("method", ["bisection", "secant"])
def test_translucent_isosurfaces_match_the_reference(renderer, output_dir, method):
    scene = translucent_scene(filter="linear-exact", refine_method=method, aov=("normal",))
    out = renderer.render_outputs(scene, depth=True)
    ref = glvol.reference.render_outputs(scene)
    twin = glvol.reference.render_outputs(scene, refine=8)
    assert ref.color[..., 3].max() > 0.9 and (ref.color[..., 3] > 0.05).mean() > 0.1
    compare_images(out.color, ref.color, TRANSLUCENT_TOLERANCE, output_dir)
    compare_images(out.color, twin.color, TOLERANCE["same_step"], output_dir)
    finite = np.isfinite(ref.depth)
    assert np.array_equal(np.isfinite(out.depth), finite)
    assert np.abs(out.depth[finite] - twin.depth[finite]).max() < TOLERANCE["depth"]
    assert np.abs(out.normal - twin.normal).max() < 1e-4


def test_hardware_filter_and_uint8_storage_match_the_reference(renderer, output_dir):
    """Iso values are data units whatever the storage; 8-bit hardware weights
    move crossings slightly, so compare most pixels tightly, all loosely."""
    base = translucent_scene()
    data = np.round(base.volume.data * 255).astype(np.uint8)
    isos = tuple(IsoSurface(iso.value * 255, iso.color, iso.opacity) for iso in base.isos)
    scene = base.replace(volume=glvol.Volume(data), isos=isos)
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    error = np.abs(gpu - ref).max(axis=-1)
    assert np.mean(error > 0.02) < 0.03, np.mean(error > 0.02)
    compare_images(renderer.render(scene.with_render(filter="linear-exact")), ref, TRANSLUCENT_TOLERANCE, output_dir)


def test_termination_ends_translucent_rays(renderer, output_dir):
    # skipping = "none": the step counts are compared with the reference, which never skips
    scene = translucent_scene(filter="linear-exact", termination=0.5, aov=("steps",), skipping="none")
    gpu = renderer.render_outputs(scene)
    twin = glvol.reference.render_outputs(scene, refine=8)
    compare_images(gpu.color, twin.color, TOLERANCE["same_step"], output_dir)
    np.testing.assert_array_equal(gpu.steps, twin.steps)  # both stop after the same piece
    full = renderer.render_outputs(scene.with_render(termination=1.0))
    assert np.abs(gpu.color - full.color).max() > 0.01
    assert gpu.steps.sum() < full.steps.sum()


def test_jitter_and_background_with_iso(renderer, output_dir):
    scene = translucent_scene(filter="linear-exact", jitter=True, background=(0.1, 0.2, 0.3), step=1.5)
    compare_images(renderer.render(scene), glvol.reference.render(scene, refine=8), TOLERANCE["same_step"], output_dir)


# ------------------------------------------------------------------ dvr shading


def test_dvr_gradient_shading_matches_the_reference(renderer, output_dir):
    from .helpers import blob_scene

    for lights in ((), (Light((-1, -1, -1), (1.0, 0.9, 0.8), 1.0),)):
        scene = blob_scene(shading=True, filter="linear-exact", termination=1.0).replace(lights=lights)
        gpu = renderer.render(scene)
        assert renderer.last_features.shading and renderer.last_features.num_lights == len(lights)
        compare_images(gpu, glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)
        plain = renderer.render(scene.with_render(shading=False))
        assert np.abs(gpu - plain).max() > 0.05  # shading does something


def test_dvr_shading_leaves_homogeneous_regions_unshaded(renderer):
    """Constant field: |grad| = 0, weight 0, the image equals the unshaded one."""
    from .helpers import smooth_tf

    scene = Scene(volume=glvol.Volume(np.full((8, 8, 8), 0.6, np.float32)), transfer=smooth_tf(),
                  render=RenderSettings(width=16, height=16, shading=True), camera=Camera(eye=(10, 8, 30)))
    np.testing.assert_array_equal(renderer.render(scene), renderer.render(scene.with_render(shading=False)))


def test_shading_is_compiled_in_only_when_asked(renderer):
    from .helpers import blob_scene

    renderer.render(blob_scene())
    assert not renderer.last_features.shading and renderer.last_features.num_lights == 0
    with pytest.raises(glvol.UnsupportedError, match="shading"):
        renderer.render(blob_scene(mode="mip", shading=True))


def test_cli_writes_colour_depth_and_normals(tmp_path):
    """Through the numpy reference (--reference): a second GL context in this
    process would leave the session renderer's context not current."""
    from glvol import cli, io

    path = tmp_path / "iso.toml"
    path.write_text(
        '[volume]\nsynthetic = "sphere"\nsize = 16\n[render]\nmode = "iso"\nwidth = 16\nheight = 16\n'
        'step = 1.0\n[camera]\neye = [0, 0, 60]\n[[iso]]\nvalue = 0.0\n'
    )
    code = cli.main(["render", str(path), "-o", str(tmp_path / "c.exr"), "--depth", str(tmp_path / "d.exr"),
                     "--aov", f"normal={tmp_path / 'n.exr'}", "--reference"])
    assert code == 0
    normal = io.read_image(tmp_path / "n.exr")
    depth = io.read_image(tmp_path / "d.exr")[..., 0]
    assert normal.shape == (16, 16, 3)
    centre = normal[8, 8]
    assert centre[2] > 0.95  # the sphere's front faces the camera at +z
    assert 53.0 < depth[8, 8] < 55.0  # 60 - R (R = 6 voxels)


def test_crossings_within_one_bracket_composite_nearest_first(renderer, output_dir):
    """Three translucent shells 1 voxel apart, base step 4: most brackets hold
    several crossings.  The image matches the twin, and does not depend on
    the order of the [[iso]] entries (they are sorted by depth per bracket)."""
    shells = (IsoSurface(1.0, (1.0, 0.2, 0.2), 0.5), IsoSurface(2.0, (0.2, 1.0, 0.2), 0.5),
              IsoSurface(3.0, (0.2, 0.2, 1.0), 0.5))
    scene = sphere_scene(4.0, 8, filter="linear-exact", termination=1.0).replace(isos=shells)
    gpu = renderer.render(scene)
    compare_images(gpu, glvol.reference.render(scene, refine=8), TOLERANCE["same_step"], output_dir)
    reordered = renderer.render(scene.replace(isos=shells[::-1]))
    compare_images(reordered, gpu, 1e-6, output_dir)
    # front to back: the outer (red) shell dominates the centre pixel
    centre = gpu[24, 24]
    assert centre[0] > centre[1] > centre[2], centre


# ------------------------------------------------------------ opaque fast path


def test_opaque_surfaces_take_the_deferred_hit_path_only_when_exact():
    """ISO_OPAQUE (the first bracket ends the ray, refined and shaded after
    the march) only where that is exact: every surface opaque, no adaptive
    sub-sampling (which needs the in-loop bracket work)."""
    scene = sphere_scene(1.0, 4)
    assert glvol.features_for(scene).iso_opaque
    assert not glvol.features_for(scene.with_render(adaptive=True)).iso_opaque
    two = Scene(volume=scene.volume, render=scene.render, camera=scene.camera,
                isos=(IsoSurface(-4.0, (0.2, 0.4, 1.0), opacity=1.0), IsoSurface(0.0, (1.0, 0.6, 0.3), opacity=0.5)))
    assert not glvol.features_for(two).iso_opaque
    opaque = Scene(volume=two.volume, render=two.render, camera=two.camera,
                   isos=tuple(IsoSurface(i.value, i.color, opacity=1.0) for i in two.isos))
    assert glvol.features_for(opaque).iso_opaque


@pytest.mark.parametrize("refine_method", ["bisection", "secant"])
def test_deferred_opaque_hit_matches_the_in_loop_hit_and_the_reference(renderer, output_dir, refine_method):
    """Two opaque surfaces (the nearer one first in some brackets), step 2,
    with depth and normals: the deferred path gives the in-loop path's image
    to float rounding (the same arithmetic compiled in another place: a few
    float32 ulps of values <= 1, measured 1.1e-6), and both match the reference."""
    import dataclasses

    base = sphere_scene(2.0, 4, refine_method=refine_method)
    scene = Scene(volume=base.volume, render=base.render, camera=base.camera,
                  isos=(IsoSurface(-3.0, (0.2, 0.4, 1.0)), IsoSurface(0.0, (1.0, 0.6, 0.3))))
    fast = renderer.features_for(scene, depth=True, aov=("normal",))
    assert fast.iso_opaque
    slow = dataclasses.replace(fast, iso_opaque=False)
    a = renderer.render_features(scene, fast)
    b = renderer.render_features(scene, slow)
    assert np.abs(a.color - b.color).max() <= 1e-5
    finite = np.isfinite(b.depth)
    assert np.array_equal(finite, np.isfinite(a.depth))
    assert np.abs(a.depth[finite] - b.depth[finite]).max() <= 1e-4
    assert np.abs(a.normal - b.normal).max() <= 1e-5
    twin = glvol.reference.render_outputs(scene, refine=4)
    assert (twin.color[..., 3] > 0.5).mean() > 0.3
    compare_images(a.color, twin.color, TOLERANCE["same_step"], output_dir)


@pytest.mark.parametrize("variant", ["translucent", "adaptive", "adaptive translucent"])
def test_deferred_bracket_work_matches_the_in_loop_path_and_the_reference(renderer, output_dir, variant):
    """ISO_DEFERRED: translucent surfaces and adaptive sub-sampling stop the whole pieces'
    loop at a pair that needs work and resume after it (mode_resume), instead of doing the
    work in a branch at every sample.  Same image, depth and normals as the in-loop path
    to float rounding: the deferred path marches whole pieces at tc_first + n tc_step
    (SPLIT_PARTIAL_PIECES), the in-loop one maps each piece's position, so sample values
    differ by ~1 ulp, which moves adaptive sub-samples (measured here: translucent
    identical, adaptive 3.6e-7, adaptive translucent 3.1e-5; 1.2e-4 at worst on a 128^3
    sphere, so the same-step tolerance), and without
    adaptive sub-sampling (which the reference does not do) the reference's.  The thin-sheet
    and silhouette tests above run adaptive on the deferred path too."""
    import dataclasses

    base = sphere_scene(3.0 if "adaptive" in variant else 1.0, 4, adaptive="adaptive" in variant)
    isos = (IsoSurface(-3.0, (0.2, 0.4, 1.0), opacity=0.4), IsoSurface(0.0, (1.0, 0.6, 0.3), opacity=0.7))
    if variant == "adaptive":
        isos = (IsoSurface(0.0, (1.0, 0.6, 0.3)),)
    scene = Scene(volume=base.volume, render=base.render, camera=base.camera, isos=isos)
    fast = renderer.features_for(scene, depth=True, aov=("normal",))
    assert fast.iso_deferred and not fast.iso_opaque
    slow = dataclasses.replace(fast, iso_deferred=False)
    a = renderer.render_features(scene, fast)
    b = renderer.render_features(scene, slow)
    assert np.abs(a.color - b.color).max() <= TOLERANCE["same_step"]
    finite = np.isfinite(b.depth)
    assert np.array_equal(finite, np.isfinite(a.depth)) and finite.mean() > 0.3
    assert np.abs(a.depth[finite] - b.depth[finite]).max() <= 1e-3
    assert np.abs(a.normal - b.normal).max() <= 1e-4
    if variant == "translucent":
        twin = glvol.reference.render_outputs(scene, refine=4)
        compare_images(a.color, twin.color, TOLERANCE["same_step"], output_dir)
