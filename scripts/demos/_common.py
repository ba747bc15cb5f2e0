"""Shared by the numbered demos: flags, the demo scene, output, ``--view``.

Uses only glvol's public API.  The demo volume is Debian's mricron-data
MRI head (``ch2.nii.gz``, 181 x 217 x 181, 1 mm) when it is installed and
``--data head`` (the default) is asked for, otherwise a synthetic volume.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import glvol
from glvol import io, presets
from glvol.scene import VolumeSource

HEAD = Path("/usr/share/mricron/templates/ch2.nii.gz")


def parser(doc: str, *, image: int = 256, data: str = "head") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("demo-out"), help="output folder (created)")
    p.add_argument("--image", type=int, default=image, help="image width and height in pixels")
    p.add_argument("--data", default=data, choices=("head", "blobs", "sphere", "marschner_lobb"),
                   help="volume: the mricron MRI head (if installed) or a synthetic one")
    p.add_argument("--size", type=int, default=64, help="synthetic volume size (voxels per side)")
    p.add_argument("--view", action="store_true", help="open the viewer on the demo's scene afterwards")
    return p


def demo_scene(args: argparse.Namespace, **render: object) -> tuple[glvol.Scene, str]:
    """The demo's scene (volume, TF, framing camera, ``render`` settings) and the volume's name."""
    volume, tf, name, source = volume_and_tf(args)
    settings = glvol.RenderSettings(width=args.image, height=args.image, **render)  # type: ignore[arg-type]
    scene = glvol.Scene(volume=volume, transfer=tf, render=settings, camera=camera_for(volume), source=source)
    return scene, name


def volume_and_tf(args: argparse.Namespace) -> tuple[glvol.Volume, glvol.TransferFunction, str, VolumeSource]:
    """The demo volume, a transfer function for it, its name and its source (for saving)."""
    if args.data == "head" and HEAD.is_file():
        data, spacing = io.read_volume(HEAD)
        volume = glvol.Volume(data, spacing, name="ch2 MRI head")
        return volume, presets.preset("mri-head", volume), "ch2 MRI head", VolumeSource(path=HEAD)
    name = "blobs" if args.data == "head" else args.data
    volume = glvol.Volume(glvol.synthetic.make(name, args.size), name=name)
    source = VolumeSource(synthetic=name, size=args.size)
    if name == "sphere":
        tf = glvol.TransferFunction(((-2.0, 0, 0, 0, 0), (0.0, 1.0, 0.8, 0.6, 0.3), (args.size, 1, 1, 1, 0.3)))
    else:
        tf = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.2, 0.1, 0.2, 0.8, 0.0), (0.45, 0.2, 0.6, 1.0, 0.08),
                                     (0.7, 1.0, 0.7, 0.2, 0.25), (1.0, 1.0, 1.0, 1.0, 0.6)))
    return volume, tf, f"synthetic {name} {args.size}^3", source


def camera_for(volume: glvol.Volume, *, azimuth: float = 30.0, elevation: float = 10.0,
               fov: float = 30.0) -> glvol.Camera:
    """A perspective camera that frames the whole box, looking at its centre."""
    radius = 0.5 * float(np.linalg.norm(volume.extent))
    distance = 1.1 * radius / np.sin(np.radians(fov / 2))
    a, e = np.radians(azimuth), np.radians(elevation)
    # world axes are RAS for the head: +z superior (up), +y anterior (the face)
    eye = distance * np.array([np.sin(a) * np.cos(e), np.cos(a) * np.cos(e), np.sin(e)])
    return glvol.Camera(eye=tuple(eye), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0), fov=fov)


def output(args: argparse.Namespace, stem: str) -> Path:
    args.out.mkdir(parents=True, exist_ok=True)
    return args.out / stem


BACKGROUND = np.float32([0.02, 0.02, 0.03])


def over_background(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA composited over the demos' dark background (opaque)."""
    out = rgba.astype(np.float32).copy()
    out[..., :3] += (1.0 - out[..., 3:4]) * BACKGROUND
    out[..., 3] = 1.0
    return out


def side_by_side(*images: np.ndarray, gap: int = 4) -> np.ndarray:
    """Premultiplied RGBA images over a dark background, in a row with grey gaps."""
    height = max(im.shape[0] for im in images)
    parts = []
    for index, im in enumerate(images):
        pad = np.zeros((height, im.shape[1], 4), np.float32)
        pad[: im.shape[0]] = over_background(im)
        parts.append(pad)
        if index < len(images) - 1:
            parts.append(np.tile(np.float32([0.5, 0.5, 0.5, 1.0]), (height, gap, 1)))
    return np.concatenate(parts, axis=1)


def heatmap(values: np.ndarray, vmax: float) -> np.ndarray:
    """A scalar image as an opaque RGBA heatmap (black -> red -> yellow -> white) on [0, vmax]."""
    x = np.clip(values / max(vmax, 1e-12), 0.0, 1.0)[..., None]
    rgb = np.clip(np.concatenate([3 * x, 3 * x - 1, 3 * x - 2], axis=-1), 0.0, 1.0) ** 2.2
    return np.concatenate([rgb, np.ones_like(x)], axis=-1).astype(np.float32)


def view(scene: glvol.Scene, args: argparse.Namespace) -> None:
    """Open the viewer on ``scene`` (saved beside the outputs) and exit with its code.

    The viewer runs as a separate process, so the demo's headless context
    and the window never meet (see docs/viewer.md, "Window context").
    """
    if not args.view:
        return
    import subprocess

    path = output(args, "view-scene.toml")
    scene.save(path)
    sys.exit(subprocess.call([sys.executable, "-m", "glvol.cli", "view", str(path)]))


def run(main) -> int:  # type: ignore[no-untyped-def]
    """Run a demo's ``main``; glvol errors become one line on stderr and exit code 2."""
    try:
        return main()
    except glvol.GlvolError as exc:
        print(f"{Path(sys.argv[0]).name}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
