"""Iso-surface and shading parameters shared by the renderer and the reference.

The constants mirror ``glsl/lib/shading.glsl`` (a GPU-free test parses the
GLSL and compares); the functions turn a scene's ``[[iso]]`` and
``[[light]]`` entries and its volume into the values the shaders take as
uniforms.  The lighting model is documented in ``docs/iso.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scene import Scene
from .volume import Volume

# Blinn-Phong coefficients (glsl/lib/shading.glsl).
K_AMBIENT = 0.1
K_DIFFUSE = 0.7
K_SPECULAR = 0.2
SHININESS = 32.0

# Adaptive sampling: the smallest sub-step, in voxels of the smallest spacing
# (never more than the base step).  Excursions of the field across an iso
# value shorter than this along a ray may be missed.
ADAPTIVE_MIN_STEP = 0.25

# dvr shading: a gradient of this fraction of the volume's value range per
# voxel (smallest spacing) gives full shading; weaker gradients blend toward
# the unshaded TF colour.
SHADING_FULL_GRADIENT = 0.05

# Shadow rays: a gradient of this fraction of the volume's value range per
# voxel (smallest spacing) moves the ray's origin by the whole shadow_bias;
# weaker ones (noise in homogeneous matter) proportionally less.
SHADOW_FULL_GRADIENT = 0.01

# A gradient with |g| <= this fraction of (value range / smallest spacing)
# is degenerate (no normal).
GRADIENT_EPSILON = 1e-6


@dataclass(frozen=True)
class Lights:
    """Unit directions the lights travel (n, 3) and their colour * intensity (n, 3).

    ``n == 0`` means the default head light.
    """

    direction: np.ndarray
    color: np.ndarray


def scene_lights(scene: Scene) -> Lights:
    if not scene.lights:
        return Lights(np.zeros((0, 3)), np.zeros((0, 3)))
    d = np.array([light.direction for light in scene.lights], dtype=np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.array([np.multiply(light.color, light.intensity) for light in scene.lights], dtype=np.float64)
    return Lights(d, c)


def iso_texel_values(scene: Scene) -> np.ndarray:
    """The ``[[iso]]`` values converted from data units to texel units."""
    storage = scene.volume.storage
    return np.array([(iso.value - storage.offset) / storage.scale for iso in scene.isos], dtype=np.float64)


def texel_range(volume: Volume) -> float:
    """The volume's value range (max - min) in texel units."""
    lo, hi = volume.value_range
    return (hi - lo) / volume.storage.scale


def gradient_epsilon(volume: Volume) -> float:
    """|grad v| (texel units per world unit) at or below which a gradient is degenerate."""
    scale = texel_range(volume) / min(volume.spacing)
    return GRADIENT_EPSILON * scale if scale > 0 else 0.0


def shading_gradient(volume: Volume) -> float:
    """|grad v| (texel units per world unit) of full dvr shading (> 0)."""
    scale = texel_range(volume) / min(volume.spacing)
    return SHADING_FULL_GRADIENT * scale if scale > 0 else 1.0


def shadow_gradient(volume: Volume) -> float:
    """|grad v| (texel units per world unit) of the whole shadow-ray origin move (> 0)."""
    scale = texel_range(volume) / min(volume.spacing)
    return SHADOW_FULL_GRADIENT * scale if scale > 0 else 1.0


def shadow_bias(volume: Volume, step: float, light_volume: bool) -> float:
    """World length a shadow ray's origin moves out along the normal (lib/shadows.glsl:shadow_origin).

    ``step`` is the camera step (world units).  One step, how deep a sample
    can lie inside the surface it first meets, plus one voxel (largest
    spacing), the thickness of a partial-volume edge under trilinear
    reconstruction.  The light volume's rays start at voxel centres and a
    sample interpolates centres up to one voxel away: one voxel more.
    Smaller moves leave acne on a shaded opaque sphere (docs/hard-cases.md).
    """
    voxel = max(volume.spacing)
    return step + (2.0 if light_volume else 1.0) * voxel


def lipschitz_bounds(volume: Volume) -> np.ndarray:
    """(Lx, Ly, Lz): bounds on |dv/dx|, |dv/dy|, |dv/dz| of the trilinear field.

    In texel units per world unit.  Within a cell the derivative along x is
    a bilinear blend of the cell's four x-edge differences, so it never
    exceeds the largest difference of neighbouring voxels along x (divided
    by the spacing); outside the voxel centres the field is constant.
    Along a unit direction d, ``|dv/ds| <= sum_i |d_i| L_i``.
    """
    data = volume.data
    nz = data.shape[0]
    chunk = max(1, (1 << 22) // max(1, data.shape[1] * data.shape[2]))
    worst = np.zeros(3)  # along x, y, z
    for k0 in range(0, nz, chunk):
        block = data[k0:min(nz, k0 + chunk + 1)].astype(np.float64)  # one slice of overlap
        for axis_xyz, axis_array in ((0, 2), (1, 1), (2, 0)):
            if block.shape[axis_array] >= 2:
                worst[axis_xyz] = max(worst[axis_xyz], float(np.abs(np.diff(block, axis=axis_array)).max()))
    return worst / volume.storage.scale / np.asarray(volume.spacing, dtype=np.float64)
