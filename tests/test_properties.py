"""Property tests: random small volumes, TFs and cameras.

For every example: the GPU matches the reference at the same step, every
output is finite, alpha is in [0, 1] and rgb <= alpha.  Derandomized with
a small example count so CI runs the same cases every time; set
GLVOL_PROPERTY_EXAMPLES=500 for a deeper local search.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import glvol
from glvol.camera import Camera
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

from .hard_cases import premultiplied_slack

pytestmark = pytest.mark.gl

EXAMPLES = int(os.environ.get("GLVOL_PROPERTY_EXAMPLES", "30"))
CI_SETTINGS = settings(
    derandomize=True,
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# GPU vs reference, random scenes.  The TF table has 16384 entries and the
# TF's control points are >= 5 % of its range apart, so the table's linear
# interpolation errs by at most |slope change| * cell / 4 <= 40 / 16383 / 4
# = 6e-4 in a or a colour, only for samples in a cell holding a control
# point; opacities <= 0.95 per reference step keep silhouette rays (float32
# vs float64 slab distances, ~1e-5 world units) below 3e-5.  Measured over
# 400 random examples: max 2.2e-6, median 3e-8.
TOLERANCE = 1e-3


@st.composite
def transfer_functions(draw) -> TransferFunction:
    n = draw(st.integers(1, 4))
    gaps = draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n))
    values = -1.0 + np.cumsum(gaps) * (3.0 / max(sum(gaps), 1e-9))
    points = []
    for v in values:
        rgb = draw(st.tuples(*[st.floats(0.0, 1.0)] * 3))
        a = draw(st.floats(0.0, 0.95))
        points.append((float(v), *rgb, a))
    return TransferFunction(tuple(points), reference_step=draw(st.sampled_from([0.5, 1.0, 3.0])))


@st.composite
def scenes(draw) -> Scene:
    shape = tuple(draw(st.lists(st.integers(1, 6), min_size=3, max_size=3)))
    spacing = tuple(draw(st.lists(st.floats(0.25, 4.0), min_size=3, max_size=3)))
    seed = draw(st.integers(0, 2**32 - 1))
    data = np.random.default_rng(seed).uniform(-1.0, 2.0, size=shape).astype(np.float32)
    volume = glvol.Volume(data, spacing=spacing, name=f"random {shape} seed {seed}")
    diag = float(np.linalg.norm(volume.extent))
    theta = draw(st.floats(0.0, np.pi))
    phi = draw(st.floats(0.0, 2 * np.pi))
    distance = draw(st.floats(0.1, 3.0)) * diag
    direction = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    target = np.array(draw(st.tuples(*[st.floats(-0.3, 0.3)] * 3))) * volume.extent
    eye = target + distance * direction
    up = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0)] * 3)))
    assume(
        np.linalg.norm(up) > 0.1
        and np.linalg.norm(np.cross(up / np.linalg.norm(up), direction)) > 0.05
    )
    if draw(st.booleans()):
        camera = Camera(
            eye=tuple(eye), target=tuple(target), up=tuple(up), fov=draw(st.floats(10.0, 120.0))
        )
    else:
        camera = Camera(
            eye=tuple(eye),
            target=tuple(target),
            up=tuple(up),
            projection="orthographic",
            ortho_height=draw(st.floats(0.3, 1.5)) * diag,
        )
    render = RenderSettings(
        mode=draw(st.sampled_from(["dvr", "mip", "minip", "average"])),
        width=draw(st.integers(1, 9)),
        height=draw(st.integers(1, 9)),
        step=draw(st.floats(0.2, 2.0)),
        jitter=draw(st.booleans()),
        filter="linear-exact",
        tf_resolution=16384,
        termination=1.0,
        background=draw(st.sampled_from([None, (0.2, 0.4, 0.6)])),
    )
    return Scene(volume=volume, transfer=draw(transfer_functions()), render=render, camera=camera)


def check_invariants(image: np.ndarray, background: bool, slack: float) -> None:
    assert np.all(np.isfinite(image))
    alpha = image[..., 3]
    assert alpha.min() >= 0.0 and alpha.max() <= 1.0
    assert image[..., :3].min() >= 0.0
    if background:
        assert np.all(alpha == 1.0) and image[..., :3].max() <= 1.0 + slack
    else:
        assert np.all(image[..., :3] <= alpha[..., None] + slack)


@CI_SETTINGS
@given(scene=scenes())
def test_random_scenes_match_the_reference(renderer, scene):
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    check_invariants(gpu, scene.render.background is not None, premultiplied_slack(scene))
    check_invariants(ref, scene.render.background is not None, 1e-12)
    error = float(np.abs(gpu.astype(np.float64) - ref).max())
    assert error <= TOLERANCE, error


@CI_SETTINGS
@given(scene=scenes(), termination=st.floats(0.5, 0.999))
def test_random_scenes_early_termination_bound(renderer, scene, termination):
    """dvr: stopping at A >= termination changes no pixel by more than 1 - termination."""
    scene = scene.with_render(mode="dvr")
    full = renderer.render(scene)
    early = renderer.render(scene.with_render(termination=termination))
    check_invariants(early, scene.render.background is not None, premultiplied_slack(scene))
    assert float(np.abs(early.astype(np.float64) - full).max()) <= (1 - termination) + 1e-6
