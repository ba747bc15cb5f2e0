"""Pinhole and orthographic cameras, and the rays they shoot (pure numpy).

SPEC conventions: ``f = normalize(target - eye)``, ``r = normalize(f x up)``,
``t = r x f``.  Pixel ``(px, py)`` (row 0 at the top) is sampled through its
centre: ``u = (2*(px+0.5)/W - 1) * aspect``, ``v = 1 - 2*(py+0.5)/H``.

Rays are expressed the way ``glsl/lib/camera.glsl`` expresses them, so that
a camera 10^4 box sizes away keeps float32 precision at the box: each ray is
``p(s) = origin + s * dir`` with ``origin`` the point where the ray crosses
the plane through the box centre perpendicular to ``f``, and ``t = t_offset
+ s`` the distance from the ray's true start (eye, or orthographic image
plane), which is at ``s = -t_offset``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from .constants import WORLD_LIMIT
from .errors import SceneError

PROJECTIONS = ("perspective", "orthographic")


# Ranges that render correctly (docs/hard-cases.md, "Ranges").  Measured on
# llvmpipe: fov 179.9 renders the closed form, 179.99 an empty image (the
# rasterized proxy's projection loses the box); the lower end is the
# footprint rule of Scene (MIN_VIEW_FRACTION), fov here only has to keep
# tan(fov/2) a normal float32.  ortho_height keeps pixel offsets within
# float32's normal range and WORLD_LIMIT.
FOV_RANGE = (1e-9, 179.9)
ORTHO_HEIGHT_RANGE = (1e-18, 1e18)


def _is_real(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def _vec3(where: str, value: Any) -> tuple[float, float, float]:
    if isinstance(value, (str, bytes)):
        raise SceneError(f"{where}: expected 3 finite numbers, got {value!r}")
    try:
        v = tuple(value)
    except TypeError:
        raise SceneError(f"{where}: expected 3 finite numbers, got {value!r}") from None
    if len(v) != 3 or not all(_is_real(x) for x in v):
        raise SceneError(f"{where}: expected 3 finite numbers, got {value!r}")
    return tuple(float(x) for x in v)  # type: ignore[return-value]


def unit_vector(v: Any) -> np.ndarray:
    """Unit vector of any finite non-zero v (scaled first, so no square under- or overflows)."""
    v = np.asarray(v, dtype=np.float64)
    with np.errstate(over="ignore", under="ignore"):
        length = np.linalg.norm(v)
    if not 1e-150 < length < 1e150:
        v = v / np.max(np.abs(v))
        length = np.linalg.norm(v)
    return v / length


@dataclass(frozen=True)
class Camera:
    """A camera in world units.

    Parameters
    ----------
    eye, target, up : 3-tuples
        World positions / direction.  ``eye != target``; ``up`` not parallel
        to the view direction.
    projection : {"perspective", "orthographic"}
    fov : float
        Vertical field of view in degrees, 0 < fov < 180 (perspective).
    ortho_height : float
        Full image height in world units (orthographic).
    """

    eye: tuple[float, float, float] = (0.0, 0.0, 200.0)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    projection: str = "perspective"
    fov: float = 30.0
    ortho_height: float = 100.0

    def __post_init__(self) -> None:
        for name in ("eye", "target", "up"):
            v = _vec3(f"[camera] {name}", getattr(self, name))
            if name != "up" and not max(abs(x) for x in v) <= WORLD_LIMIT:
                raise SceneError(
                    f"[camera] {name}: {list(v)} is beyond {WORLD_LIMIT:g} world units "
                    "(float32 lengths of world vectors would overflow)"
                )
            object.__setattr__(self, name, v)
        if self.projection not in PROJECTIONS:
            raise SceneError(
                f"[camera] projection: expected one of {PROJECTIONS}, got {self.projection!r}"
            )
        if not (_is_real(self.fov) and FOV_RANGE[0] <= self.fov <= FOV_RANGE[1]):
            raise SceneError(
                f"[camera] fov: expected {FOV_RANGE[0]:g} <= fov <= {FOV_RANGE[1]:g} degrees, "
                f"got {self.fov!r}"
            )
        if not (_is_real(self.ortho_height) and ORTHO_HEIGHT_RANGE[0] <= self.ortho_height <= ORTHO_HEIGHT_RANGE[1]):
            raise SceneError(
                f"[camera] ortho_height: expected {ORTHO_HEIGHT_RANGE[0]:g} <= ortho_height <= "
                f"{ORTHO_HEIGHT_RANGE[1]:g} world units, got {self.ortho_height!r}"
            )
        object.__setattr__(self, "fov", float(self.fov))
        object.__setattr__(self, "ortho_height", float(self.ortho_height))
        d = np.subtract(self.target, self.eye)
        if not np.any(d):
            raise SceneError("[camera] eye and target are the same point")
        f = unit_vector(d)
        up = np.asarray(self.up)
        if not np.any(up):
            raise SceneError("[camera] up is the zero vector")
        cross = np.cross(f, unit_vector(up))
        if np.linalg.norm(cross) < 1e-6:
            raise SceneError("[camera] up is parallel to the view direction (target - eye)")

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f, r, t): forward, right and true-up unit vectors (float64)."""
        f = unit_vector(np.subtract(self.target, self.eye).astype(np.float64))
        r = unit_vector(np.cross(f, np.asarray(self.up, dtype=np.float64)))
        t = np.cross(r, f)
        return f, r, t

    def centre_plane(self) -> tuple[np.ndarray, float]:
        """(q, z0): ``z0 = dot(-eye, f)`` is the world origin's depth along ``f``;
        ``q = eye + z0 * f`` is where the view axis crosses the plane through
        the origin perpendicular to ``f``."""
        f, _, _ = self.basis()
        eye = np.asarray(self.eye, dtype=np.float64)
        z0 = float(-eye @ f)
        return eye + z0 * f, z0

    def screen_coords(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of every pixel centre, each shape (H, W), row 0 at the top."""
        aspect = width / height
        px = np.arange(width, dtype=np.float64)
        py = np.arange(height, dtype=np.float64)
        u = (2.0 * (px + 0.5) / width - 1.0) * aspect
        v = 1.0 - 2.0 * (py + 0.5) / height
        return np.broadcast_to(u[None, :], (height, width)), np.broadcast_to(
            v[:, None], (height, width)
        )

    def rays(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rays of every pixel, mirroring ``camera_ray`` in ``glsl/lib/camera.glsl``.

        Returns
        -------
        origin : (H, W, 3)  point of the ray on the centre plane (world units)
        direction : (H, W, 3)  unit direction
        t_offset : (H, W)  distance from the ray's start to ``origin``
        """
        f, r, t = self.basis()
        q, z0 = self.centre_plane()
        u, v = self.screen_coords(width, height)
        if self.projection == "orthographic":
            half = 0.5 * self.ortho_height
            ox, oy = u * half, v * half
            direction = np.broadcast_to(f, u.shape + (3,)).copy()
            t_offset = np.full(u.shape, z0)
        else:
            tan_half = np.tan(np.radians(self.fov) / 2.0)
            a, b = u * tan_half, v * tan_half
            w = f + a[..., None] * r + b[..., None] * t
            length = np.linalg.norm(w, axis=-1)
            direction = w / length[..., None]
            ox, oy = z0 * a, z0 * b
            t_offset = z0 * length
        origin = q + ox[..., None] * r + oy[..., None] * t
        return origin, direction, t_offset

    def view_projection(self, aspect: float, near: float, far: float) -> np.ndarray:
        """4x4 matrix (float64, row-major) for rasterizing world geometry with this camera."""
        f, r, t = self.basis()
        eye = np.asarray(self.eye, dtype=np.float64)
        view = np.eye(4)
        view[0, :3], view[1, :3], view[2, :3] = r, t, -f
        view[:3, 3] = -view[:3, :3] @ eye
        proj = np.zeros((4, 4))
        if self.projection == "orthographic":
            half = 0.5 * self.ortho_height
            proj[0, 0] = 1.0 / (half * aspect)
            proj[1, 1] = 1.0 / half
            proj[2, 2] = -2.0 / (far - near)
            proj[2, 3] = -(far + near) / (far - near)
            proj[3, 3] = 1.0
        else:
            tan_half = np.tan(np.radians(self.fov) / 2.0)
            proj[0, 0] = 1.0 / (tan_half * aspect)
            proj[1, 1] = 1.0 / tan_half
            proj[2, 2] = -(far + near) / (far - near)
            proj[2, 3] = -2.0 * far * near / (far - near)
            proj[3, 2] = -1.0
        return proj @ view


def intersect_box(
    origin: np.ndarray, direction: np.ndarray, half: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Slab test by sign of each direction component (twin of ``intersect_box`` in GLSL).

    Returns ``(hit, s_near, s_far)`` over the leading axes; a zero direction
    component hits only if the origin lies within that slab (closed box).
    """
    s0 = np.full(origin.shape[:-1], -np.inf)
    s1 = np.full(origin.shape[:-1], np.inf)
    hit = np.ones(origin.shape[:-1], dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for axis in range(3):
            o, d, h = origin[..., axis], direction[..., axis], half[axis]
            pos, neg, zero = d > 0, d < 0, d == 0
            lo = np.where(pos, (-h - o) / d, np.where(neg, (h - o) / d, -np.inf))
            hi = np.where(pos, (h - o) / d, np.where(neg, (-h - o) / d, np.inf))
            s0 = np.maximum(s0, lo)
            s1 = np.minimum(s1, hi)
            hit &= ~(zero & (np.abs(o) > h))
    return hit, s0, s1


# --------------------------------------------------------------------------- named views, fit

# view name -> (direction from the target to the eye, up), in RAS+ world axes
# (x -> patient's right, y -> anterior, z -> superior).
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),    # facing the patient: their right on image left
    "posterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),       # left lateral: the face on image left
    "right": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "superior": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),    # from above, anterior at the top
    "inferior": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),   # from the feet (radiological axial)
}
DEFAULT_VIEW = "anterior"


def _rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues rotation of ``v`` about unit ``axis`` (right-hand rule)."""
    a = np.radians(degrees)
    return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))


