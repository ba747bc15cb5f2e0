"""Several volumes in one ray cast (issue 18; docs/volumes.md): the mixing model, blends, labels, masks.

Closed forms for homogeneous media (exact at any step: the boxes' faces cut
the pieces, so every piece lies in one set of media), GPU against the
reference integrator elsewhere, and the single-volume program untouched.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

import glvol
import glvol.reference
from glvol.camera import Camera
from glvol.errors import SceneError, UnsupportedError
from glvol.features import COUNTS, DERIVED, ENUMS, FLAGS, features_for, volumes_identifiers
from glvol.layers import IDENTITY, Label, LabelTable, Mask, VolumeLayer, label_volume
from glvol.scene import ClipPlane, RenderSettings, Scene
from glvol.shaders import assemble
from glvol.transfer import TransferFunction
from glvol.volume import Volume

from .helpers import TOLERANCE, blob_scene, compare_images, require_module

RED, GREEN, BLUE = np.eye(3)


def flat_tf(color, a: float) -> TransferFunction:
    """Every value has colour ``color`` and opacity ``a`` per reference step (1 voxel)."""
    return TransferFunction(((0.0, *color, a), (1.0, *color, a)))


def slab(shape_xyz, spacing=1.0) -> Volume:
    nx, ny, nz = shape_xyz
    return Volume(np.ones((nz, ny, nx), np.float32), (spacing,) * 3)


def translate(x=0.0, y=0.0, z=0.0, degrees_about_z=0.0):
    c, s = math.cos(math.radians(degrees_about_z)), math.sin(math.radians(degrees_about_z))
    return ((c, -s, 0.0, x), (s, c, 0.0, y), (0.0, 0.0, 1.0, z), (0.0, 0.0, 0.0, 1.0))


def looking_down(size=16, image=12, **render) -> dict:
    """Orthographic rays along -z through a 16-unit square."""
    settings = RenderSettings(width=image, height=image, **{"termination": 1.0, **render})
    return dict(render=settings, camera=Camera(eye=(0.0, 0.0, 60.0), up=(0.0, 1.0, 0.0),
                                               projection="orthographic", ortho_height=size * 0.75))


def sigma(a: float, voxel: float = 1.0) -> float:
    """Extinction per world unit of opacity ``a`` per reference step of one ``voxel`` (world units):
    a layer's TF means what it means for that volume alone."""
    return -math.log1p(-a) / voxel


def emission(color, s: float, length: float) -> np.ndarray:
    return np.asarray(color) * -math.expm1(-s * length)


# ------------------------------------------------------------------ closed forms


def overlapping_slabs(step: float, jitter: bool = False, blend: str | None = None) -> Scene:
    # A: z in [-4, 2] red, a = 0.3; B: z in [-2, 4] blue, a = 0.6; the camera at +z
    a = VolumeLayer(slab((20, 20, 6)), flat_tf(RED, 0.3), translate(z=-1.0))
    b = VolumeLayer(slab((40, 40, 12), 0.5), flat_tf(BLUE, 0.6), translate(z=1.0))
    return Scene.of_layers((a, b), **looking_down(step=step, jitter=jitter, blend=blend))


def overlapping_slabs_exact() -> np.ndarray:
    """B alone over 2, the mixture over 4, A alone over 2, front to back."""
    sa, sb = sigma(0.3), sigma(0.6, 0.5)
    mixed = (sa * RED + sb * BLUE) / (sa + sb)
    rgb = emission(BLUE, sb, 2) + math.exp(-2 * sb) * emission(mixed, sa + sb, 4) \
        + math.exp(-2 * sb - 4 * (sa + sb)) * emission(RED, sa, 2)
    alpha = 1 - math.exp(-6 * sa - 6 * sb)  # A and B each over 6
    return np.array([*rgb, alpha])


