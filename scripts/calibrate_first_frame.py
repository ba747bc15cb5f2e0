"""The measurements behind glvol/first_frame.py's constants, on this machine.

    python scripts/calibrate_first_frame.py [--size 256] [--out docs/first_frame_calibration_llvmpipe.csv]

For the bench's fields (glvol.bench.first: dense, and the ball at 10 and 50 % occupied bricks),
float32, 512², one process: per skipping kind (none, proxy, segments) the median wall time of
3 frames and the samples they take (the ``steps`` AOV), hence ns per sample; the brick ranges'
ns per voxel, interleaved with the frames (the ratio of the two is what the model weighs; on a
loaded machine both move, the ratio less); and march_samples' estimate of the samples.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import glvol
from glvol import first_frame, skipping
from glvol.bench.common import write_csv
from glvol.bench.first import field_data
from glvol.bench.render import BENCH_TF
from glvol.features import brick_occupancy, features_for, tf_table_rgba
from glvol.renderer import Renderer
from glvol.scene import Camera, RenderSettings, Scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--out", type=Path, default=Path("docs/first_frame_calibration_llvmpipe.csv"))
    args = parser.parse_args()
    n = args.size
    rows = []
    with Renderer() as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for field in ("dense", "10", "50"):
            data = field_data(n, "float32", field)
            volume = glvol.Volume(data, copy=False)
            extent = float(max(volume.extent))
            scene = Scene(volume=volume, transfer=BENCH_TF,
                          camera=Camera(eye=(0.9 * extent, 0.7 * extent, 1.6 * extent), target=(0, 0, 0), fov=30.0),
                          render=RenderSettings(width=512, height=512))
            features = features_for(scene.with_render(skipping="proxy"))
            occupied = brick_occupancy(scene, features, skipping.reconstruction_ranges(volume, "linear"),
                                       tf_table_rgba(scene, features)[:, 3].copy())
            for kind in ("none", "proxy", "segments"):
                kind_scene = scene.with_render(skipping=kind)
                steps = float(renderer.render_outputs(kind_scene, aov=("steps",)).steps.sum())
                renderer.render(kind_scene)  # warm: programs, structures
                frames, ranges = [], []
                for _ in range(3):
                    start = time.perf_counter()
                    renderer.render(kind_scene)
                    renderer.ctx.finish()
                    frames.append(time.perf_counter() - start)
                    start = time.perf_counter()
                    skipping.brick_ranges(data)
                    ranges.append(time.perf_counter() - start)
                frame, ranges_s = statistics.median(frames), statistics.median(ranges)
                without, with_kind = first_frame.march_samples(scene, occupied, "proxy" if kind == "none" else kind)
                row = {"volume": f"{n}^3", "field": field, "kind": kind, "frame_ms": round(frame * 1e3, 1),
                       "steps_M": round(steps / 1e6, 2), "estimate_M": round((without if kind == "none" else with_kind)
                                                                         / 1e6, 2),
                       "ns_per_sample": round(frame / max(steps, 1.0) * 1e9, 2),
                       "ranges_ns_per_voxel": round(ranges_s / n**3 * 1e9, 3),
                       "sample_over_voxel": round(frame / max(steps, 1.0) / (ranges_s / n**3), 2)}
                rows.append(row)
                print(" | ".join(str(v) for v in row.values()), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv(args.out, rows)
    print(f"device: {device}; wrote {args.out}")


if __name__ == "__main__":
    main()
