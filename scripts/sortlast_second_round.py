"""What cropping sort-last's second round to the continued pixels saves on a worker.

One seeded region re-render (the second round of dvr's early termination,
glvol.sortlast) drawn over the whole frame against the same draw with a
scissor at the continued rays' rect (``Renderer.render_region_states(...,
rect=...)``, what the workers do), in one process (no Dask: the worker's
own cost); interleaved rounds, best of each.  Prints a table and writes
docs/farm_second_round_llvmpipe.csv (or --out).

    .venv/bin/python scripts/sortlast_second_round.py [--out CSV] [--rounds N]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

import glvol
from glvol import compose, sortlast, synthetic
from glvol.bench.common import format_table, write_csv
from glvol.renderer import Renderer

DENSE_TF = glvol.TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.3), (1.0, 1.0, 0.8, 0.3, 1.0)))


def rows_for(renderer: Renderer, side: int, n: int, parts: int, rounds: int) -> list[dict]:
    scene = glvol.Scene(volume=glvol.Volume(synthetic.blobs(n)), transfer=DENSE_TF,
                        camera=glvol.Camera(eye=(1.6 * n, 0.6 * n, 2.0 * n), target=(0, 0, 0), fov=30.0),
                        render=glvol.RenderSettings(width=side, height=side, step=0.5, termination=0.99))
    bricked, features, grid, tree = sortlast.prepare(scene, parts)
    local = sortlast.render_local(renderer, scene, parts)
    fold = compose.TerminatingFold.start(1, side, side, 1.0 - 0.99)
    fold.sweep([local.tasks[i]["tile"] for i in local.order])
    rows = []
    for k, mask in sorted(fold.paused().items()):
        seed = fold.seed(mask)
        region = next(leaf.box for leaf in tree.leaves() if leaf.leaf == local.order[k])
        seeds = sortlast.seed_states(features, seed, side, side)
        best = {"whole frame": np.inf, "continued rect": np.inf}
        tiles = {}
        for _ in range(rounds):
            for name, rect in (("whole frame", None), ("continued rect", seed.rect)):
                start = time.perf_counter()
                _, passes = renderer.render_region_states(bricked, region, seeds, rect=rect)
                best[name] = min(best[name], time.perf_counter() - start)
                tiles[name] = sortlast.seeded_tile("dvr", passes, seed, 0.01)[0].data
        x0, y0, x1, y1 = seed.rect
        rows.append({"image": f"{side}^2", "volume": f"{n}^3", "regions": parts, "brick_size": grid.brick,
                     "tile": k, "continued_pixels": int(mask.any(axis=0).sum()),
                     "rect_of_frame": (x1 - x0) * (y1 - y0) / (side * side),
                     "whole_frame_ms": 1e3 * best["whole frame"], "rect_ms": 1e3 * best["continued rect"],
                     "rect_over_whole": best["continued rect"] / best["whole frame"],
                     "same_tile": bool(np.array_equal(tiles["whole frame"], tiles["continued rect"])),
                     "rounds": rounds})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1]
                        / "docs" / "farm_second_round_llvmpipe.csv")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    with Renderer("egl") as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        rows = rows_for(renderer, 256, 128, 2, args.rounds) + rows_for(renderer, 512, 128, 4, args.rounds)
    for row in rows:
        row["device"] = device
        row["load_average"] = round(os.getloadavg()[0], 1)
    write_csv(args.out, rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {args.out}")


if __name__ == "__main__":
    main()