@pytest.mark.parametrize("step,jitter", [(0.5, False), (0.73, True), (3.1, False)])
def test_overlapping_slabs_reference_is_the_closed_form(step, jitter):
    out = glvol.reference.render(overlapping_slabs(step, jitter))
    np.testing.assert_allclose(out[6, 6], overlapping_slabs_exact(), atol=1e-6)  # float32 output


@pytest.mark.gl
@pytest.mark.parametrize("step,jitter", [(0.5, False), (0.73, True)])
def test_overlapping_slabs_gpu_is_the_closed_form(renderer, step, jitter):
    out = renderer.render(overlapping_slabs(step, jitter))
    # every pixel's ray runs along z through all three segments
    error = np.abs(out.astype(np.float64) - overlapping_slabs_exact()).max()
    assert error <= TOLERANCE["closed_form_oblique"], error


def test_mixing_differs_from_blending_the_layers_images():
    # the test above can fail: the additive blend of the two finished images is another picture
    mixed = glvol.reference.render(overlapping_slabs(0.5))[6, 6]
    added = glvol.reference.render(overlapping_slabs(0.5, blend="additive"))[6, 6]
    sa, sb = sigma(0.3), sigma(0.6, 0.5)
    expected_added = emission(RED, sa, 6) + emission(BLUE, sb, 6)
    np.testing.assert_allclose(added[:3], expected_added, atol=1e-6)
    assert abs(added[3] - (1 - math.exp(-6 * sa) * math.exp(-6 * sb))) < 1e-6
    assert np.abs(mixed[:3] - added[:3]).max() > 0.05


def half_covered(step: float, degrees: float) -> tuple[Scene, VolumeLayer]:
    # A: a 16 x 16 x 4 slab (spacing 1), green; B: 6 x 12 x 6 world units on a grid of 0.4,
    # rotated about z and moved to cover part of A (its z extent sticks out 1 each side)
    a = VolumeLayer(slab((16, 16, 4)), flat_tf(GREEN, 0.2))
    b = VolumeLayer(slab((15, 30, 15), 0.4), flat_tf(RED, 0.5), translate(x=3.0, y=0.5, degrees_about_z=degrees))
    return Scene.of_layers((a, b), **looking_down(image=24, step=step)), b


def half_covered_exact(scene: Scene, b: VolumeLayer) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel the closed form, and where the ray is clear of B's side faces (by a margin)."""
    settings = scene.render
    origin, _, _ = scene.camera.rays(settings.width, settings.height)
    box = origin.reshape(-1, 3) @ b.world_to_box()[:3, :3].T + b.world_to_box()[:3, 3]
    half = 0.5 * b.volume.extent
    inside = np.all(np.abs(box[:, :2]) < half[:2], axis=1)
    clear = np.all(np.abs(np.abs(box[:, :2]) - half[:2]) > 1e-3, axis=1)
    sa, sb = sigma(0.2), sigma(0.5, 0.4)
    mixed = (sa * GREEN + sb * RED) / (sa + sb)
    over_b = np.array([*(emission(RED, sb, 1) + math.exp(-sb) * emission(mixed, sa + sb, 4)
                         + math.exp(-sb - 4 * (sa + sb)) * emission(RED, sb, 1)), 1 - math.exp(-4 * sa - 6 * sb)])
    over_a = np.array([*emission(GREEN, sa, 4), 1 - math.exp(-4 * sa)])
    expected = np.where(inside[:, None], over_b, over_a)
    return expected.reshape(settings.height, settings.width, 4), clear.reshape(settings.height, settings.width)


@pytest.mark.parametrize("degrees", [0.0, 30.0])
def test_half_covered_slab_reference(degrees):
    scene, b = half_covered(0.6, degrees)
    expected, clear = half_covered_exact(scene, b)
    out = glvol.reference.render(scene)
    assert 0.2 < np.mean(np.all(expected == expected[0, 0], axis=-1)) < 0.9  # both kinds of pixel
    np.testing.assert_allclose(out[clear], expected[clear], atol=1e-6)


