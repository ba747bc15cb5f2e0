"""``glvol bench bricks``: the price of bricking, and lazily read sparse stores.

- ``big-store`` (not with ``--quick``; run first, so its peak RSS is its
  own): the issue's store, 2048 x 2048 x 1024 uint16 (8 GiB logical) in
  128^3 chunks, written chunk by chunk with empty chunks absent (a few
  Gaussian blobs) into ``--scratch`` (default the temp folder; deleted
  after), rendered at 512^2 in bricks of 126 (128^3 textures) within a
  512 MiB budget: first frame (the range pass over the store, every
  occupied brick read and uploaded) and warm frame, bricks resident, bytes
  of chunks read, peak RSS of the process.
- ``dense``: the blobs volume (512^3 float32 rendered at 256^2; ``--quick``
  64^3 at 64^2) in dvr and mip, rendered from one texture and in bricks of
  62 / 126 / 254 core voxels (``--quick``: 30 / 62 / 126) within a budget that
  holds them all, frames interleaved on one context.
  ``price`` is the bricked frame time over the single texture's (timed in
  alternation with it) minus 1;
  ``max_diff`` the largest per-channel difference of the images (premultiplied
  RGBA); ``first_ms`` the first bricked frame (every brick uploaded).
  ``single, skipping none`` separates what the single texture's empty-space
  skipping (``auto``) gains from what bricking costs (bricked draws skip
  whole empty bricks only).
- ``sparse-store`` (run first, so its peak RSS is its own): a zarr store of ``--quick`` 128^3 (else 512 x 512 x 256)
  uint16 written chunk by chunk with empty chunks absent (a few blobs),
  rendered bricked within a 64 MiB budget: first and warm frame, bricks
  resident, bytes of chunks read (``chunk_bytes_read``) and the process's
  peak RSS.

Writes ``bricks.csv`` into ``--out``; docs/bricks.md quotes a run.
"""

from __future__ import annotations

import resource
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from .. import synthetic
from ..renderer import Renderer
from ..scene import Camera, RenderSettings, Scene
from ..transfer import TransferFunction
from ..volume import Volume
from .common import format_table, time_interleaved, write_csv

TF = TransferFunction(((0.0, 0, 0, 0, 0.0), (0.3, 0.2, 0.5, 1.0, 0.02), (0.7, 1.0, 0.6, 0.2, 0.2),
                       (1.0, 1, 1, 1, 0.6)))
BRICK_SIZES = (62, 126, 254)
QUICK_BRICK_SIZES = (30, 62, 126)
# The dense volume's bricks all stay resident (27 bricks of 254: 27 x 64 MiB), so
# the price measured is bricking's, not streaming's.
DENSE_BUDGET = "2GiB"


def _scene(volume: Volume, image: int, mode: str) -> Scene:
    n = max(volume.extent)
    camera = Camera(eye=(0.8 * n, 0.6 * n, 2.0 * n), target=(0, 0, 0), fov=35.0)
    return Scene(volume=volume, transfer=TF, camera=camera,
                 render=RenderSettings(mode=mode, width=image, height=image, step=1.0))


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _dense(renderer: Renderer, quick: bool) -> list[dict[str, Any]]:
    size, image = (64, 64) if quick else (512, 256)
    sizes = QUICK_BRICK_SIZES if quick else BRICK_SIZES
    volume = Volume(synthetic.blobs(size), name="blobs")
    rows = []
    for mode in ("dvr", "mip"):
        base = _scene(volume, image, mode)
        single = renderer.render(base)
        plain = base.with_render(skipping="none")
        repeats = 2 if quick else 3
        best = time_interleaved({"single": lambda s=base: renderer.render(s),
                                 "single-none": lambda s=plain: renderer.render(s)}, renderer.ctx, repeats=repeats)
        first = {}
        for b in sizes:
            # one brick size at a time against the single texture: the brick
            # cache holds one grid, and alternating sizes would re-upload
            bricked = base.with_render(brick_size=b, memory_budget=DENSE_BUDGET)  # all resident: no streaming
            start = time.perf_counter()
            image_b = renderer.render(bricked)
            renderer.finish()
            first[b] = ((time.perf_counter() - start) * 1e3, float(np.abs(image_b - single).max()),
                        dict(renderer.last_bricks))
            pair = time_interleaved({"single": lambda s=base: renderer.render(s),
                                     b: lambda s=bricked: renderer.render(s)}, renderer.ctx, repeats=repeats)
            best[b] = pair[b]
            best[("single", b)] = pair["single"]
        rows.append({"case": f"dense {size}^3", "mode": mode, "variant": "single", "brick_size": "", "bricks_drawn": 1,
                     "ms_per_frame": best["single"], "price": 0.0, "max_diff": 0.0, "first_ms": "",
                     "resident_mib": volume.data.nbytes / 2**20})
        rows.append({"case": f"dense {size}^3", "mode": mode, "variant": "single, skipping none", "brick_size": "",
                     "bricks_drawn": 1, "ms_per_frame": best["single-none"],
                     "price": best["single-none"] / best["single"] - 1.0, "max_diff": 0.0, "first_ms": "",
                     "resident_mib": volume.data.nbytes / 2**20})
        for b in sizes:
            ms, diff, stats = first[b]
            rows.append({"case": f"dense {size}^3", "mode": mode, "variant": "bricked", "brick_size": b,
                         "bricks_drawn": stats["drawn"], "ms_per_frame": best[b],
                         "price": best[b] / best[("single", b)] - 1.0, "max_diff": diff, "first_ms": ms,
                         "resident_mib": stats["resident_bytes"] / 2**20})
    return rows


