"""Short soak: ~100 renders with changing volumes, TFs, modes, sizes and
outputs in a fresh process (scripts/soak.py); RSS may not grow by more than
a bound and the live GL objects after warm-up must stay the same."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.gl, pytest.mark.slow]

ROOT = Path(__file__).resolve().parent.parent
# Each render allocates and frees images of a few kB and a volume of <= 32 kB;
# a leak of one volume texture or framebuffer per render would add >= 2 MiB
# over 60 renders.  Measured growth: 0.8 MiB over 140 renders (malloc arenas).
RSS_GROWTH_BOUND = 8 * 2**20


def test_short_soak_does_not_leak(renderer):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "soak.py"), "--renders", "100", "--warmup", "40", "--json",
         "--backend", renderer.backend if renderer.backend in ("egl", "osmesa") else "egl"],
        capture_output=True, text=True, timeout=300, env=env,
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["gl_error"] == "GL_NO_ERROR"
    assert result["rss_growth_bytes"] < RSS_GROWTH_BOUND, result
    start, end = result["start"], result["end"]
    assert start["held"]["programs"] == end["held"]["programs"] <= 16
    assert end["held"]["volume+tf textures"] == 2
    if start["driver"] is not None:
        # the end render has the same outputs (depth or not) as the warm-up's last
        assert start["driver"] == end["driver"], result
        assert end["driver"]["Texture"] <= 5 and end["driver"]["Framebuffer"] == 1
