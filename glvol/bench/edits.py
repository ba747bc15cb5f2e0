"""``glvol bench edits``: edit-to-frame latency of the viewer's edits.

The CT head (``synthetic.ct_head``, int16, 256³; quick: 48³), 512² (quick
64²), one sample per voxel, default settings (``skipping = "auto"``).  Each
edit alternates between two scenes that differ only in the edited value, on
one renderer (every frame is an edit: the volume is the same ``Volume``, so
it is never uploaded again); a second renderer renders the unedited scene
(``static``); the two are timed in interleaved rounds.  Columns:
``edit_ms`` and ``static_ms`` (best of rounds), ``beyond_frame_ms`` = the
median over edits of the stages other than the ray-casting pass
(``features``: skipping's occupancy, ``compile``, ``upload``: TF table and
targets, ``skipping``: structures and their pass; Renderer.stage_times),
and ``static_beyond_ms``, the same stages without an edit (skipping's
per-frame pass is in both); ``reclassify_ms``: ``Renderer.prepare_skipping``
alone on each edit (occupancy and structures, the edit's own work).  Target (issue
15): < 10 ms beyond the frame.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

from .. import presets, synthetic
from ..camera import Camera
from ..renderer import Renderer
from ..scene import ClipPlane, IsoSurface, RenderSettings, Scene
from ..transfer import TransferFunction
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

REPEATS = 5
NON_FRAME = ("features", "compile", "upload", "skipping")


def edit_pairs(volume: Volume, image: int) -> dict[str, tuple[Scene, Scene]]:
    n = volume.shape[0]
    camera = Camera(eye=(0.3 * n, -1.6 * n, 0.5 * n))
    settings = RenderSettings(width=image, height=image, step=1.0)
    bone = presets.preset("ct-bone")
    # the same TF with every opacity scaled: another table, the same structure
    fainter = TransferFunction(tuple(p[:4] + (0.8 * p[4],) for p in bone.points))
    dvr = Scene(volume=volume, transfer=bone, render=settings, camera=camera)
    iso = Scene(volume=volume, render=dataclasses.replace(settings, mode="iso"), camera=camera,
                isos=(IsoSurface(400.0, (0.95, 0.9, 0.8)),))
    clip = dvr.replace(clips=(ClipPlane((1.0, 0.0, 0.0), 0.0),))
    return {
        "dvr: transfer function": (dvr, dvr.replace(transfer=fainter)),
        "iso: iso value": (iso, iso.replace(isos=(IsoSurface(450.0, (0.95, 0.9, 0.8)),))),
        "dvr: clip plane": (clip, clip.replace(clips=(ClipPlane((1.0, 0.0, 0.0), 0.1 * n),))),
        "dvr: camera (no edit of the data)": (dvr, dvr.replace(camera=Camera(eye=(0.35 * n, -1.6 * n, 0.5 * n)))),
    }


def _beyond_frame(stages: dict[str, float]) -> float:
    return sum(stages.get(k, 0.0) for k in NON_FRAME) * 1e3


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    n = 48 if quick else 256
    image = 64 if quick else 512
    repeats = 2 if quick else REPEATS
    volume = Volume(synthetic.ct_head(n), name=f"ct_head {n}^3", copy=False)
    rows = []
    with Renderer(backend) as edited, Renderer(backend) as static:
        device = edited.ctx.info["GL_RENDERER"]
        for name, (a, b) in edit_pairs(volume, image).items():
            for scene in (a, b):  # compile, upload and the first occupancy out of the way
                edited.render(scene)
            static.render(a)
            toggle = [a, b]
            edit_stages: list[dict[str, float]] = []
            static_stages: list[dict[str, float]] = []

            def edit(toggle: list[Scene] = toggle, edit_stages: list[dict[str, float]] = edit_stages) -> None:
                toggle.reverse()
                edited.stage_times = {}
                edited.render(toggle[0])
                edit_stages.append(edited.stage_times)
                edited.stage_times = None

            def still(a: Scene = a, static_stages: list[dict[str, float]] = static_stages) -> None:
                static.stage_times = {}
                static.render(a)
                static_stages.append(static.stage_times)
                static.stage_times = None

            times = time_interleaved({"edit": edit, "static": still}, edited, repeats=repeats)
            reclassify = []
            for k in range(2 * repeats):  # the classification alone: occupancy and structures
                start = time.perf_counter()
                edited.prepare_skipping((b, a)[k % 2])
                reclassify.append((time.perf_counter() - start) * 1e3)
            row = {
                "volume": f"{n}^3 int16", "image": f"{image}^2", "edit": name,
                "skipping": edited.last_features.skipping,
                "edit_ms": times["edit"], "static_ms": times["static"],
                "beyond_frame_ms": statistics.median(_beyond_frame(s) for s in edit_stages),
                "static_beyond_ms": statistics.median(_beyond_frame(s) for s in static_stages),
                "reclassify_ms": statistics.median(reclassify),
                "edit_frame_ms": statistics.median(s.get("frame", 0.0) * 1e3 for s in edit_stages),
                "device": device,
            }
            for stage in NON_FRAME:
                row[f"{stage}_ms"] = statistics.median(s.get(stage, 0.0) * 1e3 for s in edit_stages)
            rows.append(row)
            print(f"  {name}: edit {row['edit_ms']:.1f} ms, static {row['static_ms']:.1f} ms, "
                  f"beyond the frame {row['beyond_frame_ms']:.1f} ms (static {row['static_beyond_ms']:.1f})",
                  flush=True)
    write_csv(out / "edits.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {out / 'edits.csv'}")
    return rows
