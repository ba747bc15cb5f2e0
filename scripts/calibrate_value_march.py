"""The measurements behind glvol/first_frame.py's seeded-march constants (VALUE_*), on this machine.

    python scripts/calibrate_value_march.py [--frames 5] [--out docs/value_march_calibration_llvmpipe.csv]

mip scenes under a TF visible from 0: bench ess's sparse-grey (256², step 0.5), sparse-grey-512
(512², step 1) and dense (the blobs, 256² and 512²), the blobs at 128³ / 128² and 160³ / 128²,
and uniform noise (48³, 40²; every brick's bound near the maximum).  Per scene: the CPU time of
the seeded march (``hierarchy``) over that of ``none`` (medians of ``--frames`` frames, the two
interleaved in one process), the samples it takes over none's (the ``steps`` AOV), the model's
estimate of both (first_frame.value_march_estimate from the sampled ranges) and what "auto"
takes on a later frame.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

import glvol
from glvol import first_frame, skipping, synthetic
from glvol.bench import ess
from glvol.bench.common import format_table, write_csv
from glvol.features import brick_sampled_occupancy, features_for, sampled_ranges
from glvol.renderer import Renderer
from glvol.scene import Scene


def scenes() -> list[tuple[str, Scene]]:
    sparse = ess.sparse_volume(256)
    blobs = glvol.Volume(synthetic.blobs(256), name="blobs 256^3")
    noise = glvol.Volume(np.random.default_rng(3).random((48, 48, 48), dtype=np.float32), name="noise 48^3")
    out = [("sparse-grey", ess.scene_for(sparse, ess.GREY_TF, "mip", 256, 0.5)),
           ("sparse-grey-512", ess.scene_for(sparse, ess.GREY_TF, "mip", 512, 1.0)),
           ("dense", ess.scene_for(blobs, ess.DENSE_TF, "mip", 256, 0.5)),
           ("dense-512", ess.scene_for(blobs, ess.DENSE_TF, "mip", 512, 1.0))]
    for n, image in ((128, 128), (160, 128)):
        volume = glvol.Volume(synthetic.blobs(n), name=f"blobs {n}^3")
        out.append((f"blobs-{n}", ess.scene_for(volume, ess.GREY_TF, "mip", image, 0.5)))
    out.append(("noise-48", ess.scene_for(noise, ess.GREY_TF, "mip", 40, 0.5)))
    return out


def cpu_ms(renderer: Renderer, scene: Scene, features) -> float:
    start = time.process_time()
    renderer.render_features(scene, features)
    renderer.finish()
    return (time.process_time() - start) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("docs/value_march_calibration_llvmpipe.csv"))
    args = parser.parse_args()
    rows = []
    with Renderer() as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        for name, scene in scenes():
            kinds = {kind: dataclasses.replace(renderer.features_for(scene), skipping=kind)
                     for kind in ("none", "hierarchy")}
            steps = {kind: float(renderer.render_features(scene, dataclasses.replace(f, aov_steps=True)).steps.sum())
                     for kind, f in kinds.items()}
            times: dict[str, list[float]] = {kind: [] for kind in kinds}
            for _ in range(args.frames):
                for kind, features in kinds.items():
                    times[kind].append(cpu_ms(renderer, scene, features))
            ranges = sampled_ranges(scene)
            occupied = brick_sampled_occupancy(scene, kinds["hierarchy"])
            floor = skipping.value_floor(ranges, "mip", kinds["hierarchy"].filter)
            without, bricks, seeded = first_frame.value_march_samples(scene, ranges, occupied, "mip", floor)
            frame = (first_frame.VALUE_FIXED * without + first_frame.VALUE_WALK_COST * bricks
                     + first_frame.VALUE_SAMPLE_COST * seeded)
            none_ms, seeded_ms = (statistics.median(times[kind]) for kind in ("none", "hierarchy"))
            rows.append({
                "scene": name, "volume": scene.volume.name, "image": f"{scene.render.width}^2",
                "step": scene.render.step, "none_cpu_ms": none_ms, "seeded_cpu_ms": seeded_ms,
                "time_ratio": seeded_ms / none_ms, "estimated_time_ratio": frame / without,
                "sample_ratio": steps["hierarchy"] / steps["none"], "estimated_sample_ratio": seeded / without,
                "walk_bricks_per_sample": bricks / without,
                "auto_later": features_for(scene, structures_wanted=lambda s, f: True).skipping,
                "auto_first": features_for(scene).skipping, "device": device,
            })
            row = rows[-1]
            print(f"  {name}: seeded / none {row['time_ratio']:.2f} (estimate {row['estimated_time_ratio']:.2f})",
                  flush=True)
    write_csv(args.out, rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {args.out}")


if __name__ == "__main__":
    main()