def _counting_array(path: Path) -> tuple[Any, dict[str, int]]:
    """The zarr array at ``path``, read through a store that counts the chunk bytes it returns
    (``read["bytes"]``)."""
    import zarr
    from zarr.storage import LocalStore

    read = {"bytes": 0}

    class Counting(LocalStore):
        async def get(self, key, prototype=None, byte_range=None):  # type: ignore[override]
            value = await super().get(key, prototype, byte_range)
            if value is not None and key.startswith("c/"):
                read["bytes"] += len(value)
            return value

    return zarr.open_array(store=Counting(path), mode="r"), read


def _first_and_warm(renderer: Renderer, scene: Any, read: dict[str, int]
                    ) -> tuple[float, dict[str, Any], int, float, dict[str, Any]]:
    """The first frame (ms, brick statistics, chunk bytes read) and a second, warm one (ms, statistics)."""
    start = time.perf_counter()
    renderer.render(scene)
    renderer.finish()
    first_ms = (time.perf_counter() - start) * 1e3
    first = dict(renderer.last_bricks)
    first_bytes = read["bytes"]
    start = time.perf_counter()
    renderer.render(scene)
    renderer.finish()
    warm_ms = (time.perf_counter() - start) * 1e3
    return first_ms, first, first_bytes, warm_ms, dict(renderer.last_bricks)


