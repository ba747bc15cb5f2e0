"""``glvol bench farm``: frames/s of the Dask frame farm for 1, 2 and 4 local workers.

A 64-frame turntable (the eye rotated about the target around the up axis)
of a small volume read from a .npy file, written as PNG.  Each worker count gets a fresh
LocalCluster, all up at once; every worker renders one restricted warm-up
frame first (its context, programs and the volume's load and upload), so the
batches measure the steady state.  ``in-process`` is the same loop on one
Renderer in the driver.  The variants run in interleaved rounds and each
keeps its best time (the machine is shared; the best is what it can do).
Every batch must write the same PNG bytes as the in-process loop.

``cores_busy`` is CPU time over wall time during the batch: of the driver
for in-process, summed over the worker processes for the farm (how much of
the machine the renderers kept busy).  ``median_task_ms`` is the time inside one frame's task (scene, render,
PNG write; for in-process the mean frame time): against ``1000 / frames_per_s
x workers`` it separates rendering from the farm's overhead.

Bytes per frame are serialized (pickled) sizes: the task sent to a worker
(the scene without its volume), the small result it returns; the volume's
share is what the workers read from the (shared) file, once each:
``file bytes x workers / frames``; ``output`` is the PNG written to disk.
"""

from __future__ import annotations

import contextlib
import math
import pickle
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from .. import farm, image_files, synthetic
from ..renderer import Renderer
from ..scene import Camera, RenderSettings, Scene, VolumeSource
from ..volume import Volume
from .common import format_table, write_csv
from .render import BENCH_TF


def orbit(eye: np.ndarray, target: np.ndarray, up: np.ndarray, angle: float) -> np.ndarray:
    """``eye`` rotated by ``angle`` radians about the axis through ``target`` along ``up`` (Rodrigues)."""
    k = up / np.linalg.norm(up)
    v = eye - target
    rotated = v * math.cos(angle) + np.cross(k, v) * math.sin(angle) + k * np.dot(k, v) * (1 - math.cos(angle))
    return target + rotated


def turntable(volume: Volume, frames: int, size: int, source: VolumeSource | None = None) -> list[Scene]:
    """``frames`` views evenly spaced on a full turn around the volume."""
    extent = float(max(volume.extent))
    eye0 = np.array([0.9 * extent, 0.7 * extent, 1.6 * extent])
    target, up = np.zeros(3), np.array([0.0, 1.0, 0.0])
    base = Scene(volume=volume, transfer=BENCH_TF, source=source,
                 render=RenderSettings(width=size, height=size, step=0.5))
    return [base.replace(camera=Camera(eye=tuple(orbit(eye0, target, up, 2 * math.pi * i / frames)),
                                       target=(0, 0, 0), up=(0, 1, 0), fov=30.0))
            for i in range(frames)]


def _cpu_seconds() -> float:
    """CPU time (user + system, all threads) this process has used."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _warm_up(client, scene: Scene, folder: Path) -> None:
    """One frame on each worker: its context, programs and the volume's load and upload."""
    fields = {k: v for k, v in vars(scene).items() if k != "volume"}
    key = farm.volume_key(scene)
    futures = [client.submit(farm.render_frame,
                             farm.FrameJob(index=-1, output=str(folder / f"warm{n}.png"), label="warm-up",
                                           scene_fields=fields, volume_key=key),
                             workers=[address], allow_other_workers=False, pure=False)
               for n, address in enumerate(client.scheduler_info(n_workers=-1)["workers"])]
    client.gather(futures)


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    frames, size, n, rounds = (16, 64, 32, 1) if quick else (64, 256, 64, 3)
    counts = (1, 2) if quick else (1, 2, 4)
    with tempfile.TemporaryDirectory(prefix="glvol-bench-farm-") as tmp, contextlib.ExitStack() as stack:
        folder = Path(tmp)
        volume_file = folder / "blobs.npy"
        np.save(volume_file, synthetic.blobs(n))
        volume = Volume(np.load(volume_file), name=str(volume_file))
        scenes = turntable(volume, frames, size, VolumeSource(path=volume_file))
        outputs = [folder / f"frame{i:03d}.png" for i in range(frames)]
        renderer = stack.enter_context(Renderer(backend))
        device = renderer.ctx.info["GL_RENDERER"]
        renderer.render(scenes[0])
        clients = {}
        for workers in counts:  # all clusters up at once: the rounds interleave them
            clients[workers] = stack.enter_context(farm.client_for(workers=workers, backend=backend))
            _warm_up(clients[workers], scenes[0], folder)

        def in_process() -> float:
            start = time.perf_counter()
            for scene, output in zip(scenes, outputs, strict=True):
                image_files.write_image(output, renderer.render(scene))
            return time.perf_counter() - start

        def worker_cpu(client) -> float:
            return sum(client.run(_cpu_seconds).values())

        reference: dict[str, bytes] = {}
        best = {key: float("inf") for key in ("in-process", *counts)}
        cores_busy: dict = {}
        results = {}
        for _ in range(rounds):
            for key in best:
                for p in outputs:
                    p.unlink(missing_ok=True)
                if key == "in-process":
                    cpu = _cpu_seconds()
                    seconds = in_process()
                    cpu = _cpu_seconds() - cpu
                    reference = reference or {p.name: p.read_bytes() for p in outputs}
                else:
                    cpu = worker_cpu(clients[key])
                    batch = farm.render_scenes(scenes, outputs, client=clients[key], progress=False)
                    seconds = batch.seconds
                    cpu = worker_cpu(clients[key]) - cpu
                    if {p.name: p.read_bytes() for p in outputs} != reference:
                        raise RuntimeError(f"bench farm: {key} workers wrote other frames than the in-process loop")
                if seconds < best[key]:  # every column of a row comes from its best round
                    best[key], cores_busy[key] = seconds, cpu / seconds
                    if key != "in-process":
                        results[key] = batch
        output_bytes = sum(len(b) for b in reference.values()) / frames
        fields = {k: v for k, v in vars(scenes[1]).items() if k != "volume"}
        task_bytes = len(pickle.dumps(farm.FrameJob(index=1, output=str(outputs[1]), label="frame 1",
                                                    scene_fields=fields, volume_key=farm.volume_key(scenes[1]))))
        rows = []
        for key, seconds in best.items():
            farmed = key != "in-process"
            rows.append({
                "workers": key, "frames": frames, "image": f"{size}^2", "volume": f"{n}^3", "rounds": rounds,
                "best_seconds": seconds, "frames_per_s": frames / seconds,
                "speedup": best["in-process"] / seconds, "cores_busy": cores_busy[key],
                "task_bytes_per_frame": task_bytes if farmed else 0,
                "median_task_ms": 1e3 * statistics.median(t["seconds"] for t in results[key].tasks.values())
                if farmed else 1e3 * seconds / frames,
                "result_bytes_per_frame": len(pickle.dumps(results[key].tasks[1])) if farmed else 0,
                "volume_bytes_per_frame": volume_file.stat().st_size * key / frames if farmed else 0.0,
                "output_bytes_per_frame": output_bytes, "device": device,
            })
            print(f"  {key} workers: {frames / seconds:.1f} frames/s", flush=True)
    write_csv(out / "farm.csv", rows)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in rows]))
    print(f"device: {device}; wrote {out / 'farm.csv'}")
    return rows
