"""AOV ``error`` (glvol/error_estimate.py; dvr: glsl/lib/error_refine.glsl, the refined march; mip and
minip: glsl/lib/error_extreme.glsl, the exact extreme, with the cubic filters glsl/lib/coarse.glsl, the
coarser rules): GPU = reference, what is refused, and the estimate against exact answers on the
synthetic scenes of ``bench accuracy``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import glvol
from glvol import cli
from glvol.bench import accuracy
from glvol.bench import error as error_bench
from glvol.camera import Camera
from glvol.constants import REFINE_SUBSAMPLES
from glvol.error_estimate import (
    EXACT_MARGIN,
    MODE_FACTOR,
    NEIGHBOURHOOD,
    ExactPasses,
    PassSpreads,
    RefinedPasses,
    box_max,
    box_mean,
    estimate_error,
    phase_pairs,
)
from glvol.errors import UnsupportedError
from glvol.features import features_for
from glvol.reference.lib.coarse import RULES, coarse_rules
from glvol.reference.lib.common import PIECE_EPSILON
from glvol.reference.lib.error_extreme import ray_extreme, segment_extreme
from glvol.reference.lib.volume import sample_volume
from glvol.reference.march import grid_pieces
from glvol.reference.raycast import camera_rays
from glvol.scene import ClipPlane, CropBox, RenderSettings, Scene
from glvol.shaders import active_source, assemble
from glvol.volume import Volume

from .helpers import TOLERANCE, blob_scene, smooth_tf

# ------------------------------------------------------------------ GPU-free


@pytest.mark.parametrize("step", [0.7, 3.0, 9.0])
def test_every_coarse_rule_covers_each_interval_once(step):
    # each rule's cells (in steps dt) over its samples add up to the interval, on rays of 1 to
    # many pieces (step 9 on a 16^3 box: silhouette rays have 1..3 pieces, where a rule of
    # period 4 may have no sample and counts each piece for itself), jittered and clipped
    scene = blob_scene(size=16, image=24, jitter=True, step=step).replace(
        clips=(ClipPlane((1.0, 0.2, 0.0), 2.5),))
    rays = camera_rays(scene, scene.world_step)
    ids = np.nonzero(rays.hit & (rays.n_last >= rays.n_first))[0]
    longest = int((rays.n_last - rays.n_first)[ids].max()) + 1
    pieces = grid_pieces(rays, ids, 0, longest)
    cells = coarse_rules(pieces)
    # what the march covers: the interval less the end pieces it drops (shorter than PIECE_EPSILON steps)
    length = np.where(pieces.valid, pieces.piece, 0.0).sum(axis=1)
    assert np.allclose(length, rays.s_far[ids] - rays.s_near[ids], rtol=0, atol=2 * PIECE_EPSILON * rays.dt)
    for rule, (period, phase) in enumerate(RULES):
        total = np.where(pieces.valid, cells[rule], 0.0).sum(axis=1) * rays.dt
        np.testing.assert_allclose(total, length, rtol=1e-12, atol=1e-9, err_msg=f"rule {period}h phase {phase}")
        members = (cells[rule] > 0) & pieces.valid
        assert np.all(members.sum(axis=1) >= 1)
    assert np.any(rays.n_last[ids] - rays.n_first[ids] < 3)  # the short rays are there


def test_a_dropped_end_piece_takes_no_cell():
    # a ray whose interval ends 1e-7 of a step into its last piece: march drops that piece, and
    # the coarser rules cover the rest once (before, its rule lost half of the piece before it)
    scene = blob_scene(size=16, image=8, step=0.5)
    rays = camera_rays(scene, scene.world_step)
    dt = rays.dt
    count = np.floor((rays.s_far - rays.grid) / dt)
    rays = dataclasses.replace(rays, s_far=np.where(rays.hit, rays.grid + (count + 1e-7) * dt, rays.s_far),
                               n_last=np.where(rays.hit, count.astype(np.int64), rays.n_last))
    ids = np.nonzero(rays.hit)[0]
    pieces = grid_pieces(rays, ids, 0, int((rays.n_last - rays.n_first)[ids].max()) + 1)
    assert np.all(~pieces.valid[np.arange(len(ids)), rays.n_last[ids] - rays.n_first[ids]])
    length = np.where(pieces.valid, pieces.piece, 0.0).sum(axis=1)
    for rule in range(len(RULES)):
        total = np.where(pieces.valid, coarse_rules(pieces)[rule], 0.0).sum(axis=1) * dt
        np.testing.assert_allclose(total, length, rtol=1e-12)


# The exact extreme of mip / minip (glvol/reference/lib/error_extreme.py, twin of the GLSL) against
# brute force on small volumes of random voxels (a kink at every voxel plane), spacing anisotropic.
WALK_DATA = np.random.default_rng(7).random((5, 6, 7))  # (z, y, x)
WALK_SPACING = (1.0, 1.5, 0.8)


def _walk_scene(**changes) -> Scene:
    camera = changes.pop("camera", Camera(eye=(9.0, 7.0, 14.0), target=(0.3, -0.2, 0.1), fov=40.0))
    size = {"width": changes.pop("width", 12), "height": changes.pop("height", 12)}
    scene = Scene(volume=Volume(WALK_DATA, spacing=WALK_SPACING, name="random"), camera=camera,
                  transfer=error_bench.MIP_TF, render=RenderSettings(mode="mip", step=0.5, **size))
    return scene.replace(**changes)


WALK_SCENES = {
    "perspective": _walk_scene(),
    "camera inside": _walk_scene(camera=Camera(eye=(0.4, 0.3, 0.2), target=(3.0, -2.0, -4.0), fov=90.0)),
    # pixel centres on the voxel centres' columns: every ray runs along cell edges (x, y integer)
    "orthographic along z, on the voxel planes": _walk_scene(camera=Camera(
        eye=(0.0, 0.0, 20.0), projection="orthographic", ortho_height=6 * 1.5), width=7, height=6),
    "clip planes and crop": _walk_scene(clips=(ClipPlane((1.0, 0.3, -0.2), 0.7),),
                                        crop=CropBox((-2.0, -3.0, -1.5), (2.2, 2.5, 1.9))),
}


def _walk_rays(scene: Scene):
    rays = camera_rays(scene, scene.world_step)
    ids = np.nonzero(rays.hit & (rays.s_far > rays.s_near))[0]
    return rays, ids


def _brute_extreme(scene: Scene, rays, ids, filter: str, sign: float, samples: int = 20001):
    """The extreme of the field at ``samples`` evenly spaced points of each interval, and the spacing (world)."""
    u = np.linspace(0.0, 1.0, samples)
    s = rays.s_near[ids, None] + (rays.s_far - rays.s_near)[ids, None] * u
    p = rays.origin[ids, None] + s[..., None] * rays.direction[ids, None]
    values = sample_volume(WALK_DATA, np.asarray(WALK_SPACING), p, filter)
    return sign * (sign * values).max(axis=1), (rays.s_far - rays.s_near)[ids] / (samples - 1)


@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("name", list(WALK_SCENES))
def test_the_exact_extreme_of_a_trilinear_ray_bounds_and_meets_brute_force(name, mode):
    # the walk's extreme is at least the brute force's (it is the sup of the field; a float64
    # rounding of 1e-12 allowed) and within the field's change over half a brute-force step of
    # it: along the ray |d value / ds| <= (voxel range) * sum_k |direction_k / spacing_k|
    scene = WALK_SCENES[name].with_render(mode=mode)
    sign = 1.0 if mode == "mip" else -1.0
    rays, ids = _walk_rays(scene)
    assert len(ids) > 20
    exact = ray_extreme(WALK_DATA, np.asarray(WALK_SPACING), "linear", rays.origin[ids], rays.direction[ids],
                        rays.s_near[ids], rays.s_far[ids], np.full(len(ids), -sign * np.inf), sign)
    brute, ds = _brute_extreme(scene, rays, ids, "linear", sign)
    lipschitz = np.ptp(WALK_DATA) * np.abs(rays.direction[ids] / np.asarray(WALK_SPACING)).sum(axis=1)
    assert np.all(sign * (exact - brute) >= -1e-12)
    assert np.all(sign * (exact - brute) <= 0.5 * lipschitz * ds + 1e-12)


def test_the_exact_extreme_of_a_cell_is_at_a_root_of_the_cubic():
    # a 2^3 cell with c100 = c010 = c001 = 1, the rest 0: along the diagonal f = (u, u, u) the
    # interpolant is 3 u (1 - u)^2, largest (4/9) at u = 1/3, and 0 at both ends
    data = np.zeros((2, 2, 2))
    data[0, 0, 1] = data[0, 1, 0] = data[1, 0, 0] = 1.0
    best = segment_extreme(data, "linear", np.zeros((1, 3)), np.ones((1, 3)), np.array([-np.inf]), 1.0)
    assert best[0] == pytest.approx(4.0 / 9.0, rel=1e-12)


@pytest.mark.parametrize("mode", ["mip", "minip"])
@pytest.mark.parametrize("name", ["perspective", "camera inside", "clip planes and crop"])
def test_the_exact_extreme_of_a_nearest_ray_is_that_of_the_voxels_whose_cells_it_crosses(name, mode):
    # brute force: every voxel whose cell (index box [i - 1/2, i + 1/2]) the interval crosses over
    # a positive length, by the slab test
    scene = WALK_SCENES[name].with_render(mode=mode, filter="nearest")
    sign = 1.0 if mode == "mip" else -1.0
    rays, ids = _walk_rays(scene)
    exact = ray_extreme(WALK_DATA, np.asarray(WALK_SPACING), "nearest", rays.origin[ids], rays.direction[ids],
                        rays.s_near[ids], rays.s_far[ids], np.full(len(ids), -sign * np.inf), sign)
    spacing = np.asarray(WALK_SPACING)
    extent = np.array(WALK_DATA.shape[::-1]) * spacing
    x0 = (rays.origin[ids] + 0.5 * extent) / spacing - 0.5
    dx = rays.direction[ids] / spacing
    expected = np.full(len(ids), -sign * np.inf)
    for k, j, i in np.ndindex(*WALK_DATA.shape):
        lo, hi = np.array([i, j, k]) - 0.5, np.array([i, j, k]) + 0.5
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (lo - x0) / dx, (hi - x0) / dx
        near = np.where(dx != 0, np.minimum(a, b), np.where((x0 >= lo) & (x0 <= hi), -np.inf, np.inf)).max(axis=1)
        far = np.where(dx != 0, np.maximum(a, b), np.where((x0 >= lo) & (x0 <= hi), np.inf, -np.inf)).min(axis=1)
        crossed = np.minimum(far, rays.s_far[ids]) > np.maximum(near, rays.s_near[ids]) + 1e-9
        expected = np.where(crossed, sign * np.maximum(sign * expected, sign * WALK_DATA[k, j, i]), expected)
    np.testing.assert_array_equal(exact, expected)


def test_the_exact_estimate_of_passes_is_their_mean_difference_plus_the_margin():
    rng = np.random.default_rng(5)
    passes = [(rng.random((3, 8, 8, 4)) - 0.5) * 1e-2 for _ in range(3)]
    for parts in passes:
        parts[1:] = 0.0
        parts[0, :2] = 0.0  # image = limit: no margin there
    exact = ExactPasses()
    for parts in passes:
        exact.add(parts)
    mean = np.abs(np.mean([p[0] for p in passes], axis=0)).max(axis=-1)
    np.testing.assert_allclose(exact.estimate("mip"), np.where(mean > 0, mean + EXACT_MARGIN, 0.0), rtol=1e-6)
    assert exact.order() is None and np.all(exact.estimate("mip")[:2] == 0.0)


def test_box_mean_is_the_mean_of_the_window():
    rng = np.random.default_rng(1)
    image = rng.random((9, 13))
    padded = np.pad(image, 2, mode="edge")
    brute = np.mean([padded[i:i + 9, j:j + 13] for i in range(5) for j in range(5)], axis=0)
    np.testing.assert_allclose(box_mean(image, 5), brute, rtol=1e-12)


def test_the_dvr_estimate_of_passes_is_their_mean_difference_and_margin_over_sqrt_n():
    rng = np.random.default_rng(4)
    passes = [(rng.random((3, 24, 24, 4)) - 0.5) * 1e-2 for _ in range(4)]
    refined = RefinedPasses()
    for parts in passes:
        refined.add(parts)
    mean = np.mean(passes, axis=0)
    expected = (np.abs(mean[0]).max(axis=-1) * REFINE_SUBSAMPLES / (REFINE_SUBSAMPLES - 1)
                + mean[1][..., 0] / 2.0)
    np.testing.assert_allclose(refined.estimate("dvr"), expected, rtol=1e-5)
    np.testing.assert_allclose(estimate_error(passes[0].astype(np.float32), "dvr", "linear"),
                               np.abs(passes[0][0]).max(axis=-1) * REFINE_SUBSAMPLES / (REFINE_SUBSAMPLES - 1)
                               + passes[0][1][..., 0], rtol=1e-5)


def test_passes_leave_the_mip_estimate_of_the_spreads_as_it_is():
    rng = np.random.default_rng(2)
    passes = [(rng.random((3, 24, 24, 4)) - 0.5).astype(np.float32) * 1e-2 for _ in range(4)]
    for mode, divisor in (("mip", 1.0),):
        spreads = PassSpreads()
        for coarse in passes:
            spreads.add(coarse)
        # the single-pass estimate of the passes' RMS spread, over sqrt(4) in dvr only
        rms = np.sqrt(np.mean([np.abs(c[0]).max(axis=-1) ** 2 for c in passes], axis=0))
        single = MODE_FACTOR[mode] * np.sqrt(box_mean(rms ** 2, NEIGHBOURHOOD)) / 2.0 ** spreads.order()
        np.testing.assert_allclose(spreads.estimate(mode), single / divisor, rtol=1e-5)
    one = PassSpreads()
    one.add(passes[0])
    np.testing.assert_array_equal(one.estimate("mip"), estimate_error(passes[0], "mip", "catmull-rom"))


def test_box_max_is_the_max_of_the_window():
    rng = np.random.default_rng(3)
    image = rng.random((9, 13))
    padded = np.pad(image, 2, mode="edge")
    brute = np.max([padded[i:i + 9, j:j + 13] for i in range(5) for j in range(5)], axis=0)
    np.testing.assert_array_equal(box_max(image, 5), brute)


def test_where_the_2h_rules_agree_on_a_whole_window_the_estimate_is_half_the_4h_spread():
    rng = np.random.default_rng(4)
    coarse = np.zeros((3, 24, 24, 4), np.float32)
    coarse[0] = (rng.random((24, 24, 4)) - 0.5) * 1e-2
    coarse[1] = (rng.random((24, 24, 4)) - 0.5) * 1e-2
    coarse[0, :12] = 0.0                  # the top half: the 2h rules agree (a symmetric object)
    coarse[0, 12:, ::2] = 0.0             # the bottom half: single pixels whose 2h rules agree by chance
    spreads = PassSpreads()
    spreads.add(coarse)
    s2, s4 = np.abs(coarse[0]).max(axis=-1), np.abs(coarse[1]).max(axis=-1)
    top = np.sqrt(box_mean(np.where(np.arange(24)[:, None] < 12, (s4 / 2) ** 2, 0.0), NEIGHBOURHOOD))
    # rows 0..7: windows of degenerate pixels only (rows 10 and 11 are not: their 5 x 5 max reaches row 12)
    np.testing.assert_allclose(spreads.estimate("dvr")[:8], top[:8], rtol=1e-5)
    assert spreads.order() == pytest.approx(np.log2(s4[10:].sum() / s2[10:].sum()), rel=1e-6)  # rows 10..23
    bottom = np.sqrt(box_mean(s2.astype(np.float64) ** 2, NEIGHBOURHOOD)) / 2.0 ** spreads.order()
    np.testing.assert_allclose(spreads.estimate("dvr")[14:], bottom[14:], rtol=1e-5)


def test_phase_pairs_alternate_in_a_checkerboard_counted_from_the_bottom_row():
    pairs = phase_pairs(5, 4)
    assert pairs[4, 0] == 0 and pairs[4, 1] == 1 and pairs[3, 0] == 1  # GL pixel (0, 0) = last row, first column
    assert np.all(pairs[:, 1:] != pairs[:, :-1]) and np.all(pairs[1:] != pairs[:-1])
    assert phase_pairs(64, 48).mean() == 0.5


def test_without_the_aov_the_program_has_no_refinement_no_coarse_rules_and_no_walk():
    def code(features):
        return "\n".join(line.split("//")[0] for line in active_source(assemble("raycast.frag", features)).splitlines())

    words = ("fine_refine", "coarse_begin", "ray_extreme")
    for mode, filter, word in (("dvr", "linear", "fine_refine"), ("mip", "catmull-rom", "coarse_begin"),
                               ("mip", "linear", "ray_extreme"), ("minip", "nearest", "ray_extreme")):
        scene = blob_scene(size=16, image=16, mode=mode, filter=filter)
        plain = features_for(scene)
        assert not plain.aov_error and features_for(scene, aov=("error",)).aov_error
        with_aov = code(features_for(scene, aov=("error",)))
        assert word in with_aov and all(other not in with_aov for other in words if other != word), (mode, filter)
        assert "refine" not in code(plain) and all(other not in code(plain) for other in words)


@pytest.mark.parametrize("changes, message", [
    ({"mode": "iso"}, "mode 'iso' is not implemented"),
    ({"mode": "average"}, "mode 'average' is not implemented"),
    ({"preintegrated": True}, "preintegrated = true is not implemented"),
    ({"skipping": "segments"}, "skipping = 'segments' is not implemented"),
    ({"opacity_correction": False}, "needs opacity_correction = true"),
])
def test_what_the_aov_does_not_implement_is_refused_with_one_line(changes, message):
    scene = blob_scene(size=16, image=16)
    if changes.get("mode") == "iso":
        scene = scene.replace(isos=(glvol.scene.IsoSurface(0.5),))
    scene = scene.with_render(**changes)
    with pytest.raises(UnsupportedError, match="aov \"error\"") as info:
        glvol.reference.render_outputs(scene, aov=("error",))
    assert message in str(info.value) and "\n" not in str(info.value)


def test_auto_skipping_marches_every_piece_with_the_aov():
    scene = blob_scene(size=16, image=16).with_render(skipping="auto")
    assert features_for(scene, aov=("error",)).skipping == "none"


# ------------------------------------------------------------------ GPU


def _minip_scene(**render) -> Scene:
    """Blobs inverted (1 - blobs) under a falling ramp: minip sees the blobs' peaks as minima."""
    scene = blob_scene(size=24, image=32, mode="minip", **render)
    return scene.replace(volume=Volume(1.0 - glvol.synthetic.blobs(24), name="inverse blobs"),
                         transfer=glvol.TransferFunction(((0.0, 1, 0.8, 0.6, 1), (1.0, 1, 0.8, 0.6, 0))))


