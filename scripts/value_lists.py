"""The seeded march by brick walks against per-tile lists (lib/skipping.glsl, VALUE_LISTS), on this machine.

    python scripts/value_lists.py [--frames 5] [--out docs/value_lists_llvmpipe.csv]

mip under glvol.bench.ess.GREY_TF (visible from 0) on bench ess's scattered blobs (256³; also
with two and four times the blobs: a quarter and ~45 % of the bricks occupied) and on the smooth
dense blobs (every brick occupied), at 256² (step 0.5) and 512² (step 1, the peers' settings).
Per scene: the occupied fraction, the CPU time of ``none``, the walks and the lists (medians of
``--frames`` frames, the three interleaved in one process; the lists of a repeated camera are
kept, so their build is timed apart: ``build_ms``, what each new camera adds), the wall times
beside them (what counts on a GPU), the samples of each over none's (the ``steps`` AOV), and
whether the images equal none's.  ``--no-cut``: the lists without their bricks' half bounds
(every half keeps its brick's bound, as for a lazily read volume), to show what the cuts at the
bricks' mid-planes give.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

import glvol
from glvol import skipping, synthetic, tile_lists
from glvol.bench import ess
from glvol.bench.common import format_table, write_csv
from glvol.gpu.uniforms import camera_uniforms
from glvol.renderer import Renderer
from glvol.scene import Scene


def scenes() -> list[tuple[str, Scene]]:
    n = 256
    out = []
    for factor in (1, 2, 4):
        volume = glvol.Volume(synthetic.scattered(n, count=factor * n**3 // 40000), name=f"scattered x{factor}")
        for image, step in ((256, 0.5), (512, 1.0)):
            out.append((f"scattered x{factor}, {image}^2", ess.scene_for(volume, ess.GREY_TF, "mip", image, step)))
    blobs = glvol.Volume(synthetic.blobs(n), name="blobs 256^3")
    for image, step in ((256, 0.5), (512, 1.0)):
        out.append((f"dense blobs, {image}^2", ess.scene_for(blobs, ess.DENSE_TF, "mip", image, step)))
    return out


def frame_ms(renderer: Renderer, scene: Scene, features) -> tuple[float, float]:
    """(CPU, wall) milliseconds of one frame: on llvmpipe the CPU time is the renderer's, on a
    GPU only the wall time is."""
    cpu, wall = time.process_time(), time.perf_counter()
    renderer.render_features(scene, features)
    renderer.finish()
    return (time.process_time() - cpu) * 1e3, (time.perf_counter() - wall) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("docs/value_lists_llvmpipe.csv"))
    parser.add_argument("--no-cut", action="store_true", help="halves that cut nothing")
    args = parser.parse_args()
    if args.no_cut:
        whole_bricks = skipping.value_half_bounds
        skipping.value_half_bounds = lambda bounds, halves: whole_bricks(bounds, None)
    rows = []
    with Renderer() as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for name, scene in scenes():
            seeded = dataclasses.replace(renderer.features_for(scene), skipping="hierarchy")
            kinds = {"none": dataclasses.replace(seeded, skipping="none", value_lists=False),
                     "walks": dataclasses.replace(seeded, value_lists=False),
                     "lists": dataclasses.replace(seeded, value_lists=True)}
            times: dict[str, list[tuple[float, float]]] = {k: [] for k in kinds}
            for _ in range(args.frames):
                for kind, features in kinds.items():
                    times[kind].append(frame_ms(renderer, scene, features))
            # the samples of the frames timed (the lists' half bounds come from a volume's second frame on)
            outputs = {k: renderer.render_features(scene, dataclasses.replace(f, aov_steps=True))
                       for k, f in kinds.items()}
            structures = renderer.skipping
            bounds, order = structures.brick_bounds, structures.list_order
            ray = camera_uniforms(scene).ray
            builds = []
            for _ in range(args.frames):
                start = time.process_time()
                tile_lists.tile_lists(bounds, ray, scene.volume.size_xyz, scene.volume.extent,
                                      scene.render.width, scene.render.height, order,
                                      halves=structures.brick_halves)
                builds.append((time.process_time() - start) * 1e3)
            ms = {k: statistics.median(c for c, _ in v) for k, v in times.items()}
            wall = {k: statistics.median(w for _, w in v) for k, v in times.items()}
            steps = {k: float(o.steps.sum()) for k, o in outputs.items()}
            build = statistics.median(builds)
            rows.append({
                "scene": name, "occupied": float((bounds > -np.inf).mean()),
                "none_cpu_ms": ms["none"], "walks": ms["walks"] / ms["none"], "lists": ms["lists"] / ms["none"],
                "build_ms": build, "lists_new_camera": (ms["lists"] + build) / ms["none"],
                "none_wall_ms": wall["none"], "walks_wall": wall["walks"] / wall["none"],
                "lists_wall": wall["lists"] / wall["none"],
                "walks_samples": steps["walks"] / steps["none"], "lists_samples": steps["lists"] / steps["none"],
                "auto_lists": renderer.features_for(scene).value_lists, "cuts": not args.no_cut,
                "same_image": all(np.array_equal(outputs[k].color, outputs["none"].color) for k in ("walks", "lists")),
                "device": device,
            })
            row = rows[-1]
            print(f"  {name}: walks {row['walks']:.2f}, lists {row['lists']:.2f} (+{build:.1f} ms per camera) of none",
                  flush=True)
    write_csv(args.out, rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; CPU (and wall) time over none's, one process; wrote {args.out}")


if __name__ == "__main__":
    main()
