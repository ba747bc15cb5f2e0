"""Peers side by side in one run: glvol, VTK (and vispy's timings) on the same scene.

The scene of ``glvol bench render``: ``synthetic.blobs(N)`` float32,
BENCH_TF, one sample per voxel, 512², the bench camera; modes dvr and mip.
For each renderer: ms/frame (best of 5), samples/s (glvol's sample count
of the same rays without skipping: one sample per voxel of path, what every
renderer marches; with skipping it is the rate that would be needed without) and
agreement with glvol's numpy reference integrator (``glvol.reference``),
in 8-bit levels of the linear premultiplied colour (max, 99th percentile,
mean over pixels and channels).  Peers are optional and run in their own
interpreters, so their packages need not be in glvol's environment:

    python scripts/peers/peers.py --out DIR [--size 256] [--case sparse-mip] [--vtk-python PY] [--vispy-python PY]
                                      [--pygfx-python PY]

``--case sparse-mip``: issue 15's sparse MIP case instead, mip only:
``synthetic.scattered(N)`` (glvol bench ess's sparse volume) under
glvol.bench.ess.GREY_TF, a grey ramp visible from 0 (vispy keeps its own
colour map: timings only).

``--vtk-python``: an interpreter with ``vtk`` (default: this one, if it
has it); ``--vispy-python``: one with vispy, glfw and PyOpenGL, run under
``xvfb-run -a`` (timings only: scripts/peers/vispy_volume.py saves no image);
``--pygfx-python``: one with pygfx (wgpu, on Vulkan: Mesa's lavapipe
without a GPU), mip only (pygfx has no emission-absorption compositing).
Writes DIR/peers.csv and prints the table.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

import glvol
from glvol.bench.common import format_table, time_interleaved, write_csv
from glvol.bench.ess import GREY_TF
from glvol.bench.render import bench_scene

HERE = Path(__file__).resolve().parent


def agreement(image: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    d = np.abs(image[..., :3].astype(np.float64) - reference[..., :3]) * 255.0
    return {"max_levels": float(d.max()), "p99_levels": float(np.percentile(d, 99)), "mean_levels": float(d.mean())}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--size", type=int, default=256)
    parser.add_argument("--case", choices=("dense", "sparse-mip"), default="dense")
    parser.add_argument("--vtk-python", default=sys.executable if importlib.util.find_spec("vtk") else None)
    parser.add_argument("--vispy-python", default=None)
    parser.add_argument("--pygfx-python", default=None)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    sparse = args.case == "sparse-mip"
    path = args.out / f"{'scattered' if sparse else 'blobs'}{args.size}.npy"
    np.save(path, glvol.synthetic.scattered(args.size) if sparse else glvol.synthetic.blobs(args.size))
    volume = glvol.Volume(np.load(path), name=path.name, copy=False)
    if sparse:
        scenes = {"mip": bench_scene(volume, "mip", 1.0).replace(transfer=GREY_TF)}
    else:
        scenes = {mode: bench_scene(volume, mode, 1.0) for mode in ("dvr", "mip")}
    rows = []
    references, samples = {}, {}
    with glvol.Renderer() as renderer:
        device = renderer.ctx.info["GL_RENDERER"]
        images = {}
        for mode, scene in scenes.items():
            plain = scene.with_render(skipping="none")  # every sample along every ray
            out = renderer.render_features(plain, renderer.features_for(plain, aov=("steps",)))
            samples[mode] = float(out.steps.sum(dtype=np.float64))
            images[mode] = renderer.render(scene)
        labels = [("glvol", "auto"), ("glvol, skipping none", "none")]
        if sparse:  # auto takes the seeded march by value there (the hierarchy kind); the proxy beside it
            labels.append(("glvol, skipping proxy", "proxy"))
        for label, skipping in labels:
            variants = {m: s.with_render(skipping=skipping) for m, s in scenes.items()}
            times = time_interleaved({m: (lambda s=s: renderer.render(s)) for m, s in variants.items()},
                                     renderer, repeats=5)
            for mode, ms in times.items():
                rows.append({"renderer": label, "mode": mode, "ms_per_frame": ms,
                             "msamples_per_s": samples[mode] / ms / 1e3, "image": images[mode]})
    for mode, scene in scenes.items():
        print(f"  reference {mode} ...", flush=True)
        references[mode] = glvol.reference.render(scene)
    for peer, python in (("vtk", args.vtk_python), ("pygfx", args.pygfx_python)):
        if not python:
            continue
        proc = subprocess.run([python, str(HERE / f"{peer}_volume.py"), str(path), str(args.out)]
                              + (["grey"] if sparse else []), capture_output=True, text=True, check=False)
        lines = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
        if proc.returncode != 0 or not lines:
            print(f"{peer} failed:\n{proc.stderr[-2000:]}", file=sys.stderr)
        for item in (item for item in lines if item["mode"] in scenes):
            rows.append({"renderer": item["peer"], "mode": item["mode"], "ms_per_frame": item["ms"],
                         "msamples_per_s": samples[item["mode"]] / item["ms"] / 1e3,
                         "image": np.load(args.out / f"{peer}_{item['mode']}.npy")})
    if args.vispy_python and shutil.which("xvfb-run"):
        proc = subprocess.run(["xvfb-run", "-a", args.vispy_python, str(HERE / "vispy_volume.py"), str(path)],
                              capture_output=True, text=True, check=False)
        m = re.search(r"(vispy \S+),.*translucent (\d+) ms, mip (\d+) ms", proc.stdout)
        if m is None:
            print(f"vispy failed:\n{proc.stdout[-1000:]}{proc.stderr[-2000:]}", file=sys.stderr)
        else:
            for mode, ms in (("dvr", float(m.group(2))), ("mip", float(m.group(3)))):
                if mode not in scenes:
                    continue
                rows.append({"renderer": m.group(1).rstrip(","), "mode": mode, "ms_per_frame": ms,
                             "msamples_per_s": samples[mode] / ms / 1e3, "image": None})
    table = []
    for row in rows:
        image = row.pop("image")
        nan = {"max_levels": float("nan"), "p99_levels": float("nan"), "mean_levels": float("nan")}
        row.update(agreement(image, references[row["mode"]]) if image is not None else nan)
        row.update(volume=f"{args.size}^3 float32", image_size="512^2", device=device)
        table.append(row)
    write_csv(args.out / "peers.csv", table)
    print(format_table([{k: v for k, v in r.items() if k not in ("device", "volume", "image_size")} for r in table]))
    print(f"{args.size}^3 float32, 512^2, one sample per voxel; glvol on {device}; wrote {args.out / 'peers.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