SCENES = {
    "dvr jitter background clip": blob_scene(size=24, image=32, jitter=True, step=0.7).replace(
        clips=(ClipPlane((1.0, 0.2, 0.0), 2.5),)).with_render(background=(0.1, 0.2, 0.3)),
    "dvr shading termination": blob_scene(size=24, image=32, step=1.3, shading=True, termination=0.9),
    "dvr log accumulation": blob_scene(size=24, image=32, step=1.5, accumulation="log"),
    "dvr near-opaque TF": blob_scene(size=24, image=32, step=6.0).replace(transfer=smooth_tf(0.9)),
    "dvr steps >> reference_step (optical-depth row)": blob_scene(size=24, image=32, step=1.5).replace(
        transfer=dataclasses.replace(smooth_tf(0.3), reference_step=1.5e-3)),
    "dvr shadows occlusion": blob_scene(size=16, image=24, step=1.5, shadows=True, occlusion=True),
    "dvr 3 jittered passes": blob_scene(size=24, image=32, step=1.0, jitter=True, samples=3),
    # the exact extreme (filters nearest, linear, linear-exact)
    "mip": blob_scene(size=24, image=32, mode="mip", step=0.9),
    "minip jitter": _minip_scene(step=1.7, jitter=True),
    "mip nearest clip crop background": blob_scene(size=24, image=32, mode="mip", step=1.3, filter="nearest").replace(
        clips=(ClipPlane((1.0, 0.2, 0.0), 2.5),), crop=CropBox((-9.0, -8.0, -10.0), (10.0, 7.0, 6.0))).with_render(
        background=(0.1, 0.2, 0.3)),
    "minip linear-exact 3 jittered passes": _minip_scene(step=2.0, jitter=True, samples=3, filter="linear-exact"),
    "mip camera inside orthographic": blob_scene(size=24, image=32, mode="mip", step=1.1).replace(
        camera=Camera(eye=(2.0, 1.0, 3.0), target=(0.0, 0.0, -9.0), projection="orthographic", ortho_height=20.0)),
    # the coarser rules (the cubic filters)
    "mip catmull-rom": blob_scene(size=24, image=32, mode="mip", step=0.9, filter="catmull-rom"),
    "minip bspline jitter": _minip_scene(step=1.7, jitter=True, filter="bspline"),
}