@pytest.mark.gl
def test_half_covered_rotated_slab_gpu(renderer):
    scene, b = half_covered(0.6, 30.0)
    expected, clear = half_covered_exact(scene, b)
    out = renderer.render(scene).astype(np.float64)
    assert np.abs(out[clear] - expected[clear]).max() <= TOLERANCE["closed_form_oblique"]


# ------------------------------------------------------------------ GPU vs reference


def mixed_scene(mode="dvr", blend=None, **render) -> Scene:
    blobs = glvol.Volume(glvol.synthetic.blobs(20), (1.0, 1.0, 1.2), name="blobs")
    sphere = glvol.Volume(glvol.synthetic.sphere(14), (1.3, 1.3, 1.3), name="sphere")
    tf_a = TransferFunction(((0.0, 0, 0, 0, 0), (0.5, 1.0, 0.3, 0.1, 0.15), (1.0, 1.0, 0.9, 0.2, 0.4)))
    tf_b = TransferFunction(((0.0, 0, 0, 0, 0), (0.6, 0.1, 0.4, 1.0, 0.2), (1.0, 0.2, 1.0, 0.8, 0.5)),
                            reference_step=0.7)
    a = VolumeLayer(blobs, tf_a)
    b = VolumeLayer(sphere, tf_b, translate(x=4.0, y=-2.0, z=1.5, degrees_about_z=25.0))
    settings = RenderSettings(width=40, height=36, mode=mode, blend=blend, **render)
    camera = Camera(eye=(25.0, 18.0, 45.0), fov=35.0)
    return Scene.of_layers((a, b), render=settings, camera=camera)


@pytest.mark.gl
@pytest.mark.parametrize("mode,blend", [("dvr", "mix"), ("dvr", "additive"), ("dvr", "max"),
                                        ("mip", "additive"), ("mip", "max")])
def test_gpu_matches_reference(renderer, output_dir, mode, blend):
    scene = mixed_scene(mode, blend, step=0.6)
    compare_images(renderer.render(scene), glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)


@pytest.mark.gl
def test_gpu_matches_reference_jitter_clip_background(renderer, output_dir):
    scene = mixed_scene(step=0.45, jitter=True, background=(0.1, 0.2, 0.3), skipping="none")
    scene = scene.replace(clips=(ClipPlane((0.3, 1.0, 0.2), 3.0),))
    out = renderer.render_outputs(scene, aov=("steps",))
    ref = glvol.reference.render_outputs(scene)
    compare_images(out.color, ref.color, TOLERANCE["same_step"], output_dir)
    np.testing.assert_array_equal(out.steps, ref.steps)  # the same pieces, segment by segment


# ------------------------------------------------------------------ blends


def two_separate_slabs(mode: str, blend: str) -> Scene:
    # A (red) and B (blue) side by side, B also behind A's right half
    a = VolumeLayer(slab((8, 16, 4)), flat_tf(RED, 0.3), translate(x=-2.0))
    b = VolumeLayer(slab((8, 16, 4)), flat_tf(BLUE, 0.6), translate(x=2.0, z=-4.0))
    return Scene.of_layers((a, b), **looking_down(image=16, mode=mode, blend=blend))


@pytest.mark.gl
@pytest.mark.parametrize("blend", ["additive", "max"])
@pytest.mark.parametrize("mode", ["dvr", "mip"])
def test_blends_closed_form(mode, blend, renderer):
    scene = two_separate_slabs(mode, blend)
    sa, sb = sigma(0.3), sigma(0.6)
    if mode == "dvr":
        a = np.array([*emission(RED, sa, 4), -math.expm1(-4 * sa)])
        b = np.array([*emission(BLUE, sb, 4), -math.expm1(-4 * sb)])
    else:  # the TF of the maximum (1.0), rgb = c a, alpha = a
        a, b = np.array([*(0.3 * RED), 0.3]), np.array([*(0.6 * BLUE), 0.6])
    both = a + b if blend == "additive" else np.maximum(a, b)
    if mode == "dvr" and blend == "additive":
        both[3] = 1 - (1 - a[3]) * (1 - b[3])
    # pixel columns: x in (-6, -2) A only, (-2, 2) A and B, (2, 6) B only
    columns = {"a": 3, "both": 7, "b": 12}
    for out in (glvol.reference.render(scene), renderer.render(scene)):
        np.testing.assert_allclose(out[8, columns["a"]], a, atol=2e-6)
        np.testing.assert_allclose(out[8, columns["b"]], b, atol=2e-6)
        np.testing.assert_allclose(out[8, columns["both"]], both, atol=2e-6)


