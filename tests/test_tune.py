"""``glvol tune``: error-budgeted settings for the user's own scene, and the termination bound."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from glvol import synthetic, tune
from glvol.errors import GlvolError
from glvol.scene import Scene
from glvol.transfer import TransferFunction
from glvol.volume import Volume

from .helpers import blob_scene, require_module

# ------------------------------------------------------------------ GPU-free


def _setting(ms: float, err: float, **changes: object) -> tune.Setting:
    return tune.Setting(tuple(changes.items()) or (("step", ms),), ms, (("rmse", err),))


def test_pareto_front_keeps_exactly_the_undominated_settings_fastest_first():
    pts = [_setting(10, 0.5), _setting(20, 0.1), _setting(15, 0.6), _setting(30, 0.1), _setting(40, 0.01),
           _setting(25, 0.2)]
    front = tune.pareto_front(pts, "rmse")
    assert [(s.ms, s.error("rmse")) for s in front] == [(10, 0.5), (20, 0.1), (40, 0.01)]


def test_choose_takes_the_fastest_front_point_within_budget_and_names_the_best_otherwise():
    front = [_setting(10, 0.5), _setting(20, 0.1), _setting(40, 0.01)]
    assert tune.choose(front, "rmse", 0.2).ms == 20
    assert tune.choose(front, "rmse", 0.01).ms == 40
    with pytest.raises(GlvolError, match=r"no setting reaches rmse <= 0.001; the most accurate .* 0.01"):
        tune.choose(front, "rmse", 0.001)


def test_error_metrics_match_their_definitions():
    truth = np.zeros((10, 10, 4))
    image = truth.copy()
    image[0, 0, 1] = 0.5  # one channel of one pixel
    image[1, :, 3] = 0.1  # alpha of a whole row
    e = tune.errors(image, truth)
    assert e["max"] == pytest.approx(0.5)
    assert e["rmse"] == pytest.approx(math.sqrt((0.25 + 10 * 0.01) / 400))
    # per-pixel max channel: 0.5 once, 0.1 ten times, 0 the other 89: the 99th percentile is 0.1
    assert e["p99"] == pytest.approx(0.1)


def test_flip_is_zero_for_equal_images_and_grows_with_the_difference():
    require_module("flip_evaluator")
    rng = np.random.default_rng(3)
    truth = np.concatenate([rng.uniform(0, 0.5, (32, 32, 3)), np.full((32, 32, 1), 0.8)], axis=-1)
    assert tune.errors(truth, truth, flip=True)["flip"] == 0.0
    small = tune.errors(truth + 0.02, truth, flip=True)["flip"]
    large = tune.errors(truth + 0.2, truth, flip=True)["flip"]
    assert 0 < small < large


def test_preview_keeps_the_aspect_and_bounds_the_longest_side():
    scene = blob_scene().with_render(width=640, height=320)
    p = tune.preview_scene(scene, 160)
    assert (p.render.width, p.render.height) == (160, 80)
    assert tune.preview_scene(scene.with_render(width=100, height=50), 160).render.width == 100


def test_the_search_is_a_joint_grid_over_the_knobs_of_the_mode():
    dvr = tune.candidates(blob_scene())
    assert len(dvr) == 5 * 2 * 2 * 2 * 2 * 2
    assert len({tuple(sorted(c.items())) for c in dvr}) == len(dvr)
    mip = tune.candidates(blob_scene().with_render(mode="mip"))
    assert {k for c in mip for k in c} == {"step", "filter", "tf_resolution"}


# ------------------------------------------------------------------ GPU


@pytest.mark.gl
@pytest.mark.parametrize("termination", [0.9, 0.99])
def test_early_termination_changes_no_channel_by_more_than_one_minus_tau(renderer, termination):
    """Stopping at A >= tau drops (1 - A) times a premultiplied colour <= 1: at most 1 - tau."""
    tf = TransferFunction(((0.0, 0.2, 0.6, 1.0, 0.0), (0.2, 0.9, 0.5, 0.2, 0.4), (1.0, 1.0, 1.0, 1.0, 0.9)))
    base = blob_scene(size=32, image=48).replace(transfer=tf)
    full = renderer.render(base.with_render(termination=1.0, skipping="none"))
    cut = renderer.render(base.with_render(termination=termination, skipping="none"))
    diff = np.abs(full - cut).max()
    assert diff <= tune.termination_bound(termination) + 1e-6
    # and termination really happened somewhere: the bound is not vacuous here
    assert diff > 0.05 * tune.termination_bound(termination)


@pytest.mark.gl
def test_richardson_estimate_of_the_truth_matches_a_much_finer_step(renderer):
    """The truth's estimated distance to the limit is within a factor 3 of its distance to step h/8."""
    scene = blob_scene(size=32, image=40).replace(
        transfer=TransferFunction(((0.0, 0, 0, 0, 0), (0.4, 0.2, 0.4, 1.0, 0.0), (0.5, 1.0, 0.8, 0.3, 0.6),
                                   (0.6, 0.2, 0.4, 1.0, 0.0), (1.0, 0, 0, 0, 0))))
    truth = tune.ground_truth(renderer.render, scene, step=0.25)
    finer = tune.ground_truth(renderer.render, scene, step=0.25 / 8)
    actual = float(np.sqrt(np.mean((truth.image - finer.image) ** 2)))
    assert 1.5 < truth.order < 2.5  # midpoint sampling of a smooth field: second order
    assert actual / 3 < truth.limit_error < actual * 3, (truth.limit_error, actual)


