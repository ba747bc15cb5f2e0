"""Scene builders and image comparison used across the tests."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from types import ModuleType
from typing import NoReturn

import numpy as np
import pytest

import glvol
from glvol import io
from glvol.camera import Camera
from glvol.scene import RenderSettings, Scene
from glvol.transfer import TransferFunction

CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")


def missing(reason: str) -> NoReturn:
    """Something a test needs is not here: skip on a laptop, fail on CI
    (where scripts/setup.sh installs everything, so nothing may be missing)."""
    if CI:
        pytest.fail(f"CI=true and {reason}")
    pytest.skip(reason)


def require_module(name: str) -> ModuleType:
    """Import an optional dependency, or :func:`missing` it."""
    try:
        return importlib.import_module(name)
    except ImportError:
        missing(f"{name} is not installed (pip install -e '.[all]')")


# The smallest scene file the CLI and loader tests start from: an 8³ sphere,
# a linear white TF, an 8×8 image (the default camera).
TINY_SCENE = """[volume]
synthetic = "sphere"
size = 8
[transfer]
points = [[0.0, 0, 0, 0, 0], [1.0, 1, 1, 1, 1]]
[render]
width = 8
height = 8
"""


# Tolerances, each with the reason it has that size.  Max abs error on
# premultiplied RGBA in [0, 1] unless stated.
TOLERANCE = {
    # GPU vs reference at the same step, float data, hardware trilinear:
    # float32 accumulation (~1e-6) and the 4096-entry TF table (the shader
    # lerps the step-corrected alpha between entries, the reference corrects
    # the exact a: ~1e-5 on smooth TFs).  Measured max ~2e-5; 1e-4 leaves margin.
    "same_step": 1e-4,
    # Same, but storage uint8/uint16: hardware filtering of normalised
    # textures on llvmpipe runs with 8-bit fractional weights (1/256 of a
    # texel difference); on smooth fields that moves values by ~1e-3 of the
    # data range and the image by a few 1e-3.
    "same_step_unorm": 1e-2,
    # Closed forms evaluated in float32 on the GPU, axis-aligned rays.
    "closed_form": 2e-6,
    # Closed forms with oblique rays: at grazing pixels the slab distances
    # (h - o) / d carry float32 error ~ulp(E) / |d_i|; measured 1.1e-5.
    "closed_form_oblique": 3e-5,
    # Depth (world units) at the same step: float32 positions near the box.
    "depth": 1e-3,
    # Filter cubic vs the exact float64 B-spline: 8 hardware-filtered fetches
    # of a float32 coefficient texture (llvmpipe filters float32 at full
    # precision) plus the same_step terms.  Measured 8.6e-6.
    "cubic": 1e-4,
    # Pre-integrated GPU vs reference, same float64-built table: float32
    # storage and bilinear filtering of the 2D table.  Measured 1.2e-5.
    "preintegrated": 1e-4,
    # Shadowed homogeneous box vs the continuous integral: each piece's
    # emission is weighted by the light transmittance at its midpoint, a
    # midpoint rule with relative error ~ (2 sigma dt)^2 / 24; sigma = 0.105,
    # dt = 0.25 bounds it by ~1e-4; measured 3.8e-5.
    "shadow_midpoint": 2e-4,
    # Mesh pixels vs a float64 ray-triangle test: the ray ends at the
    # rasterizer's float32 interpolated surface point (s within ~1e-5 world
    # units), and ends a homogeneous path exactly otherwise.  Measured 1.4e-6.
    "mesh": 3e-5,
    # Empty-space skipping vs none (issue 6): the same pieces, the same
    # samples, the same order; only a different compiled program, whose
    # float32 rounding may differ.  Measured 0 on llvmpipe.
    "skipping": 1e-5,
}


def sparse_zarr(path: Path, data: np.ndarray, chunk: int, *, fill_all: bool = False, **create: object):
    """A float32 zarr array at ``path`` of ``data`` (z, y, x) in cubic chunks of ``chunk`` voxels,
    fill value 0, that stores only the chunks holding a non-zero voxel (every chunk with
    ``fill_all``); ``create``: more arguments of ``zarr.create_array`` (``zarr_format``)."""
    zarr = require_module("zarr")
    z = zarr.create_array(str(path), shape=data.shape, chunks=(chunk,) * 3, dtype="float32", fill_value=0.0,
                          **create)
    for corner in np.ndindex(*(-(-n // chunk) for n in data.shape)):
        block = tuple(slice(c * chunk, (c + 1) * chunk) for c in corner)
        if fill_all or data[block].any():
            z[block] = data[block]
    return z


def smooth_tf(opacity: float = 0.3) -> TransferFunction:
    return TransferFunction(
        ((0.0, 0.0, 0.0, 0.0, 0.0), (0.3, 0.2, 0.4, 1.0, 0.05 * opacity / 0.3),
         (0.7, 1.0, 0.6, 0.2, opacity), (1.0, 1.0, 1.0, 1.0, min(1.0, 2 * opacity)))
    )


def blob_scene(size: int = 32, image: int = 48, **render: object) -> Scene:
    volume = glvol.Volume(glvol.synthetic.blobs(size), name="blobs")
    extent = size
    camera = Camera(eye=(0.8 * extent, 0.6 * extent, 2.0 * extent), target=(0, 0, 0), fov=35.0)
    settings = RenderSettings(width=image, height=image, **render)  # type: ignore[arg-type]
    return Scene(volume=volume, transfer=smooth_tf(), render=settings, camera=camera)


def compare_images(actual: np.ndarray, expected: np.ndarray, tolerance: float, output_dir: Path | None = None) -> float:
    """Max abs difference; on failure write actual/expected/diff to ``output_dir``."""
    assert actual.shape == expected.shape, (actual.shape, expected.shape)
    assert np.all(np.isfinite(actual)), "non-finite values in the image"
    error = float(np.max(np.abs(actual.astype(np.float64) - expected)))
    if error > tolerance and output_dir is not None:
        io.write_image(output_dir / "actual.png", actual)
        io.write_image(output_dir / "expected.png", expected)
        diff = np.abs(actual - expected)
        diff = np.concatenate([diff[..., :3] / max(error, 1e-12), np.ones_like(diff[..., :1])], axis=-1)
        io.write_image(output_dir / "diff.png", diff.astype(np.float32))
    assert error <= tolerance, f"max abs error {error:.3g} > tolerance {tolerance:.3g}"
    return error


class ChunkCounter:
    """An array that forwards slices to ``array`` (e.g. a zarr array) and records, in
    ``reads``, the index (k, j, i) of every chunk of ``chunks`` voxels each slice touches, and
    in ``task_reads`` the same per Dask task key (on a worker; None elsewhere).

    Picklable (it travels to Dask workers inside a LazyVolume); each copy counts its own reads
    and carries the ``token`` of the one made by the test.
    """

    def __init__(self, array, chunks: tuple[int, int, int]) -> None:
        import uuid

        self.array = array
        self.chunks = tuple(chunks)
        self.shape = tuple(array.shape)
        self.dtype = array.dtype
        self.reads: list[tuple[int, int, int]] = []
        self.task_reads: dict[str | None, set[tuple[int, int, int]]] = {}
        self.token = uuid.uuid4().hex

    def __getstate__(self) -> dict:
        return {**self.__dict__, "reads": [], "task_reads": {}}  # a copy (a worker's) starts its own count

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        ranges = []
        for axis, n in enumerate(self.shape):
            s = key[axis] if axis < len(key) else slice(None)
            start, stop, _ = s.indices(n)
            c = self.chunks[axis]
            ranges.append(range(start // c, -(-stop // c)) if stop > start else range(0))
        touched = [(k, j, i) for k in ranges[0] for j in ranges[1] for i in ranges[2]]
        self.reads.extend(touched)
        self.task_reads.setdefault(_dask_task(), set()).update(touched)
        return np.asarray(self.array[key])


def _dask_task() -> str | None:
    """The key of the Dask task this thread runs, or None."""
    try:
        from distributed.worker import thread_state
    except ImportError:
        return None
    key = getattr(thread_state, "key", None)
    return None if key is None else str(key)


class HeldChunkServer:
    """An HTTP server, in this process, of the zarr stores in ``folder``, that holds every chunk
    request until :meth:`release` (so a Dask worker reading a store by URL is provably inside its
    task): a context manager.  :meth:`holder_pid` is the process of a held request."""

    def __init__(self, folder: Path) -> None:
        import functools
        import http.server
        import threading

        self.gate = threading.Event()
        self.waiting: list[int] = []
        outer = self

        class Handler(http.server.SimpleHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - the base class's name
                if "/c/" in self.path:  # zarr v3 chunk keys: NAME.zarr/c/k/j/i
                    outer.waiting.append(self.client_address[1])
                    outer.gate.wait(120)
                super().do_GET()

            def log_message(self, *args) -> None:  # quiet
                pass

        class Server(http.server.ThreadingHTTPServer):
            daemon_threads = True

            def handle_error(self, request, client_address) -> None:  # a killed client's broken pipe
                pass

        self.server = Server(("127.0.0.1", 0), functools.partial(Handler, directory=str(folder)))
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def url(self, name: str) -> str:
        return f"http://127.0.0.1:{self.port}/{name}"

    def holder_pid(self, timeout: float = 60.0) -> int | None:
        """The pid of a process whose chunk request is held (polled until ``timeout`` s)."""
        import time

        import psutil

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ports = set(self.waiting)
            if ports:
                for conn in psutil.net_connections(kind="tcp"):
                    if conn.laddr and conn.laddr.port in ports and conn.raddr and conn.raddr.port == self.port:
                        return conn.pid
            time.sleep(0.02)
        return None

    def release(self) -> None:
        self.gate.set()

    def kill_holder_during(self, client, work, on_holder=None) -> tuple[object, int]:
        """Run ``work()`` in a thread until a worker of ``client`` is held here, SIGKILL that
        worker (``on_holder(address)`` first), release the requests, and return (what ``work``
        returned, the killed pid); what ``work`` raised is raised here."""
        import os
        import signal
        import threading

        pids = client.run(os.getpid)
        done: dict = {}

        def run() -> None:
            try:
                done["result"] = work()
            except BaseException as exc:  # noqa: BLE001 - re-raised below
                done["error"] = exc

        thread = threading.Thread(target=run)
        thread.start()
        pid = self.holder_pid()
        assert pid in pids.values(), "no worker reached the held chunk request"
        if on_holder is not None:
            on_holder(next(a for a, p in pids.items() if p == pid))
        os.kill(pid, signal.SIGKILL)
        self.release()
        thread.join(120)
        assert not thread.is_alive()
        if "error" in done:
            raise done["error"]
        return done["result"], pid

    def __enter__(self) -> HeldChunkServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.gate.set()
        self.server.shutdown()
        self.server.server_close()
        self.thread.join()
