"""Scene builders and closed forms shared by the hard-case tests (test_hard_*.py).

The closed form of a homogeneous medium is exact for any step (opacity
correction, true-length pieces), so it is the expected answer wherever a
test only needs the length of each ray inside the box.
"""

from __future__ import annotations

import numpy as np

import glvol
from glvol.camera import Camera, intersect_box
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

COLOR = (0.9, 0.5, 0.2)


def homogeneous(
    opacity: float,
    camera: Camera,
    shape: tuple[int, int, int] = (16, 16, 16),
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
    width: int = 16,
    height: int = 16,
    color: tuple[float, float, float] = COLOR,
    **render: object,
) -> Scene:
    """A constant volume (value 0.5) under a constant TF: a homogeneous medium."""
    render.setdefault("termination", 1.0)
    tf = TransferFunction(((0.0, *color, opacity), (1.0, *color, opacity)))
    return Scene(
        volume=glvol.Volume(np.full(shape, 0.5, np.float32), spacing=spacing),
        transfer=tf,
        camera=camera,
        render=RenderSettings(width=width, height=height, **render),  # type: ignore[arg-type]
    )


def ray_lengths(scene: Scene) -> np.ndarray:
    """Length (world units) of each pixel's ray inside the closed box, from its start."""
    origin, direction, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    hit, s0, s1 = intersect_box(origin, direction, 0.5 * scene.volume.extent)
    s0 = np.maximum(s0, -t_offset)
    return np.where(hit & (s1 > s0), s1 - s0, 0.0)


def homogeneous_closed_form(scene: Scene, length: np.ndarray | None = None) -> np.ndarray:
    """alpha = 1 - (1 - a)^(L / d_ref), rgb = c * alpha (SPEC optical model)."""
    if length is None:
        length = ray_lengths(scene)
    _, r, g, b, a = scene.transfer.points[0]
    with np.errstate(divide="ignore"):
        alpha = (
            -np.expm1(length / scene.reference_length * np.log1p(-a))
            if a < 1
            else (length > 0) * 1.0
        )
    rgba = np.concatenate([alpha[..., None] * (r, g, b), alpha[..., None]], axis=-1)
    background = scene.render.background
    if background is not None:
        rgba[..., :3] += (1.0 - rgba[..., 3:4]) * background
        rgba[..., 3] = 1.0
    return rgba


def blob_tf(opacity: float = 0.3) -> TransferFunction:
    return TransferFunction(
        (
            (0.0, 0.0, 0.0, 0.0, 0.0),
            (0.3, 0.2, 0.4, 1.0, 0.05 * opacity / 0.3),
            (0.7, 1.0, 0.6, 0.2, opacity),
            (1.0, 1.0, 1.0, 1.0, min(1.0, 2 * opacity)),
        )
    )


def blob_volume(size: int = 16, spacing=(1.0, 1.0, 1.0)) -> glvol.Volume:
    return glvol.Volume(glvol.synthetic.blobs(size), spacing=spacing, name=f"blobs {size}")


def scene_of(
    volume: glvol.Volume,
    camera: Camera,
    tf: TransferFunction | None = None,
    width: int = 24,
    height: int = 24,
    **render: object,
) -> Scene:
    """A scene with the exact shader-side trilinear filter and no early termination by default."""
    render.setdefault("termination", 1.0)
    render.setdefault("filter", "linear-exact")
    return Scene(
        volume=volume,
        transfer=tf or blob_tf(),
        camera=camera,
        render=RenderSettings(width=width, height=height, **render),
    )  # type: ignore[arg-type]


def premultiplied_slack(scene: Scene) -> float:
    """How far rgb may exceed alpha by float32 rounding: rgb and T = 1 - alpha
    are separate float32 sums.  With compensated (Kahan) sums that is 1 ulp
    of 1 (2^-24); with plain sums of n pieces, n ulps."""
    from glvol.features import features_for, max_pieces

    if features_for(scene).compensation:
        return 2.0**-24
    return (max_pieces(scene) + 2) * 2.0**-24
