"""Quality traps on real data (issue 14, item 7), each against a closed form
and the reference integrator.

- Shadow acne: a shaded opaque sphere lit from the side by one light must
  have a smooth lit hemisphere with both shadow methods, while a second
  sphere's shadow on it stays dark.
- Pre-integration with shading, shadows and occlusion: GPU against the
  reference, and pre-integration gains as much shaded as unshaded.
- Slice terracing at 1.5 mm slices: measured at the slice frequency on a
  tilted edge against the analytic field; the smoothing B-spline filter.
"""

from __future__ import annotations

import numpy as np
import pytest

import glvol
from glvol import iso, reference
from glvol.camera import Camera
from glvol.scene import ClipPlane, Light, RenderSettings, Scene
from glvol.synthetic import cell_centres
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, blob_scene, compare_images

pytestmark = pytest.mark.gl

LIGHTS = (Light((-1.0, -0.8, -0.5)), Light((0.6, -0.2, -0.8), color=(0.9, 0.8, 1.0), intensity=0.7))

# ------------------------------------------------------------------ shadow acne

ACNE_N = 48                          # grid side (voxels, spacing 1)
BIG = (np.array([-4.0, 0.0, -4.0]), 14.0)   # centre, radius: the lit sphere
TO_LIGHT = np.array([1.0, 0.3, 0.4]) / np.linalg.norm([1.0, 0.3, 0.4])
# its occluder, on the way from the light to a point of BIG between the light and the eye
SMALL = (BIG[0] + BIG[1] * np.array([0.5, 0.2, 1.0]) / np.linalg.norm([0.5, 0.2, 1.0]) + 8.0 * TO_LIGHT, 5.0)
ACNE_IMAGE = 96


def two_spheres() -> np.ndarray:
    """Signed distance to the union of BIG and SMALL, positive inside (voxels)."""
    c = cell_centres(ACNE_N)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    p = np.stack([x, y, z], axis=-1)
    return np.max([r - np.linalg.norm(p - centre, axis=-1) for centre, r in (BIG, SMALL)], axis=0).astype(np.float32)


def acne_scene(**render: object) -> Scene:
    # opaque within half a voxel of the surface: a hard surface, as bone is in a CT bone TF
    tf = TransferFunction(((-0.25, 0.9, 0.9, 0.9, 0.0), (0.25, 0.9, 0.9, 0.9, 1.0)))
    return Scene(
        volume=glvol.Volume(two_spheres(), name="two spheres"), transfer=tf,
        camera=Camera(eye=(-1.0, 0.0, 2.0 * ACNE_N), target=(-1.0, 0.0, 0.0), fov=22.0),
        lights=(Light(tuple(-TO_LIGHT)),),
        render=RenderSettings(width=ACNE_IMAGE, height=ACNE_IMAGE, **{"step": 0.5, "shading": True, **render}),
    )


def _ray_sphere(o: np.ndarray, d: np.ndarray, centre: np.ndarray, r: float) -> np.ndarray:
    """Nearest s >= 0 where o + s d meets the sphere; inf where it misses."""
    oc = o - centre
    b = np.sum(oc * d, axis=-1)
    disc = b * b - (np.sum(oc * oc, axis=-1) - r * r)
    with np.errstate(invalid="ignore"):
        s = -b - np.sqrt(disc)
    return np.where((disc > 0) & (s > 0), s, np.inf)


