"""Extreme but finite parameters (issue 12): every scene value that reaches
the GPU has a range that renders correctly (docs/hard-cases.md, "Ranges");
inside it the image equals the closed form or the same scene in ordinary
numbers, outside it a one-line SceneError/VolumeError names the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol.camera import FOV_RANGE, ORTHO_HEIGHT_RANGE, Camera
from glvol.constants import WORLD_LIMIT
from glvol.errors import SceneError, VolumeError
from glvol.scene import FAR_EYE_DIAGONALS, ClipPlane, CropBox, IsoSurface, Light, MeshSpec, RenderSettings, Scene
from glvol.transfer import TransferFunction

from .hard_cases import homogeneous, homogeneous_closed_form
from .helpers import TOLERANCE, compare_images

DIAGONAL = float(np.sqrt(3) * 16)  # the 16^3 box of hard_cases.homogeneous
OBLIQUE = np.array([1e5, 6e4, 1.6e5]) / np.linalg.norm([1e5, 6e4, 1.6e5])


def _one_line(info) -> str:
    message = str(info.value)
    assert "\n" not in message
    return message


# ------------------------------------------------------------------ camera


@pytest.mark.gl
@pytest.mark.parametrize("diagonals", [1e3, 1e6, 0.9 * FAR_EYE_DIAGONALS])
@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_far_eye_within_the_limit_is_the_closed_form(renderer, diagonals, projection):
    """Oblique eye up to 0.9e8 box diagonals away (2.5e9 units): closed form.
    Measured max error 1e-6 at every distance (GPU float32 sums)."""
    distance = diagonals * DIAGONAL
    kw = (dict(projection=projection, ortho_height=20.0) if projection == "orthographic"
          else dict(fov=float(np.degrees(2 * np.arctan(12.0 / distance)))))
    scene = homogeneous(0.2, Camera(eye=tuple(OBLIQUE * distance), **kw), width=24, height=20)
    expected = homogeneous_closed_form(scene)
    assert expected[..., 3].max() > 0.9
    compare_images(renderer.render(scene), expected, TOLERANCE["closed_form_oblique"])


def test_far_eye_beyond_the_limit_is_refused():
    camera = Camera(eye=tuple(OBLIQUE * 1.1 * FAR_EYE_DIAGONALS * DIAGONAL), fov=1e-6)
    with pytest.raises(SceneError) as info:
        homogeneous(0.2, camera)
    assert "[camera] eye: 3.05e+09 world units from the volume's centre, more than 1e+08 box diagonals" in \
        _one_line(info)


@pytest.mark.parametrize("eye", [(1e30, 2e30, 3e30), (1e200, 1e200, 0.0), (0.0, 0.0, 1.0001e18)])
def test_eye_beyond_world_limit_is_one_line_not_up_parallel(recwarn, eye):
    """A far eye said "up is parallel to the view direction" plus two overflow warnings."""
    with pytest.raises(SceneError) as info:
        Camera(eye=eye)
    message = _one_line(info)
    assert message.startswith("[camera] eye:") and f"beyond {WORLD_LIMIT:g} world units" in message
    assert "parallel" not in message and len(recwarn) == 0


@pytest.mark.parametrize("up", [(0.0, 1e-300, 0.0), (0.0, 1e300, 0.0), (1e-320, 1.0, 0.0)])
def test_tiny_and_huge_up_vectors_give_the_ordinary_basis(recwarn, up):
    ordinary = Camera(eye=(3.0, 4.0, 50.0)).basis()
    extreme = Camera(eye=(3.0, 4.0, 50.0), up=up).basis()
    for a, b in zip(ordinary, extreme, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-15)
    assert len(recwarn) == 0


@pytest.mark.parametrize("key, value", [
    ("fov", 0.5e-9), ("fov", 179.99), ("fov", 0.0), ("fov", 180.0),
    ("ortho_height", 1e-19), ("ortho_height", 1.1e18), ("ortho_height", 0.0),
])
def test_fov_and_ortho_height_outside_their_range(key, value):
    projection = "perspective" if key == "fov" else "orthographic"
    with pytest.raises(SceneError) as info:
        Camera(projection=projection, **{key: value})
    assert _one_line(info).startswith(f"[camera] {key}: expected")


@pytest.mark.gl
@pytest.mark.parametrize("camera", [
    dict(fov=FOV_RANGE[1]),
    dict(fov=float(np.degrees(2 * np.arctan(1.01e-5 * DIAGONAL / (2 * (9.0 + DIAGONAL / 2)))))),
    dict(projection="orthographic", ortho_height=1.01e-5 * DIAGONAL),
    dict(projection="orthographic", ortho_height=ORTHO_HEIGHT_RANGE[1]),
], ids=["widest", "narrowest perspective", "narrowest ortho", "widest ortho"])
def test_views_at_the_range_ends_are_the_closed_form(renderer, camera):
    """The widest fov and the narrowest views MIN_VIEW_FRACTION allows render
    the closed form (measured 5e-8); just beyond (fov 179.99, 1/300 of the
    narrowest) the GPU image was empty."""
    scene = homogeneous(0.2, Camera(eye=(0.0, 0.0, 9.0), target=(0.01, 0.02, 0.0), **camera), width=9, height=7)
    expected = homogeneous_closed_form(scene)
    assert expected[..., 3].max() > 0.9
    compare_images(renderer.render(scene), expected, TOLERANCE["closed_form_oblique"])


@pytest.mark.parametrize("camera, key", [
    (dict(fov=float(np.degrees(2 * np.arctan(0.99e-5 * DIAGONAL / (2 * (9.0 + DIAGONAL / 2)))))), "fov"),
    (dict(projection="orthographic", ortho_height=0.99e-5 * DIAGONAL), "ortho_height"),
])
def test_views_narrower_than_the_box_resolves_are_refused(camera, key):
    with pytest.raises(SceneError) as info:
        homogeneous(0.2, Camera(eye=(0.0, 0.0, 9.0), **camera))
    assert _one_line(info).startswith(f"[camera] {key}: the view is ")
    assert "less than 1e-05 of its diagonal (27.7)" in str(info.value)


# ------------------------------------------------------------------ clip planes


@pytest.mark.gl
@pytest.mark.parametrize("scale", [1e-30, 3e-39, 1e-300, 1e30, 1e300])
def test_clip_normals_of_any_length_cut_like_the_unit_normal(renderer, scale):
    """(n, d) and (s n, s d) are one half-space: the GPU gets unit normals
    (float64 normalisation), so the image is bit-identical to the unit plane's."""
    base = homogeneous(0.2, Camera(eye=(30.0, 22.0, 45.0), fov=50.0), width=24, height=20)
    unit = base.replace(clips=(ClipPlane((0.6, 0.8, 0.0), 1.5),))
    scaled = base.replace(clips=(ClipPlane((0.6 * scale, 0.8 * scale, 0.0), 1.5 * scale),))
    expected = renderer.render(unit)
    assert (expected[..., 3] > 0).sum() < (renderer.render(base)[..., 3] > 0).sum()  # the plane cuts
    np.testing.assert_array_equal(renderer.render(scaled), expected)