# ------------------------------------------------------------------ labels and masks


def label_scene(filter: str = "linear", boundaries: str = "nearest") -> Scene:
    # labels 1 | 3 meet at a plane tilted in x-z; label 2 exists in the table (green) but not in the data
    k, j, i = np.mgrid[0:12, 0:12, 0:12]
    data = np.where(i + 0.5 * k < 9, 1, 3).astype(np.int32)
    table = LabelTable((Label(1, tuple(RED), 0.4), Label(2, tuple(GREEN), 0.9), Label(3, tuple(BLUE), 0.4)),
                       boundaries=boundaries)
    labels = VolumeLayer(label_volume(data), labels=table)
    camera = Camera(eye=(30.0, 10.0, 35.0), fov=30.0)
    return Scene.of_layers((labels,), render=RenderSettings(width=40, height=40, filter=filter, step=0.3),
                           camera=camera)


@pytest.mark.gl
def test_label_boundaries_show_only_the_labels_that_meet(renderer, output_dir):
    scene = label_scene()
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"], output_dir)
    for out in (gpu, ref):
        assert np.max(out[..., 1]) == 0.0  # label 2 is never invented between 1 and 3
        # some pixels see both labels (the boundary), some only one
        both = (out[..., 0] > 0.01) & (out[..., 2] > 0.01)
        assert 0 < both.sum() < (out[..., 3] > 0.01).sum()


@pytest.mark.gl
def test_opaque_labels_in_front_of_a_medium(renderer):
    # an opaque label (optical depth stored as 1e30) in front: its colour exactly, nothing of what is behind
    labels = VolumeLayer(label_volume(np.ones((2, 16, 16), np.uint8)), labels=LabelTable((Label(1, (0.2, 0.4, 0.8),
                                                                                                1.0),)),
                         transform=translate(z=3.0))
    body = VolumeLayer(slab((16, 16, 4)), flat_tf(RED, 0.5))
    scene = Scene.of_layers((labels, body), **looking_down(image=8, step=0.7))
    for out in (renderer.render(scene), glvol.reference.render(scene)):
        np.testing.assert_allclose(out[4, 4], [0.2, 0.4, 0.8, 1.0], atol=2e-6)


@pytest.mark.gl
def test_smooth_label_boundaries_mix_only_the_labels_that_meet(renderer, output_dir):
    # label_boundaries = "smooth": each label's indicator interpolated; still no label 2 between 1 and 3
    scene = label_scene(boundaries="smooth")
    gpu = renderer.render(scene)
    ref = glvol.reference.render(scene)
    compare_images(gpu, ref, TOLERANCE["same_step"], output_dir)  # texelFetch and float32 weights: measured 2e-6
    nearest = glvol.reference.render(label_scene())
    for out in (gpu, ref):
        assert np.max(out[..., 1]) == 0.0
    assert np.abs(ref - nearest).max() > 0.01  # a different reconstruction of the same labels
    assert features_for(scene).smooth_labels == 1 and features_for(label_scene()).smooth_labels == 0


