"""``glvol bench accuracy --quick`` runs end to end and its numbers make sense."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest

from .helpers import require_module

pytestmark = pytest.mark.gl


def test_quick_accuracy_bench_writes_csv_and_plot(tmp_path, renderer):
    """In a subprocess: a second Renderer in this process would take the
    current EGL context away from the session renderer when it is released."""
    require_module("matplotlib")
    run = subprocess.run([sys.executable, "-m", "glvol.cli", "bench", "accuracy", "--quick", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    rows = list(csv.DictReader(open(tmp_path / "accuracy.csv")))
    assert (tmp_path / "accuracy.png").stat().st_size > 10000
    get = {(r["scene"], r["knob"], r["setting"]): r for r in rows}
    # closed forms: opacity correction makes the slab exact at any step; without it, it is not
    assert float(get[("slab", "step", "step 2")]["rmse"]) < 1e-5
    assert float(get[("slab", "no-opacity-correction", "step 2")]["rmse"]) > 1e-2
    # the reference's own convergence: halving its step shrinks its error
    ref = [float(get[("blobs-peak", "reference", f"reference step {s}")]["rmse"]) for s in ("1", "0.5", "0.25")]
    assert ref[0] > ref[1] > ref[2], ref
    assert all(float(r["ms_per_frame"]) > 0 for r in rows)
    assert float(get[("sphere", "preintegrated", "step 2")]["rebuild_ms"]) > 0
    # iso: refinement shrinks the hit-depth error (voxels)
    assert get[("iso-sphere", "refine bisection", "refine 0")]["metric"] == "depth (voxels)"
    coarse = float(get[("iso-sphere", "refine bisection", "refine 0")]["rmse"])
    refined = float(get[("iso-sphere", "refine bisection", "refine 4")]["rmse"])
    assert refined < coarse / 4, (coarse, refined)
