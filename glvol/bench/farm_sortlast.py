"""``glvol bench farm-sortlast`` (and the second part of ``glvol bench farm``): sort-last costs.

Three tables (docs/farm.md, "Sort-last"):

``farm_composite.csv`` — the driver's cost per frame: a 256³ volume's brick
grid split by the k-d tree into 2, 4, 8, 16 regions (the brick size
:func:`glvol.regions.choose_brick_size` picks), viewed by the turntable's
first camera at 512² and 2048²; each tile covers its region's projected
box (:func:`glvol.sortlast.footprint`, an upper bound of what a worker
returns) and holds random valid states.  ``composite_ms``: the tiles
folded front to back into one frame (:func:`glvol.compose.fold`, what the
driver does); ``tree_ms``: the same order combined pairwise along the k-d
tree (:func:`glvol.regions.composite_tree`); ``resolve_ms``: the TF applied
once and the background; best of ``repeats``.  ``tile_bytes``: what the
workers send the driver per frame (float32 channels: dvr 4, mip 1, average
2), against ``frame_state_bytes`` (one full-frame state).

``farm_sortlast.csv`` — one real frame (dvr, blobs, ``[render] step`` 0.5)
rendered sort-last on 1 and 2 local workers against the in-process single
texture and the in-process bricked render, all bricked variants with the
brick size chosen for 2 regions, rounds interleaved, best of each (the
in-memory volume is scattered to the workers once, in the warm-up): ``frame_s`` on the driver, the slowest
region's time inside its task, the composite and resolve, the bytes sent
(pickled tasks) and received (pickled results), and the largest difference
from the in-process single texture.

``farm_sortlast_termination.csv`` — the cost of exact early termination:
the same frame (with the bench TF, then the opaque :data:`DENSE_TF`) with
``termination`` 0.99 (the default) and 1.0 (off),
sort-last on 1 and 2 workers (and 4 regions on 2 workers), rounds
interleaved, best of each: ``frame_s``, the first round's slowest region,
and the second round (:class:`glvol.sortlast.SecondRound`): its rounds,
region re-renders, the rays (pixels x jitter passes) and distinct pixels
continued, and its wall time on the driver; ``max_diff`` against the
in-process single texture of the same termination.
"""

from __future__ import annotations

import contextlib
import pickle
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .. import compose, farm, regions, sortlast, synthetic
from ..bricks import BrickGrid
from ..renderer import Renderer
from ..scene import Camera, RenderSettings, Scene, TransferFunction
from ..volume import Volume
from .common import format_table, write_csv
from .farm import turntable
from .render import BENCH_TF

# The third table's opaque case: most rays reach termination = 0.99, many behind the first region.
DENSE_TF = TransferFunction(((0.0, 0, 0, 0, 0), (0.3, 0.2, 0.5, 1.0, 0.3), (1.0, 1.0, 0.8, 0.3, 1.0)))


def _random_tile(mode: str, rect: tuple[int, int, int, int], rng: np.random.Generator) -> compose.Tile:
    x0, y0, x1, y1 = rect
    data = rng.uniform(0.0, 1.0, (1, compose.CHANNELS[mode], y1 - y0, x1 - x0)).astype(np.float32)
    if mode == "dvr":
        data[:, :3] *= data[:, 3:4]
    elif mode == "average":
        data[:, 1] += 0.5
    return compose.Tile(rect=rect, data=data)


