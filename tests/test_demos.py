"""Smoke tests of scripts/demos/: each runs headless at a small size, writes its
pictures and prints its line of numbers, and the numbers are sane."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

DEMOS = Path(__file__).resolve().parent.parent / "scripts" / "demos"
SMALL = ["--data", "blobs", "--size", "16", "--image", "24"]

pytestmark = pytest.mark.gl


def _run(name: str, tmp_path: Path, *extra: str) -> str:
    result = subprocess.run(
        [sys.executable, str(DEMOS / name), "--out", str(tmp_path), *extra],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_every_demo_is_smoke_tested():
    tested = {"01_image_vs_object_order.py", "02_front_to_back_vs_back_to_front.py",
              "03_isosurface_refinement.py", "04_empty_space_skipping.py", "05_turntable.py"}
    assert {p.name for p in DEMOS.glob("[0-9][0-9]_*.py")} == tested


def test_01_image_vs_object_order(tmp_path, renderer):
    out = _run("01_image_vs_object_order.py", tmp_path, *SMALL)
    for stem in ("raycast", "slices", "difference", "image_vs_object_order"):
        assert (tmp_path / f"01_{stem}.png").is_file()
    diff = float(re.search(r"max \|diff\| (\S+)", out).group(1))
    assert 0 < diff < 0.05  # same integral, different sample positions


def test_02_compositing_orders_agree_and_termination_saves(tmp_path, renderer):
    out = _run("02_front_to_back_vs_back_to_front.py", tmp_path, "--data", "sphere", "--size", "16",
               "--image", "16")
    order = float(re.search(r"back-to-front max diff (\S+);", out).group(1))
    assert order < 1e-12
    full, early = (float(x) for x in re.search(r"samples (\S+) -> (\S+) with", out).groups())
    assert early < full
    change = float(re.search(r"image change (\S+) <=", out).group(1))
    assert change <= 0.01 + 1e-6
    assert (tmp_path / "02_samples_saved.png").is_file()


def test_03_isosurface_refinement(tmp_path, renderer):
    out = _run("03_isosurface_refinement.py", tmp_path, "--size", "24", "--image", "32")
    errors = [float(x) for x in re.findall(r"refine \d: mean (\S+)", out)]
    assert len(errors) == 2 and errors[1] < errors[0]


def test_04_empty_space_skipping(tmp_path, renderer):
    out = _run("04_empty_space_skipping.py", tmp_path, *SMALL)
    assert re.search(r"samples/pixel: none \d", out)
    for diff in re.findall(r"image max diff (\S+)\)", out):
        assert float(diff) <= 1e-3  # skipping must not change the image
    assert (tmp_path / "04_steps_none.png").is_file()


def test_05_turntable(tmp_path, renderer):
    out = _run("05_turntable.py", tmp_path, *SMALL, "--frames", "3")
    assert sorted(p.name for p in (tmp_path / "frames").iterdir()) == [f"frame_00{i}.png" for i in range(3)]
    assert re.search(r"3 frames 24x24", out)
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return
    assert (tmp_path / "05_turntable.mp4").stat().st_size > 0
