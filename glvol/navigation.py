"""Turntable camera navigation (the viewer's drags and wheel; demos share it):
pure functions of a :class:`~glvol.camera.Camera`, in window pixels."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .camera import Camera

DEGREES_PER_PIXEL = 0.5     # turntable speed (window coordinates)
ZOOM_PER_NOTCH = 0.9        # distance factor per wheel notch (towards the target)
POLE_MARGIN_DEG = 1.0       # the elevation stops this short of the poles, so ``up`` stays valid


def rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues rotation of ``v`` about the unit ``axis`` (right-handed)."""
    a = math.radians(degrees)
    k = axis / np.linalg.norm(axis)
    return v * math.cos(a) + np.cross(k, v) * math.sin(a) + k * np.dot(k, v) * (1 - math.cos(a))


def orbit(camera: Camera, dx: float, dy: float, up: np.ndarray) -> Camera:
    """Turntable: ``dx`` pixels turn about ``up``, ``dy`` pixels change the elevation.

    Dragging right turns the camera to the left around the target (the
    object appears to turn right); dragging down raises the eye.
    """
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    target = np.asarray(camera.target)
    offset = np.asarray(camera.eye) - target
    offset = rotate(offset, up, -dx * DEGREES_PER_PIXEL)
    # elevation: angle between offset and up, kept inside (margin, 180 - margin)
    distance = np.linalg.norm(offset)
    polar = math.degrees(math.acos(np.clip(np.dot(offset, up) / distance, -1.0, 1.0)))
    new_polar = np.clip(polar - dy * DEGREES_PER_PIXEL, POLE_MARGIN_DEG, 180.0 - POLE_MARGIN_DEG)
    right = np.cross(offset, up)
    if np.linalg.norm(right) > 1e-12 * distance:
        offset = rotate(offset, right, polar - new_polar)
    return replace(camera, eye=tuple(target + offset), up=tuple(up))


def pan(camera: Camera, dx: float, dy: float, window_height: float) -> Camera:
    """Move eye and target in the image plane so the scene follows the cursor."""
    f, r, t = camera.basis()
    if camera.projection == "orthographic":
        per_pixel = camera.ortho_height / window_height
    else:
        distance = np.linalg.norm(np.subtract(camera.target, camera.eye))
        per_pixel = 2.0 * distance * math.tan(math.radians(camera.fov) / 2) / window_height
    shift = (-dx * r + dy * t) * per_pixel
    return replace(camera, eye=tuple(np.add(camera.eye, shift)), target=tuple(np.add(camera.target, shift)))


def zoom(camera: Camera, notches: float) -> Camera:
    """``notches > 0`` moves closer: distance (or ortho height) x ``0.9 ** notches``."""
    factor = ZOOM_PER_NOTCH**notches
    if camera.projection == "orthographic":
        return replace(camera, ortho_height=camera.ortho_height * factor)
    target = np.asarray(camera.target)
    return replace(camera, eye=tuple(target + (np.asarray(camera.eye) - target) * factor))