def composite_rows(sizes: tuple[int, ...], counts: tuple[int, ...], modes: tuple[str, ...], n: int,
                   repeats: int) -> list[dict]:
    """The driver's compositing cost per frame (the module docstring's first table)."""
    rng = np.random.default_rng(0)
    rows = []
    for size in sizes:
        for count in counts:
            # the k-d split and the footprints need only the volume's size and spacing, the camera and
            # the frame size: the turntable's first view of an n^3 box, no voxels
            eye = (0.9 * n, 0.7 * n, 1.6 * n)
            big = SimpleNamespace(volume=SimpleNamespace(size_xyz=(n, n, n), spacing=(1.0, 1.0, 1.0)),
                                  camera=Camera(eye=eye, target=(0, 0, 0), up=(0, 1, 0), fov=30.0),
                                  render=RenderSettings(width=size, height=size, step=0.5, mode="dvr"))
            brick = regions.choose_brick_size(big, count)
            grid = BrickGrid(big.volume.size_xyz, brick)
            tree = regions.kd_split(grid, count)
            eye_voxel, direction = regions.view_of(big)
            for mode in modes:
                tiles = [_random_tile(mode, sortlast.footprint(big, grid, leaf.box), rng) for leaf in tree.leaves()]
                table = np.asarray(BENCH_TF.table(256), np.float32)
                order = regions.visibility_order(tree, grid, eye_voxel, direction)
                best_c = best_t = best_r = float("inf")
                for _ in range(repeats):
                    start = time.perf_counter()
                    state = compose.fold(mode, [tiles[i] for i in order], size, size)
                    middle = time.perf_counter()
                    compose.resolve(mode, state, width=size, height=size, table=table, tf_map=(255.0, 0.0),
                                    background=None)
                    resolved = time.perf_counter()
                    regions.composite_tree(mode, tree, tiles, grid, eye_voxel, direction)
                    best_c, best_r = min(best_c, middle - start), min(best_r, resolved - middle)
                    best_t = min(best_t, time.perf_counter() - resolved)
                tile_bytes = sum(t.data.nbytes for t in tiles)
                rows.append({
                    "image": f"{size}^2", "tiles": count, "mode": mode, "volume": f"{n}^3", "brick_size": brick,
                    "composite_ms": 1e3 * best_c, "tree_ms": 1e3 * best_t, "resolve_ms": 1e3 * best_r,
                    "tile_bytes": tile_bytes, "frame_state_bytes": size * size * 4 * compose.CHANNELS[mode],
                    "tile_pixels_over_frame": sum(t.data.shape[2] * t.data.shape[3] for t in tiles) / size**2,
                    "repeats": repeats,
                })
                print(f"  {size}^2 {count} tiles {mode}: composite {1e3 * best_c:.1f} ms", flush=True)
    return rows


def frame_rows(clients: dict[int, object], renderer: Renderer, scene: Scene, rounds: int) -> list[dict]:
    """One real frame sort-last on each client against the in-process renders (the second table)."""
    brick = regions.choose_brick_size(scene, max(clients))
    bricked_scene = scene.with_render(brick_size=brick)  # one brick size for every bricked variant
    want = renderer.render(scene)
    single, bricked = "in-process single texture", f"in-process bricked ({brick})"
    variants: dict[str, object] = {single: None, bricked: None, **{str(w): c for w, c in clients.items()}}
    best: dict[str, float] = {name: float("inf") for name in variants}
    info: dict[str, dict] = {}
    for client in clients.values():  # warm: contexts, programs, the volume on every worker
        sortlast.render_on(client, bricked_scene)
    renderer.render(bricked_scene)
    for _ in range(rounds):
        for name, client in variants.items():
            start = time.perf_counter()
            if client is None:
                image = renderer.render(scene if name == single else bricked_scene)
                seconds, result = time.perf_counter() - start, None
            else:
                result = sortlast.render_on(client, bricked_scene)
                image, seconds = result.color, result.seconds
            if seconds < best[name]:
                best[name] = seconds
                info[name] = {"result": result, "diff": float(np.abs(image - want).max())}
    rows = []
    fields = {k: v for k, v in vars(bricked_scene).items() if k != "volume"}
    for name, seconds in best.items():
        result = info[name]["result"]
        row = {"variant": name if result is None else f"sort-last, {name} worker(s)",
               "image": f"{scene.render.width}^2", "volume": f"{scene.volume.shape[0]}^3", "brick_size": brick,
               "frame_s": seconds, "vs_single": seconds / best[single],
               "slowest_region_s": "", "composite_ms": "", "resolve_ms": "", "sent_bytes": "", "received_bytes": "",
               "max_diff": info[name]["diff"], "rounds": rounds}
        if result is not None:
            sent = sum(len(pickle.dumps(sortlast.RegionJob(leaf=leaf.leaf, region=leaf.box, label="bench",
                                                          scene_fields=fields, volume_key=None)))
                       for leaf in result.tree.leaves())
            row.update(slowest_region_s=max(t["seconds"] for t in result.tasks.values()),
                       composite_ms=1e3 * result.composite_seconds, resolve_ms=1e3 * result.resolve_seconds,
                       sent_bytes=sent, received_bytes=sum(len(pickle.dumps(t)) for t in result.tasks.values()))
        rows.append(row)
    return rows


