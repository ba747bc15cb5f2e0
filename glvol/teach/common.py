"""Shared by the teaching figures: the built-in scenes, matplotlib, display and saving.

Every figure is computed with the renderer's public API and the reference
integrator (:mod:`glvol.reference`); this module only frames and draws.
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GlvolError
from ..image_files import linear_to_srgb
from ..scene import Scene, scene_from_dict

# Built-in scenes, as scene files (glvol teach NAME without SCENE uses the figure's).
SCENES: dict[str, str] = {
    "blobs": """
[volume]
synthetic = "blobs"
size = 64
[transfer]
points = [[0.0, 0, 0, 0, 0], [0.25, 0.1, 0.3, 0.9, 0.03], [0.5, 0.2, 0.7, 1.0, 0.3],
          [0.75, 1.0, 0.6, 0.2, 0.8], [1.0, 1.0, 1.0, 0.9, 0.95]]
[render]
width = 256
height = 256
step = 0.5
termination = 0.99
[camera]
view = "anterior"
azimuth = 30.0
elevation = 20.0
zoom = 1.3
""",
    "shell": """
# a thin shell: the sphere's signed distance (voxels) through a TF spike at 8
[volume]
synthetic = "sphere"
size = 64
[transfer]
points = [[-8.0, 0, 0, 0, 0], [7.0, 1.0, 0.5, 0.1, 0.0], [8.0, 1.0, 0.8, 0.3, 0.9],
          [9.0, 0.2, 0.4, 1.0, 0.0], [24.0, 0, 0, 0, 0]]
[render]
width = 256
height = 256
step = 4.0
[camera]
view = "anterior"
azimuth = 20.0
elevation = 15.0
zoom = 1.8
""",
    "marschner-lobb": """
# the Marschner-Lobb test signal, iso 0.5, at a coarse step where refinement matters
[volume]
synthetic = "marschner_lobb"
size = 41
[render]
mode = "iso"
width = 256
height = 256
step = 2.0
refine = 4
[[iso]]
value = 0.5
color = [0.9, 0.8, 0.6]
[camera]
view = "anterior"
azimuth = 30.0
elevation = 35.0
zoom = 1.2
""",
    "sparse": """
[volume]
synthetic = "scattered"
size = 128
[transfer]
points = [[0.00, 0.0, 0.0, 0.0, 0.0], [0.20, 0.2, 0.5, 1.0, 0.0], [0.45, 1.0, 0.6, 0.2, 0.4],
          [1.00, 1.0, 1.0, 1.0, 0.9]]
