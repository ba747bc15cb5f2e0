"""``glvol bench bricks-skipping``: the skipping kinds inside bricks against the single texture.

The sparse volume of ``bench ess`` (small blobs scattered through 256^3
float32; ``--quick`` 64^3) under its TF, dvr and mip, 256^2 (``--quick``
64^2), rendered from one texture and in bricks of 62 (``--quick`` 30) with
each of ``none``, ``proxy``, ``hierarchy`` and ``segments``, all frames of a
mode interleaved on one context (best of 3 after a warm-up; every brick
resident).  Columns: ``samples`` (the ``steps`` output summed over the
image), ``ms_per_frame``, ``max_diff`` (largest per-channel difference from
the single texture with the same kind, premultiplied RGBA), bricks drawn.
Writes ``bricks-skipping.csv`` into ``--out``; docs/bricks.md quotes a run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..renderer import Renderer
from .common import format_table, time_interleaved, write_csv
from .ess import KINDS, SPARSE_TF, scene_for, sparse_volume

BRICK = 62
QUICK_BRICK = 30


def run(*, out: Path, backend: str = "egl", quick: bool = False) -> list[dict[str, Any]]:
    n, image, brick = (64, 64, QUICK_BRICK) if quick else (256, 256, BRICK)
    volume = sparse_volume(n)
    rows: list[dict[str, Any]] = []
    with Renderer(backend) as renderer:
        for mode in ("dvr", "mip"):
            base = scene_for(volume, SPARSE_TF, mode, image).with_render(memory_budget="2GiB")
            scenes = {(layout, kind): base.with_render(skipping=kind, brick_size=brick if layout == "bricked" else None)
                      for layout in ("single", "bricked") for kind in KINDS}
            outputs, drawn = {}, {}
            for key, scene in scenes.items():
                outputs[key] = renderer.render_outputs(scene, aov=("steps",))
                drawn[key] = renderer.last_bricks.get("drawn", 1) if key[0] == "bricked" else 1
            best = time_interleaved({key: (lambda s=scene: renderer.render(s)) for key, scene in scenes.items()},
                                    renderer.ctx, repeats=2 if quick else 3)
            for (layout, kind), result in outputs.items():
                single = outputs[("single", kind)]
                rows.append({"volume": volume.name, "mode": mode, "layout": layout, "skipping": kind,
                             "brick_size": brick if layout == "bricked" else "", "bricks_drawn": drawn[(layout, kind)],
                             "samples": int(result.steps.sum()), "ms_per_frame": best[(layout, kind)],
                             "max_diff": float(np.abs(result.color - single.color).max())})
    print(format_table(rows))
    write_csv(out / "bricks-skipping.csv", rows)
    return rows