@pytest.mark.gl
@pytest.mark.parametrize("name", list(SCENES))
def test_the_gpu_error_outputs_and_estimate_equal_the_reference(renderer, name):
    scene = SCENES[name]
    features = features_for(scene, aov=("error",))
    assert features.near_opaque >= ("near-opaque" in name) and features.lerp_optical_depth == ("optical-depth" in name)
    gpu = renderer.render_outputs(scene, aov=("error",))
    ref = glvol.reference.render_outputs(scene, aov=("error",))
    # dvr: image - refined and the margin; mip: image - limit, or the coarser rules.  Each image is a
    # composite like the colour, within TOLERANCE["same_step"] of the reference's (float32 sums, the
    # TF table): a difference of two within twice that (measured: 1.1e-5 at most)
    np.testing.assert_allclose(gpu.coarse, ref.coarse, atol=2 * TOLERANCE["same_step"])
    # the estimate: dvr 8/7 x the difference + the margin; mip |image - limit| + EXACT_MARGIN, or
    # 1.65 x the RMS of S2 / 2^q, whose window moves by at most the largest move of its pixels, q by
    # a few %
    np.testing.assert_allclose(gpu.error, ref.error, rtol=0.05, atol=1.65 * 2 * TOLERANCE["same_step"])
    assert np.any(ref.error > 10 * TOLERANCE["same_step"])
    # the image is the one without the AOV (mip: only the rounding of the end pieces' sample points
    # may differ; measured: equal)
    np.testing.assert_allclose(gpu.color, renderer.render_outputs(scene).color, atol=1e-5)


