"""Short soak: 154 renders with changing volumes, TFs, modes, sizes and
outputs in a fresh process (scripts/soak.py); RSS may not grow by more than
a bound and the live GL objects after warm-up must stay the same."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.gl, pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
# Each render allocates and frees images of a few kB and a volume of <= 32 kB;
# a leaked GL object shows in the object counts below, a leak of host memory
# per render in RSS.  Measured after the 100-render warm-up: about +1 MiB
# over the next 54 renders; the whole 1000-render soak plateaus at +16 MiB
# (compiled variants, allocator arenas), so the bound is not near the noise.
RSS_GROWTH_BOUND = 8 * 2**20


def test_short_soak_does_not_leak(renderer):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "scripts" / "soak.py"),
            "--renders",
            "154",
            "--warmup",
            # past the warm-up in which the feature variants are compiled (RSS
            # grows ~11 MiB up to render 100, ~2 MiB from 100 to 154), at the
            # same phase of the size/depth cycle as render 154 (scripts/soak.py)
            "100",
            "--json",
            "--backend",
            renderer.backend if renderer.backend in ("egl", "osmesa") else "egl",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["gl_error"] == "GL_NO_ERROR"
    assert result["rss_growth_bytes"] < RSS_GROWTH_BOUND, result
    start, end = result["start"], result["end"]
    # one program (and VAO) per feature variant used so far, nothing more
    # one ray-casting program per feature variant used so far; the other
    # programs (skipping passes) are made once
    for r in (start, end):
        assert r["held"]["raycast programs"] == r["variants"]
    assert (start["held"]["Program"] - start["variants"]) == (end["held"]["Program"] - end["variants"])
    # one volume texture however many volumes went through; the rest is
    # re-used in place: the same objects at the start and at the end
    assert end["held"]["Texture3D"] == 1
    others = ("Program", "VertexArray", "raycast programs")  # one per feature variant, counted above
    assert {k: v for k, v in start["held"].items() if k not in others} == {
        k: v for k, v in end["held"].items() if k not in others}, result
    if start["driver"] is not None:
        for r in (start, end):
            assert r["driver"]["Program"] == r["held"]["Program"], result
            assert r["driver"]["VertexArray"] == r["held"]["VertexArray"], result
        # the end render has the same outputs (depth or not) as the warm-up's last
        for kind in ("Texture", "Buffer", "Framebuffer"):
            assert start["driver"][kind] == end["driver"][kind], result
        held_textures = sum(v for k, v in end["held"].items() if k.startswith("Texture"))
        assert end["driver"]["Texture"] == held_textures, result


def test_two_renderers_in_one_process(renderer):
    """A second Renderer (e.g. the CLI's, called from a test or a notebook)
    makes its own context current, and releasing it leaves none current.
    The first must still render the same image and delete only its own
    objects.  (Before the fix the first renderer's next call hit a released
    context: GL_INVALID_OPERATION, or a segfault in the test suite.)"""
    import numpy as np

    import glvol
    from glvol.camera import Camera

    from .hard_cases import homogeneous

    scene = homogeneous(0.3, Camera(eye=(10.0, 8.0, 40.0)))
    before = renderer.render(scene)
    other = glvol.Renderer(renderer.backend)
    try:
        np.testing.assert_array_equal(other.render(scene), before)
        np.testing.assert_array_equal(renderer.render(scene), before)  # first, while the other is current
        third = glvol.Renderer(renderer.backend)
        third.release()  # releases while `other` was current: must not delete other's textures
        np.testing.assert_array_equal(other.render(scene), before)
    finally:
        other.release()
    np.testing.assert_array_equal(renderer.render(scene), before)
    assert renderer.gl_error() == "GL_NO_ERROR"