def test_label_table_defaults_and_the_palette():
    table = LabelTable((Label(2, (0.5, 0.5, 0.5), 0.8, False, "hidden"),))
    rgba = table.rgba(4)
    assert rgba[0, 3] == 0.0  # label 0: the background, invisible
    assert rgba[2, 3] == 0.0  # visible = false
    np.testing.assert_allclose(rgba[1], [0.9, 0.1, 0.1, 0.5])  # the palette's first colour, default opacity
    assert table.entry(3).name == "label 3"


@pytest.mark.parametrize("dtype", [bool, np.uint8, np.uint16, np.int32, np.int64])
def test_label_volumes_of_every_integer_type(dtype):
    data = (np.arange(27).reshape(3, 3, 3) % 2).astype(dtype)
    vol = label_volume(data)
    np.testing.assert_array_equal(vol.data, data.astype(np.int64))
    assert vol.data.dtype in (np.uint8, np.uint16)


@pytest.mark.parametrize("data,match", [(np.full((2, 2, 2), -1, np.int32), "0..16383"),
                                        (np.full((2, 2, 2), 70000, np.int32), "0..16383"),
                                        (np.full((2, 2, 2), 0.5, np.float32), "whole numbers")])
def test_bad_labels_are_one_line_errors(data, match):
    with pytest.raises(SceneError, match=match):
        label_volume(data)


def masked_scene() -> Scene:
    # a homogeneous slab restricted to label 2 of an invisible mask: labels 1 (x < 0) | 2 (x >= 0)
    k, j, i = np.mgrid[0:4, 0:16, 0:16]
    labels = label_volume(np.where(i < 8, 1, 2))
    mask = VolumeLayer(labels, labels=LabelTable(), visible=False)
    body = VolumeLayer(slab((32, 32, 8), 0.5), flat_tf(GREEN, 0.25), mask=Mask(1, (2,)))
    return Scene.of_layers((body, mask), **looking_down(image=16, step=0.7))


@pytest.mark.gl
def test_mask_restricts_a_volume_to_chosen_labels(renderer):
    scene = masked_scene()
    expected = np.array([*emission(GREEN, sigma(0.25, 0.5), 4), -math.expm1(-4 * sigma(0.25, 0.5))])
    for out in (glvol.reference.render(scene), renderer.render(scene)):
        np.testing.assert_allclose(out[8, 4], 0.0, atol=0)  # label 1: masked out
        np.testing.assert_allclose(out[8, 12], expected, atol=2e-6)  # label 2: kept


def test_label_nifti_next_to_its_image(tmp_path):
    nib = require_module("nibabel")
    rng = np.random.default_rng(3)
    image = rng.random((6, 5, 4)).astype(np.float32)  # NIfTI (i, j, k)
    affine = np.diag([-1.5, -1.0, 2.0, 1.0])  # LPS-ish: flips that the reader maps to RAS
    nib.save(nib.Nifti1Image(image, affine), tmp_path / "image.nii.gz")
    nib.save(nib.Nifti1Image((image > 0.5).astype(np.int16) * 3, affine), tmp_path / "labels.nii.gz")
    (tmp_path / "s.toml").write_text(
        '[[volume]]\npath = "image.nii.gz"\n[volume.transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.5]]\n'
        '[[volume]]\npath = "labels.nii.gz"\nlabels = true\n')
    scene = Scene.load(tmp_path / "s.toml")
    img, lab = scene.layers[0].volume, scene.layers[1].volume
    assert img.spacing == lab.spacing == (1.5, 1.0, 2.0)
    np.testing.assert_array_equal(lab.data, (img.data > 0.5) * 3)  # the same orientation rules


