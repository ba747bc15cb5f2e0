"""glvol teach: every delivered figure generated at a small size, and the numbers it
shows checked against the renderer and the reference integrator computed here
independently (issue 20)."""

from __future__ import annotations

import re

import numpy as np
import pytest

import glvol
from glvol import cli, teach
from glvol.reference import trace
from glvol.reference.trace import back_to_front, composited_pieces, trace_ray
from glvol.transfer import TransferFunction

from .helpers import TOLERANCE, blob_scene, require_module

# The trace runs the reference's own march and dvr hooks in float64, one piece
# per step; ReferenceOutput stores float32, so the two agree to float32
# rounding of values <= 1 (6e-8), and the chunk size changes nothing else.
TRACE_VS_REFERENCE = 1e-6


def _opaque_scene(**render):
    scene = blob_scene(size=24, image=24, **render)
    return scene.replace(transfer=TransferFunction(((0.0, 0, 0, 0, 0), (0.5, 1, 0.5, 0.2, 0.6), (1.0, 1, 1, 1, 1))))


# --------------------------------------------------------------------------- the trace seam (no GL)

@pytest.mark.parametrize("render", [{"termination": 0.95}, {"termination": 1.0, "jitter": True},
                                    {"opacity_correction": False, "background": (0.2, 0.3, 0.4)}])
def test_trace_ends_where_the_reference_pixel_is(render):
    scene = _opaque_scene(**render)
    ref = glvol.reference.render_outputs(scene)
    for px, py in ((12, 12), (5, 7), (15, 10), (0, 0)):
        tr = trace_ray(scene, px, py)
        np.testing.assert_allclose(tr.final, ref.color[py, px], atol=TRACE_VS_REFERENCE)
        assert int(tr.used.sum()) == ref.steps[py, px]
        if len(tr.t):
            assert np.all(np.diff(tr.opacity) >= 0) and np.all(np.diff(tr.t) > 0)
            assert tr.entry <= tr.sa[0] and tr.sb[-1] <= tr.exit + 1e-9
            if scene.render.background is None:
                assert tr.opacity[-1] == pytest.approx(tr.final[3])


def test_trace_marks_termination_after_the_sample_that_reaches_it():
    scene = _opaque_scene(termination=0.9)
    tr = trace_ray(scene, 12, 12)
    assert tr.terminated is not None and tr.terminated < tr.exit
    stop = int(np.argmax(tr.opacity >= 0.9))
    assert tr.opacity[stop - 1] < 0.9 <= tr.opacity[stop] and stop == len(tr.t) - 1
    assert tr.terminated == pytest.approx(tr.sb[stop])


def test_trace_refuses_other_modes_and_pixels_outside():
    with pytest.raises(glvol.UnsupportedError, match="mode dvr"):
        trace_ray(blob_scene(size=8, image=8, mode="mip"), 1, 1)
    with pytest.raises(glvol.SceneError, match=r"pixel \(8, 0\) lies outside the 8x8 image"):
        trace_ray(blob_scene(size=8, image=8), 8, 0)


def test_back_to_front_of_the_recorded_pieces_is_the_reference_image(monkeypatch):
    scene = _opaque_scene(termination=1.0)
    ref = glvol.reference.render(scene)
    pieces = composited_pieces(scene)
    np.testing.assert_allclose(pieces.front_to_back.reshape(ref.shape), ref, atol=TRACE_VS_REFERENCE)
    assert np.abs(back_to_front(pieces) - pieces.front_to_back).max() < 1e-12  # float64 rounding
    # in blocks (a small budget: many blocks), the same numbers
    monkeypatch.setattr(trace, "PIECES_BLOCK_BYTES", 100 * 32 * 60)
    f2b, b2f = trace.both_orders(scene)
    np.testing.assert_array_equal(f2b, pieces.front_to_back)
    np.testing.assert_array_equal(b2f, back_to_front(pieces))


# --------------------------------------------------------------------------- figures (GL)

@pytest.fixture
def plt():
    require_module("matplotlib")