@pytest.mark.gl
def test_the_walk_reaches_the_far_end_of_a_ray_of_2000_cells(renderer):
    # a 2000 x 4 x 4 volume seen along x: each ray crosses 2000 voxel planes (the walk's budget is
    # nx + ny + nz + 1 iterations); the only non-zero voxels are at x = 1990, between the samples
    # of step 7 (midpoints 3 + 7k), so the image is the TF of 0 (up to the table's lookup, 1/8192)
    # and the limit, the TF of 1, is all the walk's
    data = np.zeros((4, 4, 2000), np.float32)
    data[:, :, 1990] = 1.0
    scene = Scene(volume=Volume(data, name="rod"), transfer=error_bench.MIP_TF,
                  camera=Camera(eye=(-3000.0, 0.0, 0.0), target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0),
                                projection="orthographic", ortho_height=3.0),
                  render=RenderSettings(mode="mip", width=4, height=4, step=7.0))
    gpu = renderer.render_outputs(scene, aov=("error",))
    ref = glvol.reference.render_outputs(scene, aov=("error",))
    assert np.all(gpu.color < 1e-3)
    limit = gpu.color - gpu.coarse[0]
    np.testing.assert_allclose(limit[..., 3], 1.0, atol=1e-6)
    np.testing.assert_allclose(gpu.error, ref.error, atol=2 * TOLERANCE["same_step"])


