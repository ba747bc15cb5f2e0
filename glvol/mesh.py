"""Opaque triangle meshes (``[[mesh]]``): PLY/OBJ files read with trimesh.

trimesh is the optional ``mesh`` extra (``pip install 'glvol[mesh]'``);
scenes without meshes never import it.  Vertices are world units after the
entry's ``transform``.  A PLY header is read first: the element counts it
declares are checked against memory and the file's size before trimesh
reads the body, so a truncated file says what was expected.  Every face
index must name a vertex, and every world vertex must lie within
:data:`glvol.constants.WORLD_LIMIT` (float32 lengths stay finite).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .constants import WORLD_LIMIT
from .errors import GlvolError, SceneError

if TYPE_CHECKING:  # the scene validates meshes by loading them: no runtime import back up
    from .scene import MeshSpec

_PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2, "uint16": 2,
    "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8,
}
MAX_PLY_HEADER = 1 << 16


def _ply_counts(path: Path) -> tuple[str, dict[str, int], int, int] | None:
    """``(format, {element: count}, minimum body bytes, header bytes)`` of a PLY file, or None if not PLY.

    The minimum assumes triangles (a list of 3 indices per face) for binary
    files and one line per element for ASCII files.
    """
    where = f"[[mesh]] {path}"
    with open(path, "rb") as fh:
        head = fh.read(MAX_PLY_HEADER)
    if not head.startswith(b"ply"):
        return None
    end = head.find(b"end_header")
    if end < 0:
        raise SceneError(f"{where}: PLY header has no end_header in its first {MAX_PLY_HEADER} bytes")
    header_bytes = head.index(b"\n", end) + 1 if b"\n" in head[end:] else len(head)
    fmt = ""
    counts: dict[str, int] = {}
    sizes: dict[str, int] = {}
    current = None
    for raw in head[:end].decode("ascii", "replace").splitlines():
        words = raw.split()
        if not words:
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise SceneError(f"{where}: PLY element {words[1]} count {words[2]!r} is not an integer") from None
            if count < 0:
                raise SceneError(f"{where}: PLY element {words[1]} count {count}: expected >= 0")
            current = words[1]
            counts[current] = count
            sizes[current] = 0
        elif words[0] == "property" and current is not None:
            if len(words) >= 5 and words[1] == "list":
                sizes[current] += _PLY_SIZES.get(words[2], 1) + 3 * _PLY_SIZES.get(words[3], 1)
            elif len(words) >= 3:
                sizes[current] += _PLY_SIZES.get(words[1], 1)
    if fmt == "ascii":
        minimum = sum(counts.values())  # lines
    else:
        minimum = sum(counts[name] * sizes[name] for name in counts)
    return fmt, counts, minimum, header_bytes


def _check_ply(path: Path) -> dict[str, int]:
    parsed = _ply_counts(path)
    if parsed is None:
        return {}
    fmt, counts, minimum, header_bytes = parsed
    where = f"[[mesh]] {path}"
    declared = f"{counts.get('vertex', 0)} vertices and {counts.get('face', 0)} faces"
    from .formats.checks import available_memory

    if minimum * 8 > available_memory() // 2:  # float64/int64 copies of the body
        raise SceneError(f"{where}: PLY header declares {declared}, more than this machine's memory holds")
    size = os.path.getsize(path) - header_bytes
    if fmt == "ascii":
        with open(path, "rb") as fh:
            fh.seek(header_bytes)
            lines = sum(1 for line in fh if line.strip())
        if lines < minimum:
            raise SceneError(f"{where}: truncated PLY: the header declares {declared} "
                             f"({minimum} lines of data), the file has {lines}")
    elif size < minimum:
        raise SceneError(f"{where}: truncated PLY: the header declares {declared} "
                         f"(at least {minimum} bytes of {fmt} data), the file has {size}")
    return counts


def load_mesh(spec: MeshSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64 world units, faces (m, 3) int32)`` of one ``[[mesh]]``."""
    where = f"[[mesh]] {spec.path}"
    try:
        import trimesh
    except ImportError:
        raise GlvolError(f"{where}: reading meshes needs the 'mesh' extra (pip install 'glvol[mesh]')") from None
    counts = _check_ply(Path(spec.path))
    try:
        mesh = trimesh.load(str(spec.path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise SceneError(f"{where}: cannot read mesh ({' '.join(str(exc).split())})") from None
    vertices = np.asarray(getattr(mesh, "vertices", ()), dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(getattr(mesh, "faces", ()), dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise SceneError(f"{where}: no triangles in the file")
    if "vertex" in counts and len(vertices) != counts["vertex"]:
        raise SceneError(f"{where}: the PLY header declares {counts['vertex']} vertices, read {len(vertices)}")
    bad = (faces < 0) | (faces >= len(vertices))
    if bad.any():
        face = int(np.argwhere(bad)[0][0])
        index = int(faces[face][bad[face]][0])
        raise SceneError(
            f"{where}: face {face} uses vertex index {index}, but the file has {len(vertices)} vertices "
            f"(valid 0..{len(vertices) - 1})"
        )
    if not np.all(np.isfinite(vertices)):
        raise SceneError(f"{where}: non-finite vertex coordinates")
    m = np.asarray(spec.transform, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        world = vertices @ m[:3, :3].T + m[:3, 3]
    reach = float(np.max(np.abs(world))) if world.size else 0.0
    if not reach <= WORLD_LIMIT:
        raise SceneError(
            f"{where}: vertices after the transform reach {reach:.3g} world units; the limit is {WORLD_LIMIT:g} "
            "(float32 lengths of world vectors must stay finite)"
        )
    return world, faces.astype(np.int32)
