"""Both headless backends, the CLI's outputs, and resource ownership."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol import cli, io

from .helpers import TOLERANCE, blob_scene, missing

pytestmark = pytest.mark.gl

ROOT = Path(__file__).resolve().parent.parent


_BACKEND_SCRIPT = """
import sys, numpy as np, glvol
from tests.helpers import blob_scene
scene = blob_scene(termination=1.0)
with glvol.Renderer(sys.argv[1]) as r:
    image = r.render(scene)
    renderer = r.ctx.info["GL_RENDERER"]
    error = r.gl_error()
np.save(sys.argv[2], image)
print(renderer, "|", error)
"""


def _render_in_subprocess(backend: str, tmp_path: Path) -> np.ndarray:
    """Each backend in its own process: EGL and OSMesa cannot share one (see context.py)."""
    out = tmp_path / f"{backend}.npy"
    result = subprocess.run(
        [sys.executable, "-c", _BACKEND_SCRIPT, backend, str(out)], cwd=ROOT, capture_output=True, text=True
    )
    if result.returncode != 0:
        message = result.stderr.strip().splitlines()[-1] if result.stderr.strip() else "no output"
        if "ContextError" in result.stderr:
            missing(f"no {backend} context: {message}")
        pytest.fail(f"{backend} render failed: {message}")
    assert result.stdout.strip().endswith("| GL_NO_ERROR"), result.stdout
    return np.load(out)


@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_every_backend_renders_the_reference_image(backend, tmp_path):
    image = _render_in_subprocess(backend, tmp_path)
    ref = glvol.reference.render(blob_scene(termination=1.0))
    assert np.max(np.abs(image - ref)) <= TOLERANCE["same_step"]


def test_egl_and_osmesa_cannot_be_mixed_in_one_process(renderer):
    """The session uses EGL; asking for OSMesa now is a clear error, not a crash."""
    with pytest.raises(glvol.ContextError, match="cannot be mixed"):
        glvol.Renderer("osmesa")


def test_unknown_backend_is_a_clear_error():
    with pytest.raises(glvol.ContextError, match="backend"):
        glvol.Renderer("vulkan")


def test_renderer_release_is_idempotent_and_borrowed_contexts_survive():
    with glvol.create_context("egl") as owned:
        r = glvol.Renderer(ctx=owned.ctx)
        r.render(blob_scene(image=8))
        r.release()
        r.release()
        assert owned.ctx.error == "GL_NO_ERROR"  # the context is still alive
        with pytest.raises(glvol.GlvolError, match="after release"):
            r.render(blob_scene(image=8))
        with pytest.raises(glvol.GlvolError, match="after release"):
            r.prepare_skipping(blob_scene(image=8).with_render(skipping="segments"))


def test_cli_writes_png_exr_and_depth(tmp_path):
    scene_path = tmp_path / "scene.toml"
    scene_path.write_text(
        '[volume]\nsynthetic = "blobs"\nsize = 24\n'
        "[transfer]\npoints = [[0.0, 0, 0, 0, 0], [0.5, 1, 0.5, 0.2, 0.3], [1.0, 1, 1, 1, 0.8]]\n"
        "[render]\nwidth = 32\nheight = 24\ntermination = 1.0\n"
        "[camera]\neye = [20, 10, 50]\n"
    )
    exr, png, depth, steps = (tmp_path / n for n in ("o.exr", "o.png", "d.exr", "s.exr"))
    assert cli.main(["render", str(scene_path), "-o", str(exr), "--depth", str(depth), "--aov", f"steps={steps}"]) == 0
    assert cli.main(["render", str(scene_path), "-o", str(png)]) == 0
    scene = glvol.Scene.load(scene_path)
    ref, ref_depth = glvol.reference.render(scene, depth=True)
    np.testing.assert_allclose(io.read_image(exr), ref, atol=TOLERANCE["same_step"])
    z = io.read_image(depth)[..., 0]
    finite = np.isfinite(ref_depth)
    assert np.array_equal(np.isfinite(z), finite)
    np.testing.assert_allclose(z[finite], ref_depth[finite], atol=TOLERANCE["depth"] * 50)
    # PNG: the EXR's pixels un-premultiplied, sRGB-encoded, 8 bits
    png_pixels = io.read_image(png)
    np.testing.assert_array_equal(np.round(png_pixels * 255), io.to_png_pixels(io.read_image(exr)))
    ref_steps = glvol.reference.render_outputs(scene).steps
    assert np.array_equal(io.read_image(steps)[..., 0], ref_steps)
    # no temporary files left behind
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.exr", "o.exr", "o.png", "s.exr", "scene.toml"]


def test_png_encoding_is_srgb_with_straight_alpha():
    rgba = np.array([[[0.25, 0.1, 0.0, 0.5], [0.0, 0.0, 0.0, 0.0]]], np.float32)
    pixels = io.to_png_pixels(rgba)
    # straight colour 0.5 -> sRGB 0.7354 -> 188; 0.2 -> 0.4845 -> 124
    assert pixels[0, 0].tolist() == [188, 124, 0, 128]
    assert pixels[0, 1].tolist() == [0, 0, 0, 0]


def test_print_shader_shows_the_features_render_uses(capsys, renderer):
    """--print-shader and render() take their features from one function: the
    skipping kind "auto" resolves to is the one shown (issue 13)."""
    scene_file = ROOT / "examples" / "demo.toml"
    assert cli.main(["render", str(scene_file), "--print-shader"]) == 0
    out = capsys.readouterr().out
    assert "#define MODE 0" in out and "#version 450" in out
    # at the scene's own size: "auto" weighs its first frame against the brick ranges
    # (glvol.first_frame), and a thumbnail of it would take "none"
    scene = glvol.Scene.load(scene_file)
    features = renderer.features_for(scene)  # what render() compiles (Renderer.render_outputs)
    assert scene.render.skipping == "auto" and features.skipping != "none"
    assert out.splitlines()[0] == f"// features: {features.summary()}"


def test_console_script_runs_without_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "glvol.cli", "render", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "x.png")],
        capture_output=True, text=True,
    )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr


def test_alternating_outputs_reuse_their_render_targets(renderer):
    """Depth on, off, on: the second round creates no GL object."""
    scene = blob_scene(image=16)
    renderer.render(scene)
    renderer.render(scene, depth=True)
    before = {id(o) for o in renderer.gl_objects()}
    for _ in range(3):
        renderer.render(scene)
        renderer.render(scene, depth=True)
    assert {id(o) for o in renderer.gl_objects()} == before


def test_written_images_get_the_usual_file_mode(tmp_path):
    """Outputs are written to a temporary file (mode 0600) and renamed; the result gets 0666 & ~umask."""
    mask = os.umask(0o022)
    try:
        io.write_image(tmp_path / "x.png", np.zeros((2, 2, 4), np.float32))
    finally:
        os.umask(mask)
    assert (tmp_path / "x.png").stat().st_mode & 0o777 == 0o644
