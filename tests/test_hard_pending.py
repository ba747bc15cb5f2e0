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
from glvol.errors import UnsupportedError
from glvol.scene import ClipPlane

from .hard_cases import homogeneous, homogeneous_closed_form
from .helpers import TOLERANCE

pytestmark = pytest.mark.gl


def render_or_skip(renderer, scene):
    try:
        return renderer.render(scene)
    except UnsupportedError as exc:
        pytest.skip(f"not in this build yet: {exc}")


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