def _small_head_scene(tmp_path) -> str:
    path = tmp_path / "head.toml"
    path.write_text("""
[volume]
synthetic = "ct_head"
size = 32
[transfer]
points = [[-1000.0, 0, 0, 0, 0], [-600.0, 0, 0, 0, 0], [-400.0, 0.95, 0.7, 0.55, 0.35], [-200.0, 0, 0, 0, 0],
          [400.0, 0, 0, 0, 0], [700.0, 0.95, 0.9, 0.8, 0.6], [1000.0, 1, 1, 0.95, 0.9]]
[render]
width = 64
height = 48
[camera]
eye = [20.0, -50.0, 25.0]
up = [0.0, 0.0, 1.0]
""")
    return str(path)


@pytest.mark.gl
def test_tune_cli_writes_a_scene_within_budget_and_reports_the_full_size_error(tmp_path, renderer):
    """In a subprocess (a second Renderer here would take the session's EGL context away)."""
    require_module("matplotlib")
    scene = _small_head_scene(tmp_path)
    out, plot = tmp_path / "tuned.toml", tmp_path / "front.png"
    budget = 0.05
    run = subprocess.run([sys.executable, "-m", "glvol.cli", "tune", scene, "--max-error", str(budget), "--quick",
                          "--preview", "48", "-o", str(out), "--plot", str(plot)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    tuned = Scene.load(out)
    original = Scene.load(scene)
    assert tuned.render.width == 64 and tuned.camera == original.camera
    line = next(x for x in run.stdout.splitlines() if x.startswith("chosen:"))
    predicted = float(line.split("predicted rmse ")[1].split()[0])
    measured = float(next(x for x in run.stdout.splitlines() if x.startswith("measured at full size"))
                     .split("rmse ")[1].split(",")[0])
    assert predicted <= budget
    # the preview predicts the full-size error (same rays per voxel, fewer of them)
    assert measured < 2 * budget and 0.33 < measured / predicted < 3, (predicted, measured)
    # the tuned scene really renders within budget against the fine-step truth at full size
    truth = tune.ground_truth(renderer.render, original).image
    # (printed to 3 digits)
    assert tune.errors(renderer.render(tuned), truth)["rmse"] == pytest.approx(measured, rel=0.01)
    assert plot.stat().st_size > 5000


@pytest.mark.gl
def test_tune_refuses_an_unreachable_budget_in_one_line(tmp_path):
    run = subprocess.run([sys.executable, "-m", "glvol.cli", "tune", _small_head_scene(tmp_path), "--max-error",
                          "1e-9", "--quick", "--preview", "24", "-o", str(tmp_path / "t.toml")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 2
    assert run.stderr.startswith("glvol: error: tune: no setting reaches rmse <= 1e-09")
    assert len(run.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "t.toml").exists()


def test_ct_head_is_air_skin_bone_brain_in_hounsfield_units():
    v = synthetic.ct_head(64)
    assert v.dtype == np.int16 and v.shape == (64, 64, 64)
    line = v[32, 32, :]  # along x through the centre
    assert line[0] == -1000 and line[32] in (30, 5)
    assert line.max() == 1000  # the skull shell is crossed
    assert Volume(v).value_range == (-1000.0, 1000.0)
