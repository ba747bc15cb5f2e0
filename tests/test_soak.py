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


def test_each_image_is_its_own_array_though_reads_share_one_staging_buffer(renderer):
    """The target reads every output through one staging buffer (gpu/targets.py): an image
    returned earlier must not change when later frames, of other scenes, outputs and sizes,
    are read through it, and a new size drops the buffer for one of its own."""
    import numpy as np

    from .helpers import blob_scene

    first = blob_scene(16, 24)
    image = renderer.render(first)
    kept = image.copy()
    staging = renderer.target.staging
    assert staging is not None and len(staging) == 24 * 24 * 16
    other = renderer.render_outputs(blob_scene(16, 24).with_render(mode="mip"), aov=("steps",))
    assert renderer.target.staging is staging and not np.array_equal(other.color, kept)
    np.testing.assert_array_equal(image, kept)
    assert other.steps.max() > 0 and np.all(other.color[..., 3] <= 1.0)
    smaller = renderer.render(first.with_render(width=12, height=10))
    assert renderer.target.staging is not staging and len(renderer.target.staging) == 12 * 10 * 16
    np.testing.assert_array_equal(image, kept)
    np.testing.assert_array_equal(renderer.render(first), kept)
    assert smaller.shape == (10, 12, 4)


def _rss() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


# 1000 renders of 8x8..14x14 images of an 8^3 volume: each allocates a few kB;
# a per-render leak of one such image would add > 1 MB.  Measured growth
# after the 200-render warm-up: see the assertion message (a few 100 kB of
# allocator noise).
SOAK_RENDERS = 1000
SOAK_WARMUP = 200
SOAK_RSS_BOUND = 4 * 2**20


def test_1000_renders_changing_camera_tf_mesh_transform_and_size_keep_memory_flat(renderer, tmp_path):
    """RSS and the GL objects the renderer holds stay flat (issue 12)."""
    import dataclasses

    import numpy as np

    import glvol
    from glvol.camera import Camera
    from glvol.scene import MeshSpec, RenderSettings, Scene
    from glvol.transfer import TransferFunction

    from .test_effects_gpu import _trimesh

    sphere = _trimesh().creation.icosphere(subdivisions=1, radius=1.5)
    sphere.export(tmp_path / "sphere.ply")
    mesh = MeshSpec(tmp_path / "sphere.ply", color=(0.2, 0.8, 0.4))
    volume = glvol.Volume(glvol.synthetic.blobs(8))
    sizes = [(8, 8), (10, 12), (14, 9), (12, 14)]  # a new size (new targets) every render

    def scene(k: int) -> Scene:
        angle = 0.05 * k
        tf = TransferFunction(((0.0, 0, 0, 0, 0), (0.4 + 0.2 * (k % 7) / 7, 1, 0.6, 0.2, 0.3), (1.0, 1, 1, 1, 0.8)))
        t = ((1, 0, 0, np.sin(angle)), (0, 1, 0, 0), (0, 0, 1, np.cos(angle)), (0, 0, 0, 1))
        w, h = sizes[k % len(sizes)]
        return Scene(volume=volume, transfer=tf, camera=Camera(eye=(20 * np.sin(angle), 5, 20 * np.cos(angle))),
                     meshes=(dataclasses.replace(mesh, transform=t),),
                     render=RenderSettings(width=w, height=h, step=1.0, skipping="none"))

    def held() -> dict[str, int]:
        counts: dict[str, int] = {}
        for obj in renderer.gl_objects():
            counts[type(obj).__name__] = counts.get(type(obj).__name__, 0) + 1
        return counts

    for k in range(SOAK_WARMUP):
        renderer.render(scene(k))
    rss, objects = _rss(), held()
    for k in range(SOAK_WARMUP, SOAK_RENDERS):
        assert np.isfinite(renderer.render(scene(k))).all()
    growth = _rss() - rss
    assert held() == objects
    print(f"soak: RSS grew {growth} bytes over {SOAK_RENDERS - SOAK_WARMUP} renders")
    assert growth < SOAK_RSS_BOUND, f"RSS grew {growth} bytes over {SOAK_RENDERS - SOAK_WARMUP} renders"
    assert renderer.gl_error() == "GL_NO_ERROR"