@pytest.mark.gl
def test_one_ray_figure_shows_the_pixels_gpu_and_reference_values(renderer, plt, tmp_path):
    scene = teach.scene_for("one-ray", size=32)
    result = teach.make(renderer, "one-ray", scene, tmp_path / "one.png")
    assert (tmp_path / "one.png").stat().st_size > 10_000
    px, py = result.trace.pixel
    ref = glvol.reference.render_outputs(scene)
    gpu = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    np.testing.assert_allclose(result.trace.final, ref.color[py, px], atol=TRACE_VS_REFERENCE)
    # GPU vs reference at the same step: TOLERANCE["same_step"] (float32, the TF table)
    np.testing.assert_allclose(result.gpu, gpu.color[py, px], atol=0)
    assert np.abs(result.gpu - ref.color[py, px]).max() <= TOLERANCE["same_step"]
    assert result.trace.terminated is not None, "the default pixel is a terminated ray"
    assert result.gpu_steps == gpu.steps[py, px] == int(result.trace.used.sum())
    text = "\n".join(result.lines())
    shown = [float(x) for x in re.search(r"reference \(([^)]*)\)", text).group(1).split(",")]
    np.testing.assert_allclose(shown, ref.color[py, px], atol=1e-6)


@pytest.mark.gl
def test_compositing_figure_orders_agree_and_saving_is_the_aov_sums(renderer, plt, tmp_path):
    scene = teach.scene_for("compositing", size=32)
    result = teach.make(renderer, "compositing", scene, tmp_path / "comp.png")
    assert (tmp_path / "comp.png").stat().st_size > 10_000
    full = scene.with_render(termination=1.0)
    ref = glvol.reference.render_outputs(full)
    assert result.order_difference < 1e-12
    np.testing.assert_allclose(result.reference_f2b, ref.color, atol=TRACE_VS_REFERENCE)
    assert result.gpu_difference.max() <= TOLERANCE["same_step"]
    steps_full = renderer.render_outputs(full, aov=("steps",)).steps.sum()
    steps_early = renderer.render_outputs(full.with_render(termination=0.99), aov=("steps",)).steps.sum()
    assert steps_full == ref.steps.sum()  # no threshold to straddle: the same pieces
    saving = 100 * (1 - steps_early / steps_full)
    assert result.saving == pytest.approx(saving) and saving > 5
    shown = float(re.search(r"\(([\d.]+) % saved\)", "\n".join(result.lines())).group(1))
    assert shown == pytest.approx(saving, abs=0.05)
    ref_early = glvol.reference.render_outputs(full.with_render(termination=0.99)).steps.sum()
    assert abs(ref_early - steps_early) <= 0.01 * steps_early  # rays within float32 of the threshold


@pytest.mark.gl
def test_opacity_correction_numbers_are_the_errors_against_the_reference(renderer, plt, tmp_path):
    scene = teach.scene_for("opacity-correction", size=24)
    result = teach.make(renderer, "opacity-correction", scene, tmp_path / "oc.png")
    assert (tmp_path / "oc.png").stat().st_size > 10_000
    exact = glvol.reference.render(scene, step=teach.opacity_correction.EXACT_STEP).astype(np.float64)
    shown = {}
    for line in result.lines()[1:]:
        step, on, error = re.fullmatch(r"step (\S+) correction (on|off) ?: RMSE (\S+)", line).groups()
        shown[float(step), on == "on"] = float(error)
    assert set(shown) == {(s, c) for s in (2.0, 1.0, 0.5, 0.25) for c in (True, False)}
    for (step, corrected), value in shown.items():
        image = renderer.render(scene.with_render(step=step, opacity_correction=corrected)).astype(np.float64)
        error = float(np.sqrt(np.mean((image - exact) ** 2)))
        assert value == pytest.approx(error, rel=5e-3)  # printed to 3 significant digits
    on = [shown[s, True] for s in (2.0, 1.0, 0.5, 0.25)]
    assert on == sorted(on, reverse=True), "with correction the error falls with the step"
    for step in (2.0, 0.5, 0.25):
        assert shown[step, False] > 5 * shown[step, True]


# --------------------------------------------------------------------------- the command

def test_teach_list(capsys):
    assert cli.main(["teach", "--list"]) == 0
    out = capsys.readouterr().out
    for name in teach.FIGURES:
        assert name in out
    assert "built-in scenes: blobs" in out


