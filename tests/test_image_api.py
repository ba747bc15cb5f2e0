"""glvol.save_image and notebook display (issue 14, item 4): PNG bytes decode to the CLI's pixels."""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import io

from .helpers import blob_scene


def _decode(tmp_path, data: bytes) -> np.ndarray:
    (tmp_path / "d.png").write_bytes(data)
    return np.round(io.read_image(tmp_path / "d.png") * 255.0).astype(np.uint8)  # OpenImageIO decodes


def test_repr_png_is_a_valid_png_of_the_render(tmp_path, renderer):
    rgba = renderer.render(blob_scene(16, 20))
    shown = glvol.show(rgba)
    data = shown._repr_png_()
    assert data.startswith(b"\x89PNG\r\n\x1a\n")
    np.testing.assert_array_equal(_decode(tmp_path, data), io.to_png_pixels(rgba))
    out = renderer.render_outputs(blob_scene(16, 20))
    np.testing.assert_array_equal(_decode(tmp_path, glvol.show(out)._repr_png_()), io.to_png_pixels(out.color))
    # a RenderOutput displays and saves itself
    np.testing.assert_array_equal(_decode(tmp_path, out._repr_png_()), io.to_png_pixels(out.color))
    written = out.save(tmp_path / "out.png")
    np.testing.assert_array_equal(np.round(io.read_image(written) * 255).astype(np.uint8), io.to_png_pixels(out.color))


def test_save_image_writes_what_the_cli_writes(tmp_path):
    rgba = np.zeros((3, 5, 4), np.float32)
    rgba[1, 2] = (0.25, 0.5, 0.125, 0.5)
    path = glvol.save_image(tmp_path / "a.png", rgba)
    np.testing.assert_array_equal(np.round(io.read_image(path) * 255).astype(np.uint8), io.to_png_pixels(rgba))
    glvol.Image(rgba).save(tmp_path / "a.exr")
    np.testing.assert_allclose(io.read_image(tmp_path / "a.exr"), rgba)
    with pytest.raises(glvol.GlvolError, match="expected \\(H, W, 4\\)"):
        glvol.save_image(tmp_path / "b.png", np.zeros((3, 5)))
    with pytest.raises(glvol.GlvolError, match="must end in .png or .exr"):
        glvol.save_image(tmp_path / "b.jpg", rgba)