def test_clip_plane_array_is_unit_normals():
    scene = homogeneous(0.2, Camera()).replace(clips=(ClipPlane((3e-39, 0.0, 4e-39), 5e-39),))
    np.testing.assert_allclose(scene.clip_plane_array(), [[0.6, 0.0, 0.8, 1.0]], rtol=1e-15)


def test_clip_plane_farther_than_the_world_limit_is_refused():
    with pytest.raises(SceneError) as info:
        ClipPlane((1e-30, 0.0, 0.0), 1.0)
    assert "[[clip]] offset: the plane is 1e+30 world units from the origin" in _one_line(info)
    ClipPlane((1e-30, 0.0, 0.0), 1e-13)  # 1e17 from the origin: accepted


def test_crop_beyond_the_world_limit_is_refused():
    with pytest.raises(SceneError, match=r"\[crop\] max: .* is beyond 1e\+18 world units"):
        CropBox((0.0, 0.0, 0.0), (1e19, 1.0, 1.0))


# ------------------------------------------------------------------ volume, lights, isos


@pytest.mark.parametrize("spacing, needle", [
    ((1e-19, 1.0, 1.0), "each must be in [1e-18, 1e+18]"),
    ((1.0, 1e19, 1.0), "each must be in [1e-18, 1e+18]"),
    ((1.0, 1.0, 1e17), "the box is 1.6e+18 world units wide"),
])
def test_spacing_outside_the_range_is_refused(spacing, needle):
    with pytest.raises(VolumeError) as info:
        glvol.Volume(np.zeros((16, 4, 4), np.float32), spacing=spacing)
    assert needle in _one_line(info)


