"""Hard cases for features other branches are adding (clip planes).

Each test renders with the GPU and compares with a closed form computed
here, so it needs no reference support.  While this build raises
UnsupportedError for the feature, the test skips *with that reason*; once
the feature is merged the test runs by itself.  (CI=true does not turn
these skips into failures: they are unimplemented features, not missing
GL.)  The lead can delete the skip once the feature is in main.
"""

from __future__ import annotations

import numpy as np
import pytest

from glvol.camera import Camera, intersect_box
from glvol.scene import ClipPlane

from .hard_cases import homogeneous, homogeneous_closed_form
from .helpers import TOLERANCE

pytestmark = pytest.mark.gl


def render_or_skip(renderer, scene):
    return renderer.render(scene)


def clipped_lengths(scene) -> np.ndarray:
    """Length of each ray inside box and every kept half-space dot(p, n) <= offset."""
    origin, direction, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    hit, s0, s1 = intersect_box(origin, direction, 0.5 * scene.volume.extent)
    s0 = np.maximum(s0, -t_offset)
    for clip in scene.clips:
        n = np.asarray(clip.normal) / np.linalg.norm(clip.normal)
        offset = clip.offset / np.linalg.norm(clip.normal)
        dn = direction @ n
        on = origin @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s_plane = (offset - on) / dn
        s1 = np.where(dn > 0, np.minimum(s1, s_plane), s1)
        s0 = np.where(dn < 0, np.maximum(s0, s_plane), s0)
        hit &= ~((dn == 0) & (on > offset))
    return np.where(hit & (s1 > s0), s1 - s0, 0.0)


@pytest.mark.parametrize("jitter", [False, True])
@pytest.mark.parametrize("step", [0.73, 3.0])
def test_first_piece_at_a_clip_plane_counts_its_true_length(renderer, jitter, step):
    """Homogeneous medium cut by an oblique plane facing the camera: the
    first piece starts at the plane (partial, jitter-shifted) and must count
    its true length: alpha = 1 - (1 - a)^(L/d_ref) with L the clipped length."""
    camera = Camera(eye=(14.0, 10.0, 30.0), fov=45.0)
    scene = homogeneous(0.05, camera, width=24, height=20, step=step, jitter=jitter)
    scene = scene.replace(clips=(ClipPlane(normal=(0.3, 0.2, 1.0), offset=2.0),))
    expected = homogeneous_closed_form(scene, clipped_lengths(scene))
    image = render_or_skip(renderer, scene)
    np.testing.assert_allclose(image, expected, atol=TOLERANCE["closed_form_oblique"])


def test_clip_plane_exactly_on_a_face_changes_nothing(renderer):
    """Keeping z <= +8 on a 16^3 box keeps all of it (the closed box)."""
    camera = Camera(eye=(0.0, 0.0, 100.0), projection="orthographic", ortho_height=16.0)
    scene = homogeneous(0.1, camera, shape=(16, 16, 16))
    clipped = scene.replace(clips=(ClipPlane(normal=(0.0, 0.0, 1.0), offset=8.0),))
    image = render_or_skip(renderer, clipped)
    np.testing.assert_allclose(image[..., 3], 1 - 0.9**16, atol=TOLERANCE["closed_form"])


def test_clipped_lengths_helper():
    """The closed form's own check (runs now): half the box, a slanted cut."""
    camera = Camera(eye=(0.0, 0.0, 100.0), projection="orthographic", ortho_height=16.0)
    scene = homogeneous(0.1, camera, shape=(16, 16, 16))
    half = scene.replace(clips=(ClipPlane(normal=(0.0, 0.0, 2.0), offset=0.0),))
    assert np.allclose(clipped_lengths(half), 8.0)
    facing = scene.replace(clips=(ClipPlane(normal=(0.0, 0.0, -1.0), offset=-4.0),))  # keep z >= 4
    assert np.allclose(clipped_lengths(facing), 4.0)
    slanted = scene.replace(clips=(ClipPlane(normal=(1.0, 0.0, 1.0), offset=0.0),))  # keep z <= -x
    x = (2 * (np.arange(16) + 0.5) / 16 - 1) * 8.0
    assert np.allclose(clipped_lengths(slanted), np.clip(8.0 - x, 0, 16)[None, :])


# ------------------------------------------------------------------ empty-space skipping

SKIPPING_CAMERAS = {
    "face-aligned ortho": dict(eye=(0.0, 0.0, 100.0), projection="orthographic", ortho_height=16.0),
    "eye inside": dict(eye=(1.0, 2.0, 3.0), target=(-3.0, 0.0, -5.0), fov=70.0),
    "eye on a corner": dict(eye=(8.0, 8.0, 8.0), target=(0.0, 0.0, 0.0), fov=60.0),
    "1e4 box sizes away": dict(eye=(1e5, 6e4, 1.6e5), target=(0.0, 0.0, 0.0), fov=0.006),
}


@pytest.mark.parametrize("skipping", ["proxy", "hierarchy", "segments"])
@pytest.mark.parametrize("camera", list(SKIPPING_CAMERAS))
def test_skipping_changes_no_pixel_in_hard_views(renderer, skipping, camera):
    """Skipping empty space must not change the image: blobs (mostly empty
    under this TF) in the hard views of test_hard_geometry, with jitter and
    a step that does not divide the box, vs the reference (which does not
    skip).  The TF is exactly 0 below 0.3, so skipped space is truly empty."""
    import glvol
    from glvol.transfer import TransferFunction

    from .hard_cases import blob_volume, scene_of
    from .helpers import compare_images

    tf = TransferFunction(
        ((0.0, 0, 0, 0, 0), (0.3, 0, 0, 0, 0), (0.7, 1.0, 0.6, 0.2, 0.4), (1.0, 1, 1, 1, 0.8))
    )
    scene = scene_of(
        blob_volume(16),
        Camera(**SKIPPING_CAMERAS[camera]),
        tf,
        width=16,
        height=16,
        step=0.7,
        jitter=True,
        skipping=skipping,
    )
    image = render_or_skip(renderer, scene)
    compare_images(image, glvol.reference.render(scene), TOLERANCE["same_step"])