@pytest.mark.gl
def test_bricked_rendering_refuses_the_aov(tmp_path):
    scene = blob_scene(size=24, image=16)
    with glvol.Renderer(max_texture_size=16) as bricked, pytest.raises(UnsupportedError, match='aov "error"'):
        bricked.render_outputs(scene, aov=("error",))


@pytest.mark.gl
def test_cli_writes_the_estimate_and_refuses_it_for_iso(tmp_path, capsys):
    path = tmp_path / "blobs.toml"
    path.write_text('[volume]\nsynthetic = "blobs"\nsize = 24\n[transfer]\npreset = "ramp"\n'
                    '[render]\nwidth = 24\nheight = 24\njitter = true\n')
    out = tmp_path / "err.exr"
    assert cli.main(["render", str(path), "-o", str(tmp_path / "o.png"), "--aov", f"error={out}"]) == 0
    written = glvol.io.read_image(out)[..., 0]
    expected = glvol.reference.render_outputs(glvol.Scene.load(path), aov=("error",)).error
    np.testing.assert_allclose(written, expected, rtol=0.05, atol=2 * TOLERANCE["same_step"])
    iso = tmp_path / "iso.toml"
    iso.write_text('[volume]\nsynthetic = "sphere"\nsize = 16\n[render]\nmode = "iso"\nwidth = 8\nheight = 8\n'
                   '[[iso]]\nvalue = 0.0\n')
    capsys.readouterr()
    assert cli.main(["render", str(iso), "-o", str(tmp_path / "i.png"), "--aov", f"error={tmp_path / 'e.exr'}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("glvol: error:") and 'aov "error"' in err and err.count("\n") == 1
    assert not (tmp_path / "i.png").exists() and not (tmp_path / "e.exr").exists()


# ------------------------------------------------------------------ against exact answers

# The settings of ``glvol bench error`` (steps 0.5, 1, 2 voxels, with and without jitter, 4
# jittered passes) on its scenes at its sizes; docs/accuracy.md has the table.  The issue's
# criteria, coverage >= 0.95 and mean ratio within [1/3, 3] (error_bench.error_metrics: over the
# pixels whose true error exceeds FLOOR), on every row: measured coverage >= 0.951 and ratio
# <= 2.4 for dvr (the refined march), >= 0.996 and <= 1.02 for ml-mip (the exact extreme,
# against the reference at step MIP_FINE).


def _studies():
    from glvol import reference

    image = 64
    ml = accuracy.ml_study(image, 0.125, "dvr")
    mip = accuracy.ml_study(image, 0.125, "mip")
    blobs = accuracy.blobs_study(64, image, 1 / 16)
    # Marschner-Lobb against the reference on the voxels with the same filter (what the estimate
    # is of: the step's error, not the reconstruction's; docs/accuracy.md); mip at a finer step
    # (its sampled maximum converges at first order at the trilinear signal's kinks)
    return {"ml": (ml.scene, reference.render(ml.scene, step=0.125).astype(np.float64), "dvr"),
            "ml-mip": (mip.scene, reference.render(mip.scene, step=error_bench.MIP_FINE).astype(np.float64), "mip"),
            "blobs-peak": (blobs.scene, blobs.truth, "dvr")}


@pytest.mark.gl
def test_the_estimate_bounds_the_error_of_the_synthetic_scenes(renderer):
    studies = _studies()
    sphere = accuracy.sphere_study(64, 64)
    failures = []
    for label, changes in error_bench.settings(quick=False):
        cases = {**studies, "sphere": (sphere.scene, sphere.truth, "dvr")}
        for name, (scene, truth, _) in cases.items():
            out = renderer.render_outputs(scene.with_render(**changes), aov=("error",))
            m = error_bench.error_metrics(out.error, error_bench.true_error(out.color, truth))
            if m["meets"] != "yes":
                failures.append(f"{name} {label}: coverage {m['coverage']:.3f}, mean ratio {m['mean_ratio']:.2f}")
    assert not failures, failures


@pytest.mark.gl
def test_slab_and_gaussian_have_errors_below_the_floor_and_so_has_the_estimate(renderer):
    # the error is below the floor on both.  The slab's samples are all alike: nothing is refined
    # and the estimate is rounding.  The Gaussian's core changes by more than REFINE_THRESHOLD
    # from one sample to the next and is refined; there the margin (made for a jump; the largest
    # change between sub-samples less the smallest, which float32 and the TF table's entries keep
    # from 0 on a smooth ramp) overestimates: measured 2.4e-4 at most, on 14-17 % of the pixels
    for study in (accuracy.slab_study(16), accuracy.gaussian_study(64, 64)):
        for changes in ({"step": 2.0}, {"step": 2.0, "jitter": True}):
            out = renderer.render_outputs(study.scene.with_render(**changes), aov=("error",))
            true = error_bench.true_error(out.color, study.truth)
            assert true.max() < error_bench.FLOOR, (study.name, changes)
            limit = 1e-6 if study.name == "slab" else 3 * error_bench.FLOOR
            assert out.error.max() < limit, (study.name, changes, out.error.max())
            assert np.mean(out.error > error_bench.FLOOR) < 0.25, (study.name, changes)


@pytest.mark.gl
def test_the_refined_march_is_nearer_the_closed_form_of_the_sphere(renderer):
    # the centred sphere on a fixed grid (its rays symmetric about the centre: the blind spot of
    # the coarser rules) and jittered: image - refined is the error, and the refined image is 8
    # sub-samples closer to the closed form at the surface crossings (order 1: 1/8 of the error,
    # 1/4 allowed for the pixels where the image happens to be nearly exact)
    sphere = accuracy.sphere_study(64, 64)
    for changes in ({"step": 1.0}, {"step": 2.0, "jitter": True}):
        out = renderer.render_outputs(sphere.scene.with_render(**changes), aov=("error",))
        true = error_bench.true_error(out.color, sphere.truth)
        difference = out.coarse[0]  # image - refined
        refined_error = error_bench.true_error(out.color - difference, sphere.truth)
        assert true.max() > 0.01 and refined_error.mean() < 0.25 * true.mean(), changes
        m = error_bench.error_metrics(out.error, true)
        assert m["coverage"] >= error_bench.COVERAGE and m["mean_ratio"] <= error_bench.MAX_RATIO, (changes, m)


@pytest.mark.gl
def test_bench_error_quick_writes_both_tables(tmp_path, renderer):
    import csv

    assert cli.main(["bench", "error", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "error.csv")))
    assert {r["scene"] for r in rows} == {"slab", "sphere", "ml", "blobs-peak"}
    assert all(r["meets"] == "below floor" for r in rows if r["scene"] == "slab")
    voxels = [r for r in rows if r["scene"] == "ml" and r["truth"].startswith("reference on the voxels")]
    assert len(voxels) == 2 and all(0.0 < float(r["coverage"]) <= 1.0 for r in voxels)
    costs = list(csv.DictReader(open(tmp_path / "error_cost.csv")))
    assert {r["mode"] for r in costs} == {"dvr", "mip"}
    assert all(float(r["ms_with"]) > 0 and float(r["ms_without"]) > 0 for r in costs)