@pytest.mark.gl
@pytest.mark.parametrize("spacing", [1e-18, 1e16])
def test_spacing_at_the_range_ends_is_the_closed_form(renderer, spacing):
    """Same box in units of 1e-18 and 1e16: the image is the unit-spacing one."""
    ortho = 20.0 * spacing
    camera = Camera(eye=(0.3 * spacing, 0.2 * spacing, 40.0 * spacing), projection="orthographic", ortho_height=ortho)
    scene = homogeneous(0.2, camera, spacing=(spacing,) * 3, width=12, height=12)
    compare_images(renderer.render(scene), homogeneous_closed_form(scene), TOLERANCE["closed_form_oblique"])


def test_light_intensity_and_iso_value_ranges():
    Light(intensity=1e30)
    with pytest.raises(SceneError, match=r"\[\[light\]\] intensity: expected a number in \[0, 1e\+30\]"):
        Light(intensity=1e31)
    IsoSurface(3.4e38)
    with pytest.raises(SceneError, match=r"\[\[iso\]\] value: expected a number within float32's range"):
        IsoSurface(1e39)


@pytest.mark.gl
@pytest.mark.parametrize("scale", [1e-100, 1e100])
def test_light_directions_of_any_representable_length_shade_like_the_unit_one(renderer, recwarn, scale):
    from .hard_cases import blob_volume, scene_of

    base = scene_of(blob_volume(16), Camera(eye=(20.0, 15.0, 40.0)), width=16, height=16).with_render(shading=True)
    unit = renderer.render(base.replace(lights=(Light((0.6, 0.0, -0.8)),)))
    scaled = base.replace(lights=(Light((0.6 * scale, 0.0, -0.8 * scale)),))
    compare_images(renderer.render(scaled), unit, 1e-6)
    compare_images(glvol.reference.render(scaled), unit, TOLERANCE["same_step"])
    assert len(recwarn) == 0


@pytest.mark.parametrize("direction", [(0.0, 0.0, -1e-300), (0.0, 0.0, -1e300)])
def test_light_directions_whose_square_underflows_or_overflows_are_refused(direction):
    """iso.scene_lights normalises in float64: 1e-300 gave NaN pixels and two RuntimeWarnings."""
    with pytest.raises(SceneError) as info:
        Light(direction)
    assert _one_line(info).startswith("[[light]] direction: length 1e+300") or "length 1e-300" in str(info.value)


# ------------------------------------------------------------------ Python API types


VOLUME = glvol.Volume(np.zeros((2, 2, 2), np.float32))
TF = TransferFunction(((0.0, 0, 0, 0, 0), (1.0, 1, 1, 1, 1)))


