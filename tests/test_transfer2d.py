"""2-D transfer functions (value x gradient magnitude, [transfer2d]): closed form, GPU vs reference,
the program of a scene without one, refusals, scene files."""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import glvol
from glvol.camera import Camera
from glvol.errors import SceneError, UnsupportedError
from glvol.features import features_for
from glvol.reference.raycast import camera_rays
from glvol.scene import RenderSettings, Scene
from glvol.shaders import active_source, assemble, glsl_dir
from glvol.transfer2d import TransferFunction2D, Widget

from .helpers import TOLERANCE, blob_scene, compare_images

# ------------------------------------------------------------------ closed form: a boundary only |grad v| selects
#
# The field varies along x only: 0 up to voxel 4, a gentle ramp 0 -> 1 over
# 32 voxels (|grad v| = 1/32 per world unit), a steep drop 1 -> 0 over 4
# voxels (|grad v| = 1/4), 0 beyond.  Both ramps pass through every value in
# [0, 1], so any 1-D TF that makes the steep side visible makes the gentle
# side visible at the same values; the 2-D TF below (one rectangle over all
# values and |grad v| in [0.15, 0.35]) selects only the steep side.
#
# Orthographic rays along -z see one value and one gradient along their whole
# path through the box (depth L = NZ voxels): a homogeneous medium, so with
# opacity correction the pixel is exactly alpha = 1 - (1 - A)^(L / d_ref) and
# colour C * alpha where the rectangle holds, and 0 elsewhere, at any step.
# Central differences one voxel apart are exact inside a linear segment: the
# test reads only pixels whose x lies at least one voxel inside a segment.

NX, NY, NZ = 48, 4, 16
GENTLE = (4, 36)   # voxel indices where the gentle ramp starts and ends
STEEP = (36, 40)   # ... the steep drop
A, C = 0.1, (0.9, 0.5, 0.2)


def boundary_profile() -> np.ndarray:
    x = np.arange(NX, dtype=np.float64)
    v = np.interp(x, [0, GENTLE[0], GENTLE[1], STEEP[1], NX - 1], [0.0, 0.0, 1.0, 0.0, 0.0])
    return v


def boundary_scene(step: float = 0.5) -> Scene:
    v = boundary_profile().astype(np.float32)
    data = np.broadcast_to(v[None, None, :], (NZ, NY, NX)).copy()
    tf = TransferFunction2D(value_range=(0.0, 1.0), gradient_range=(0.0, 0.5), resolution=(11, 51),
                            widgets=(Widget("rectangle", value=(0.0, 1.0), gradient=(0.15, 0.35), color=C,
                                            opacity=A),))
    camera = Camera(eye=(0.0, 0.0, 40.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), projection="orthographic",
                    ortho_height=8.0)
    settings = RenderSettings(width=96, height=16, step=step, skipping="none", termination=1.0)
    return Scene(volume=glvol.Volume(data), transfer2d=tf, render=settings, camera=camera)


