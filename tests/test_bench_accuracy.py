"""``glvol bench accuracy --quick`` runs end to end and its numbers make sense."""

from __future__ import annotations

import csv

import pytest

from glvol import cli

pytestmark = pytest.mark.gl


def test_quick_accuracy_bench_writes_csv_and_plot(tmp_path, renderer):
    pytest.importorskip("matplotlib")
    assert cli.main(["bench", "accuracy", "--quick", "--out", str(tmp_path)]) == 0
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