def test_label_nrrd_next_to_its_image(tmp_path):
    nrrd = require_module("nrrd")
    rng = np.random.default_rng(4)
    image = rng.random((5, 4, 3)).astype(np.float32)  # NRRD (i, j, k), fastest first
    header = {"space": "left-posterior-superior", "space directions": np.diag([0.5, 0.75, 2.0]),
              "space origin": [0.0, 0.0, 0.0]}
    nrrd.write(str(tmp_path / "image.nrrd"), image, header)
    nrrd.write(str(tmp_path / "labels.nrrd"), (image > 0.4).astype(np.int32) * 7, header)
    (tmp_path / "s.toml").write_text(
        '[[volume]]\npath = "image.nrrd"\n[volume.transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.5]]\n'
        '[[volume]]\npath = "labels.nrrd"\nlabels = true\n')
    scene = Scene.load(tmp_path / "s.toml")
    img, lab = scene.layers[0].volume, scene.layers[1].volume
    assert img.spacing == lab.spacing == (0.5, 0.75, 2.0)
    np.testing.assert_array_equal(lab.data, (img.data > 0.4) * 7)
    assert lab.data.dtype == np.uint8


# ------------------------------------------------------------------ the single-volume program


def test_a_single_volume_program_is_unchanged():
    """No define or code of several volumes reaches the program of a scene with one [volume]."""
    expected = set(ENUMS) | set(FLAGS) | set(COUNTS) | set(DERIVED)
    for name, allowed in ENUMS.items():
        expected |= {f"{name}_{v.upper().replace('-', '_')}" for v in allowed}
    for scene in (blob_scene(), blob_scene(mode="mip", jitter=True), blob_scene(shading=True)):
        features = features_for(scene)
        assert features.volume_count == 0 and "blend" not in features.summary()
        text = assemble("raycast.frag", features).text
        defined = set(re.findall(r"^#define (\w+) ", text, re.M))
        assert defined >= expected
        assert not (defined & volumes_identifiers())
        assert "volumes.frag" not in text and "u_layers" not in text and "VOLUME_COUNT" not in text


def test_a_layers_program_defines_its_features():
    features = features_for(mixed_scene(blend="max"))
    assert (features.volume_count, features.blend) == (2, "max")
    text = assemble("volumes.frag", features).text
    assert "#define VOLUME_COUNT 2" in text and "#define BLEND 2" in text


# ------------------------------------------------------------------ per-volume empty-space skipping


def sparse_layers(**render) -> Scene:
    # two small structures in large empty boxes on different grids, one rotated
    a = np.zeros((48, 48, 48), np.float32)
    a[5:15, 30:40, 8:20] = 1.0
    b = np.zeros((32, 40, 24), np.float32)
    b[20:28, 4:12, 10:16] = 1.0
    tf = lambda c: TransferFunction(((0.0, *c, 0.0), (0.4, *c, 0.0), (1.0, *c, 0.3)))  # noqa: E731
    rotated = ((0.8, -0.6, 0.0, 5.0), (0.6, 0.8, 0.0, -3.0), (0.0, 0.0, 1.0, 2.0), (0.0, 0.0, 0.0, 1.0))
    layers = (VolumeLayer(Volume(a), tf((1.0, 0.3, 0.1))), VolumeLayer(Volume(b, (1.5,) * 3), tf((0.1, 0.4, 1.0)),
                                                                        rotated))
    return Scene.of_layers(layers, render=RenderSettings(width=48, height=48, **render),
                           camera=Camera(eye=(60.0, 40.0, 90.0), fov=40.0))


@pytest.mark.gl
def test_per_volume_skipping_is_exact_and_skips(renderer, output_dir):
    scene = sparse_layers(jitter=True)
    plain = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    skipped = renderer.render_outputs(scene, aov=("steps",))  # "auto": each layer's occupied box
    assert renderer.last_features.skipping == "proxy"
    # the pieces marched are the same pieces; those left out add exactly nothing
    compare_images(skipped.color, plain.color, TOLERANCE["skipping"], output_dir)
    assert skipped.steps.sum() < 0.7 * plain.steps.sum()
    assert np.all(skipped.steps <= plain.steps)
    compare_images(skipped.color, glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)


