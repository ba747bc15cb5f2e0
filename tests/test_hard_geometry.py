"""Hard geometry and camera cases, each against a written-down answer.

Expected answers: the closed form of a homogeneous medium (exact for any
step, see hard_cases.py), the numpy reference at the same step, or an exact
property (mirror symmetry, a uniform image).
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol.camera import Camera

from .hard_cases import blob_volume, homogeneous, homogeneous_closed_form, ray_lengths, scene_of
from .helpers import TOLERANCE, compare_images

pytestmark = pytest.mark.gl

ORTHO_Z = dict(eye=(0.0, 0.0, 100.0), projection="orthographic")


# ------------------------------------------------------------------ box faces


def test_rays_exactly_along_faces_edges_and_through_corners(renderer):
    """Box 15^3 (faces at +-7.5), 16x16 pixels, ortho_height 16: pixel centres
    sit at +-0.5, ..., +-7.5 exactly (float32-exact), so columns 0 and 15 and
    rows 0 and 15 run along the faces, the four corner pixels along edges.
    The box is closed: those rays are inside, and every pixel gets the full
    length 15: alpha = 1 - (1 - a)^15.  (Before the fix the proxy was the
    box itself and the rasterizer's tie rule dropped column 15 and row 0.)"""
    scene = homogeneous(0.1, Camera(**ORTHO_Z, ortho_height=16.0), shape=(15, 15, 15))
    image = renderer.render(scene)
    expected = 1 - 0.9**15
    np.testing.assert_allclose(image[..., 3], expected, atol=TOLERANCE["closed_form"])
    np.testing.assert_allclose(image, homogeneous_closed_form(scene), atol=TOLERANCE["closed_form"])


def test_rays_that_just_miss_the_box(renderer):
    """Same grid, box shrunk by 1e-6 of its size: the outer rays miss by
    7.5e-6 world units (15 float32 ulps) and must be exactly empty."""
    scene = homogeneous(
        0.1,
        Camera(**ORTHO_Z, ortho_height=16.0),
        shape=(15, 15, 15),
        spacing=(1 - 1e-6, 1 - 1e-6, 1.0),
    )
    image = renderer.render(scene)
    border = np.zeros((16, 16), bool)
    border[[0, -1], :] = border[:, [0, -1]] = True
    assert np.all(image[border] == 0.0)
    np.testing.assert_allclose(image[~border][:, 3], 1 - 0.9**15, atol=TOLERANCE["closed_form"])


def test_axis_parallel_ray_through_the_centre(renderer):
    """Odd image, eye on the z axis: the centre pixel's direction is exactly
    (0, 0, -1), two zero components in the slab test; length = nz = 12."""
    scene = homogeneous(
        0.2, Camera(eye=(0, 0, 40), fov=40.0), shape=(12, 10, 8), width=17, height=17
    )
    image = renderer.render(scene)
    assert image[8, 8, 3] == pytest.approx(1 - 0.8**12, abs=TOLERANCE["closed_form"])
    np.testing.assert_allclose(
        image, homogeneous_closed_form(scene), atol=TOLERANCE["closed_form_oblique"]
    )


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rays_along_every_face_orientation_in_perspective(renderer, axis):
    """Eye in the plane of a face, looking along it: half the rays graze the
    face plane; closed-form lengths from the float64 camera."""
    eye = np.zeros(3)
    eye[axis] = 8.0
    eye[(axis + 1) % 3] = 30.0
    up = np.zeros(3)
    up[(axis + 2) % 3] = 1.0
    scene = homogeneous(0.2, Camera(eye=tuple(eye), target=(0, 0, 0), up=tuple(up), fov=50.0))
    np.testing.assert_allclose(
        renderer.render(scene),
        homogeneous_closed_form(scene),
        atol=TOLERANCE["closed_form_oblique"],
    )


# ------------------------------------------------------------------ eye placement

H = 8.0  # half size of the 16^3 box
EYES = {
    "on a face": dict(eye=(0, 0, H), target=(0, 0, 0), fov=60.0),
    "on a face, off centre": dict(eye=(2, 3, H), target=(0, 0, 0), fov=60.0),
    "on a face, looking along it": dict(eye=(0, 0, H), target=(0, -5, H), up=(0, 0, 1), fov=60.0),
    "on an edge": dict(eye=(H, 0, H), target=(0, 0, 0), fov=60.0),
    "at a corner": dict(eye=(H, H, H), target=(0, 0, 0), fov=60.0),
    "at a corner, looking out": dict(eye=(H, H, H), target=(2 * H, 2 * H, 2 * H), fov=60.0),
    "inside": dict(eye=(1, 2, 3), target=(-3, 0, -5), fov=70.0),
    "at the centre": dict(eye=(0, 0, 0), target=(0, 0, -1), fov=90.0),
    "1e-5 outside a face": dict(eye=(0, 0, H + 1e-5), target=(0, 0, 0), fov=60.0),
    "1e-3 outside, wide": dict(eye=(1, 1, H + 1e-3), target=(0, 0, 0), fov=120.0),
    "1e4 box sizes away": dict(eye=(1e5, 6e4, 1.6e5), target=(0, 0, 0), fov=0.006),
    "ortho plane inside": dict(
        eye=(1, 0, 0), target=(-1, -0.3, -0.2), projection="orthographic", ortho_height=20.0
    ),
    "ortho plane on a face": dict(
        eye=(0, 0, H), target=(0, 0, 0), projection="orthographic", ortho_height=20.0
    ),
    "ortho plane beyond the box": dict(
        eye=(0, 0, -20), target=(0, 0, -40), projection="orthographic", ortho_height=20.0
    ),
}


@pytest.mark.parametrize("name", list(EYES))
def test_eye_placement_closed_form(renderer, name):
    """Homogeneous medium: alpha = 1 - 0.8^L for the length L of each ray
    in front of its start (a camera inside renders what lies ahead)."""
    scene = homogeneous(0.2, Camera(**EYES[name]), width=24, height=20)
    expected = homogeneous_closed_form(scene)
    image = renderer.render(scene)
    # The far camera's rays cross the box ~1.9e5 units from the eye: the
    # float32 positions of the ray origins on the centre plane carry ~1e-2
    # relative to 1e5 of error in the camera maths before the t_offset split;
    # lengths then differ by ~1e-3 world units -> alpha by ~2e-4.
    tolerance = 5e-4 if "1e4" in name else TOLERANCE["closed_form_oblique"]
    compare_images(image, expected, tolerance)
    if "looking out" in name or "beyond" in name:
        assert np.all(image == 0.0)
    else:
        assert expected[..., 3].max() > 0.5


@pytest.mark.parametrize("name", list(EYES))
def test_eye_placement_matches_reference(renderer, name):
    """A structured volume, same cameras: GPU vs reference at the same step,
    colour and depth (depth relative: 1e-7 of the distance for the far eye)."""
    scene = scene_of(blob_volume(16), Camera(**EYES[name]), width=24, height=20)
    gpu, depth = renderer.render(scene, depth=True)
    ref, ref_depth = glvol.reference.render(scene, depth=True)
    compare_images(gpu, ref, TOLERANCE["same_step"])
    finite = np.isfinite(ref_depth)
    np.testing.assert_array_equal(np.isfinite(depth), finite)
    if finite.any():
        err = np.abs(depth[finite] - ref_depth[finite])
        assert np.all(err <= TOLERANCE["depth"] * np.maximum(1.0, 2e-2 * ref_depth[finite])), (
            err.max()
        )


# ------------------------------------------------------------------ tiny and extreme volumes


@pytest.mark.parametrize(
    "shape, spacing, eye",
    [
        ((1, 1, 1), (1.0, 1.0, 1.0), (3, 2, 4)),
        ((1, 12, 12), (1.0, 1.0, 1.0), (3, 2, 20)),
        ((12, 1, 12), (1.0, 1.0, 1.0), (3, 20, 2)),
        ((2, 2, 2), (1.0, 1.0, 1.0), (3, 2, 4)),
        ((6, 6, 6), (1.0, 1.0, 100.0), (10, 8, 310)),
        ((6, 6, 6), (100.0, 1.0, 1.0), (310, 10, 8)),
        ((6, 6, 6), (0.01, 1.0, 1.0), (1, 5, 12)),
    ],
)
def test_tiny_volumes_and_extreme_spacing(renderer, shape, spacing, eye):
    """Closed form (homogeneous) and reference (blobs cut to the shape)."""
    camera = Camera(eye=eye, target=(0, 0, 0), fov=50.0)
    scene = homogeneous(0.3, camera, shape=shape, spacing=spacing, width=20, height=20)
    expected = homogeneous_closed_form(scene)
    assert expected[..., 3].max() > 0.25, "the box must be on screen"
    compare_images(renderer.render(scene), expected, TOLERANCE["closed_form_oblique"])
    data = glvol.synthetic.blobs(16)[: shape[0], : shape[1], : shape[2]]
    structured = scene_of(glvol.Volume(data, spacing=spacing), camera, width=20, height=20)
    compare_images(
        renderer.render(structured), glvol.reference.render(structured), TOLERANCE["same_step"]
    )


# ------------------------------------------------------------------ image shapes


@pytest.mark.parametrize("width, height", [(1, 1), (1, 64), (64, 1), (37, 13), (13, 37)])
def test_small_and_non_square_images(renderer, width, height):
    camera = Camera(eye=(3, 2, 40), fov=30.0 if height > 1 else 5.0)
    scene = scene_of(blob_volume(16), camera, width=width, height=height)
    gpu, ref = renderer.render(scene), glvol.reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"])
    assert ref[..., 3].max() > 0.3


@pytest.mark.parametrize("width, height", [(1, 4096), (4096, 1)])
def test_one_by_4096_images(renderer, width, height):
    """Every pixel vs the closed form of a homogeneous 2x2x2 box (ortho)."""
    camera = Camera(
        eye=(0.3, 0.2, 50), projection="orthographic", ortho_height=3.0 if height > 1 else 0.01
    )
    scene = homogeneous(0.4, camera, shape=(2, 2, 2), width=width, height=height)
    expected = homogeneous_closed_form(scene)
    assert 0 < np.mean(expected[..., 3] > 0) < 1
    compare_images(renderer.render(scene), expected, TOLERANCE["closed_form_oblique"])


def test_4096_by_4096_image(renderer):
    """A 1x1x1 volume (spacing 100), mip, ortho along z: pixel (px, py) is
    covered iff |x|, |y| <= 50 at its centre, and then shows TF(0.8) =
    (c * a, a) with c = (0.8, 0.4, 0.2), a = 0.8; the footprint is separable, so the whole expected
    image is the outer product of two 1-D masks."""
    from glvol.scene import RenderSettings, Scene
    from glvol.transfer import TransferFunction

    n = 4096
    scene = Scene(
        volume=glvol.Volume(np.full((1, 1, 1), 0.8, np.float32), spacing=(100.0, 100.0, 100.0)),
        transfer=TransferFunction(((0.0, 0, 0, 0, 0), (1.0, 1.0, 0.5, 0.25, 1.0))),
        camera=Camera(eye=(0, 0, 500), projection="orthographic", ortho_height=256.0),
        render=RenderSettings(width=n, height=n, mode="mip"),
    )
    image = renderer.render(scene)
    centres = (2 * (np.arange(n) + 0.5) / n - 1) * 128.0
    inside = np.abs(centres) <= 50.0
    assert image.shape == (n, n, 4)
    alpha = image[..., 3]
    np.testing.assert_array_equal(alpha > 0, inside[:, None] & inside[None, :])
    covered = image[alpha > 0]
    np.testing.assert_allclose(
        covered, np.broadcast_to([0.64, 0.32, 0.16, 0.8], covered.shape), atol=1e-6
    )


# ------------------------------------------------------------------ symmetry


def _sphere_scene(camera: Camera, **render: object):
    return scene_of(glvol.Volume(glvol.synthetic.sphere(16)), camera, width=24, height=20, **render)


@pytest.mark.parametrize("mode", ["dvr", "mip", "average"])
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_mirrored_camera_gives_the_mirrored_image(renderer, mode, projection):
    """The sphere volume is symmetric under x -> -x (and y -> -y).  Mirroring
    the camera in x mirrors the image left-right; in y (same up vector)
    top-bottom (r = f x up keeps its sign, t = r x f flips).  Exact up to
    float32 rounding of mirrored coordinates (measured 4e-7)."""
    from glvol.transfer import TransferFunction

    tf = TransferFunction(((0.0, 0, 0, 0, 0), (2.0, 0.3, 0.6, 1.0, 0.1), (6.0, 1.0, 0.8, 0.3, 0.5)))
    extra = dict(fov=40.0) if projection == "perspective" else dict(ortho_height=22.0)
    base = Camera(eye=(9.0, 5.0, 25.0), target=(1.0, -0.5, 0.0), projection=projection, **extra)
    mirror_x = Camera(
        eye=(-9.0, 5.0, 25.0), target=(-1.0, -0.5, 0.0), projection=projection, **extra
    )
    mirror_y = Camera(eye=(9.0, -5.0, 25.0), target=(1.0, 0.5, 0.0), projection=projection, **extra)
    a = renderer.render(_sphere_scene(base, mode=mode).replace(transfer=tf))
    b = renderer.render(_sphere_scene(mirror_x, mode=mode).replace(transfer=tf))
    assert a[..., 3].max() > 0.05
    np.testing.assert_allclose(b, a[:, ::-1], atol=TOLERANCE["closed_form_oblique"])
    c = renderer.render(_sphere_scene(mirror_y, mode=mode).replace(transfer=tf))
    np.testing.assert_allclose(c, a[::-1], atol=TOLERANCE["closed_form_oblique"])
    assert np.abs(a - a[::-1]).max() > 0.01, "the scene itself must not be symmetric"


def test_face_aligned_image_is_symmetric(renderer):
    """The face-ray grid of the first test, on the sphere: the image must be
    symmetric under both flips and transposition (the tie-rule bug broke it)."""
    from glvol.transfer import TransferFunction

    volume = glvol.Volume(glvol.synthetic.sphere(15))
    tf = TransferFunction(
        ((-3.0, 0.5, 0.5, 0.5, 0.2), (0.0, 0.5, 0.5, 0.5, 0.2), (6.0, 1, 1, 1, 0.6))
    )
    scene = scene_of(volume, Camera(**ORTHO_Z, ortho_height=16.0), tf, width=16, height=16)
    image = renderer.render(scene)
    for flipped in (image[::-1], image[:, ::-1], image.transpose(1, 0, 2)):
        np.testing.assert_allclose(flipped, image, atol=TOLERANCE["closed_form"])
    assert np.all(image[..., 3] > 0.1)  # the border rays are inside the closed box


def test_ray_lengths_helper_is_the_closed_box():
    """The closed form's own check: a ray on a face counts the full length."""
    scene = homogeneous(0.1, Camera(**ORTHO_Z, ortho_height=16.0), shape=(15, 15, 15))
    lengths = ray_lengths(scene)
    assert np.all(lengths == 15.0)