@pytest.mark.parametrize("make, needle", [
    (lambda: Scene(VOLUME, transfer="x"), "Scene transfer: expected a TransferFunction or None, got str 'x'"),
    (lambda: Scene(VOLUME, TF, render="x"), "Scene render: expected a RenderSettings, got str 'x'"),
    (lambda: Scene(VOLUME, TF, camera=5), "Scene camera: expected a Camera, got int 5"),
    (lambda: Scene(VOLUME, TF, isos=1), "Scene isos: expected a tuple of IsoSurface, got int 1"),
    (lambda: Scene(VOLUME, TF, isos=[0.5]), "Scene isos[0]: expected a IsoSurface, got float 0.5"),
    (lambda: Scene(VOLUME, TF, lights=["a"]), "Scene lights[0]: expected a Light"),
    (lambda: Scene(VOLUME, TF, clips=[(1, 0, 0)]), "Scene clips[0]: expected a ClipPlane"),
    (lambda: Scene(VOLUME, TF, meshes=["m.ply"]), "Scene meshes[0]: expected a MeshSpec"),
    (lambda: Scene(VOLUME, TF, crop=((0, 0, 0), (1, 1, 1))), "Scene crop: expected a CropBox or None"),
    (lambda: Scene(VOLUME, TF, source="x"), "Scene source: expected a VolumeSource or None"),
    (lambda: Scene(VOLUME, TF, path=5), "Scene path: expected a file path or None"),
    (lambda: Scene("x", TF), "Scene volume: expected a glvol.Volume or a numpy array, got str 'x'"),
    (lambda: Scene(None, TF), "Scene volume: expected a glvol.Volume or a numpy array, got NoneType"),
    (lambda: RenderSettings(aov=5), "[render] aov: expected a list of names"),
    (lambda: RenderSettings(aov="steps"), "[render] aov: expected a list of names"),
    (lambda: Camera(eye="abc"), "[camera] eye: expected 3 finite numbers, got 'abc'"),
    (lambda: Camera(eye=5), "[camera] eye: expected 3 finite numbers, got 5"),
    (lambda: Camera(fov="x"), "[camera] fov: expected"),
    (lambda: Camera(fov=None), "[camera] fov: expected"),
    (lambda: Camera(fov=True), "[camera] fov: expected"),
    (lambda: Camera(projection="orthographic", ortho_height="1"), "[camera] ortho_height: expected"),
    (lambda: MeshSpec(path=5), "[[mesh]] path: expected a file path, got 5"),
    (lambda: MeshSpec(path=""), "[[mesh]] path: expected a file path"),
    (lambda: glvol.Volume(np.zeros((2, 2, 2)), spacing="abc"), "spacing must be three finite numbers > 0"),
    (lambda: glvol.Volume(np.zeros((2, 2, 2)), spacing=5), "spacing must be three finite numbers > 0"),
    (lambda: TransferFunction("x"), "transfer function: points: expected a sequence of [value, r, g, b, a]"),
    (lambda: TransferFunction(5), "transfer function: points: expected a sequence"),
    (lambda: TransferFunction([["a", 0, 0, 0, 0]]),
     "transfer function: points[0]: expected [value, r, g, b, a] numbers"),
    (lambda: TransferFunction([5]), "transfer function: points[0]: expected [value, r, g, b, a] numbers, got 5"),
    (lambda: TransferFunction([[0, 0, 0, 0, 0]], reference_step="1"), "transfer function: reference_step: expected"),
])
def test_wrong_types_in_the_python_api_are_scene_errors_at_construction(make, needle):
    with pytest.raises((SceneError, VolumeError)) as info:
        make()
    assert needle in _one_line(info)


def test_api_mesh_path_becomes_a_path():
    assert MeshSpec(path="m.ply").path == Path("m.ply")


# ------------------------------------------------------------------ transfer function span


def _tiny_tf_scene(span: float) -> Scene:
    data = (glvol.synthetic.blobs(16) * span).astype(np.float32)
    tf = TransferFunction(((0.0, 0, 0, 0, 0), (span, 1, 0.5, 0.2, 0.8)))
    return Scene(glvol.Volume(data), tf, RenderSettings(width=12, height=12), Camera(eye=(20.0, 15.0, 40.0)))


@pytest.mark.gl
def test_tf_span_at_the_limit_matches_the_reference(renderer):
    """Data and TF within [0, 1e-30]: the reference (measured 2.7e-7).  At
    1e-36 the GPU's index scale overflowed float32 and the image was wrong by 0.99."""
    scene = _tiny_tf_scene(1e-30)
    reference = glvol.reference.render(scene)
    assert reference[..., 3].max() > 0.5
    compare_images(renderer.render(scene), reference, TOLERANCE["same_step"])


def test_tf_span_below_the_limit_is_refused():
    with pytest.raises(SceneError) as info:
        _tiny_tf_scene(1e-36)
    assert _one_line(info).startswith("[transfer] points: the values span 1e-36 (0 to 1e-36)")


# ------------------------------------------------------------------ render settings


@pytest.mark.gl
@pytest.mark.parametrize("settings", [dict(termination=1e-7), dict(occlusion=True, occlusion_radius=1e-30),
                                      dict(occlusion=True, occlusion_radius=1e6)])
def test_render_settings_at_their_range_ends_match_the_reference(renderer, settings):
    """Measured: termination 1e-7 agrees to 1.5e-7 (1e-20 was 4.7e-3 apart);
    occlusion radius 1e-30 to 1.7e-6 (1e-300 was 0.97 apart)."""
    from .hard_cases import blob_volume, scene_of

    scene = scene_of(blob_volume(16), Camera(eye=(20.0, 15.0, 40.0)), width=16, height=16).with_render(**settings)
    compare_images(renderer.render(scene), glvol.reference.render(scene), TOLERANCE["same_step"])


@pytest.mark.parametrize("key, value", [("termination", 5e-8), ("termination", 1e-20),
                                        ("occlusion_radius", 1e-31), ("occlusion_radius", 1e-300)])
def test_render_settings_beyond_their_range_are_refused(key, value):
    with pytest.raises(SceneError) as info:
        RenderSettings(**{key: value})
    assert _one_line(info).startswith(f"[render] {key}: expected")
