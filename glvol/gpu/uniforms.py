"""Uniform values computed from the scene (float64 maths, float32 upload)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import iso as iso_params
from ..features import Features
from ..scene import Scene
from ..volume import Volume


@dataclass
class CameraUniforms:
    """``ray``: lib/camera.glsl's uniforms (the per-pixel ray); ``view_projection``:
    the rasterizer's matrix; ``proxy_half``: half-size of the rasterized box
    (raycast.vert); ``face_margin``: growth of skipping's brick faces
    (faces.vert); ``back_faces``: draw the proxy's back faces."""

    ray: dict[str, Any]
    view_projection: tuple[float, ...]
    proxy_half: tuple[float, float, float]
    face_margin: float
    back_faces: bool


def camera_uniforms(scene: Scene) -> CameraUniforms:
    """Camera, box and rasterization uniforms.

    Also decides which faces of the rasterized proxy (the box grown by about
    a pixel) to draw: front faces when every ray starts outside the proxy,
    else back faces (camera inside or on it, orthographic image plane cutting
    it).
    """
    cam = scene.camera
    width, height = scene.render.width, scene.render.height
    aspect = width / height
    f, r, t = cam.basis()
    q, z0 = cam.centre_plane()
    half = 0.5 * scene.box_extent  # several volumes: the origin-centred box holding them all
    diag = float(np.linalg.norm(2 * half))
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    eye = np.asarray(cam.eye)
    # The rasterized proxy is the box grown by one pixel's footprint at the
    # box's far side (plus a relative margin), so that rays along faces and
    # edges get a fragment whatever the rasterizer's tie rule; every decision
    # below (which faces, near plane) is about that proxy.
    far_depth = max(float(((signs * half - eye) @ f).max()), 0.0)
    if cam.projection == "orthographic":
        footprint = cam.ortho_height / height
    else:
        footprint = 2.0 * math.tan(math.radians(cam.fov) / 2) * far_depth / height
    margin = footprint + 1e-4 * float(half.max())
    # The brick faces of empty-space skipping (faces.vert) need the growth
    # only against tie rules and float32 error (~1e-4 pixel): a sixteenth of
    # a pixel (a whole pixel would march ~1.5 voxels of empty space on each
    # side of every occupied brick; docs/skipping.md).
    brick_margin = footprint / 16.0 + 1e-4 * float(half.max())
    half_proxy = half + margin
    corners = signs * half_proxy
    depths = (corners - eye) @ f
    far = float(depths.max()) + diag
    if cam.projection == "orthographic":
        nearest = float(depths.min())
        back_faces = nearest <= 1e-6 * diag
        near = 0.5 * nearest if not back_faces else 0.0
        near = min(near, far * 0.5)
    else:
        distance = float(np.linalg.norm(np.maximum(np.abs(eye) - half_proxy, 0.0)))
        back_faces = distance <= 1e-6 * diag
        tan_half = math.tan(math.radians(cam.fov) / 2)
        cos_corner = 1.0 / math.sqrt(1.0 + tan_half**2 * (1.0 + aspect**2))
        near = 1e-6 * diag if back_faces else 0.5 * distance * cos_corner
        far = max(far, near * 4.0)
    view_projection = cam.view_projection(aspect, near, far)
    ray = {
        "u_box_half": tuple(half),
        "u_cam_q": tuple(q),
        "u_cam_f": tuple(f),
        "u_cam_r": tuple(r),
        "u_cam_t": tuple(t),
        "u_cam_z0": z0,
        "u_tan_half_fov": math.tan(math.radians(cam.fov) / 2),
        "u_ortho_half_height": 0.5 * cam.ortho_height,
        "u_orthographic": int(cam.projection == "orthographic"),
        "u_aspect": aspect,
        "u_viewport": (float(width), float(height)),
    }
    return CameraUniforms(ray, tuple(view_projection.T.astype(np.float32).ravel()), tuple(half_proxy),
                          brick_margin, back_faces)


class LipschitzCache:
    """The volume's Lipschitz bounds (adaptive iso steps), computed once per volume."""

    def __init__(self) -> None:
        self.volume: Volume | None = None
        self.bounds: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def get(self, volume: Volume) -> tuple[float, float, float]:
        if self.volume is not volume:
            self.bounds = tuple(iso_params.lipschitz_bounds(volume))
            self.volume = volume
        return self.bounds


def shadow_uniforms(scene: Scene, light_volume: bool) -> dict[str, Any]:
    """lib/shadows.glsl's shadow-ray uniforms: the light and the move of the ray's origin
    along the normal (``light_volume``: for the light volume pass, shadow_volume.comp)."""
    volume = scene.volume
    return {
        "u_shadow_light": tuple(scene.light_direction()),
        "u_shadow_bias": iso_params.shadow_bias(volume, scene.world_step, light_volume),
        "u_shadow_gradient": iso_params.shadow_gradient(volume),
        "u_spacing": tuple(volume.spacing),
    }


def shading_uniforms(scene: Scene, features: Features, lipschitz: LipschitzCache) -> dict[str, Any]:
    """Iso values, lights, gradient and adaptive-sampling uniforms (see glvol.iso)."""
    volume = scene.volume
    out: dict[str, Any] = {}
    dvr_shading = features.mode == "dvr" and features.shading
    shaded = dvr_shading or features.mode == "iso"  # lib/gradient.glsl and lib/shading.glsl
    if shaded:
        out["u_spacing"] = tuple(volume.spacing)
        out["u_gradient_epsilon"] = iso_params.gradient_epsilon(volume)
    if dvr_shading:  # dvr's shading blend
        out["u_shading_gradient"] = iso_params.shading_gradient(volume)
    if shaded and features.num_lights:
        lights = iso_params.scene_lights(scene)
        out["u_light_dir"] = lights.direction
        out["u_light_color"] = lights.color
    if features.mode == "iso":
        out["u_iso_value"] = iso_params.iso_texel_values(scene)
        out["u_iso_color"] = np.array([iso.color for iso in scene.isos])
        out["u_iso_opacity"] = np.array([iso.opacity for iso in scene.isos])
        out["u_refine"] = scene.render.refine
    if features.adaptive:
        out["u_lipschitz"] = lipschitz.get(volume)
        out["u_adaptive_min_step"] = min(iso_params.ADAPTIVE_MIN_STEP * min(volume.spacing), scene.world_step)
    return out
