"""Hostile mesh files and transforms (issue 12): a face index beyond the
vertex count, a truncated PLY, extreme transforms.  Each is refused at scene
load with one line naming the scene file, the mesh and what was expected."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest

from glvol import cli
from glvol.errors import SceneError
from glvol.mesh import load_mesh
from glvol.scene import MeshSpec, Scene

from .helpers import require_module

trimesh = require_module("trimesh")

SCENE = """[volume]
synthetic = "sphere"
size = 8
[transfer]
points = [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 0.5]]
[render]
width = 8
height = 8
[camera]
eye = [0, 0, 40]
[[mesh]]
path = "m.ply"
"""

HEADER = ("ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
          "element face {nf}\nproperty list uchar int vertex_indices\nend_header\n")
TRIANGLE = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)]


def _binary_ply(path: Path, vertices, faces, nv=None, nf=None) -> Path:
    body = b"".join(struct.pack("<3f", *v) for v in vertices)
    body += b"".join(struct.pack("<B3i", 3, *f) for f in faces)
    head = HEADER.format(fmt="binary_little_endian", nv=len(vertices) if nv is None else nv,
                         nf=len(faces) if nf is None else nf)
    path.write_bytes(head.encode() + body)
    return path


def _ascii_ply(path: Path, vertices, faces, nv=None, nf=None) -> Path:
    lines = [" ".join(map(str, v)) for v in vertices] + ["3 " + " ".join(map(str, f)) for f in faces]
    head = HEADER.format(fmt="ascii", nv=len(vertices) if nv is None else nv, nf=len(faces) if nf is None else nf)
    path.write_text(head + "\n".join(lines) + "\n")
    return path


def _load_error(tmp_path: Path, capsys) -> str:
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE)
    with pytest.raises(SceneError) as info:
        Scene.load(scene)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{scene}: [[mesh]] {tmp_path / 'm.ply'}: "), message
    code = cli.main(["render", str(scene), "-o", str(tmp_path / "o.exr"), "--reference"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err and str(scene) in err, err
    assert not (tmp_path / "o.exr").exists()
    return message


@pytest.mark.parametrize("writer", [_binary_ply, _ascii_ply])
def test_control_triangle_loads(tmp_path, writer):
    writer(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2)])
    vertices, faces = load_mesh(MeshSpec(tmp_path / "m.ply"))
    np.testing.assert_array_equal(vertices, TRIANGLE)
    assert faces.tolist() == [[0, 1, 2]]


@pytest.mark.parametrize("writer", [_binary_ply, _ascii_ply])
@pytest.mark.parametrize("index", [3, 1_000_000, -1])
def test_face_index_beyond_the_vertices_is_refused(tmp_path, capsys, writer, index):
    writer(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2), (0, index, 2)])
    message = _load_error(tmp_path, capsys)
    assert f"face 1 uses vertex index {index}, but the file has 3 vertices (valid 0..2)" in message


def test_truncated_binary_ply_says_what_was_expected(tmp_path, capsys):
    path = _binary_ply(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2)] * 4)
    data = path.read_bytes()
    path.write_bytes(data[:-20])
    message = _load_error(tmp_path, capsys)
    assert "truncated PLY: the header declares 3 vertices and 4 faces (at least 88 bytes of " \
           "binary_little_endian data), the file has 68" in message


def test_truncated_ascii_ply_says_what_was_expected(tmp_path, capsys):
    _ascii_ply(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2)], nf=5)  # 1 face written of 5 declared
    message = _load_error(tmp_path, capsys)
    assert "truncated PLY: the header declares 3 vertices and 5 faces (8 lines of data), the file has 4" in message


def test_ply_with_no_faces_says_no_triangles(tmp_path, capsys):
    _binary_ply(tmp_path / "m.ply", TRIANGLE, [])
    assert "no triangles in the file" in _load_error(tmp_path, capsys)


def test_ply_header_declaring_billions_is_refused_before_reading(tmp_path, capsys):
    _binary_ply(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2)], nv=4_000_000_000_000)
    assert "declares 4000000000000 vertices" in _load_error(tmp_path, capsys)


def test_obj_face_index_beyond_the_vertices_is_refused(tmp_path):
    (tmp_path / "m.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n")
    try:
        load_mesh(MeshSpec(tmp_path / "m.obj"))
    except SceneError as exc:  # trimesh may drop the face or keep it: if kept, glvol must refuse it
        assert "m.obj" in str(exc) and "\n" not in str(exc)
    else:
        _, faces = load_mesh(MeshSpec(tmp_path / "m.obj"))
        assert faces.max() < 3


# ------------------------------------------------------------------ transforms


def _scaled(s: float) -> tuple[tuple[float, ...], ...]:
    return ((s, 0.0, 0.0, 0.0), (0.0, s, 0.0, 0.0), (0.0, 0.0, s, 0.0), (0.0, 0.0, 0.0, 1.0))


@pytest.mark.parametrize("scale", [1e-5, 1e-12, 1e12])
def test_uniform_tiny_and_huge_scales_are_not_singular(tmp_path, scale):
    """|det| = s^3 is no test of singularity: 1e-5 (det 1e-15) was refused as singular."""
    _binary_ply(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2)])
    vertices, _ = load_mesh(MeshSpec(tmp_path / "m.ply", transform=_scaled(scale)))
    np.testing.assert_allclose(vertices, np.array(TRIANGLE) * scale)


def test_nearly_flat_transform_is_refused():
    flat = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1e-9, 0.0), (0.0, 0.0, 0.0, 1.0))
    with pytest.raises(SceneError, match=r"singular or nearly so \(singular values 1 \.\. 1e-09"):
        MeshSpec(Path("m.ply"), transform=flat)


@pytest.mark.parametrize("scale", [1e19, 1e38])
def test_transform_that_overflows_float32_is_refused(tmp_path, scale):
    _binary_ply(tmp_path / "m.ply", TRIANGLE, [(0, 1, 2)])
    with pytest.raises(SceneError, match=r"vertices after the transform reach .* the limit is 1e\+18"):
        load_mesh(MeshSpec(tmp_path / "m.ply", transform=_scaled(scale)))