def acne_regions(scene: Scene, shift: float, margin: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (float64 ray tracing of the two spheres) whose first hit is on BIG
    at least ``margin`` voxels inside its silhouette and outside SMALL's, and faces the light
    (n . l > 0.2): ``lit`` where the ray from there toward the light passes
    SMALL by more than ``shift + margin``, ``umbra`` where it passes SMALL's
    centre closer than its radius minus ``shift + margin``.  ``shift``: how
    far the shadow ray's origin moves out along the normal (the shadow's
    edge moves by at most that)."""
    o, d, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    o = o - t_offset[..., None] * d  # from the eye
    s_big = _ray_sphere(o, d, *BIG)
    hit = o + np.where(np.isfinite(s_big), s_big, 0.0)[..., None] * d
    normal = (hit - BIG[0]) / BIG[1]
    oc = o - BIG[0]
    miss_by = np.sqrt(np.maximum(np.sum(oc * oc, -1) - np.sum(oc * d, -1) ** 2, 0.0))  # ray to BIG's centre
    os = o - SMALL[0]
    misses_small_by = np.sqrt(np.maximum(np.sum(os * os, -1) - np.sum(os * d, -1) ** 2, 0.0)) - SMALL[1]
    on_big = (np.isfinite(s_big) & (misses_small_by > margin) & (miss_by < BIG[1] - margin)
              & (normal @ TO_LIGHT > 0.2))
    rel = SMALL[0] - hit
    along = rel @ TO_LIGHT
    passes_at = np.sqrt(np.maximum(np.sum(rel * rel, -1) - along**2, 0.0))  # light ray to SMALL's centre
    lit = on_big & ((passes_at > SMALL[1] + shift + margin) | (along < 0))
    umbra = on_big & (passes_at < SMALL[1] - shift - margin) & (along > 0)
    return lit, umbra


def laplacian_rms(x: np.ndarray, mask: np.ndarray) -> float:
    """RMS of the 5-point Laplacian of ``x`` over pixels whose 4 neighbours are in ``mask``."""
    inner = mask[1:-1, 1:-1] & mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
    lap = 4 * x[1:-1, 1:-1] - x[:-2, 1:-1] - x[2:, 1:-1] - x[1:-1, :-2] - x[1:-1, 2:]
    return float(np.sqrt(np.mean(lap[inner] ** 2)))


def shadow_ratio(shadowed: np.ndarray, unshadowed: np.ndarray) -> np.ndarray:
    """Per pixel: shadowed / unshadowed colour (sum of rgb)."""
    return shadowed[..., :3].sum(-1) / np.maximum(unshadowed[..., :3].sum(-1), 1e-9)


@pytest.mark.parametrize("method", ["rays", "volume"])
def test_a_shaded_opaque_sphere_has_a_smooth_lit_hemisphere(renderer, output_dir, method):
    """Closed form: no matter lies between a point of a convex opaque sphere's lit
    side and the light, so there the shadowed image equals the unshadowed
    (shaded) one; where a second opaque sphere blocks the light it is dark.

    Tolerances: on the lit pixels (1.5 voxels clear of the silhouette and of
    the occluder's shadow edge, n . l > 0.2) the ratio shadowed / unshadowed
    must stay >= 0.95 (shadow acne made it as low as 0.18 before the shadow
    rays started outside their own surface) and its 5-point Laplacian RMS
    <= 0.01: the moire's dots and rings alternate from pixel to pixel (0.12
    to 0.26 before, >= 0.038 with too small a bias), the unshadowed
    shading's own is 0.0008.  In the umbra the light crosses SMALL's opaque
    middle: ratio <= 0.05.  Numbers: scripts/quality_traps.py.
    """
    plain = acne_scene()
    scene = acne_scene(shadows=True, shadow_method=method)
    lit, umbra = acne_regions(scene, iso.shadow_bias(scene.volume, scene.world_step, method == "volume"))
    assert lit.sum() > 300 and umbra.sum() > 30, (lit.sum(), umbra.sum())  # the geometry is what the test says
    gpu = renderer.render(scene)
    ref = reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"], output_dir)
    pairs = (("gpu", gpu, renderer.render(plain)), ("reference", ref, reference.render(plain)))
    for name, shadowed, unshadowed in pairs:
        ratio = shadow_ratio(shadowed, unshadowed)
        darkened = float(np.mean(ratio[lit] < 0.95))
        assert darkened == 0.0, (f"{name}: {darkened:.1%} of the lit hemisphere darker than unshadowed "
                                 f"by > 5 % (min ratio {ratio[lit].min():.3f})")
        assert laplacian_rms(ratio, lit) <= 0.01, f"{name}: high-frequency residual {laplacian_rms(ratio, lit):.4f}"
        assert ratio[umbra].max() <= 0.05, f"{name}: the occluder's shadow is lost (ratio {ratio[umbra].max():.3f})"


# ------------------------------------------------------------------ pre-integration with lighting

@pytest.mark.parametrize(
    "render, lights",
    [
        ({"shading": True}, LIGHTS),
        ({"shading": True}, ()),  # the head light
        ({"shading": True, "accumulation": "log", "jitter": True}, LIGHTS),
        ({"shading": True, "shadows": True, "occlusion": True, "opacity_correction": False}, LIGHTS),
        ({"shading": True, "shadows": True, "shadow_method": "volume"}, LIGHTS),
    ],
    ids=["shading", "headlight", "log-jitter", "shadows-occlusion-uncorrected", "light-volume"],
)
def test_preintegration_with_lighting_matches_the_reference(renderer, output_dir, render, lights):
    """The pre-integrated piece's premultiplied colour is shaded (and shadowed)
    at the piece's midpoint on both sides; a clip plane makes partial pieces.
    Tolerance: the pre-integrated one (float32 table, bilinear lookup; measured
    max below 2e-5 here)."""
    scene = blob_scene(size=20, image=28, step=1.5, preintegrated=True, tf_resolution=256, **render).replace(
        lights=lights, clips=(ClipPlane((0.2, 1.0, 0.0), 4.0),))
    compare_images(renderer.render(scene), reference.render(scene), TOLERANCE["preintegrated"], output_dir)


def test_preintegration_gains_as_much_shaded_as_unshaded(renderer):
    """Against the reference at step 0.1 (the integral's limit): on a sharp TF
    feature at step 1 pre-integration at least halves the RMSE of post-
    classification, shaded as unshaded (measured 0.0159 vs 0.0415 unshaded,
    0.0120 vs 0.0336 shaded).  Shading at one midpoint per piece does not
    undo what the table gains."""
    tf = TransferFunction(((0.0, 0.2, 0.4, 1.0, 0.0), (0.55, 0.2, 0.4, 1.0, 0.0), (0.6, 1.0, 0.8, 0.3, 0.9),
                           (0.65, 0.2, 0.4, 1.0, 0.0), (1.0, 0.2, 0.4, 1.0, 0.0)))
    for shading in (False, True):
        base = blob_scene(size=24, image=32, shading=shading, tf_resolution=256).replace(lights=LIGHTS, transfer=tf)
        exact = reference.render(base.with_render(step=0.1))

        def rmse(image: np.ndarray, exact: np.ndarray = exact) -> float:
            return float(np.sqrt(np.mean((image.astype(np.float64) - exact) ** 2)))

        post = rmse(renderer.render(base.with_render(step=1.0)))
        pre = rmse(renderer.render(base.with_render(step=1.0, preintegrated=True)))
        assert pre < 0.5 * post, (shading, pre, post)


# ------------------------------------------------------------------ slice terracing

CT_SPACING = (0.957, 0.957, 1.5)  # mm: a CT head's voxels (x, y, z)
SLAB_SHAPE = (24, 40, 40)         # nz, ny, nx
SLICE_PROFILE = 0.64              # mm: the edge's Gaussian sigma, FWHM 1.5 mm = the slice spacing
SLAB_HALF_HEIGHT = 10.0           # mm: half the orthographic view's height
TERRACE_IMAGE = 96


def slab_edge(p: np.ndarray, tilt: float) -> np.ndarray:
    """Bone (1000) below the plane through 0 with normal (0, sin tilt, cos tilt), air (0)
    above, across an edge blurred by a Gaussian of SLICE_PROFILE (a scanner's slice profile)."""
    from math import erf

    depth = -(p[..., 1] * np.sin(tilt) + p[..., 2] * np.cos(tilt))
    return 500.0 * (1.0 + np.vectorize(erf)(depth / (SLICE_PROFILE * np.sqrt(2.0))))


def slab_scene(tilt: float, **render: object) -> Scene:
    nz, ny, nx = SLAB_SHAPE
    sx, sy, sz = CT_SPACING
    centres = [(np.arange(n) - n / 2 + 0.5) * s for n, s in ((nz, sz), (ny, sy), (nx, sx))]
    z, y, x = np.meshgrid(*centres, indexing="ij")
    data = slab_edge(np.stack([x, y, z], axis=-1), tilt).astype(np.float32)
    tf = TransferFunction(((300.0, 0.9, 0.85, 0.8, 0.0), (700.0, 0.9, 0.85, 0.8, 1.0)))
    return Scene(
        volume=glvol.Volume(data, spacing=CT_SPACING, name="tilted slab"), transfer=tf,
        camera=Camera(eye=(0.0, 0.0, 100.0), target=(0, 0, 0), projection="orthographic",
                      ortho_height=2 * SLAB_HALF_HEIGHT),
        lights=(Light((0.3, -0.4, -1.0)),),
        render=RenderSettings(width=TERRACE_IMAGE, height=TERRACE_IMAGE, **{"shading": True, **render}),
    )


def terracing(image: np.ndarray, tilt: float) -> float:
    """Amplitude of the image's brightness at the slice frequency, relative to its mean.

    The z slices cut the plane in lines y = k dz / tan(tilt); the orthographic
    view along -z maps y to rows, so terraces are a row-periodic pattern of
    that period.  The rows' mean brightness over the middle half of the image
    is projected on a complex exponential of exactly that frequency (a whole
    number of periods: no leakage from the mean).
    """
    period = CT_SPACING[2] / np.tan(tilt) * TERRACE_IMAGE / (2 * SLAB_HALF_HEIGHT)  # pixels
    n = TERRACE_IMAGE // 4
    rows = image[n:-n, n:-n, :3].sum(axis=-1).mean(axis=1)
    count = int(len(rows) // period * period)
    rows = rows[:count]
    phase = np.exp(-2j * np.pi * np.arange(count) / period)
    return float(2 * abs(np.sum((rows - rows.mean()) * phase)) / count / rows.mean())


@pytest.mark.parametrize("degrees", [20, 30, 45])
def test_slice_terracing_comes_from_the_reconstruction_and_bspline_halves_it(renderer, output_dir, degrees):
    """A tilted bone edge in CT voxels (0.957 x 0.957 x 1.5 mm, the edge as
    sharp as the slice profile allows): the reference integrator on the
    analytic field renders it flat (terracing < 0.1 % of the brightness);
    trilinear on the voxels shows the z slices as stripes (1.8 % at 30
    degrees).  They are not a sampling artefact of the ray (jitter and a
    halved step leave them within 20 %) and the interpolating cubic kernels
    do not help (they pass through the same aliased slices: >= 0.9x); the
    smoothing B-spline (filter "bspline") cuts them (measured 0.61x, 0.49x,
    0.24x at 20, 30, 45 degrees; asserted <= 0.7x), and the GPU's matches
    the reference's B-spline."""
    tilt = np.radians(degrees)
    exact = reference.render(slab_scene(tilt), field=lambda p: slab_edge(p, tilt))
    measured = {name: terracing(renderer.render(slab_scene(tilt, **render)), tilt) for name, render in {
        "linear": {}, "jitter": {"jitter": True}, "step 0.25": {"step": 0.25},
        "cubic": {"filter": "cubic"}, "catmull-rom": {"filter": "catmull-rom"}}.items()}
    smooth = slab_scene(tilt, filter="bspline")
    gpu = renderer.render(smooth)
    compare_images(gpu, reference.render(smooth), TOLERANCE["cubic"], output_dir)
    measured["bspline"] = terracing(gpu, tilt)
    linear = measured["linear"]
    assert terracing(exact, tilt) < 0.1 * linear and linear > 0.004, (terracing(exact, tilt), measured)
    for name in ("jitter", "step 0.25"):
        assert abs(measured[name] / linear - 1.0) < 0.2, measured
    for name in ("cubic", "catmull-rom"):
        assert measured[name] >= 0.9 * linear, measured
    assert measured["bspline"] <= 0.7 * linear, measured
