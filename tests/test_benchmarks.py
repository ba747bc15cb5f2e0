"""Benchmarks run end to end (quick sizes) and write what they promise.

Timings are not asserted (this is a shared machine); the CSV's structure
and the sample counts are.
"""

from __future__ import annotations

import csv

import pytest

from glvol import cli

pytestmark = pytest.mark.gl


def test_bench_render_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "render", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "render.csv")))
    assert {(r["volume"], r["mode"], r["step"]) for r in rows} == {
        (v, m, s) for v in ("32^3", "64^3") for m in ("dvr", "mip") for s in ("0.5", "1.0")
    }
    for r in rows:
        assert float(r["ms_per_frame"]) > 0 and float(r["ceiling_ms"]) > 0
        # halving the step doubles the samples (up to the partial pieces at the ends)
    by_key = {(r["volume"], r["mode"], r["step"]): float(r["samples_per_frame"]) for r in rows}
    ratio = by_key[("64^3", "mip", "0.5")] / by_key[("64^3", "mip", "1.0")]
    assert 1.9 < ratio < 2.1


def test_unknown_bench_suite_is_a_one_line_error(capsys, tmp_path):
    assert cli.main(["bench", "nonsense", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_bench_iso_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "iso", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "iso.csv")))
    timed = [r for r in rows if not r["method"].startswith("limit")]  # the reference row has no time
    assert timed and all(float(r["ms_per_frame"]) > 0 for r in timed)
    # refinement buys accuracy at the same base step
    err = {(r["step"], r["method"], r["refine"], r["adaptive"]): float(r["depth_err_max_vox"]) for r in timed}
    assert err[("4.0", "bisection", "8", "False")] < 0.1 * err[("4.0", "bisection", "0", "False")]