def boundary_expectation(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(selected pixels, gentle pixels, expected premultiplied RGBA) of the pixels the closed form covers."""
    rays = camera_rays(scene, scene.world_step)
    w, h = scene.render.width, scene.render.height
    x_index = (rays.origin[:, 0] + 0.5 * NX) - 0.5  # index coordinate of each pixel's column (spacing 1)
    x_index = x_index.reshape(h, w)
    inside = rays.hit.reshape(h, w)
    steep = inside & (x_index >= STEEP[0] + 1) & (x_index <= STEEP[1] - 1)
    gentle = inside & (x_index >= GENTLE[0] + 1) & (x_index <= GENTLE[1] - 1)
    alpha = 1.0 - (1.0 - A) ** (NZ / 1.0)
    expected = np.zeros((h, w, 4))
    expected[steep, :3] = np.asarray(C) * alpha
    expected[steep, 3] = alpha
    return steep, gentle, expected


def test_the_boundary_profile_defeats_a_value_tf():
    v = boundary_profile()
    gentle = v[GENTLE[0] + 1: GENTLE[1]]
    steep = v[STEEP[0] + 1: STEEP[1]]
    # every value of the steep side is also a value of the gentle side (between two of its voxels)
    assert gentle.min() < steep.min() and steep.max() < gentle.max()


@pytest.mark.parametrize("step", [0.5, 0.3])
def test_reference_matches_the_closed_form(step):
    scene = boundary_scene(step)
    steep, gentle, expected = boundary_expectation(scene)
    assert steep.sum() >= 8 and gentle.sum() >= 100
    image = glvol.reference.render(scene)
    # float64: only rounding, summed over ~50 pieces
    np.testing.assert_allclose(image[steep | gentle], expected[steep | gentle], atol=1e-12)


@pytest.mark.gl
@pytest.mark.parametrize("step", [0.5, 0.3])
def test_gpu_matches_the_closed_form(renderer, step):
    scene = boundary_scene(step)
    steep, gentle, expected = boundary_expectation(scene)
    image = renderer.render(scene)
    # float32: the table's corrected alpha and T -= T * alpha over <= 54 pieces, the last one's
    # partial opacity through exp/log (~1e-7 each); gentle pixels are exactly 0 (zero nodes).
    assert np.all(image[gentle] == 0.0)
    np.testing.assert_allclose(image[steep], expected[steep], atol=TOLERANCE["closed_form_oblique"])


# ------------------------------------------------------------------ GPU vs reference

def widget_tf(**changes) -> TransferFunction2D:
    widgets = (
        Widget("triangle", gradient=(0.0, 0.2), value=0.45, width=0.5, color=(1.0, 0.6, 0.2), opacity=0.5),
        Widget("rectangle", gradient=(0.0, 0.04), value=(0.6, 1.0), color=(0.2, 0.4, 1.0), opacity=0.25),
    )
    args = dict(value_range=(0.0, 1.0), gradient_range=(0.0, 0.2), widgets=widgets, resolution=(256, 64))
    args.update(changes)
    return TransferFunction2D(**args)


def tf2d_blob_scene(**render) -> Scene:
    scene = blob_scene(size=24, image=40, **{"skipping": "none", **render})
    return scene.replace(transfer=None, transfer2d=widget_tf())


@pytest.mark.gl
@pytest.mark.parametrize("render", [{}, {"shading": True}, {"jitter": True, "step": 0.8},
                                    {"filter": "cubic"}, {"opacity_correction": False}])
def test_gpu_matches_reference_with_widgets(renderer, output_dir, render):
    scene = tf2d_blob_scene(**render)
    compare_images(renderer.render(scene), glvol.reference.render(scene),
                   TOLERANCE["cubic" if render.get("filter") == "cubic" else "same_step"], output_dir)


@pytest.mark.gl
def test_gpu_matches_reference_with_a_table_and_integer_storage(renderer, output_dir):
    # uint8 storage: the value and gradient maps carry the storage scale (texel -> data units);
    # linear-exact filtering keeps llvmpipe's 8-bit filter weights out of it.
    rng = np.random.default_rng(7)
    g, v = np.meshgrid(np.linspace(0, 1, 24), np.linspace(0, 1, 40), indexing="ij")
    table = np.stack([v, 1 - v, g, 0.4 * np.clip(np.sin(6 * v) * g + 0.1 * rng.random(v.shape), 0, 1)], axis=-1)
    blobs = glvol.synthetic.blobs(24)
    data = np.round(blobs / blobs.max() * 200).astype(np.uint8)
    tf = TransferFunction2D(value_range=(20.0, 220.0), gradient_range=(0.0, 40.0), table=table)
    scene = blob_scene(size=24, image=40, skipping="none", filter="linear-exact").replace(
        volume=glvol.Volume(data), transfer=None, transfer2d=tf)
    image = renderer.render(scene)
    assert image[..., 3].max() > 0.3
    compare_images(image, glvol.reference.render(scene), TOLERANCE["same_step"], output_dir)


# ------------------------------------------------------------------ the program of a scene without a 2-D TF

def _without_transfer_2d(root: Path) -> None:
    """Remove lib/transfer2d.glsl and every ``#if TRANSFER_2D`` / ``#if !TRANSFER_2D`` block (keeping
    the branch a program without the feature compiles): the shader tree as it was before the feature."""
    (root / "lib" / "transfer2d.glsl").unlink()
    for path in root.rglob("*"):
        if path.suffix not in (".glsl", ".frag", ".vert", ".comp"):
            continue
        out: list[str] = []
        stack: list[tuple[bool, bool]] = []  # (this block is a TRANSFER_2D block, keep its current branch)
        keep = True
        for line in path.read_text().splitlines():
            m = re.match(r"^\s*#\s*(if|ifdef|ifndef|elif|else|endif)\b(.*)$", line)
            if m and m.group(1).startswith("if"):
                cond = m.group(2).strip()
                mine = m.group(1) == "if" and cond in ("TRANSFER_2D", "!TRANSFER_2D")
                stack.append((mine, keep))
                if mine:
                    keep = keep and cond.startswith("!")
                    continue
            elif m and stack and stack[-1][0]:
                mine, outer = stack[-1]
                assert m.group(1) != "elif", f"{path.name}: #elif in a TRANSFER_2D block"
                if m.group(1) == "else":
                    keep = outer and not keep
                else:
                    keep = outer
                    stack.pop()
                continue
            elif m and m.group(1) == "endif":
                stack.pop()
            if keep:
                out.append(line)
        path.write_text("\n".join(out) + "\n")


def _code(text: str) -> str:
    """Active source less the two defines the feature adds (TRANSFER_2D 0, TF2D_IMAGE_UNIT), which no code uses."""
    return "\n".join(line for line in text.splitlines()
                     if not re.match(r"#define (TRANSFER_2D|TF2D_IMAGE_UNIT) ", line))


@pytest.mark.parametrize("render", [{}, {"shading": True}, {"preintegrated": True}, {"mode": "mip"},
                                    {"shading": True, "shadows": True, "jitter": True}, {"mode": "average"}])
def test_a_scene_without_a_2d_tf_compiles_the_program_it_did_before(tmp_path, render):
    root = tmp_path / "glsl"
    shutil.copytree(glsl_dir(), root)
    _without_transfer_2d(root)
    scene = blob_scene(size=12, image=16, **render)
    features = features_for(scene)
    assert not features.transfer_2d
    for stage in ("raycast.frag", "raycast.vert"):
        now = active_source(assemble(stage, features))
        before = active_source(assemble(stage, features, root=root))
        assert _code(now) == _code(before), stage
        assert "tf2d" not in now and "transfer2d" not in now


def test_the_2d_tf_appears_in_the_program_only_when_used():
    scene = tf2d_blob_scene()
    features = features_for(scene)
    assert features.transfer_2d and "transfer_2d" in features.summary()
    text = active_source(assemble("raycast.frag", features))
    assert "// ---- lib/transfer2d.glsl" in text and "c = tf2d_lookup(value, length(g))" in text
    assert "tf_lookup(value)" not in text  # the 1-D lookup is not in the march
    plain = active_source(assemble("raycast.frag", features_for(blob_scene(size=12, image=16))))
    assert "tf2d" not in plain


# ------------------------------------------------------------------ refusals

@pytest.mark.parametrize(("render", "message"), [
    ({"mode": "mip"}, 'mode "dvr" only'),
    ({"preintegrated": True}, "preintegrated = true"),
    ({"accumulation": "log"}, 'accumulation = "log"'),
    ({"shadows": True}, "shadows = true"),
    ({"occlusion": True}, "occlusion = true"),
    ({"skipping": "proxy"}, "skipping = 'proxy'"),
])
def test_unsupported_combinations_are_refused_in_one_line(render, message):
    scene = tf2d_blob_scene(**render)
    with pytest.raises(UnsupportedError, match=re.escape(message)) as info:
        glvol.reference.render(scene)
    assert "\n" not in str(info.value) and "[transfer2d]" in str(info.value)


def test_skipping_auto_resolves_to_none():
    assert features_for(tf2d_blob_scene(skipping="auto")).skipping == "none"


@pytest.mark.gl
def test_bricked_rendering_refuses_a_2d_tf(renderer):
    scene = tf2d_blob_scene(brick_size=8)
    with pytest.raises(UnsupportedError, match=re.escape("[transfer2d] is not implemented")):
        renderer.render(scene)


# ------------------------------------------------------------------ scene files

SCENE = """
[volume]
synthetic = "blobs"
size = 12

