"""``glvol bench startup``: where the CLI's time to the first image goes.

Fresh processes, each ``glvol render SCENE -o out.png --timings``
(glvol/stopwatch.py: import, scene load, context, features, compile,
upload, skipping, frame, frame again, write) on a 256³ float32 ``.npy``
volume (``first.bench_data``), 512², dvr and iso, default settings; with
Mesa's on-disk shader cache (``MESA_SHADER_CACHE_DIR``) empty (``cold``)
and then filled by the previous process (``warm``).  Also the wall time of
``glvol --help`` and of ``python -c "import glvol"``.  Medians of REPEATS.
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .common import format_table, write_csv
from .first import bench_data

REPEATS = 3
STAGES = ("import", "scene load", "context", "features", "compile", "upload", "skipping", "frame", "frame again",
          "write", "total")


def _glvol(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    code = "import sys; from glvol import cli; sys.exit(cli.main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, check=False)


def timings(scene: Path, out: Path, backend: str, cache: Path) -> dict[str, float]:
    env = dict(os.environ, MESA_SHADER_CACHE_DIR=str(cache))
    proc = _glvol("render", str(scene), "-o", str(out), "--backend", backend, "--timings", env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"bench startup: glvol render failed:\n{proc.stderr}")
    found = {m.group(1): float(m.group(2)) for line in proc.stderr.splitlines()
             if (m := re.match(r"(\S+(?: \S+)?)\s+([0-9.]+)", line))}
    return {stage: found.get(stage, 0.0) for stage in STAGES}


def wall(cmd: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, capture_output=True, check=True)
    return time.perf_counter() - start


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 32 if quick else 256
    repeats = 1 if quick else REPEATS
    rows = []
    with tempfile.TemporaryDirectory(prefix="glvol-bench-startup-") as tmp:
        folder = Path(tmp)
        path = folder / "vol.npy"
        np.save(path, bench_data(n, "float32"))
        scenes = {
            "dvr": "[transfer]\npoints = [[0, 0, 0, 0, 0], [1, 1, 1, 1, 0.3]]\n[render]\nmode = \"dvr\"\n",
            "iso": "[render]\nmode = \"iso\"\n[[iso]]\nvalue = 0.6\ncolor = [1, 0.8, 0.6]\n",
        }
        for mode, body in scenes.items():
            scene = folder / f"{mode}.toml"
            body = body.replace("[render]\n", "[render]\nwidth = 512\nheight = 512\nstep = 1.0\n")
            scene.write_text(f'[volume]\npath = "{path}"\nspacing = [1, 1, 1]\norientation = "RAS"\n' + body)
            samples: dict[str, list[dict[str, float]]] = {"cold": [], "warm": []}
            for r in range(repeats):
                cache = folder / f"cache-{mode}-{r}"
                for state in ("cold", "warm"):  # the warm run reads what the cold one wrote
                    samples[state].append(timings(scene, folder / "out.png", backend, cache))
            for state, runs in samples.items():
                row = {"volume": f"{n}^3 float32", "mode": mode, "shader cache": state}
                row.update({stage: statistics.median(r[stage] for r in runs) for stage in STAGES})
                rows.append(row)
                print(f"  {mode} {state}: total {row['total']:.2f} s (compile {row['compile']:.3f}, "
                      f"frame {row['frame']:.3f}, frame again {row['frame again']:.3f})", flush=True)
        help_s = statistics.median(wall([sys.executable, "-c", "from glvol import cli; cli.main(['--help'])"])
                                   for _ in range(repeats))
        import_s = statistics.median(wall([sys.executable, "-c", "import glvol"]) for _ in range(repeats))
        bare_s = statistics.median(wall([sys.executable, "-c", "pass"]) for _ in range(repeats))
    extra = {"volume": "-", "mode": "-", "shader cache": "-"}
    for name, value in (("python -c pass", bare_s), ("import glvol", import_s), ("glvol --help", help_s)):
        rows.append({**extra, "mode": name, **{stage: float("nan") for stage in STAGES}, "total": value})
    write_csv(out / "startup.csv", rows)
    print(format_table(rows))
    print(f"wrote {out / 'startup.csv'}")
    return rows
