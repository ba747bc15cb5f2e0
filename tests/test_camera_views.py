"""Named views in RAS world and the fitted default camera (issue 14, item 3).

A synthetic NIfTI with an affine that permutes and flips the index axes has
a bright marker at the patient's left-anterior-superior corner and a dim one
at the right-posterior-inferior corner; each named view must show them where
an anatomist expects.
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol.camera import VIEWS, fit_camera
from glvol.scene import Scene

from .helpers import require_module

# view -> where the bright (left, anterior, superior) marker appears: (image side, top/bottom)
EXPECTED = {
    "anterior": ("right", "top"),    # facing the patient: their left is on our right
    "posterior": ("left", "top"),
    "left": ("left", "top"),         # left lateral: the face (anterior) points to image left
    "right": ("right", "top"),
    "superior": ("left", "top"),     # from above, nose up: their left on our left
    "inferior": ("right", "top"),    # from the feet, anterior up (radiological axial)
}


def _marker_file(tmp_path) -> None:
    nib = require_module("nibabel")
    ni, nj, nk = 12, 10, 14
    data = np.zeros((ni, nj, nk), np.float32)  # NIfTI order [i, j, k]
    # affine: i -> posterior (1.5 mm), j -> left (2 mm), k -> superior (1 mm)
    affine = np.array([[0, -2.0, 0, 0], [-1.5, 0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])
    data[0:2, nj - 2:nj, nk - 2:nk] = 1.0    # anterior (low i), left (high j), superior (high k)
    data[ni - 2:ni, 0:2, 0:2] = 0.5          # posterior, right, inferior
    nib.save(nib.Nifti1Image(data, affine), tmp_path / "markers.nii.gz")


def _scene(tmp_path, camera: str, mode: str = "mip", size: int = 48) -> Scene:
    (tmp_path / "s.toml").write_text(
        '[volume]\npath = "markers.nii.gz"\n[transfer]\npoints = [[0, 0, 0, 0, 1], [1, 1, 1, 1, 1]]\n'
        f'[render]\nmode = "{mode}"\nwidth = {size}\nheight = {size}\n[camera]\n{camera}\n'
    )
    return Scene.load(tmp_path / "s.toml")


def _where(image: np.ndarray, value: float) -> tuple[str, str]:
    grey = image[..., 0]
    rows, cols = np.nonzero(np.abs(grey - value) < 0.05)
    assert rows.size, f"no pixel at {value}"
    h, w = grey.shape
    return ("left" if cols.mean() < w / 2 else "right"), ("top" if rows.mean() < h / 2 else "bottom")


@pytest.mark.parametrize("view", list(VIEWS))
def test_named_views_show_the_anatomy_where_expected(tmp_path, renderer, view):
    _marker_file(tmp_path)
    scene = _scene(tmp_path, f'view = "{view}"')
    image = renderer.render(scene)
    side, height = EXPECTED[view]
    assert _where(image, 1.0) == (side, height)
    opposite = ({"left": "right", "right": "left"}[side], {"top": "bottom", "bottom": "top"}[height])
    assert _where(image, 0.5) == opposite  # the dim marker is diagonally across


def test_marker_volume_is_read_into_ras(tmp_path):
    _marker_file(tmp_path)
    scene = _scene(tmp_path, 'view = "anterior"')
    data = scene.volume.data  # [z, y, x]: x right, y anterior, z superior
    z, y, x = np.argwhere(data == 1.0).mean(axis=0)
    nz, ny, nx = data.shape
    assert x < nx / 2 and y > ny / 2 and z > nz / 2  # left (low x), anterior, superior
    assert scene.volume.spacing == (2.0, 1.5, 1.0)


def test_default_camera_frames_the_whole_volume(tmp_path, renderer):
    np.save(tmp_path / "box.npy", np.ones((20, 30, 40), np.float32))
    (tmp_path / "s.toml").write_text(
        '[volume]\npath = "box.npy"\nspacing = [1, 1, 2]\n[transfer]\npoints = [[0, 0, 0, 0, 1], [1, 1, 1, 1, 1]]\n'
        '[render]\nmode = "mip"\nwidth = 64\nheight = 48\n'
    )
    scene = Scene.load(tmp_path / "s.toml")
    extent = scene.volume.extent
    radius = 0.5 * np.linalg.norm(extent)
    half = np.radians(30.0) / 2
    fit_half = min(half, np.arctan(64 / 48 * np.tan(half)))
    assert np.linalg.norm(scene.camera.eye) == pytest.approx(radius / np.sin(fit_half))
    assert scene.camera.eye[1] > 0 and scene.camera.up == (0.0, 0.0, 1.0)  # anterior view
    alpha = renderer.render(scene)[..., 3]
    assert alpha[24, 32] == 1.0  # the box is in the middle
    border = np.concatenate([alpha[0], alpha[-1], alpha[:, 0], alpha[:, -1]])
    assert np.all(border == 0.0)  # and all of it inside the frame
    # the projected box spans a good part of the height (the sphere just fits it)
    rows = np.nonzero(alpha.max(axis=1) > 0)[0]
    assert rows.size > 0.5 * 48


def test_orthographic_fit_azimuth_elevation_distance_zoom():
    extent = (10.0, 20.0, 30.0)
    radius = 0.5 * np.linalg.norm(extent)
    ortho = fit_camera(extent, 2.0, view="superior", projection="orthographic", zoom=2.0)
    assert ortho.ortho_height == pytest.approx(2 * radius / 2.0)
    turned = fit_camera(extent, view="anterior", azimuth=90.0)
    left = fit_camera(extent, view="left")
    np.testing.assert_allclose(turned.eye, left.eye, atol=1e-12)
    raised = fit_camera(extent, view="anterior", elevation=30.0, distance=100.0)
    np.testing.assert_allclose(raised.eye, (0.0, 100 * np.cos(np.radians(30)), 50.0), atol=1e-12)
    assert fit_camera(extent, distance=100.0, zoom=4.0).eye[1] == pytest.approx(25.0)


@pytest.mark.parametrize("camera, message", [
    ('view = "front"', "view: expected one of"),
    ('eye = [0, 0, 100]\nview = "left"', "view: only without eye"),
    ('eye = [0, 0, 100]\nzoom = 2.0', "zoom: only without eye"),
    ('up = [0, 0, 1]', "up: only with eye"),
    ("zoom = 0", "zoom: expected a number > 0"),
    ("elevation = 90", "elevation: expected -90 < elevation < 90"),
    ("distance = -1", "distance: expected a number > 0"),
])
def test_camera_view_errors(tmp_path, camera, message):
    _marker_file(tmp_path)
    with pytest.raises(glvol.SceneError, match=message):
        _scene(tmp_path, camera)


def test_view_round_trips(tmp_path):
    _marker_file(tmp_path)
    scene = _scene(tmp_path, 'view = "left"\nazimuth = 20\nelevation = 10\nzoom = 1.5')
    back = Scene.load(scene.save(tmp_path / "back.toml"))  # saved as the eye/target/up it resolved to
    assert back.camera == scene.camera