def test_skipping_of_several_volumes_resolves_and_refuses():
    assert features_for(sparse_layers()).skipping == "proxy"
    assert features_for(sparse_layers(mode="mip")).skipping == "none"
    with pytest.raises(UnsupportedError, match="skipping = 'proxy' is not implemented .* mode 'mip'"):
        glvol.reference.render(sparse_layers(mode="mip", skipping="proxy"))


def test_print_shader_shows_only_what_the_layers_use(tmp_path, capsys):
    from glvol import cli

    text = (LAYERS_TOML + '[render]\nwidth = 8\nheight = 8\n')
    (tmp_path / "plain.toml").write_text(text)
    np.save(tmp_path / "labels.npy", np.arange(24).reshape(2, 3, 4) % 3)
    (tmp_path / "labels.toml").write_text(text.replace('synthetic = "sphere"\nsize = 6\n[volume.transfer]\n'
                                                       'points = [[0, 0, 0, 0, 0], [1, 0, 0, 1, 0.5]]\n',
                                                       'path = "labels.npy"\nlabels = true\n'))
    shown = {}
    for name in ("plain", "labels"):
        assert cli.main(["render", str(tmp_path / f"{name}.toml"), "--print-shader"]) == 0
        shown[name] = capsys.readouterr().out
    assert "volume_count=2" in shown["plain"] and "uniform sampler3D u_layers[VOLUME_COUNT]" in shown["plain"]
    assert "is_label" not in shown["plain"] and "is_label" in shown["labels"]
    assert "u_occupied_lo" in shown["plain"]  # skipping auto = proxy in dvr


LAYERS_TOML = """[[volume]]
synthetic = "blobs"
size = 8
[volume.transfer]
points = [[0, 0, 0, 0, 0], [1, 1, 0, 0, 0.5]]
[[volume]]
synthetic = "sphere"
size = 6
[volume.transfer]
points = [[0, 0, 0, 0, 0], [1, 0, 0, 1, 0.5]]
"""


# ------------------------------------------------------------------ refusals and edits


@pytest.mark.parametrize("change,match", [
    (dict(skipping="segments"), "skipping"), (dict(shading=True), "shading"), (dict(filter="cubic"), "cubic"),
    (dict(mode="iso"), "mode 'iso'"), (dict(mode="mip", blend="mix"), "blend = 'mix'"),
    (dict(brick_size=8), "bricks"), (dict(shadows=True), "shadows"),
])
def test_unsupported_combinations_are_one_line(change, match):
    scene = mixed_scene()
    scene = scene.replace(render=dataclasses.replace(scene.render, **change),
                          isos=(glvol.scene.IsoSurface(0.5),) if change.get("mode") == "iso" else ())
    with pytest.raises(UnsupportedError, match=match) as info:
        glvol.reference.render(scene)
    assert "\n" not in str(info.value)


def test_scene_errors_name_the_entry(tmp_path):
    base = '[[volume]]\nsynthetic = "sphere"\nsize = 4\n[volume.transfer]\npoints = [[0, 0, 0, 0, 0]]\n'
    cases = {
        base + "[[volume]]\nsynthetic = \"blobs\"\nsize = 4\n": "[[volume]][1]: [volume.transfer] is required",
        base.replace("size = 4", "size = 4\nmask = 0"): "[[volume]][0] mask",
        base + '[transfer]\npoints = [[0, 0, 0, 0, 0]]\n': "each volume has its own",
        base.replace("size = 4", "size = 4\ntransform = [[1, 0], [0, 1]]"): "transform: expected 4 rows",
        base.replace("size = 4", "size = 0"): "[[volume]][0] size",
        base.replace("size = 4", "size = 4\nlabels = true"): "[[volume]][0] labels: a synthetic volume",
        base * 5: "[[volume]]: expected 1..4 entries, got 5",
        base.replace("size = 4", "size = 4\nmask_labels = [1]"): "[[volume]][0] mask_labels: only with mask",
        base.replace("size = 4", "size = 4\nlabel_opacity = 0.5"): "[[volume]][0] label_opacity: only for a label",
        base.replace("size = 4", "size = 4\ncolour = 1"): "[[volume]][0]: unknown key 'colour'",
        base.replace("[[0, 0, 0, 0, 0]]", "[[0, 0, 0, 0, 2]]"): "[[volume]][0].transfer",
        '[volume]\nsynthetic = "sphere"\n[transfer]\npoints = [[0, 0, 0, 0, 0]]\n[render]\nblend = "max"\n':
            "blend: only for several volumes",
    }
    for text, match in cases.items():
        (tmp_path / "s.toml").write_text(text)
        with pytest.raises(SceneError, match=re.escape(match)) as info:
            Scene.load(tmp_path / "s.toml")
        assert "\n" not in str(info.value)


