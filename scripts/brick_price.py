"""The price of bricking, quickly: one dense volume, single texture against bricked, in one process.

    python scripts/brick_price.py [--size 512] [--bricks 62,126,254] [--modes dvr,mip] [--out price.csv]

``glvol bench bricks``'s dense case (``synthetic.blobs(size)`` float32 at
256², its camera and TF) with ``skipping = "none"`` on both sides, so the
frames differ only by bricking; each pair timed alternately, best of 3
process CPU times (llvmpipe renders on this process's threads, and CPU time
moves less than wall time on a shared machine) and, beside them, best of 3
wall times.  Prints a table and writes a CSV: ``price`` = bricked / single
- 1 in CPU time, ``wall_price`` the same in wall time.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import glvol
from glvol import synthetic
from glvol.bench.bricks import _scene
from glvol.bench.common import write_csv
from glvol.volume import Volume


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--bricks", default="62,126,254")
    parser.add_argument("--modes", default="dvr,mip")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    volume = Volume(synthetic.blobs(args.size), name="blobs")
    rows = []
    with glvol.Renderer() as renderer:
        for brick in (int(b) for b in args.bricks.split(",")):
            for mode in args.modes.split(","):
                single = _scene(volume, 256, mode).with_render(skipping="none")
                bricked = single.with_render(brick_size=brick, memory_budget="2GiB")
                diff = float(np.abs(renderer.render(single) - renderer.render(bricked)).max())
                best = {"single": np.inf, "bricked": np.inf}
                wall = {"single": np.inf, "bricked": np.inf}
                for _ in range(args.repeats):
                    for name, scene in (("single", single), ("bricked", bricked)):
                        start, start_wall = time.process_time(), time.perf_counter()
                        renderer.render(scene)
                        renderer.finish()
                        best[name] = min(best[name], time.process_time() - start)
                        wall[name] = min(wall[name], time.perf_counter() - start_wall)
                rows.append({"size": args.size, "mode": mode, "brick_size": brick,
                             "single_cpu_ms": round(best["single"] * 1e3, 1),
                             "bricked_cpu_ms": round(best["bricked"] * 1e3, 1),
                             "price": round(best["bricked"] / best["single"] - 1.0, 3),
                             "single_wall_ms": round(wall["single"] * 1e3, 1),
                             "bricked_wall_ms": round(wall["bricked"] * 1e3, 1),
                             "wall_price": round(wall["bricked"] / wall["single"] - 1.0, 3), "max_diff": diff,
                             "load": round(os.getloadavg()[0], 2)})
                print(" | ".join(str(v) for v in rows[-1].values()), flush=True)
    if args.out is not None:
        write_csv(args.out, rows)


if __name__ == "__main__":
    main()