[transfer2d]
value_range = [0.0, 1.0]
gradient_range = [0.0, 0.25]
resolution = [64, 16]
reference_step = 0.5

[[transfer2d.widget]]
shape = "triangle"
value = 0.5
width = 0.4
gradient = [0.02, 0.25]
color = [1.0, 0.8, 0.6]
opacity = 0.7

[[transfer2d.widget]]
shape = "rectangle"
value = [0.6, 0.9]
gradient = [0.0, 0.05]
color = [0.1, 0.2, 0.9]
opacity = 0.2

[render]
width = 16
height = 16
"""


def test_widgets_load_and_round_trip(tmp_path):
    (tmp_path / "a.toml").write_text(SCENE)
    a = Scene.load(tmp_path / "a.toml")
    tf = a.transfer2d
    assert a.transfer is None and tf.resolution == (64, 16) and tf.nodes.shape == (16, 64, 4)
    assert tf.widgets[0].shape == "triangle" and tf.widgets[1].value == (0.6, 0.9)
    assert a.reference_length == 0.5
    b = Scene.load(a.save(tmp_path / "b.toml"))
    assert b.transfer2d == a.transfer2d and b.transfer2d.widgets == a.transfer2d.widgets
    np.testing.assert_array_equal(b.transfer2d.nodes, a.transfer2d.nodes)


def test_table_file_loads_and_round_trips(tmp_path):
    table = np.random.default_rng(3).random((5, 7, 4))
    np.save(tmp_path / "tf2d.npy", table)
    text = SCENE[:SCENE.index("resolution")] + 'table = "tf2d.npy"\n\n[render]\nwidth = 16\nheight = 16\n'
    (tmp_path / "a.toml").write_text(text)
    a = Scene.load(tmp_path / "a.toml")
    np.testing.assert_array_equal(a.transfer2d.nodes, table)
    (tmp_path / "sub").mkdir()
    saved = a.save(tmp_path / "sub" / "b.toml")
    assert 'table = "../tf2d.npy"' in saved.read_text()
    assert Scene.load(saved).transfer2d == a.transfer2d
    # a table built in code is written beside the scene
    code = a.replace(transfer2d=dataclasses.replace(a.transfer2d, path=None))
    again = Scene.load(code.save(tmp_path / "c.toml"))
    assert (tmp_path / "c.tf2d.npy").is_file() and again.transfer2d == a.transfer2d


def test_evaluate_is_bilinear_between_nodes_and_constant_beyond():
    table = np.zeros((2, 3, 4))
    table[..., 3] = [[0.0, 0.2, 0.4], [0.6, 0.8, 1.0]]
    tf = TransferFunction2D(value_range=(10.0, 20.0), gradient_range=(0.0, 2.0), table=table)
    a = tf.evaluate(np.array([10.0, 12.5, 15.0, 30.0, -5.0]), np.array([0.0, 1.0, 2.0, 1.0, 9.0]))[:, 3]
    np.testing.assert_allclose(a, [0.0, 0.5 * (0.1 + 0.7), 0.8, 0.5 * (0.4 + 1.0), 0.6])


def test_widgets_combine_as_one_medium():
    red = Widget("rectangle", value=(0.0, 1.0), gradient=(0.0, 1.0), color=(1.0, 0.0, 0.0), opacity=0.5)
    blue = Widget("rectangle", value=(0.0, 1.0), gradient=(0.0, 1.0), color=(0.0, 0.0, 1.0), opacity=0.25)
    tf = TransferFunction2D(value_range=(0.0, 1.0), gradient_range=(0.0, 1.0), widgets=(red, blue),
                            resolution=(2, 2))
    np.testing.assert_allclose(tf.nodes[0, 0], [2 / 3, 0.0, 1 / 3, 1 - 0.5 * 0.75])
    tri = Widget("triangle", value=0.5, width=0.4, gradient=(0.0, 1.0), opacity=1.0)
    # at g = 0.5 the triangle is 0.2 wide: the tent is 1 at 0.5, 0.5 at 0.55, 0 at 0.6
    opacity = tri.opacity_at(np.array([0.5, 0.55, 0.6, 0.45]), np.array(0.5))
    np.testing.assert_allclose(opacity, [1, 0.5, 0, 0.5], atol=1e-12)


@pytest.mark.parametrize(("patch", "message"), [
    (("resolution = [64, 16]", "resolution = [1, 16]"), "resolution: expected [nv, ng]"),
    (("gradient_range = [0.0, 0.25]", "gradient_range = [-1.0, 0.25]"), "gradient_range: expected lo >= 0"),
    (('shape = "triangle"', 'shape = "circle"'), "shape: expected one of 'rectangle', 'triangle'"),
    (("width = 0.4\n", ""), "[[transfer2d.widget]][0] (triangle) width: expected a number > 0"),
    (("opacity = 0.7", "opacity = 1.5"), "[[transfer2d.widget]][0] (triangle) opacity"),
    (("opacity = 0.7", "opacity = 0.7\nsize = 3"), "[[transfer2d.widget]][0]: unknown key 'size'"),
    (("resolution = [64, 16]", 'resolution = [64, 16]\ntable = "t.npy"'), "table: file not found"),
    (("[render]", "[transfer]\npoints = [[0, 0, 0, 0, 0]]\n[render]"), "either [transfer] or [transfer2d]"),
    (("value_range = [0.0, 1.0]\n", ""), "value_range and gradient_range are required"),
])
def test_bad_scenes_are_refused_in_one_line(tmp_path, patch, message):
    (tmp_path / "a.toml").write_text(SCENE.replace(*patch, 1))
    with pytest.raises(SceneError, match=re.escape(message)) as info:
        Scene.load(tmp_path / "a.toml")
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(("table", "message"), [
    (np.zeros((4, 5, 3)), "shape (ng, nv, 4)"),
    (np.full((4, 5, 4), 1.5), "entry [g, v, channel] = [0, 0, 0]"),
    (np.zeros((1, 5, 4)), "2..4096 nodes"),
])
def test_bad_tables_are_refused(tmp_path, table, message):
    np.save(tmp_path / "t.npy", table)
    text = SCENE[:SCENE.index("resolution")] + 'table = "t.npy"\n'
    (tmp_path / "a.toml").write_text(text)
    with pytest.raises(SceneError, match=re.escape(message)):
        Scene.load(tmp_path / "a.toml")


# ------------------------------------------------------------------ a 2-D TF constant along |grad v| is the 1-D TF

@pytest.mark.gl
def test_a_2d_tf_constant_along_the_gradient_renders_the_1d_tf(renderer, output_dir):
    from glvol.bench.tf2d import preset_as_2d

    scene = blob_scene(size=24, image=40, skipping="none")
    as_2d = scene.replace(transfer=None, transfer2d=preset_as_2d(scene))
    # both interpolate 4096 entries of the same TF: the 1-D table's corrected alpha, the 2-D table's raw a
    # corrected per sample, which differ by ~1e-5 per sample on this smooth TF (TOLERANCE["same_step"])
    compare_images(renderer.render(as_2d), renderer.render(scene), TOLERANCE["same_step"], output_dir)


@pytest.mark.gl
def test_bench_tf2d_quick_writes_csv(tmp_path, renderer):
    import csv

    from glvol import cli

    assert cli.main(["bench", "tf2d", "--quick", "--out", str(tmp_path)]) == 0
    rows = {r["tf"]: r for r in csv.DictReader(open(tmp_path / "tf2d.csv"))}
    assert set(rows) == {"1-D TF", "1-D TF, shaded", "2-D TF = 1-D TF", "2-D TF, shaded", "2-D TF, boundaries"}
    assert all(float(r["ms_per_frame"]) > 0 for r in rows.values())
    assert float(rows["2-D TF = 1-D TF"]["max_diff_vs_1d"]) <= TOLERANCE["same_step"]
    assert float(rows["2-D TF, boundaries"]["max_diff_vs_1d"]) > 0.1  # a different classification


def test_the_error_aov_refuses_a_2d_tf_in_one_line():
    with pytest.raises(UnsupportedError, match=r'aov "error": \[transfer2d\]') as info:
        glvol.reference.render_outputs(tf2d_blob_scene(), aov=("error",))
    assert "\n" not in str(info.value)