@pytest.mark.gl
def test_a_transfer_edit_uploads_no_volume(renderer):
    scene = mixed_scene()
    renderer.render(scene)
    before = renderer.layers.uploads
    edited = Scene.of_layers((scene.layers[0], VolumeLayer(scene.layers[1].volume, flat_tf(GREEN, 0.1),
                                                           scene.layers[1].transform)),
                             render=scene.render, camera=scene.camera)
    renderer.render(edited)
    assert renderer.layers.uploads == before


@pytest.mark.gl
def test_sample_budgets_count_every_layer(renderer):
    scene = mixed_scene(step=1e-4)
    with pytest.raises(SceneError, match=r"reference: \[\[volume\]\] \(2 volumes\).*REFERENCE_MAX_SAMPLES") as info:
        glvol.reference.render(scene)
    assert "\n" not in str(info.value)
    with pytest.raises(SceneError, match=r"MAX_SAMPLES_PER_RAY|DRIVER_LOOP_LIMIT"):
        renderer.render(scene)


def test_a_scene_built_in_code_saves_each_layer_beside_it(tmp_path):
    scene = masked_scene()
    layers = (scene.layers[0], dataclasses.replace(scene.layers[1], transform=translate(1.0, 2.0, 3.0, 40.0)))
    scene = Scene.of_layers(layers, render=scene.render.__class__(blend="max"), camera=scene.camera)
    path = scene.save(tmp_path / "s.toml")
    assert sorted(p.name for p in tmp_path.glob("*.npy")) == ["s.volume0.npy", "s.volume1.npy"]
    again = Scene.load(path)
    assert again.render == scene.render
    for a, b in zip(scene.layers, again.layers, strict=True):
        assert (a.transfer, a.transform, a.labels, a.mask, a.visible) == (b.transfer, b.transform, b.labels,
                                                                          b.mask, b.visible)
        np.testing.assert_array_equal(a.volume.data, b.volume.data)


def test_the_viewer_refuses_several_volumes_in_one_line(tmp_path, capsys):
    from glvol import cli

    (tmp_path / "s.toml").write_text(LAYERS_TOML)
    assert cli.main(["view", str(tmp_path / "s.toml"), "--frames", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not implemented in the viewer" in err


def test_duplicate_labels_are_an_error():
    with pytest.raises(SceneError, match="label 2 is listed twice"):
        LabelTable((Label(2, (1.0, 0.0, 0.0)), Label(2, (0.0, 1.0, 0.0))))


def test_identity_is_the_default_transform():
    assert VolumeLayer(slab((2, 2, 2)), flat_tf(RED, 0.1)).transform == IDENTITY


def test_the_error_aov_and_sort_last_refuse_several_volumes_in_one_line():
    scene = mixed_scene()
    with pytest.raises(UnsupportedError, match='aov "error"') as info:
        glvol.reference.render_outputs(scene, aov=("error",))
    assert "\n" not in str(info.value)
    from glvol.support import check_sort_last_supported

    with pytest.raises(UnsupportedError, match="several volumes") as info:
        check_sort_last_supported(scene, glvol.features.features_for(scene))
    assert "\n" not in str(info.value)