def _sparse_store(renderer: Renderer, quick: bool, folder: Path) -> list[dict[str, Any]]:
    import zarr

    from ..stores import LazyVolume

    shape, chunk = ((128, 128, 128), 32) if quick else ((256, 512, 512), 64)
    z = zarr.create_array(str(folder / "sparse.zarr"), shape=shape, chunks=(chunk,) * 3, dtype="uint16",
                          fill_value=0)
    rng = np.random.default_rng(7)
    nz, ny, nx = shape
    for _ in range(6):  # a few blobs, each written as the chunks it touches
        c = np.array([rng.integers(chunk, n - chunk) for n in shape])
        k0, j0, i0 = (c // chunk) * chunk
        kk, jj, ii = np.mgrid[k0:k0 + chunk, j0:j0 + chunk, i0:i0 + chunk]
        r2 = ((kk - c[0]) ** 2 + (jj - c[1]) ** 2 + (ii - c[2]) ** 2) / (0.3 * chunk) ** 2
        z[k0:k0 + chunk, j0:j0 + chunk, i0:i0 + chunk] = (60000 * np.exp(-r2)).astype(np.uint16)

    array, read = _counting_array(folder / "sparse.zarr")
    volume = LazyVolume(array, name="sparse.zarr")
    tf = TransferFunction(((0.0, 0, 0, 0, 0.0), (6000.0, 0.2, 0.5, 1.0, 0.0), (40000.0, 1.0, 0.8, 0.4, 0.5),
                           (65535.0, 1, 1, 1, 0.9)))
    scene = _scene(volume, 128 if quick else 512, "dvr").replace(transfer=tf).with_render(
        brick_size=chunk - 2, memory_budget="64MiB")
    first_ms, stats, first_bytes, warm_ms, _ = _first_and_warm(renderer, scene, read)
    return [{"case": f"sparse store {nz}x{ny}x{nx} uint16", "mode": "dvr", "variant": "bricked lazy",
             "brick_size": chunk - 2, "bricks_drawn": stats["drawn"], "ms_per_frame": warm_ms, "price": "",
             "max_diff": "", "first_ms": first_ms, "resident_mib": stats["resident_bytes"] / 2**20,
             "bricks": stats["bricks"], "occupied": stats["occupied"],
             "chunk_bytes_read": first_bytes, "logical_mib": array.nbytes / 2**20,
             "peak_rss_mib": _peak_rss_bytes() / 2**20}]


BIG_SHAPE = (1024, 2048, 2048)  # (nz, ny, nx): 8 GiB of uint16
BIG_CHUNK = 128
BIG_BRICK = 126


def _big_store(renderer: Renderer, folder: Path) -> list[dict[str, Any]]:
    """The issue's 2048 x 2048 x 1024 uint16 store, sparse, at 512^2 within 512 MiB."""
    import zarr

    from ..stores import LazyVolume

    shape, chunk = BIG_SHAPE, BIG_CHUNK
    start = time.perf_counter()
    z = zarr.create_array(str(folder / "big.zarr"), shape=shape, chunks=(chunk,) * 3, dtype="uint16", fill_value=0)
    written = synthetic.write_sparse_blobs(z, chunk)  # Gaussian blobs, sigma 40 voxels
    write_s = time.perf_counter() - start
    on_disk = sum(p.stat().st_size for p in (folder / "big.zarr").rglob("*") if p.is_file())
    array, read = _counting_array(folder / "big.zarr")
    volume = LazyVolume(array, name="big.zarr")
    tf = TransferFunction(((0.0, 0, 0, 0, 0.0), (6000.0, 0.2, 0.5, 1.0, 0.0), (40000.0, 1.0, 0.8, 0.4, 0.3),
                           (65535.0, 1, 1, 1, 0.9)))
    scene = _scene(volume, 512, "dvr").replace(transfer=tf).with_render(brick_size=BIG_BRICK,
                                                                        memory_budget="512MiB")
    first_ms, stats, first_bytes, warm_ms, warm = _first_and_warm(renderer, scene, read)
    nz, ny, nx = shape
    return [{"case": f"sparse store {nx}x{ny}x{nz} uint16", "mode": "dvr", "variant": "bricked lazy, 512^2",
             "brick_size": BIG_BRICK, "bricks_drawn": stats["drawn"], "ms_per_frame": warm_ms, "price": "",
             "max_diff": "", "first_ms": first_ms, "resident_mib": stats["resident_bytes"] / 2**20,
             "bricks": stats["bricks"], "occupied": stats["occupied"], "uploaded_warm": warm["uploaded"],
             "chunk_bytes_read": first_bytes, "logical_mib": array.nbytes / 2**20,
             "chunks_written": written, "store_mib_on_disk": on_disk / 2**20, "write_s": write_s,
             "peak_rss_mib": _peak_rss_bytes() / 2**20}]


def run(*, out: Path, backend: str = "egl", quick: bool = False, scratch: Path | None = None) -> None:
    with Renderer(backend) as renderer:
        store_rows = []
        if not quick:  # first: its peak RSS is the process's so far
            with tempfile.TemporaryDirectory(dir=scratch) as tmp:
                store_rows += _big_store(renderer, Path(tmp))
        with tempfile.TemporaryDirectory(dir=scratch) as tmp:
            store_rows += _sparse_store(renderer, quick, Path(tmp))
        rows = _dense(renderer, quick)
    keys = list(dict.fromkeys(k for r in store_rows for k in r))
    rows = [{k: r.get(k, "") for k in keys} for r in rows + store_rows]
    print(format_table(rows))
    write_csv(out / "bricks.csv", rows)