@pytest.mark.parametrize("argv, message", [
    (["teach", "nope", "-o", "x.png"], "no figure 'nope'"),
    (["teach", "one-ray", "-o", "x.jpg"], "written as .png"),
    (["teach", "one-ray"], "expected NAME"),
    (["teach", "compositing", "--pixel", "1", "1", "-o", "x.png"], "--pixel belongs to figures one-ray, isosurface"),
    (["teach", "one-ray", "nothere.toml", "-o", "x.png"], "nothere.toml"),
])
def test_teach_bad_input_is_one_line(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not list(tmp_path.iterdir())


@pytest.mark.gl
def test_teach_command_on_a_scene_file(renderer, plt, tmp_path, capsys):
    path = _opaque_scene(termination=0.95).save(tmp_path / "scene.toml")
    out = tmp_path / "fig.png"
    assert cli.main(["teach", "one-ray", str(path), "--pixel", "12", "12", "-o", str(out)]) == 0
    assert out.is_file()
    text = capsys.readouterr().out
    assert "pixel (12, 12)" in text and f"wrote {out}" in text
    assert cli.main(["teach", "one-ray", str(path), "--pixel", "24", "0", "-o", str(out)]) == 2


# Rasterized face points are perspective-correct float32 interpolations of
# the box corners: error ~ a few ulp of the extent in texture units (1/E of a
# world unit); measured 1.1e-6 at 128 px.  The slab test in the shader runs in
# float32 on the same ray: measured 1.7e-7.
FACE_TOLERANCE = 2e-5


@pytest.mark.gl
@pytest.mark.parametrize("camera", [None, {"projection": "orthographic", "ortho_height": 40.0}])
def test_ray_setup_colours_are_the_box_entry_and_exit(renderer, plt, tmp_path, camera):
    scene = teach.scene_for("ray-setup", size=32)
    if camera is not None:
        c = scene.camera
        scene = scene.replace(camera=glvol.Camera(eye=c.eye, target=c.target, up=c.up, **camera))
    result = teach.make(renderer, "ray-setup", scene, tmp_path / "rs.png")
    assert (tmp_path / "rs.png").stat().st_size > 10_000
    origin, direction, t_offset = scene.camera.rays(32, 32)
    extent = np.asarray(scene.volume.extent)
    hit, s0, s1 = glvol.camera.intersect_box(origin, direction, extent / 2)
    s0 = np.maximum(s0, -t_offset)
    hit &= s1 > s0
    entry = (origin + s0[..., None] * direction) / extent + 0.5
    exit_ = (origin + s1[..., None] * direction) / extent + 0.5
    front, back = result.front[..., 3] > 0, result.back[..., 3] > 0
    assert front.sum() > 200
    assert np.sum(back != hit) <= 0.05 * hit.sum()  # silhouette pixels: raster tie rule vs exact test
    assert np.abs(result.front[front & hit, :3] - entry[front & hit]).max() <= FACE_TOLERANCE
    assert np.abs(result.back[back & hit, :3] - exit_[back & hit]).max() <= FACE_TOLERANCE
    both = back & hit
    assert np.abs(result.exit[both, :3] - exit_[both]).max() <= FACE_TOLERANCE
    # the exit face: the plane each direction's sign picks, nearest first
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (np.sign(direction) * extent / 2 - origin) / direction
    s = np.where(direction != 0, s, np.inf)
    axis = np.argmin(s, axis=-1)
    face = 2 * axis + (np.take_along_axis(direction, axis[..., None], -1)[..., 0] > 0)
    agree = result.exit_face[both] == face[both]
    assert agree.mean() > 0.98  # pixels whose ray leaves through an edge may pick either face
    edge = ~agree
    if edge.any():  # there the two candidate planes are at the same distance
        ss = np.sort(s[both][edge], axis=-1)
        assert np.all(ss[:, 1] - ss[:, 0] < 1e-4 * np.linalg.norm(extent))
    assert result.front_error == pytest.approx(np.abs(result.front[front & hit & (result.entry[..., 3] > 0), :3]
                                                      - entry[front & hit & (result.entry[..., 3] > 0)]).max())


@pytest.mark.gl
def test_skipping_figure_counts_are_the_steps_aov_and_images_are_unchanged(renderer, plt, tmp_path):
    scene = teach.scene_for("skipping", size=32)
    result = teach.make(renderer, "skipping", scene, tmp_path / "sk.png", repeats=1)
    assert (tmp_path / "sk.png").stat().st_size > 10_000
    text = result.lines()
    lines = {m.group(1): m for m in (re.match(r"(\w+)\s*: (\d+) samples \(([\d.]+) per pixel.*?([\d.]+) ms, "
                                              r"speed-up ([\d.]+)x, image max \|diff\| vs none (\S+)", line)
                                     for line in text[1:5])}
    assert set(lines) == {"none", "proxy", "hierarchy", "segments"}
    none = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",))
    steps = {}
    for kind, m in lines.items():
        out = renderer.render_outputs(scene.with_render(skipping=kind), aov=("steps",))
        steps[kind] = out.steps.sum()
        assert int(m.group(2)) == out.steps.sum()
        assert float(m.group(6)) <= TOLERANCE["skipping"]
        assert np.abs(out.color - none.color).max() <= TOLERANCE["skipping"]
        assert float(m.group(5)) == pytest.approx(result.ms["none"] / result.ms[kind], abs=0.006)
        if kind != "none":
            assert out.steps.sum() < 0.5 * none.steps.sum(), f"{kind} skips most of the layers scene"
    # the layers scene: the proxy keeps the empty space between the layers, the others do not
    assert steps["proxy"] > 2 * steps["hierarchy"] and steps["proxy"] > 2 * steps["segments"]
    # the list entries shown are the segment pass's own atomic counter
    renderer.render(scene.with_render(skipping="segments"))
    count = renderer.skipping.last["segment_nodes"]
    assert int(re.search(r"segments: (\d+) list entries", text[-1]).group(1)) == count == result.list_lengths.sum()


def _occupancy(scene):
    """The bricks the scene's classification occupies, without GL (numpy, glvol.features)."""
    from glvol import features, skipping

    f = features.features_for(scene)
    ranges = skipping.reconstruction_ranges(scene.volume, f.filter)
    alpha = features.tf_table_rgba(scene, f)[:, 3].copy() if f.mode != "iso" else None
    return features.brick_occupancy(scene, f, ranges, alpha), ranges


def _boxes_crossed(origin, direction, lo, hi):
    """Slab test of rays (n, 3) against boxes (m, 3): (n, m) near, far; near > far where missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lo[None] - origin[:, None]) / direction[:, None]
        b = (hi[None] - origin[:, None]) / direction[:, None]
    return np.nanmax(np.minimum(a, b), axis=2), np.nanmin(np.maximum(a, b), axis=2)


@pytest.mark.gl
def test_proxy_geometry_is_the_renderers_faces_and_their_crossings(renderer, plt, tmp_path):
    from glvol import skipping
    from glvol.gpu.uniforms import camera_uniforms

    scene = teach.scene_for("proxy-geometry", size=32)
    result = teach.make(renderer, "proxy-geometry", scene, tmp_path / "pg.png")
    assert (tmp_path / "pg.png").stat().st_size > 10_000
    occupancy, ranges = _occupancy(scene)
    faces = skipping.boundary_faces(occupancy, ranges, scene.volume.spacing)
    np.testing.assert_array_equal(result.structures.faces, faces)  # the vertex buffer, read back
    assert result.lines()[0].startswith(f"{occupancy.sum()} of {occupancy.size} bricks occupied")
    assert f"{len(faces) // 6} boundary faces" in result.lines()[0]
    # per pixel, the first entry into and the last exit from the occupied bricks (grown by the face
    # margin as faces.vert grows them), by a slab test on every occupied brick
    rays = result.rays
    nbx, nby, nbz = ranges.counts_xyz
    z, y, x = np.nonzero(occupancy)
    planes = skipping.brick_planes(ranges.size_xyz, ranges.brick, scene.volume.spacing)
    margin = camera_uniforms(scene).face_margin
    lo = np.stack([planes[0][x], planes[1][y], planes[2][z]], axis=1) - margin
    hi = np.stack([planes[0][x + 1], planes[1][y + 1], planes[2][z + 1]], axis=1) + margin
    near, far = _boxes_crossed(rays.origin, rays.direction, lo, hi)
    met = (near <= far) & (far >= rays.s_near[:, None]) & (near <= rays.s_far[:, None])
    some = met.any(axis=1) & rays.hit
    entry = np.where(met, np.maximum(near, rays.s_near[:, None]), np.inf).min(axis=1) + rays.t_offset
    exit_ = np.where(met, np.minimum(far, rays.s_far[:, None]), -np.inf).max(axis=1) + rays.t_offset
    shown = result.some.reshape(-1)
    assert some.sum() > 100
    assert np.sum(shown != some) <= 0.02 * some.sum()  # pixels at a face's edge: the raster tie rule
    both = shown & some
    # float32 crossings of world distances ~300: a few ulps (3e-5 each)
    assert np.abs(result.entry.reshape(-1)[both] - entry[both]).max() < 1e-3
    assert np.abs(result.exit.reshape(-1)[both] - exit_[both]).max() < 1e-3
    # the interval shown is the one the ray caster marched: its pieces are the steps AOV
    from glvol.teach import skip_trace

    none = renderer.render_outputs(scene.with_render(skipping="none"), aov=("steps",)).steps
    ids = np.flatnonzero(shown)
    twin = skip_trace.twin_steps(rays, ids, result.entry.reshape(-1)[ids] - rays.t_offset[ids],
                                 result.exit.reshape(-1)[ids] - rays.t_offset[ids], 0, none)
    gpu = result.render.steps.reshape(-1)
    assert np.sum(twin != gpu) <= 0.01 * rays.hit.sum() and np.abs(twin - gpu).max() <= 1


def _twin_agrees(result, lines):
    """The figure's twin steps equal the GPU's steps AOV but for float rounding, and say so."""
    pixels, differ, worst = result.disagreement
    assert differ <= 0.005 * pixels and worst <= 1
    m = re.search(r"differ at (\d+) of (\d+) pixels \(by at most (\d+)\)", lines[-1])
    assert (int(m.group(1)), int(m.group(2)), int(m.group(3))) == (differ, pixels, worst)


@pytest.mark.gl
@pytest.mark.parametrize("name, pixel", [("layers", None), ("marschner-lobb", (12, 20))])
def test_hierarchy_walk_twin_takes_the_gpus_steps_through_the_renderers_pyramid(renderer, plt, tmp_path, name,
                                                                                 pixel):
    from glvol import skipping

    scene = teach.scene_for("hierarchy-walk", name, size=32)
    result = teach.make(renderer, "hierarchy-walk", scene, tmp_path / "hw.png", pixel=pixel)
    assert (tmp_path / "hw.png").stat().st_size > 10_000
    occupancy, _ = _occupancy(scene)
    pyramid = skipping.pyramid(occupancy)
    packed, offsets = pyramid.packed()
    structures = renderer.skipping
    np.testing.assert_array_equal(teach.skip_trace.structures(renderer, result.scene).pyramid, packed)
    assert list(structures.hierarchy_uniforms["u_level_offset"][:pyramid.levels]) == offsets
    gpu = renderer.render_outputs(result.scene, aov=("steps",)).steps
    none = renderer.render_outputs(result.scene.with_render(skipping="none"), aov=("steps",)).steps
    np.testing.assert_array_equal(result.render.steps, gpu)
    _twin_agrees(result, result.lines())
    px, py = result.pixel
    assert result.twin[py, px] == gpu[py, px] == result.marched.sum()
    m = re.search(r"without skipping (\d+), hierarchy (\d+) \(twin\) / (\d+)", result.lines()[1])
    assert tuple(int(g) for g in m.groups()) == (none[py, px], gpu[py, px], gpu[py, px])
    # the walk of the pixel: nodes one after another along the ray, from its entry past its exit;
    # an occupied node has every brick under it occupied, an empty one none
    v = result.visits()
    i = result.index
    assert v["s"][0] == pytest.approx(result.rays.s_near[i]) and v["s_exit"][-1] >= result.rays.s_far[i]
    np.testing.assert_array_equal(v["s"][1:], v["s_exit"][:-1])
    assert np.all(v["level"] <= v["start"])
    for level, cell, occupied in zip(v["level"], v["cell"], v["occupied"], strict=True):
        w = 2 ** int(level)
        x, y, z = (int(c) * w for c in cell)
        under = occupancy[z:z + w, y:y + w, x:x + w]
        assert under.size and (under.all() if occupied else not under.any())
    # every sample skipped lies in an empty brick
    n = len(result.sample_t)
    one = teach.skip_trace.pixel_rays(result.scene, [i])
    s = teach.skip_trace.piece_midpoints(one, 0, n)
    tc = (one.origin[0] + s[:, None] * one.direction[0]) / np.asarray(scene.volume.extent) + 0.5
    brick = np.clip(np.floor(tc * np.asarray(scene.volume.size_xyz) / skipping.BRICK).astype(int), 0,
                    np.array(occupancy.shape[::-1]) - 1)
    skipped = result.valid & ~result.marched
    assert skipped.sum() > 0 or name != "layers"
    assert not occupancy[brick[skipped, 2], brick[skipped, 1], brick[skipped, 0]].any()


def test_hierarchy_walk_refuses_mip(capsys, tmp_path):
    path = blob_scene(size=8, image=8, mode="mip").save(tmp_path / "mip.toml")
    assert cli.main(["teach", "hierarchy-walk", str(path), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs [render] mode = one of dvr, iso" in err


@pytest.mark.gl
def test_segment_list_is_the_gpus_and_its_intervals_give_the_steps_aov(renderer, plt, tmp_path):
    from glvol import skipping
    from glvol.gpu.uniforms import camera_uniforms

    scene = teach.scene_for("segment-list", size=32)
    result = teach.make(renderer, "segment-list", scene, tmp_path / "sl.png")
    assert (tmp_path / "sl.png").stat().st_size > 10_000
    occupancy, ranges = _occupancy(scene)
    boxes = skipping.occupancy_boxes(occupancy)
    faces = skipping.box_faces(boxes, ranges, scene.volume.spacing)
    structures = teach.skip_trace.structures(renderer, result.scene)
    np.testing.assert_array_equal(structures.faces, faces)
    assert result.lengths.sum() == renderer.skipping.last["segment_nodes"] == len(structures.nodes)
    gpu = renderer.render_outputs(result.scene, aov=("steps",)).steps
    np.testing.assert_array_equal(result.render.steps, gpu)
    _twin_agrees(result, result.lines())
    px, py = result.pixel
    assert result.twin[py, px] == gpu[py, px] == result.marched.sum() > 0
    assert len(result.intervals) >= 2
    # the pixel's list: where its ray enters and leaves each box (grown by the face margin)
    planes = skipping.brick_planes(ranges.size_xyz, ranges.brick, scene.volume.spacing)
    margin = camera_uniforms(scene).face_margin
    lo = np.stack([planes[a][boxes[:, a]] for a in range(3)], axis=1) - margin
    hi = np.stack([planes[a][boxes[:, 3 + a]] for a in range(3)], axis=1) + margin
    i = result.index
    near, far = _boxes_crossed(result.rays.origin[[i]], result.rays.direction[[i]], lo, hi)
    met = near[0] <= far[0]
    expected = np.sort(np.concatenate([near[0][met], far[0][met]]))
    np.testing.assert_allclose(np.sort(result.keys), expected, atol=1e-3)  # float32 of distances ~300
    assert result.entries.sum() == met.sum() == len(result.boxes)
    shown = re.search(r"segments (\d+) \(twin\) / (\d+)", result.lines()[2]).groups()
    assert tuple(int(g) for g in shown) == (gpu[py, px], gpu[py, px])


@pytest.mark.gl
def test_preintegration_figure_table_and_errors(renderer, plt, tmp_path):
    scene = teach.scene_for("preintegration", size=24)
    result = teach.make(renderer, "preintegration", scene, tmp_path / "pi.png")
    assert (tmp_path / "pi.png").stat().st_size > 10_000
    # the table's diagonal is a homogeneous piece: alpha = 1 - (1 - a(v))^(dt / d_ref)
    a = scene.transfer.evaluate(result.values)[:, 3]
    ratio = scene.world_step / scene.reference_length
    np.testing.assert_allclose(np.diagonal(result.table[..., 3]), 1 - (1 - a) ** ratio, atol=1e-6)
    exact = glvol.reference.render(scene, step=teach.preintegration.EXACT_STEP).astype(np.float64)
    errors = {}
    for pre in (False, True):
        image = renderer.render(scene.with_render(preintegrated=pre)).astype(np.float64)
        errors[pre] = float(np.sqrt(np.mean((image - exact) ** 2)))
    m = re.search(r"post-classified (\S+), pre-integrated (\S+)", result.lines()[1])
    assert float(m.group(1)) == pytest.approx(errors[False], rel=5e-3)
    assert float(m.group(2)) == pytest.approx(errors[True], rel=5e-3)
    assert errors[True] < errors[False] / 3, "pre-integration resolves the spike a step of 4 voxels misses"


@pytest.mark.gl
def test_image_order_figure_rmse_and_slice_polygons(renderer, plt, tmp_path):
    from glvol.slicer import SliceRenderer, slice_polygons

    scene = teach.scene_for("image-order", size=32)
    result = teach.make(renderer, "image-order", scene, tmp_path / "io.png")
    assert (tmp_path / "io.png").stat().st_size > 10_000
    full = scene.with_render(termination=1.0)
    with SliceRenderer(renderer) as slicer:
        slices = slicer.render(full).astype(np.float64)
        count = slicer.slice_count
    rays = renderer.render(full).astype(np.float64)
    error = float(np.sqrt(np.mean((rays - slices) ** 2)))
    m = re.search(r"(\d+) slices; ray casting vs slicing RMSE (\S+), max \|diff\| (\S+)", result.lines()[0])
    assert int(m.group(1)) == count
    assert float(m.group(2)) == pytest.approx(error, rel=5e-3)
    assert float(m.group(3)) == pytest.approx(np.abs(rays - slices).max(), rel=5e-3)
    assert 0 < error < 0.01  # the same integral; only the sample positions differ (measured ~1e-4)
    # the 3-D panel: planes perpendicular to f, inside the box, about the asked count
    f = result.scene.camera.basis()[0]
    depth = (result.coarse_triangles - np.asarray(scene.camera.eye)) @ f
    assert np.ptp(depth, axis=1).max() < 1e-3
    assert np.all(np.abs(result.coarse_triangles) <= 0.5 * np.asarray(scene.volume.extent) + 1e-3)
    assert abs(result.coarse_count - teach.image_order.COARSE_SLICES) <= 1
    assert result.coarse_count == slice_polygons(result.coarse)[1]


@pytest.mark.gl
def test_isosurface_figure_refinement_and_depth_errors(renderer, plt, tmp_path):
    scene = teach.scene_for("isosurface", size=32)
    result = teach.make(renderer, "isosurface", scene, tmp_path / "iso.png")
    assert (tmp_path / "iso.png").stat().st_size > 10_000
    voxel = min(scene.volume.spacing)
    exact = glvol.reference.render_outputs(scene).depth.astype(np.float64)
    shown = {int(m.group(1)): (float(m.group(2)), float(m.group(3))) for m in
             (re.match(r"refine (\d+): depth error mean (\S+), max (\S+) voxels", line) for line in result.lines())
             if m}
    assert set(shown) == set(teach.isosurface.REFINES)
    for k, (mean, worst) in shown.items():
        depth = renderer.render_outputs(scene.with_render(refine=k), depth=True).depth.astype(np.float64)
        both = np.isfinite(depth) & np.isfinite(exact)
        error = np.abs(depth[both] - exact[both]) / voxel
        assert mean == pytest.approx(error.mean(), rel=5e-3) and worst == pytest.approx(error.max(), rel=5e-3)
        # bisection halves a bracket one step long: at most step / 2^(k+1), plus float32 depth
        assert worst <= scene.render.step / 2 ** (k + 1) + TOLERANCE["depth"] / voxel
    # the traced ray: the bracket holds the hit, bisection and secant converge, and the GPU's
    # depth at that pixel is the reference's bisection estimate after `refine` steps
    r = result.ray
    a, b = r.bracket
    assert a <= r.exact <= b
    est = r.estimates["bisection"]
    assert np.all(np.abs(est - r.exact) <= (b - a) / 2.0 ** (np.arange(len(est)) + 1) + 1e-9)
    assert abs(r.estimates["secant"][-1] - r.exact) < 1e-6 * voxel
    px, py = r.pixel
    for k in teach.isosurface.REFINES:
        assert result.depths[k][py, px] == pytest.approx(est[k], abs=TOLERANCE["depth"])


@pytest.mark.gl
@pytest.mark.parametrize("name", list(teach.FIGURES))
def test_every_figure_runs_on_a_scene_file(renderer, plt, tmp_path, capsys, name):
    """`glvol teach NAME FILE`: the figure's default scene saved as a file, read back, drawn small."""
    path = teach.builtin_scene(teach.FIGURES[name].DEFAULT_SCENE).save(tmp_path / "scene.toml")
    out = tmp_path / "fig.png"
    assert cli.main(["teach", name, str(path), "--size", "16", "-o", str(out)]) == 0
    assert out.stat().st_size > 10_000 and f"wrote {out}" in capsys.readouterr().out


@pytest.mark.gl
@pytest.mark.parametrize("name, scene", [("compositing", "marschner-lobb"), ("isosurface", "blobs")])
def test_a_figure_refuses_a_scene_of_the_wrong_mode(renderer, capsys, tmp_path, name, scene):
    out = tmp_path / "fig.png"
    assert cli.main(["teach", name, scene, "--size", "8", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs [render] mode" in err
    assert not out.exists()


@pytest.mark.gl
def test_adaptive_figure_finds_every_ray_the_reference_sees(renderer, plt, tmp_path):
    scene = teach.scene_for("adaptive", size=32)
    result = teach.make(renderer, "adaptive", scene, tmp_path / "ad.png")
    assert (tmp_path / "ad.png").stat().st_size > 10_000
    truth = glvol.reference.render_outputs(scene, step=teach.adaptive.FINE_STEP).depth
    seen = np.isfinite(truth)
    assert seen.sum() > 100
    found = {}
    for adaptive in (False, True):
        depth = renderer.render_outputs(scene.with_render(adaptive=adaptive), depth=True).depth
        found[adaptive] = 100 * np.isfinite(depth)[seen].mean()
        assert not np.any(np.isfinite(depth) & ~seen)
    m = re.search(r"fixed (\S+) %, adaptive (\S+) % \(depth error max (\S+) voxels", result.lines()[1])
    assert float(m.group(1)) == pytest.approx(found[False], abs=0.05)
    assert float(m.group(2)) == pytest.approx(found[True], abs=0.05) == 100.0
    assert found[False] < 90  # base step 4 jumps over part of a sheet one voxel thick
    assert float(m.group(3)) < 0.01  # docs/iso.md: depth within 0.01 voxel


@pytest.mark.gl
def test_image_order_leaves_out_what_the_slicer_cannot_do(renderer, plt):
    scene = _opaque_scene(shading=True).replace(clips=(glvol.scene.ClipPlane((1.0, 0.0, 0.0), 0.0),))
    result = teach.image_order.compute(renderer, scene)
    assert result.lines()[-1] == "left out of both images (the slicer has none of them): shading, [[clip]]"
    plain = _opaque_scene(shading=False, termination=1.0)
    np.testing.assert_array_equal(result.raycast, renderer.render(plain))
    assert result.rmse < 0.01


@pytest.mark.gl
def test_preintegration_leaves_out_shading(renderer, plt):
    scene = teach.scene_for("preintegration", size=16).with_render(shading=True)
    result = teach.preintegration.compute(renderer, scene)
    assert result.lines()[-1].endswith("(the lesson compares classification alone): shading")
    np.testing.assert_array_equal(result.pre, renderer.render(scene.with_render(shading=False, preintegrated=True)))


@pytest.mark.gl
def test_one_ray_and_compositing_follow_one_pass_of_a_multi_sample_scene(renderer):
    """[render] samples = N averages N jittered passes; the figures trace single rays, so they
    render one pass (pass 0, the trace's) and still match the reference."""
    scene = _opaque_scene(termination=0.95, jitter=True, samples=4)
    one = teach.one_ray.compute(renderer, scene, pixel=(12, 12))
    assert one.scene.render.samples == 1
    assert np.abs(one.gpu - one.trace.final).max() <= TOLERANCE["same_step"]
    comp = teach.compositing.compute(renderer, scene)
    assert comp.gpu_difference.max() <= TOLERANCE["same_step"]


def test_teach_without_matplotlib_is_one_line(capsys, tmp_path, monkeypatch):
    import sys

    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    out = tmp_path / "fig.png"
    assert cli.main(["teach", "one-ray", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'glvol[plot]'" in err
    assert not out.exists()


@pytest.mark.gl
@pytest.mark.parametrize("name", ["hierarchy-walk", "segment-list"])
def test_skipping_pixel_figures_refuse_a_pixel_outside(renderer, plt, capsys, tmp_path, name):
    out = tmp_path / "fig.png"
    assert cli.main(["teach", name, "--size", "8", "--pixel", "8", "0", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pixel (8, 0) lies outside the 8x8 image" in err
    assert not out.exists()


def test_mixing_figure_numbers_are_the_reference_blends(renderer, plt, tmp_path):
    scene = teach.scene_for("mixing", size=32)
    result = teach.make(renderer, "mixing", scene, tmp_path / "mix.png")
    assert (tmp_path / "mix.png").stat().st_size > 10_000
    mixed = glvol.reference.render(scene)
    added = glvol.reference.render(scene.with_render(blend="additive"))
    np.testing.assert_allclose(result.mixed, mixed, atol=TOLERANCE["same_step"])
    np.testing.assert_allclose(result.added, added, atol=TOLERANCE["same_step"])
    for layer, alone in zip(scene.layers, result.alone, strict=True):
        single = glvol.Scene.of_layers((layer,), render=scene.render, camera=scene.camera)
        np.testing.assert_allclose(alone, glvol.reference.render(single), atol=TOLERANCE["same_step"])
    a, b = result.alone
    np.testing.assert_allclose(result.over, a + (1 - a[..., 3:]) * b, atol=1e-7)
    diff = np.abs(mixed - added).max(axis=-1)
    assert result.mix_vs_added == pytest.approx(float(diff.max()), abs=2 * TOLERANCE["same_step"])
    assert result.mix_vs_added > 0.1  # the media overlap: the two pictures differ visibly
    px, py = result.pixel
    assert diff[py, px] == pytest.approx(float(diff.max()), abs=2 * TOLERANCE["same_step"])
    assert f"{result.mix_vs_added:.3g}" in "\n".join(result.lines())
