"""The viewer on the issue's 8 GiB sparse store: how soon a first (coarse) image shows, how
the bricks stream in, and when the full level replaces it; the offline first frame beside it.

    xvfb-run -a -s "-screen 0 640x640x24" .venv/bin/python scripts/viewer_levels.py --out DIR \\
        [--scratch DIR] [--size 512]

Writes the store of ``glvol bench bricks`` (2048 x 2048 x 1024 uint16 in 128^3 chunks,
six Gaussian blobs, empty chunks absent; a few tens of MB) into ``--scratch`` twice: a
plain array (the viewer builds its coarse level) and an OME-Zarr group whose multiscales
add that store downsampled 8x (256 x 256 x 128, the level the viewer shows).  For each it
opens the viewer (bricks of 126 within 512 MiB) and records, per frame, the level drawn,
the frame's and the streaming step's wall time and the bricks resident; then renders the
same scene offline in a fresh headless renderer, counting the chunks (and their bytes) it
asks the store for: ``read_over_stored`` is 1 when each stored chunk is decoded once for
the range pass and the uploads together.  Prints a table and writes
``viewer_levels.csv`` into ``--out``; docs/bricks.md quotes a run.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from glvol import Renderer, levels, synthetic
from glvol.bench.bricks import BIG_BRICK, BIG_CHUNK, BIG_SHAPE, _scene
from glvol.bench.common import format_table, write_csv
from glvol.scene import VolumeSource
from glvol.stores import LazyVolume, open_zarr
from glvol.transfer import TransferFunction
from glvol.viewer import STREAM_SECONDS, Viewer

TF = TransferFunction(((0.0, 0, 0, 0, 0.0), (6000.0, 0.2, 0.5, 1.0, 0.0), (40000.0, 1.0, 0.8, 0.4, 0.3),
                       (65535.0, 1, 1, 1, 0.9)))


def write_store(path: Path, pyramid: bool) -> None:
    """The recipe of glvol bench bricks' big store (glvol/bench/bricks.py: _big_store); with
    ``pyramid`` as dataset "0" of an OME-Zarr group, dataset "1" the store downsampled 8x."""
    import zarr

    shape, chunk = BIG_SHAPE, BIG_CHUNK
    if pyramid:
        group = zarr.open_group(str(path), mode="w")
        z = group.create_array("0", shape=shape, chunks=(chunk,) * 3, dtype="uint16", fill_value=0)
    else:
        z = zarr.create_array(str(path), shape=shape, chunks=(chunk,) * 3, dtype="uint16", fill_value=0)
    synthetic.write_sparse_blobs(z, chunk)
    if pyramid:
        coarse = levels.downsample(z, 3)
        group.create_array("1", shape=coarse.shape, chunks=(chunk,) * 3, dtype="uint16", fill_value=0)[:] = coarse
        group.attrs["ome"] = {"version": "0.5", "multiscales": [{
            "axes": [{"name": n, "type": "space"} for n in "zyx"],
            "datasets": [{"path": str(k), "coordinateTransformations": [{"type": "scale", "scale": [8.0 ** k] * 3}]}
                         for k in (0, 1)]}]}


class _counted:
    """Level 0 of ``store`` opened through a LocalStore that counts the chunks (and their bytes) read."""

    def __init__(self, store: Path) -> None:
        import zarr
        from zarr.storage import LocalStore

        root = store / "0" if (store / "0").is_dir() else store
        files = [p for p in root.rglob("c/*/*/*") if p.is_file()]
        self.stored, self.stored_bytes = len(files), sum(p.stat().st_size for p in files)
        reads = self.reads = {"chunks": 0, "bytes": 0}

        class Counting(LocalStore):
            async def get(self, key, prototype=None, byte_range=None):  # type: ignore[override]
                value = await super().get(key, prototype, byte_range)
                if value is not None and key.startswith("c/"):
                    reads["chunks"] += 1
                    reads["bytes"] += len(value)
                return value

        self.array = zarr.open_array(store=Counting(root), mode="r")


def measure(store: Path, size: int, case: str) -> list[dict]:
    scene = _scene(LazyVolume(open_zarr(store)[0], name=store.name), size, "dvr").replace(
        transfer=TF, source=VolumeSource(path=store))  # the viewer finds a pyramid through the path
    scene = scene.with_render(brick_size=BIG_BRICK, memory_budget="512MiB")
    rows = []
    start = time.perf_counter()
    viewer = Viewer(scene, scripted=True)
    # what a window does: the range pass runs STREAM_SECONDS between frames (scripted runs: a fixed
    # count of reads), and a frame renders only when something changed (scripted runs: every frame)
    viewer.range_budget = {"seconds": STREAM_SECONDS}
    viewer.scripted = False
    try:
        full_frames = 0
        for frame in range(2000):
            t0 = time.perf_counter()
            viewer.render_frame()
            t1 = time.perf_counter()
            viewer.stream_step()
            t2 = time.perf_counter()
            level = viewer.shown_level
            stream = viewer.stream or {}
            rows.append({"case": f"viewer, {case}", "frame": frame, "level": 0 if level is None else level.index,
                         "level_shape": "" if level is None else "x".join(map(str, level.shape[::-1])),
                         "frame_ms": (t1 - t0) * 1e3, "stream_ms": (t2 - t1) * 1e3,
                         "since_open_s": t2 - start, "resident": stream.get("resident", ""),
                         "occupied": stream.get("occupied", "")})
            viewer.frame_index += 1
            full_frames += level is None
            if full_frames == 2:  # the first full frame, then a warm one
                break
    finally:
        leaked = viewer.release()
    assert leaked == 0, leaked
    counted = _counted(store)
    with Renderer() as offline:  # the same scene on a store that counts the chunks asked for
        t0 = time.perf_counter()
        offline.render(scene.replace(volume=LazyVolume(counted.array, name=store.name)))
        offline.finish()
        rows.append({"case": f"offline first frame, {case}", "frame": 0, "level": 0, "level_shape": "",
                     "frame_ms": (time.perf_counter() - t0) * 1e3, "stream_ms": "", "since_open_s": "",
                     "resident": offline.last_bricks["resident"], "occupied": offline.last_bricks["occupied"],
                     "chunks_stored": counted.stored, "chunk_reads": counted.reads["chunks"],
                     "chunk_bytes_read": counted.reads["bytes"],
                     "read_over_stored": counted.reads["bytes"] / counted.stored_bytes})
    for row in rows:
        row["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--scratch", type=Path, default=None)
    parser.add_argument("--size", type=int, default=512)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for case, pyramid in (("built level", False), ("OME-Zarr pyramid", True)):
        with tempfile.TemporaryDirectory(dir=args.scratch) as tmp:
            write_store(Path(tmp) / "big.zarr", pyramid)
            rows += measure(Path(tmp) / "big.zarr", args.size, case)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    rows = [{k: r.get(k, "") for k in keys} for r in rows]
    print(format_table(rows))
    write_csv(args.out / "viewer_levels.csv", rows)


if __name__ == "__main__":
    main()
