"""The reference package as a structural twin of glsl/ (GPU-free).

The shared march covers each ray's interval exactly once; every mode file
in glsl/modes has a module with the same hooks; the secondary-ray march of
lib/light_path gives the closed-form transmittance of a homogeneous medium.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.reference import march, modes
from glvol.reference.lib.common import PIECE_EPSILON
from glvol.reference.lib.light_path import Medium, light_path_transmittance
from glvol.reference.lib.occlusion import ambient_occlusion
from glvol.reference.raycast import camera_rays
from glvol.scene import ClipPlane, RenderSettings, Scene
from glvol.transfer import TransferFunction

from .helpers import blob_scene

ROOT = Path(__file__).resolve().parent.parent
HOOKS = ("mode_begin", "sample_position", "mode_step", "mode_end")


@pytest.mark.parametrize("jitter", [False, True])
def test_the_march_covers_every_interval_once(jitter):
    # mode average sums the piece lengths: per ray they add up to s_far - s_near,
    # less at most the two end pieces shorter than PIECE_EPSILON * dt
    scene = blob_scene(size=16, image=24, mode="average", jitter=jitter, step=0.7).replace(
        clips=(ClipPlane((1.0, 0.2, 0.0), 2.5),))
    dt = scene.world_step
    rays = camera_rays(scene, dt)
    sample = lambda p: np.zeros(p.shape[:-1])  # noqa: E731
    state = modes.average.mode_begin(scene, rays, sample)
    samples = march.march(rays, modes.average, state, sample, chunk=5)
    length = np.where(rays.hit, rays.s_far - rays.s_near, 0.0)
    assert np.any(rays.hit) and np.any(~rays.hit)
    assert np.max(np.abs(state.length - length)) <= 2 * PIECE_EPSILON * dt + 1e-12
    # one sample per piece: about length / dt of them, the two cut ends included
    pieces = np.where(rays.hit, rays.n_last - rays.n_first + 1, 0)
    assert np.all(samples <= pieces) and np.all(samples >= pieces - 2)


def test_every_glsl_mode_file_has_a_twin_with_the_same_hooks():
    mode_files = sorted(p.stem for p in (ROOT / "glsl" / "modes").glob("*.glsl"))
    twins = set(modes.MODULES.values())
    for stem in mode_files:
        if stem == "ceiling":  # benchmark-only upper bound of the march: no image to compare
            continue
        text = (ROOT / "glsl" / "modes" / f"{stem}.glsl").read_text()
        assert re.search(r"\bbool mode_step\(", text)
        module = getattr(modes, stem)
        assert module in twins, f"glsl/modes/{stem}.glsl has no module in glvol.reference.modes"
        for hook in HOOKS:
            assert callable(getattr(module, hook, None)), f"glvol.reference.modes.{stem} lacks {hook}"
    assert set(modes.MODULES) == set(glvol.scene.MODES)


def homogeneous_medium(a: float, opacity_correction: bool = True) -> tuple[Scene, Medium]:
    tf = TransferFunction(((0.0, 1.0, 1.0, 1.0, a), (1.0, 1.0, 1.0, 1.0, a)))
    scene = Scene(volume=glvol.Volume(np.full((10, 12, 14), 0.5, dtype=np.float32)), transfer=tf,
                  render=RenderSettings(width=4, height=4, opacity_correction=opacity_correction),
                  camera=Camera())
    return scene, Medium.of(scene, 0.37)


def test_light_path_transmittance_is_the_closed_form_in_a_homogeneous_medium():
    # T = (1 - a)^(L / d_ref) whatever the cut: whole pieces and the two partial ones
    scene, medium = homogeneous_medium(0.2)
    rng = np.random.default_rng(3)
    points = rng.uniform(-4, 4, (50, 3))
    direction = np.array([0.6, -0.48, 0.64])
    ok, s0, s1 = medium.interval(points, direction)
    t = light_path_transmittance(medium, points, direction, ok, s0, s1, medium.dt)
    expected = np.where(ok, (1 - 0.2) ** ((s1 - s0) / scene.reference_length), 1.0)
    assert np.all(ok)
    np.testing.assert_allclose(t, expected, rtol=1e-12)


def test_ambient_occlusion_is_the_mean_of_six_closed_forms():
    # far from the walls every axis ray runs the whole radius: T = (1 - a)^(r / d_ref)
    scene, medium = homogeneous_medium(0.1)
    points = np.zeros((3, 3))
    radius = 2.5
    expected = (1 - 0.1) ** (radius / scene.reference_length)
    np.testing.assert_allclose(ambient_occlusion(medium, points, radius), expected, rtol=1e-12)
