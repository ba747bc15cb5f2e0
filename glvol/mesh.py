"""Opaque triangle meshes (``[[mesh]]``): PLY/OBJ files read with trimesh.

trimesh is the optional ``mesh`` extra (``pip install 'glvol[mesh]'``);
scenes without meshes never import it.  Vertices are world units after the
entry's ``transform``.
"""

from __future__ import annotations

import numpy as np

from .errors import GlvolError, SceneError
from .scene import MeshSpec


def load_mesh(spec: MeshSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64 world units, faces (m, 3) int32)`` of one ``[[mesh]]``."""
    try:
        import trimesh
    except ImportError:
        raise GlvolError(
            f"[[mesh]] {spec.path}: reading meshes needs the 'mesh' extra (pip install 'glvol[mesh]')"
        ) from None
    try:
        mesh = trimesh.load(str(spec.path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise SceneError(f"[[mesh]] {spec.path}: cannot read mesh ({exc})") from None
    vertices = np.asarray(getattr(mesh, "vertices", ()), dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(mesh, "faces", ()), dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise SceneError(f"[[mesh]] {spec.path}: no triangles in the file")
    if not np.all(np.isfinite(vertices)):
        raise SceneError(f"[[mesh]] {spec.path}: non-finite vertex coordinates")
    m = np.asarray(spec.transform, dtype=np.float64)
    world = vertices @ m[:3, :3].T + m[:3, 3]
    return world, faces.astype(np.int32)
