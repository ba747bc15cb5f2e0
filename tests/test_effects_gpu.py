"""Effects on the GPU against closed forms and the reference integrator.

Clip planes and the crop box cut the ray interval (closed forms with
jitter on); a mesh sphere inside a homogeneous volume is seen through the
volume in front of it (closed form with an exact ray-triangle test);
shadows and ambient occlusion match the reference and only darken; the
uber-shader renders what the specialized program renders.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

import glvol
from glvol import reference
from glvol.camera import Camera, intersect_box
from glvol.features import features_for, uber_features
from glvol.gpu.base import compile_program
from glvol.scene import ClipPlane, CropBox, Light, MeshSpec, RenderSettings, Scene
from glvol.shaders import Source, active_source
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, blob_scene, compare_images, require_module

pytestmark = pytest.mark.gl

COLOR = (0.9, 0.5, 0.2)


def homogeneous(
    opacity: float,
    camera: Camera,
    *,
    shape=(16, 20, 24),
    step=0.37,
    jitter=True,
    image=(32, 24),
    **render,
) -> Scene:
    tf = TransferFunction(((0.0, *COLOR, opacity), (1.0, *COLOR, opacity)))
    return Scene(
        volume=glvol.Volume(np.full(shape, 0.5, np.float32)),
        transfer=tf,
        camera=camera,
        render=RenderSettings(
            width=image[0], height=image[1], step=step, termination=1.0, jitter=jitter, **render
        ),
    )


def sigma(scene: Scene) -> float:
    return -np.log1p(-scene.transfer.points[0][4]) / scene.reference_length


def box_interval(scene: Scene):
    """Each pixel's ray and its interval in the volume box (float64, independent of the GLSL)."""
    origin, direction, t_offset = scene.camera.rays(scene.render.width, scene.render.height)
    hit, s0, s1 = intersect_box(origin, direction, 0.5 * scene.volume.extent)
    s0 = np.maximum(s0, -t_offset)
    return origin, direction, t_offset, hit & (s1 > s0), s0, s1


def emission_absorption(scene: Scene, length: np.ndarray) -> np.ndarray:
    alpha = 1.0 - np.exp(-sigma(scene) * np.maximum(length, 0.0))
    return np.concatenate([alpha[..., None] * COLOR, alpha[..., None]], axis=-1)


# ------------------------------------------------------------------ clipping


@pytest.mark.parametrize("step", [0.37, 1.3])
def test_clip_planes_cut_the_path_exactly_with_jitter(renderer, step):
    """Homogeneous medium, oblique planes, perspective: L is the clipped length."""
    scene = homogeneous(0.2, Camera(eye=(30, 22, 45), fov=50.0), step=step).replace(
        clips=(ClipPlane((1.0, 0.5, 0.0), 3.0), ClipPlane((0.0, -2.0, -1.0), 4.0))
    )
    origin, direction, _, hit, s0, s1 = box_interval(scene)
    for plane in scene.clips:
        n = np.asarray(plane.normal)
        rate, room = direction @ n, plane.offset - origin @ n
        crossing = room / rate
        s1 = np.where(rate > 0, np.minimum(s1, crossing), s1)
        s0 = np.where(rate < 0, np.maximum(s0, crossing), s0)
    length = np.where(hit, s1 - s0, 0.0)
    assert (hit & (length <= 0)).any() and (length > 1).any()  # the planes cut part of the box away
    expected = emission_absorption(scene, length)
    np.testing.assert_allclose(
        renderer.render(scene), expected, atol=TOLERANCE["closed_form_oblique"]
    )


def test_crop_box_keeps_only_its_inside(renderer):
    camera = Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=16.0)
    scene = homogeneous(0.3, camera, image=(32, 32)).replace(
        crop=CropBox((-3.0, -20.0, -5.0), (5.0, 2.0, 1.5))
    )
    origin, *_ = box_interval(scene)
    inside = (origin[..., 0] > -3) & (origin[..., 0] < 5) & (origin[..., 1] < 2)
    expected = emission_absorption(scene, np.where(inside, 6.5, 0.0))  # z from -5 to 1.5
    np.testing.assert_allclose(renderer.render(scene), expected, atol=TOLERANCE["closed_form"])