def fit_camera(
    extent: tuple[float, float, float],
    aspect: float = 1.0,
    *,
    view: str = DEFAULT_VIEW,
    target: tuple[float, float, float] = (0.0, 0.0, 0.0),
    distance: float | None = None,
    zoom: float = 1.0,
    azimuth: float = 0.0,
    elevation: float = 0.0,
    projection: str = "perspective",
    fov: float = 30.0,
) -> Camera:
    """A camera on a named RAS view that frames a box of ``extent`` (world units).

    The eye looks at ``target`` from the view's direction, turned by
    ``azimuth`` degrees about the view's up axis (right-hand rule: from
    ``anterior``, +90 is ``left``) and raised by ``elevation`` degrees toward
    up (|elevation| < 90).  ``distance`` defaults to the one at which the
    sphere about ``target`` through the box's farthest corner (radius
    ``|extent| / 2`` for the centre) just fits the narrower of the vertical
    and horizontal field of view; orthographic cameras get ``ortho_height`` = the sphere's
    diameter over ``min(1, aspect)`` instead.  ``zoom`` divides the distance
    (perspective) or the ortho height (orthographic).
    """
    if view not in VIEWS:
        raise SceneError(f"[camera] view: expected one of {', '.join(map(repr, VIEWS))}, got {view!r}")
    for name, value in (("zoom", zoom), ("azimuth", azimuth), ("elevation", elevation)):
        if not np.isfinite(value):
            raise SceneError(f"[camera] {name}: expected a finite number, got {value!r}")
    if not zoom > 0:
        raise SceneError(f"[camera] zoom: expected a number > 0, got {zoom!r}")
    if not -90.0 < elevation < 90.0:
        raise SceneError(f"[camera] elevation: expected -90 < elevation < 90 degrees, got {elevation!r}")
    if distance is not None and not (np.isfinite(distance) and distance > 0):
        raise SceneError(f"[camera] distance: expected a number > 0 (world units), got {distance!r}")
    if not (0.0 < fov < 180.0):
        raise SceneError(f"[camera] fov: expected 0 < fov < 180 degrees, got {fov}")
    back, up = (np.asarray(x, dtype=np.float64) for x in VIEWS[view])
    back = _rotate(back, up, azimuth)
    side = np.cross(back, up)  # rotating about it raises back toward up
    back = _rotate(back, side / np.linalg.norm(side), elevation)
    radius = float(np.linalg.norm(np.abs(np.asarray(target, dtype=np.float64)) + 0.5 * np.asarray(extent)))
    half = np.radians(fov) / 2.0
    fit_half = min(half, float(np.arctan(aspect * np.tan(half))))
    if distance is None:
        distance = radius / np.sin(fit_half)
    ortho_height = 2.0 * radius / min(1.0, aspect) / zoom
    if projection == "perspective":
        distance = distance / zoom
    eye = np.asarray(target, dtype=np.float64) + distance * back
    if projection == "orthographic":
        return Camera(eye=tuple(eye), target=tuple(target), up=tuple(up), projection=projection,
                      ortho_height=ortho_height)
    return Camera(eye=tuple(eye), target=tuple(target), up=tuple(up), projection=projection, fov=fov)
