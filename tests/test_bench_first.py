"""``glvol bench first --quick``: one row per dtype and skipping setting, every stage accounted for."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from glvol.bench.first import STAGES, bench_data


def test_bench_data_spans_each_dtypes_range():
    for dtype in ("float32", "uint16", "uint8"):
        data = bench_data(16, dtype)
        assert data.dtype == np.dtype(dtype) and data.shape == (16, 16, 16)
        top = 1.0 if dtype == "float32" else np.iinfo(dtype).max
        assert 0.0 <= float(data.min()) < 0.3 * top and 0.7 * top < float(data.max()) <= top


@pytest.mark.gl
def test_bench_first_quick_writes_the_stages(tmp_path):
    args = ["bench", "first", "--quick", "--out", str(tmp_path)]
    code = f"from glvol import cli; raise SystemExit(cli.main({args!r}))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(open(tmp_path / "first.csv")))
    assert {(r["field"], r["dtype"], r["skipping"]) for r in rows} == {
        (f, d, s) for f in ("dense", "50") for d in ("float32", "uint16", "uint8") for s in ("none", "auto", "proxy")}
    for r in rows:
        stages = {k: float(r[k]) for k in STAGES}
        assert all(v >= 0.0 for v in stages.values()), r
        assert stages["upload_s"] > 0.0  # Volume.write_texture was timed
        # the skipping stages run only with skipping, and are part of the first image
        preparation = stages["ranges_s"] + stages["occupancy_s"] + stages["structure_s"]
        assert (preparation > 0.0) == (r["skipping"] != "none"), r
        assert (stages["ranges_s"] > 0.0) == (r["kind"] != "none"), r  # "auto" builds them only to skip
        assert preparation + stages["upload_s"] + stages["compile_s"] <= stages["first_s"], r
        assert float(r["peak_rss_mib"]) > float(r["data_mib"])
        # the ball leaves about half the bricks empty (32³: 64 bricks, shells of them)
        assert abs(float(r["occupied"]) - (1.0 if r["field"] == "dense" else 0.5)) < 0.15, r
        assert 0.0 <= float(r["sampled"]) <= float(r["occupied"]), r


def test_a_configuration_the_device_refuses_is_a_row_that_says_so():
    """llvmpipe refuses a 2 GiB texture (1024^3 uint16): the row carries the message and no numbers."""
    from glvol.bench.first import failed_row

    row = failed_row(1024, "uint16", "auto", "upload: OpenGL error GL_OUT_OF_MEMORY allocating about 2 GB")
    assert row["kind"] == "failed: upload: OpenGL error GL_OUT_OF_MEMORY allocating about 2 GB"
    assert row["data_mib"] == 2048.0
    assert all(np.isnan(row[k]) for k in STAGES)