def test_a_clip_plane_changes_only_the_rays_it_cuts(renderer):
    camera = Camera(eye=(3, 2, 60), target=(1, 0, 0), projection="orthographic", ortho_height=18.0)
    base = blob_scene(size=24, image=32, jitter=True).replace(camera=camera)
    clipped = base.replace(clips=(ClipPlane((1.0, 0.0, 0.0), 2.0),))
    a, b = renderer.render(base), renderer.render(clipped)
    origin, direction, *_ = box_interval(base)
    # rays nearly along -z: the x of a ray inside the box spans origin.x +- 12 |dir.x| / |dir.z|
    spread = 12.0 * np.abs(direction[..., 0] / direction[..., 2])
    kept = origin[..., 0] + spread < 2.0 - 1e-6
    cut = origin[..., 0] - spread > 2.0 + 1e-6
    assert kept.any() and cut.any()
    assert np.array_equal(a[kept], b[kept])
    assert np.all(b[cut] == 0.0) and np.any(a[cut][..., 3] > 0.05)


def test_clipping_matches_the_reference(renderer, output_dir):
    scene = blob_scene(size=24, image=32, jitter=True).replace(
        clips=(ClipPlane((1.0, 0.3, 0.0), 2.0),), crop=CropBox((-10, -9, -11), (9, 10, 6))
    )
    compare_images(
        renderer.render(scene), reference.render(scene), TOLERANCE["same_step"], output_dir
    )


# ------------------------------------------------------------------ shadows and occlusion

LIGHT = (Light((-1.0, -0.8, -0.5)),)


def test_shadows_of_a_homogeneous_box_toward_the_head_light(renderer):
    """Orthographic camera along -z, default head light travels -z too: a sample at
    depth u sees the light through u of medium, so rgb = c/2 (1 - exp(-2 sigma L))."""
    camera = Camera(eye=(0, 0, 100), projection="orthographic", ortho_height=10.0)
    scene = homogeneous(0.1, camera, step=0.25, shadows=True)
    s = sigma(scene)
    length = 16.0
    alpha = 1 - np.exp(-s * length)
    rgb = 0.5 * np.asarray(COLOR) * (1 - np.exp(-2 * s * length))
    image = renderer.render(scene)
    np.testing.assert_allclose(image[..., 3], alpha, atol=TOLERANCE["closed_form"])
    np.testing.assert_allclose(
        image[..., :3],
        np.broadcast_to(rgb, image[..., :3].shape),
        atol=TOLERANCE["shadow_midpoint"],
    )


@pytest.mark.parametrize(
    "effect",
    [{"shadows": True}, {"shadows": True, "shadow_method": "volume"}, {"occlusion": True}],
    ids=["shadows", "shadow-volume", "occlusion"],
)
def test_an_effect_only_darkens(renderer, effect):
    base = blob_scene(size=24, image=32, jitter=True).replace(lights=LIGHT)
    a = renderer.render(base)
    b = renderer.render(base.with_render(**effect))
    assert np.array_equal(a[..., 3], b[..., 3]), "opacity must not change"
    assert np.all(b[..., :3] <= a[..., :3] + 1e-7)
    assert np.max(a[..., :3] - b[..., :3]) > 0.05, f"{effect} had no visible effect"