def termination_rows(clients: dict[int, object], renderer: Renderer, scene: Scene, rounds: int,
                     tf: str = "bench") -> list[dict]:
    """The third table: sort-last with early termination on and off (its second round's cost);
    ``tf`` names the scene's TF in the rows."""
    brick = regions.choose_brick_size(scene, 4)
    variants = [(workers, parts, termination) for termination in (0.99, 1.0)
                for workers, parts in ((1, 1), (2, 2), (2, 4)) if workers in clients]
    scenes = {t: scene.with_render(brick_size=brick, termination=t) for t in (0.99, 1.0)}
    wants = {t: renderer.render(s) for t, s in scenes.items()}
    for workers, parts, termination in variants:  # warm: contexts, programs, the volume on every worker
        sortlast.render_on(clients[workers], scenes[termination], parts=parts)
    best: dict[tuple, tuple[float, object]] = {}
    for _ in range(rounds):
        for variant in variants:
            workers, parts, termination = variant
            result = sortlast.render_on(clients[workers], scenes[termination], parts=parts)
            if variant not in best or result.seconds < best[variant][0]:
                best[variant] = (result.seconds, result)
    rows = []
    for (workers, parts, termination), (seconds, result) in best.items():
        second = result.second
        rows.append({
            "tf": tf, "workers": workers, "regions": parts, "termination": termination,
            "image": f"{scene.render.width}^2", "volume": f"{scene.volume.shape[0]}^3", "brick_size": brick,
            "frame_s": seconds, "slowest_region_s": max(t["seconds"] for t in result.tasks.values()),
            "second_rounds": second.rounds, "second_regions": second.regions, "continued_rays": second.rays,
            "continued_pixels": second.pixels,
            "continued_fraction": second.pixels / (scene.render.width * scene.render.height),
            "second_ms": 1e3 * second.seconds,
            "max_diff": float(np.abs(result.color - wants[termination]).max()), "rounds": rounds,
        })
    return rows


def run(out: Path, backend: str = "egl", quick: bool = False) -> list[dict]:
    sizes, counts, n, repeats = ((64,), (2, 4), 64, 1) if quick else ((512, 2048), (2, 4, 8, 16), 256, 5)
    rows = composite_rows(sizes, counts, ("dvr", "mip", "average"), n, repeats)
    write_csv(out / "farm_composite.csv", rows)
    print(format_table(rows))
    side, volume_n, rounds = (32, 24, 1) if quick else (256, 128, 3)
    scene = turntable(Volume(synthetic.blobs(volume_n)), 1, side)[0].with_render(termination=1.0)
    with contextlib.ExitStack() as stack:
        renderer = stack.enter_context(Renderer(backend))
        device = renderer.ctx.info["GL_RENDERER"]
        clients = {w: stack.enter_context(farm.client_for(workers=w, backend=backend)) for w in (1, 2)}
        frames = frame_rows(clients, renderer, scene, rounds)
        terminated = termination_rows(clients, renderer, scene, rounds) + \
            termination_rows(clients, renderer, scene.replace(transfer=DENSE_TF), rounds, "dense")
    for row in frames + terminated:
        row["device"] = device
    write_csv(out / "farm_sortlast.csv", frames)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in frames]))
    write_csv(out / "farm_sortlast_termination.csv", terminated)
    print(format_table([{k: v for k, v in r.items() if k != "device"} for r in terminated]))
    print(f"device: {device}; wrote {out / 'farm_composite.csv'}, {out / 'farm_sortlast.csv'} and "
          f"{out / 'farm_sortlast_termination.csv'}")
    return rows + frames + terminated