[render]
width = 256
height = 256
step = 0.5
[camera]
view = "anterior"
azimuth = 30.0
elevation = 20.0
zoom = 1.3
""",
}
# the blobs seen whole: the same scene without the zoom
SCENES["blobs-whole"] = SCENES["blobs"].replace("zoom = 1.3", "zoom = 1.0")
# two media (glvol teach mixing; docs/volumes.md): a red and a blue blob field, overlapping
SCENES["two-media"] = """
[[volume]]
synthetic = "blobs"
size = 48
transform = [[1, 0, 0, -10], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
[volume.transfer]
points = [[0.0, 0, 0, 0, 0], [0.3, 1.0, 0.15, 0.05, 0.0], [1.0, 1.0, 0.3, 0.1, 0.35]]
[[volume]]
synthetic = "blobs"
size = 48
transform = [[0, -1, 0, 10], [1, 0, 0, 0], [0, 0, 1, 4], [0, 0, 0, 1]]
[volume.transfer]
points = [[0.0, 0, 0, 0, 0], [0.3, 0.05, 0.3, 1.0, 0.0], [1.0, 0.1, 0.5, 1.0, 0.35]]
[render]
width = 256
height = 256
step = 0.5
termination = 1.0
[camera]
view = "anterior"
elevation = 20.0
zoom = 1.2
"""


SHEET_SIZE = 32


def sheet_scene() -> Scene:
    """A sheet one voxel thick (value 1 in slice z = 16 of a 32^3 zero volume), iso 0.5 at base step 4."""
    data = np.zeros((SHEET_SIZE,) * 3, np.float32)
    data[SHEET_SIZE // 2] = 1.0
    doc = tomllib.loads("""
[volume]
synthetic = "sphere"
size = 32
[render]
mode = "iso"
width = 256
height = 256
step = 4.0
refine = 8
[[iso]]
value = 0.5
color = [1.0, 0.6, 0.3]
[camera]
view = "anterior"
azimuth = 25.0
elevation = 35.0
""")
    scene = scene_from_dict(doc)  # the sphere only frames the camera: the box is the same
    from ..volume import Volume

    return scene.replace(volume=Volume(data, name="thin sheet"), source=None)


LAYERS_SIZE = 128
# (y index, inner radius, outer radius) in voxels: a disc at the back, a ring, a small disc in front
LAYERS = ((12, 0.0, 56.0), (60, 20.0, 44.0), (108, 0.0, 24.0))


def layers_scene() -> Scene:
    """Three thin layers (value 1 in one y slice each, in the middle of a brick) of a 128^3 zero
    volume, across the anterior view: much empty space between structures along every ray."""
    n = LAYERS_SIZE
    c = np.arange(n) - 0.5 * n + 0.5
    r = np.hypot(c[:, None], c[None, :])  # over (z, x)
    data = np.zeros((n,) * 3, np.float32)
    for y, inner, outer in LAYERS:
        data[:, y, :] = ((r >= inner) & (r <= outer)).astype(np.float32)
    doc = tomllib.loads("""
[volume]
synthetic = "sphere"
size = 128
[transfer]
points = [[0.0, 0, 0, 0, 0], [0.2, 0.2, 0.4, 1.0, 0.0], [1.0, 1.0, 0.55, 0.15, 0.35]]
[render]
width = 256
height = 256
step = 0.5
[camera]
view = "anterior"
azimuth = 15.0
elevation = 10.0
""")
    scene = scene_from_dict(doc)  # the sphere only frames the camera: the box is the same
    from ..volume import Volume

    return scene.replace(volume=Volume(data, name="three layers"), source=None)


# built in code, not as a scene file (a volume no synthetic name makes)
BUILT: dict[str, Any] = {"sheet": sheet_scene, "layers": layers_scene}


def builtin_names() -> tuple[str, ...]:
    return (*SCENES, *BUILT)


def builtin_scene(name: str) -> Scene:
    """One of :data:`SCENES` (read as a scene file is) or :data:`BUILT`."""
    if name in BUILT:
        return BUILT[name]()
    if name not in SCENES:
        raise GlvolError(f"teach: no built-in scene {name!r} (built-in: {', '.join(builtin_names())})")
    return scene_from_dict(tomllib.loads(SCENES[name]))


def sized(scene: Scene, size: int | None) -> Scene:
    """``scene`` with its longer image side ``size`` pixels (the aspect kept); None keeps it."""
    if size is None:
        return scene
    if not 4 <= size <= 4096:
        raise GlvolError(f"teach --size: expected 4..4096 pixels, got {size}")
    w, h = scene.render.width, scene.render.height
    if w >= h:
        return scene.with_render(width=size, height=max(1, round(size * h / w)))
    return scene.with_render(width=max(1, round(size * w / h)), height=size)


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, or a one-line error naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise GlvolError("glvol teach needs matplotlib: pip install 'glvol[plot]'") from None
    return plt


def display(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied linear RGBA over black, sRGB-encoded: what ``glvol render`` shows."""
    return linear_to_srgb(np.asarray(rgba, dtype=np.float64)[..., :3])


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root-mean-square difference over every pixel and RGBA channel."""
    return float(np.sqrt(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)))


def check_output(path: Path) -> None:
    if path.suffix.lower() != ".png":
        raise GlvolError(f"{path}: a teaching figure is written as .png")
    if not path.parent.is_dir():
        raise GlvolError(f"{path}: the folder {path.parent} does not exist")


def save_figure(figure: Any, path: Path, dpi: int = 110) -> Path:
    """Write ``figure`` to ``path`` (PNG) through a temporary file renamed when complete."""
    check_output(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        figure.savefig(tmp, dpi=dpi)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        pyplot().close(figure)
    return path


def volume_box_axes(ax3: Any, scene: Scene) -> np.ndarray:
    """Draw the volume's box edges on a 3-D axes, set equal world limits and labels; returns the half extent."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    half = 0.5 * np.asarray(scene.volume.extent)
    corners = np.array([[(i & 1) * 2 - 1, (i >> 1 & 1) * 2 - 1, (i >> 2 & 1) * 2 - 1] for i in range(8)]) * half
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    ax3.add_collection3d(Line3DCollection([corners[[i, j]] for i, j in edges], colors="k", linewidths=0.8))
    for setter, h in zip((ax3.set_xlim, ax3.set_ylim, ax3.set_zlim), half, strict=True):
        setter(-h, h)
    ax3.set_box_aspect(tuple(half))
    ax3.set_xlabel("x (world)")
    ax3.set_ylabel("y (world)")
    ax3.set_zlabel("z (world)")
    return half


def samples_taken_panel(ax: Any, sample_t: np.ndarray, valid: np.ndarray, marched: np.ndarray, kind: str) -> None:
    """The samples ``none`` takes (piece midpoints ``sample_t``, world units) above those ``kind`` marches."""
    ax.eventplot([sample_t[valid], sample_t[marched]], lineoffsets=[1, 0], linelengths=0.7,
                 colors=["0.55", "k"], linewidths=0.6)
    ax.set_yticks([1, 0])
    ax.set_yticklabels([f"none: {int(valid.sum())}", f"{kind}: {int(marched.sum())}"])
    ax.set_ylim(-0.6, 1.6)
    ax.set_title("samples taken (piece midpoints)")