@pytest.mark.parametrize(
    "render, lights",
    [
        ({"shadows": True}, LIGHT),
        ({"shadows": True}, ()),  # default head light
        ({"occlusion": True, "occlusion_radius": 3.0}, ()),
        ({"shadows": True, "occlusion": True, "opacity_correction": False}, LIGHT),
        ({"shadows": True, "shadow_method": "volume"}, LIGHT),
    ],
    ids=["shadows", "shadows-headlight", "occlusion", "both-uncorrected", "light-volume"],
)
def test_shadows_and_occlusion_match_the_reference(renderer, output_dir, render, lights):
    scene = blob_scene(size=20, image=28, jitter=True, **render).replace(
        lights=lights, clips=(ClipPlane((0.2, 1.0, 0.0), 4.0),)
    )
    compare_images(
        renderer.render(scene), reference.render(scene), TOLERANCE["same_step"], output_dir
    )


def test_the_light_volume_follows_the_light_and_the_transfer_function(renderer, output_dir):
    """The light-attenuation volume is cached; a new light or TF recomputes it."""
    scene = blob_scene(size=16, image=24, shadows=True, shadow_method="volume").replace(
        lights=LIGHT
    )
    renderer.render(scene)
    moved = scene.replace(lights=(Light((0.7, -0.2, -0.6)),))
    compare_images(
        renderer.render(moved), reference.render(moved), TOLERANCE["same_step"], output_dir
    )
    denser = moved.replace(
        transfer=TransferFunction(((0.0, 0.5, 0.5, 0.5, 0.0), (1.0, 1.0, 0.8, 0.6, 0.9)))
    )
    compare_images(
        renderer.render(denser), reference.render(denser), TOLERANCE["same_step"], output_dir
    )


def test_the_uber_shader_renders_what_the_specialized_program_renders(renderer):
    scenes = [
        blob_scene(size=20, image=24),
        blob_scene(size=20, image=24, jitter=True, shadows=True).replace(lights=LIGHT),
        blob_scene(size=20, image=24, occlusion=True).replace(clips=(ClipPlane((1, 0, 0), 1.0),)),
    ]
    for scene in scenes:
        features = features_for(scene)
        specialized = renderer.render_features(scene, features).color
        uber = renderer.render_features(scene, uber_features(features)).color
        np.testing.assert_allclose(uber, specialized, atol=1e-6)


def test_the_active_source_compiles_to_the_same_image(renderer):
    """What --print-shader shows is the program: it renders the identical image."""
    scene = blob_scene(size=16, image=24, jitter=True, shadows=True).replace(
        clips=(ClipPlane((1, 0, 0), 1.0),), lights=LIGHT
    )
    features = features_for(scene)
    expected = renderer.render_features(scene, features).color
    sources = renderer.source(features)
    active = {stage: Source(active_source(src), src.files) for stage, src in sources.items()}
    files = ("raycast.vert", "raycast.frag")
    with renderer.current() as ctx:
        original = renderer.programs.get(files, features)
        # the active text declares only this variant's uniforms: allow what the full files do
        compiled = dataclasses.replace(compile_program(ctx, active, features, "active source"),
                                       allowed=original.allowed)
        renderer.programs.replace(files, features, compiled)
    try:
        actual = renderer.render_features(scene, features).color
    finally:
        with renderer.current():
            renderer.raycast.forget(compiled)
            renderer.programs.replace(files, features, original)
            compiled.release()
    assert np.array_equal(actual, expected)


# ------------------------------------------------------------------ meshes


def _trimesh():
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        import trimesh  # the 'all' extra installs it; never skip in CI

        return trimesh
    return require_module("trimesh")


