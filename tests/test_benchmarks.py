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
        # dvr rows also time the ceiling with the TF read; mip has none (nan)
        assert (float(r["ceiling_tf_ms"]) > 0) == (r["mode"] == "dvr")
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


def test_tf_read_cost_script_reads_the_same_table_every_way(tmp_path):
    """scripts/tf_read_cost.py (README, "Core loop") times ways of reading the
    TF table; they must compute the same thing for the timings to compare.
    In a child process: the script makes its own EGL context."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "scripts" / "tf_read_cost.py"
    done = subprocess.run([sys.executable, str(script), "--size", "24", "--image", "24", "--repeats", "2",
                           "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    diff = {r["method"]: float(r["max_diff_vs_imageLoad"]) for r in csv.DictReader(open(tmp_path / "tf_read.csv"))}
    # The same two float32 entries and the same float32 lerp: identical.
    assert diff["texelFetch x2 + lerp"] == 0.0 and diff["storage buffer x2 + lerp"] == 0.0
    assert diff["textureGather x2 + lerp"] == 0.0
    # GL_LINEAR derives its weight from a normalised coordinate, which loses
    # ~log2(4096) bits of the fraction: <= 2.4e-4 of a table step (random
    # table: <= 1) per sample, x 0.01 per sample, over 24 samples <= 6e-5.
    assert diff["texture() GL_LINEAR"] <= 1e-4
    # Without the lerp (or without the table) the image is visibly different.
    assert diff["imageLoad x1 (nearest)"] > 1e-3 and diff["none"] > 1e-3


def test_bench_iso_dvr_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "iso-dvr", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "iso-dvr.csv")))
    isos = ("iso", "iso translucent", "iso adaptive")
    assert {(r["renderer"], r["skipping"] == "none") for r in rows} == {
        (k, s) for k in ("dvr", "dvr shaded") + isos + tuple(f"{i}, hit in loop" for i in isos)
        for s in (True, False)}
    for r in rows:
        assert float(r["ms_per_frame"]) > 0 and float(r["samples_per_frame"]) > 0
    # each iso program marches the pieces of its in-loop twin; the bone surface ends rays before dvr's
    # near-opaque bone does
    samples = {(r["renderer"], r["skipping"]): float(r["samples_per_frame"]) for r in rows}
    for s in {r["skipping"] for r in rows}:
        for i in isos:
            assert samples[(i, s)] == samples[(f"{i}, hit in loop", s)], i
        assert samples[("iso", s)] < samples[("dvr", s)]


def test_bench_memory_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "memory", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "memory.csv")))
    assert {(r["volume"], r["dtype"]) for r in rows} == {("64x64x64", "float32"), ("64x64x64", "int16")}
    for r in rows:  # a process holds at least its interpreter; the budget is data x 3 above it
        assert float(r["peak_rss_mib"]) >= float(r["base_mib"]) > 0
        assert float(r["budget_mib"]) == pytest.approx(float(r["base_mib"]) + 3 * float(r["data_mib"]))


def test_bench_startup_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "startup", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "startup.csv")))
    renders = [r for r in rows if r["shader cache"] in ("cold", "warm")]
    assert {(r["mode"], r["shader cache"]) for r in renders} == {
        (m, c) for m in ("dvr", "iso") for c in ("cold", "warm")}
    for r in renders:
        assert float(r["total"]) >= float(r["import"]) > 0 and float(r["frame"]) > 0
    assert {r["mode"] for r in rows if r["shader cache"] == "-"} == {"python -c pass", "import glvol", "glvol --help"}


def test_bench_edits_quick_writes_csv_and_never_uploads_the_volume_again(tmp_path, renderer, monkeypatch):
    from glvol import volume as volume_module

    writes = []
    original = volume_module.Volume.write_texture
    monkeypatch.setattr(volume_module.Volume, "write_texture",
                        lambda self, *a, **k: (writes.append(self), original(self, *a, **k))[1])
    assert cli.main(["bench", "edits", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "edits.csv")))
    assert [r["edit"] for r in rows] == ["dvr: transfer function", "iso: iso value", "dvr: clip plane",
                                         "dvr: camera (no edit of the data)"]
    for r in rows:
        assert float(r["edit_ms"]) > 0 and float(r["static_ms"]) > 0 and float(r["beyond_frame_ms"]) >= 0
    # one upload per renderer (the edited one and the static one), never one per edit
    assert len(writes) == 2


def test_bench_volumes_quick_writes_csv(tmp_path, renderer):
    assert cli.main(["bench", "volumes", "--quick", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "volumes.csv")))
    channels = {(r["mode"], r["blend"], r["channels"], r["label_mask"]) for r in rows}
    for count in ("1", "2", "4"):
        assert ("dvr", "mix", count, "False") in channels and ("mip", "additive", count, "False") in channels
    assert ("dvr", "mix", "1", "True") in channels and ("dvr", "-", "1", "False") in channels
    assert all(float(r["ms_per_frame"]) > 0 for r in rows)