def ray_mesh(
    origin: np.ndarray, direction: np.ndarray, vertices: np.ndarray, faces: np.ndarray
) -> np.ndarray:
    """Nearest ray parameter s of a hit (Moller-Trumbore, float64), +inf where none."""
    o, d = origin.reshape(-1, 3), direction.reshape(-1, 3)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = b - a, c - a
    best = np.full(o.shape[0], np.inf)
    for i in range(0, o.shape[0], 256):
        oo, dd = o[i : i + 256, None, :], d[i : i + 256, None, :]
        p = np.cross(dd, e2)
        det = np.sum(e1 * p, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            tv = oo - a
            u = np.sum(tv * p, axis=-1) * inv
            q = np.cross(tv, e1)
            v = np.sum(dd * q, axis=-1) * inv
            s = np.sum(e2 * q, axis=-1) * inv
        ok = (np.abs(det) > 1e-12) & (u >= 0) & (v >= 0) & (u + v <= 1)
        best[i : i + 256] = np.where(ok, s, np.inf).min(axis=1)
    return best.reshape(origin.shape[:-1])


def test_a_mesh_sphere_inside_a_homogeneous_volume(renderer, tmp_path, output_dir):
    """Over the sphere: the volume in front composited over its flat colour;
    beside it: the full path; outside the box: the sphere alone."""
    trimesh = _trimesh()
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=5.0)
    sphere.apply_translation((8.0, 1.0, -2.0))  # pokes out of the box's +x face (x up to 13 > 10)
    sphere.export(tmp_path / "sphere.ply")
    mesh_color = (0.2, 0.8, 0.4)
    scene = homogeneous(
        0.04,
        Camera(eye=(8, 8, 42), target=(3, 0, 0), fov=40.0),
        shape=(20, 20, 20),
        image=(48, 40),
        step=0.5,
    ).replace(meshes=(MeshSpec(tmp_path / "sphere.ply", color=mesh_color, shading=False),))
    image, depth = renderer.render(scene, depth=True)

    origin, direction, t_offset, hit, s0, s1 = box_interval(scene)
    s_mesh = ray_mesh(origin, direction, np.asarray(sphere.vertices), np.asarray(sphere.faces))
    on_mesh = np.isfinite(s_mesh) & (s_mesh > -t_offset)
    length = np.where(hit, np.minimum(s1, np.where(on_mesh, s_mesh, np.inf)) - s0, 0.0)
    expected = emission_absorption(scene, length)
    volume_alpha = expected[..., 3].copy()
    expected[on_mesh, :3] += (1 - expected[on_mesh, 3:4]) * mesh_color
    expected[on_mesh, 3] = 1.0
    # rasterization decides silhouette pixels by its own rules: compare the rest
    edge = np.zeros_like(on_mesh)
    for axis in (0, 1):
        for shift in (1, -1):
            edge |= on_mesh != np.roll(on_mesh, shift, axis=axis)
    interior = ~edge
    assert on_mesh[interior].sum() > 60 and (~on_mesh[interior]).sum() > 600
    assert (on_mesh & ~hit).any(), "part of the sphere should lie outside the volume box"
    compare_images(
        np.where(interior[..., None], image, 0),
        np.where(interior[..., None], expected, 0),
        TOLERANCE["mesh"],
        output_dir,
    )
    # depth: the volume in front stays below A = 0.5, so the depth is the mesh's
    front = interior & on_mesh
    assert np.all(volume_alpha[front] < 0.5)
    np.testing.assert_allclose(depth[front], (t_offset + s_mesh)[front], atol=TOLERANCE["depth"])


def test_a_shaded_mesh_is_lit_by_the_head_light(renderer, tmp_path):
    """shading = true: diffuse toward the light; facing the camera it is brightest."""
    trimesh = _trimesh()
    trimesh.creation.icosphere(subdivisions=3, radius=6.0).export(tmp_path / "sphere.obj")
    scene = homogeneous(
        0.0, Camera(eye=(0, 0, 60), fov=30.0), shape=(16, 16, 16), image=(32, 32)
    ).replace(meshes=(MeshSpec(tmp_path / "sphere.obj", color=(1.0, 1.0, 1.0), shading=True),))
    image = renderer.render(scene)
    centre, rim = image[16, 16, 0], image[16, 11, 0]  # 5 of 6 px out: cos ~ 0.6
    assert 0.97 < centre <= 1.0 and 0.2 <= rim < 0.8 and image[0, 0, 3] == 0.0
