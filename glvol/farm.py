"""Frame farm: render a batch of frames on Dask distributed.

``render_scenes(scenes, outputs)`` renders in-memory scenes (an animation's
frames), ``render_files(scene_files, outputs)`` scene files (``glvol
render-many``).  Both run on a local cluster started in-process (``workers``
processes, one thread each) or on an existing scheduler (``scheduler =
"tcp://HOST:PORT"``).

Each worker keeps one long-lived :class:`~glvol.renderer.Renderer` in a
:class:`RendererPlugin` (a distributed ``WorkerPlugin``), with its context,
compiled programs and uploaded volume.  Frames stay ordinary tasks rather
than calls on an Actor: the scheduler re-runs the tasks of a worker that
dies (an Actor's calls die with its worker), and every task is idempotent:
it renders one frame and writes its own output atomically (temp file +
rename in the output folder, :mod:`glvol.image_files`'s writers), so a frame re-run
elsewhere replaces nothing but an identical file.

Volumes travel once per worker, not once per frame: a volume read from a
file (or a synthetic one) is loaded by the worker from its source and kept
in a per-worker cache keyed by (path, mtime, size, read options, spacing);
a volume built in code is scattered once per batch to every worker.
The Renderer caches its upload by identity, so consecutive frames of one
volume upload it once per worker.
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import logging
import os
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import GlvolError
from .progress import progress as show_progress

try:  # the farm extra; without it the module imports and every entry point says what to install
    from distributed import WorkerPlugin as _WorkerPluginBase
except ImportError:  # pragma: no cover - CI installs .[all]
    _WorkerPluginBase = object  # type: ignore[misc,assignment]

PLUGIN_NAME = "glvol-renderer"
IMAGE_FORMATS = ("png", "exr")
# Distinct volumes a worker keeps loaded (the renderer holds one upload at a time).
VOLUME_CACHE_SIZE = 4
# Environment variable that pins a worker's EGL device index (beats every other rule).
DEVICE_ENV = "GLVOL_EGL_DEVICE"


def _require_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise GlvolError(
            "the frame farm needs Dask distributed: pip install 'glvol[farm]' (dask[array], distributed)"
        ) from None
    return distributed


# --------------------------------------------------------------------------- what travels


@dataclass(frozen=True)
class VolumeKey:
    """Where a worker gets a volume from, and what it must find there.

    ``kind`` is ``"file"`` (``path`` read with ``options``; ``mtime_ns`` and
    ``file_size`` as the driver saw them), ``"url"`` (``path`` a zarr URL
    each worker opens through fsspec; its shape and dtype checked, no mtime)
    or ``"synthetic"`` (``path`` is the generator's name, ``size`` its size).
    """

    kind: str
    path: str
    options: tuple[tuple[str, Any], ...]
    nonfinite: str
    spacing: tuple[float, float, float]
    shape: tuple[int, int, int]
    dtype: str
    mtime_ns: int = 0
    file_size: int = 0
    size: int | None = None


@dataclass(frozen=True)
class FrameJob:
    """One frame: a scene file, or a scene's fields without its volume.

    ``label`` names the frame in errors (its scene file, else ``frame N``);
    ``scattered``: the Dask key of the volume scattered for it (a volume built in code).
    """

    index: int
    output: str
    label: str
    scene_file: str | None = None
    scene_fields: dict[str, Any] | None = None
    volume_key: VolumeKey | None = None
    scattered: str | None = None


def volume_key(scene: Any) -> VolumeKey | None:
    """The key a worker can reload ``scene.volume`` by, or None if it only exists in memory."""
    source, volume = scene.source, scene.volume
    if source is None:
        return None
    common = dict(nonfinite=source.nonfinite, spacing=tuple(float(s) for s in volume.spacing),
                  shape=tuple(int(n) for n in volume.shape), dtype=str(volume.data.dtype))
    if source.url is not None and volume.name == source.url:  # each worker opens the store itself
        return VolumeKey(kind="url", path=source.url, options=(), **common)
    if source.synthetic is not None and volume.name == f"synthetic {source.synthetic}":
        return VolumeKey(kind="synthetic", path=source.synthetic, options=(), size=source.size, **common)
    if source.path is not None and volume.name == str(source.path):
        path = Path(source.path).resolve()
        try:
            stat = path.stat()
        except OSError:
            return None
        return VolumeKey(kind="file", path=str(path), options=tuple(source.options),
                         mtime_ns=stat.st_mtime_ns, file_size=stat.st_size, **common)
    return None  # the scene's volume was replaced in code: its source no longer describes it


def _load_volume(key: VolumeKey) -> Any:
    from . import formats, synthetic
    from .stores import make_volume

    if key.kind == "synthetic":
        data = synthetic.make(key.path, key.size)
        name = f"synthetic {key.path}"
    elif key.kind == "url":
        data, _ = formats.read_volume(key.path)
        name = key.path
    else:
        stat = os.stat(key.path)
        if (stat.st_mtime_ns, stat.st_size) != (key.mtime_ns, key.file_size):
            raise GlvolError(f"{key.path}: the volume file changed while the batch ran")
        data, _ = formats.read_volume(key.path, **dict(key.options))
        name = key.path
    volume = make_volume(data, key.spacing, nonfinite=key.nonfinite, name=name, copy=False)  # a zarr store stays lazy
    if (tuple(volume.shape), str(volume.data.dtype)) != (key.shape, key.dtype):
        raise GlvolError(f"{name}: the worker read shape {volume.shape} {volume.data.dtype}, "
                         f"the driver had {key.shape} {key.dtype}")
    return volume


# --------------------------------------------------------------------------- the worker side


class RendererPlugin(_WorkerPluginBase):  # type: ignore[misc,valid-type]
    """Worker plugin: one long-lived Renderer per worker, and its volume cache.

    ``devices``: None renders on EGL's default device; a list of EGL device
    indices gives the worker named ``i`` (LocalCluster names workers 0..N-1)
    ``devices[i % len(devices)]``; ``"auto"`` (when the host has two or more
    hardware EGL devices, else the default device) takes the device whose
    ``EGL_CUDA_DEVICE_NV`` is the first entry of ``CUDA_VISIBLE_DEVICES``
    (how dask-cuda hands each worker its GPU), else the worker named ``i``
    gets hardware device ``i % count`` in CUDA order.  ``GLVOL_EGL_DEVICE``
    in a worker's environment overrides all of this.  The renderer is
    made on first use, in the worker's task thread (an EGL context is current
    in one thread); ``teardown`` releases it on that thread.
    """

    name = PLUGIN_NAME

    def __init__(self, backend: str = "egl", devices: Sequence[int] | str | None = None) -> None:
        self.backend = backend
        self.devices = devices if devices is None or isinstance(devices, str) else tuple(devices)
        self._renderer: Any = None
        self._context: Any = None
        self._volumes: OrderedDict[Any, Any] = OrderedDict()
        self._worker: Any = None
        self.device: int | None = None
        self.uploads = 0  # volumes this worker loaded (file/synthetic) or received

    def __getstate__(self) -> dict[str, Any]:
        return {"backend": self.backend, "devices": self.devices}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["backend"], state["devices"])  # type: ignore[misc]

    def setup(self, worker: Any) -> None:
        self._worker = worker
        if worker.state.nthreads != 1:
            raise GlvolError(f"glvol farm: workers must run one thread each, {worker.address} has "
                             f"{worker.state.nthreads} (start them with --nthreads 1)")

    def _choose_device(self) -> int | None:
        """The EGL device index this worker renders on (None: EGL's default device)."""
        from . import egl_devices

        override = os.environ.get(DEVICE_ENV)
        if override is not None:
            try:
                return int(override)
            except ValueError:
                raise GlvolError(f"{DEVICE_ENV}: expected an EGL device index, got {override!r}") from None
        if self.devices is None:
            return None
        name = self._worker.name if self._worker is not None else 0
        if self.devices != "auto":
            if not isinstance(name, int):
                raise GlvolError(f"glvol farm: worker {name!r} has no integer name to pick an EGL device by "
                                 f"(set {DEVICE_ENV} per worker instead)")
            return list(self.devices)[name % len(self.devices)]  # type: ignore[arg-type]
        hardware = egl_devices.hardware_devices()
        if len(hardware) < 2:
            return None
        visible = os.environ.get("CUDA_VISIBLE_DEVICES", "").split(",")[0].strip()
        if visible.isdigit():  # dask-cuda gives each worker its own GPU first in this list
            for device in hardware:
                if device.cuda_ordinal == int(visible):
                    return device.index
        if isinstance(name, int):
            return hardware[name % len(hardware)].index
        return None

    def renderer(self) -> Any:
        """This worker's Renderer, made on first call."""
        if self._renderer is None:
            from .renderer import Renderer

            self.device = self._choose_device()
            if self.device is None:
                self._renderer = Renderer(self.backend)
            else:
                from .egl_devices import create_device_context

                self._context = create_device_context(self.device)
                self._renderer = Renderer(ctx=self._context.ctx)
        return self._renderer

    def volume(self, key: Any, load: Callable[[], Any]) -> Any:
        """The cached volume of ``key``, loading it with ``load()`` the first time."""
        if key in self._volumes:
            self._volumes.move_to_end(key)
            return self._volumes[key]
        volume = load()
        self.uploads += 1
        self._volumes[key] = volume
        while len(self._volumes) > VOLUME_CACHE_SIZE:
            self._volumes.popitem(last=False)
        return volume

    def _release(self) -> None:
        if self._renderer is not None:
            self._renderer.release()
            self._renderer = None
        if self._context is not None:
            self._context.release()
            self._context = None
        self._volumes.clear()

    def teardown(self, worker: Any) -> None:
        if self._renderer is None:
            return
        executor = worker.executors.get("default")
        if executor is None:
            self._release()
        else:  # the thread the context is current in
            executor.submit(self._release).result()


def _plugin() -> RendererPlugin:
    from distributed import get_worker

    plugin = get_worker().plugins.get(PLUGIN_NAME)
    if plugin is None:
        raise GlvolError("glvol farm: this worker has no glvol renderer plugin (register RendererPlugin)")
    return plugin


def _frame_scene(plugin: RendererPlugin, job: FrameJob, volume: Any) -> Any:
    from .scene import Scene

    if job.scene_file is not None:
        scene = Scene.load(job.scene_file)
        key = volume_key(scene)
        if key is not None:  # another scene file of the same volume: keep the uploaded object
            scene = scene.replace(volume=plugin.volume(key, lambda: scene.volume))
        return scene
    if job.volume_key is not None:
        volume = plugin.volume(job.volume_key, lambda: _load_volume(job.volume_key))
    else:  # by its key: Dask's memory manager may drop a worker's copy, which then fetches a new one
        volume = plugin.volume(("scattered", job.scattered or id(volume)), lambda: volume)
    return Scene(volume=volume, **job.scene_fields)  # type: ignore[arg-type]


def render_frame(job: FrameJob, volume: Any = None) -> dict[str, Any]:
    """The task: render one frame on this worker's renderer and write it atomically.

    Bad input is re-raised as the same glvol error class with the frame's
    label in front: one line, which the driver reports without the remote
    traceback.
    """
    from . import image_files

    plugin = _plugin()
    start = time.perf_counter()
    try:
        scene = _frame_scene(plugin, job, volume)
        color = plugin.renderer().render(scene)
        image_files.write_image(job.output, color)
    except GlvolError as exc:
        message = " | ".join(str(exc).splitlines())
        if job.scene_file is not None and message.startswith(job.scene_file):
            message = job.label + message[len(job.scene_file):]
        if not message.startswith(job.label):
            message = f"{job.label}: {message}"
        raise _remote_error(exc, message) from None
    except OSError as exc:
        raise GlvolError(f"{job.label}: {exc.filename or job.output}: {exc.strerror or exc}") from None
    return {"index": job.index, "seconds": time.perf_counter() - start, "pid": os.getpid(),
            "uploads": plugin.uploads, "device": plugin.device}


def _remote_error(exc: GlvolError, message: str) -> GlvolError:
    try:
        return type(exc)(message)
    except Exception:  # a subclass with another constructor
        return GlvolError(message)


# --------------------------------------------------------------------------- the driver side


@dataclass
class FarmResult:
    """What a batch did: frames rendered and skipped (indices), wall seconds, per-frame task info."""

    rendered: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    seconds: float = 0.0
    workers: int = 0
    tasks: dict[int, dict[str, Any]] = field(default_factory=dict)


def is_complete(path: Path, width: int | None = None, height: int | None = None) -> bool:
    """True if ``path`` is a readable image (of ``width`` x ``height`` when given).

    glvol writes outputs by rename, so a file under the final name is whole;
    the header read guards against a file that is not an image at all.
    """
    if not path.is_file():
        return False
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        oiio.geterror()
        return False
    try:
        spec = inp.spec()
        return (width is None or spec.width == width) and (height is None or spec.height == height)
    finally:
        inp.close()


def _remove_stale_temps(outputs: Sequence[Path], since: float) -> None:
    """Delete the temporaries a killed worker left in the outputs' folders.

    ``glvol.image_files`` writes ``.glvol-XXXXXXXX<suffix>`` beside an output and
    renames it; when the batch is over, one made since the batch began
    (``since``, seconds since the epoch) that is still there belongs to a
    write that never finished.  (Another glvol process writing into the same
    folder at the same time could lose a temporary: give batches their own
    folders.)
    """
    from . import image_files

    patterns = {str(o.parent / f"{glob.escape(image_files.TEMP_PREFIX)}{'?' * 8}{glob.escape(o.suffix.lower())}")
                for o in outputs}
    for pattern in patterns:
        for stale in glob.glob(pattern):
            with contextlib.suppress(OSError):
                if os.stat(stale).st_mtime >= since - 1.0:  # 1 s: file systems with coarse mtimes
                    os.unlink(stale)


@contextlib.contextmanager
def client_for(workers: int | None = None, scheduler: str | None = None, *, backend: str = "egl",
               devices: Sequence[int] | str | None = "auto") -> Iterator[Any]:
    """A Dask client whose workers carry :class:`RendererPlugin`.

    ``scheduler`` connects to an existing cluster (``tcp://HOST:PORT``);
    otherwise a LocalCluster of ``workers`` processes (1 thread each) is
    started in-process and closed on exit, which releases every worker's
    renderer.  On an existing cluster the plugin is registered once (a later
    client keeps the registered one, with its settings) and stays: each
    worker releases its renderer when it shuts down.
    """
    distributed = _require_distributed()
    if scheduler is not None and workers is not None:
        raise GlvolError("glvol farm: give --workers (a local cluster) or --scheduler (an existing one), not both")
    if scheduler is None:
        workers = 1 if workers is None else workers
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise GlvolError(f"--workers: expected an integer >= 1, got {workers!r}")
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.CRITICAL, worker_class=distributed.Nanny))
            client = stack.enter_context(distributed.Client(cluster, set_as_default=False))
        else:
            try:
                client = stack.enter_context(distributed.Client(scheduler, timeout="10s", set_as_default=False))
            except OSError as exc:
                raise GlvolError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        # On an existing cluster the plugin stays with the workers (their renderers
        # stay warm for the next batch, from any client); the first registration wins.
        plugin = RendererPlugin(backend, devices)
        plugin.idempotent = scheduler is not None
        client.register_plugin(plugin, name=PLUGIN_NAME)
        yield client


def _run(jobs: list[FrameJob], skipped: list[int], *, client: Any, volumes: dict[int, Any],
         progress: bool, on_done: Callable[[int], None] | None) -> FarmResult:
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    result = FarmResult(skipped=skipped, workers=len(client.scheduler_info(n_workers=-1)["workers"]))
    start, began = time.perf_counter(), time.time()
    futures = {}
    token = f"{os.getpid()}-{time.monotonic_ns()}"
    for job in jobs:
        args = (job,) if job.index not in volumes else (job, volumes[job.index])
        future = client.submit(render_frame, *args, key=f"glvol-frame-{job.index}-{token}", pure=False)
        futures[future] = job
    done = as_completed(list(futures), loop=client.loop)
    try:  # the bar shows on a terminal only (glvol.progress)
        for future in show_progress(done, total=len(jobs), desc="frames", unit="frame",
                                    enabled=None if progress else False):
            job = futures[future]
            try:
                info = future.result()
            except GlvolError as exc:
                raise exc.with_traceback(None) from None
            except KilledWorker:
                raise GlvolError(f"{job.label}: the workers rendering this frame died repeatedly") from None
            result.rendered.append(job.index)
            result.tasks[job.index] = info
            if on_done is not None:
                on_done(job.index)
    finally:
        pending = [f for f in futures if not f.done()]
        if pending:
            client.cancel(pending)
        _remove_stale_temps([Path(j.output) for j in jobs], began)
    result.rendered.sort()
    result.seconds = time.perf_counter() - start
    return result


def _check_outputs(outputs: Sequence[Path], count: int) -> list[Path]:
    outputs = [Path(o) for o in outputs]
    if len(outputs) != count:
        raise GlvolError(f"glvol farm: {count} scenes but {len(outputs)} outputs")
    seen: dict[Path, int] = {}
    for i, output in enumerate(outputs):
        if output.suffix.lower().lstrip(".") not in IMAGE_FORMATS:
            raise GlvolError(f"{output}: output must end in .png or .exr")
        key = output.resolve()
        if key in seen:
            raise GlvolError(f"{output}: output of frames {seen[key]} and {i} (each frame needs its own file)")
        seen[key] = i
        if not output.parent.is_dir():
            raise GlvolError(f"{output}: output folder {output.parent} does not exist")
    return [o.resolve() for o in outputs]


@contextlib.contextmanager
def _client_or(client: Any, workers: int | None, scheduler: str | None, backend: str,
               devices: Sequence[int] | str | None) -> Iterator[Any]:
    if client is not None:
        yield client
    else:
        with client_for(workers, scheduler, backend=backend, devices=devices) as made:
            yield made


def render_scenes(
    scenes: Sequence[Any], outputs: Sequence[str | Path], *, workers: int | None = None,
    scheduler: str | None = None, resume: bool = False, progress: bool = True, backend: str = "egl",
    devices: Sequence[int] | str | None = "auto", client: Any = None,
    on_done: Callable[[int], None] | None = None,
) -> FarmResult:
    """Render ``scenes[i]`` to ``outputs[i]`` (.png or .exr) on a Dask cluster.

    ``workers``: local worker processes (default 1); ``scheduler``: an
    existing cluster instead; ``client``: an existing :class:`distributed.Client`
    whose workers carry :class:`RendererPlugin` (see :func:`client_for`;
    several batches then share the workers and their uploads).  ``resume``
    skips frames whose output is already a complete image of the scene's
    size.  ``on_done(i)`` is called on the driver as frame ``i`` finishes.
    A frame's bad input raises its glvol error (``frame i: ...`` or its
    scene file's name first); frames already written stay.
    """
    from .scene import Scene

    paths = _check_outputs(outputs, len(scenes))
    jobs, skipped, in_memory = [], [], []
    for i, (scene, output) in enumerate(zip(scenes, paths, strict=True)):
        if resume and is_complete(output, scene.render.width, scene.render.height):
            skipped.append(i)
            continue
        key = volume_key(scene)
        fields = {f.name: getattr(scene, f.name) for f in dataclasses.fields(Scene) if f.name != "volume"}
        label = str(scene.path) if scene.path is not None else f"frame {i}"
        jobs.append(FrameJob(index=i, output=str(output), label=label, scene_fields=fields, volume_key=key))
        if key is None:
            in_memory.append((i, scene.volume))
    with _client_or(client, workers, scheduler, backend, devices) as active:
        volumes: dict[int, Any] = {}
        scattered: dict[int, Any] = {}
        for i, volume in in_memory:  # one transfer per distinct volume and worker
            if id(volume) not in scattered:  # on every worker: a copy outlives a killed worker
                scattered[id(volume)] = active.scatter(volume, hash=False, broadcast=True)
            volumes[i] = scattered[id(volume)]
        jobs = [dataclasses.replace(job, scattered=str(volumes[job.index].key)) if job.index in volumes else job
                for job in jobs]
        return _run(jobs, skipped, client=active, volumes=volumes, progress=progress, on_done=on_done)


def render_files(
    scene_files: Sequence[str | Path], outputs: Sequence[str | Path], *, workers: int | None = None,
    scheduler: str | None = None, resume: bool = False, progress: bool = True, backend: str = "egl",
    devices: Sequence[int] | str | None = "auto", client: Any = None,
    on_done: Callable[[int], None] | None = None,
) -> FarmResult:
    """Render each scene file to its output; the workers read the files (a shared folder on a cluster).

    Scene files that name the same volume file share one upload per worker.
    ``resume`` skips outputs that are already complete images.  Other
    parameters as :func:`render_scenes`.
    """
    paths = _check_outputs(outputs, len(scene_files))
    for scene_file in scene_files:  # before any cluster starts
        if not Path(scene_file).is_file():
            raise GlvolError(f"{scene_file}: scene file not found")
    jobs, skipped = [], []
    for i, (scene_file, output) in enumerate(zip(scene_files, paths, strict=True)):
        if resume and is_complete(output):
            skipped.append(i)
            continue
        scene_path = Path(scene_file)
        jobs.append(FrameJob(index=i, output=str(output), label=str(scene_path),
                             scene_file=str(scene_path.resolve())))
    with _client_or(client, workers, scheduler, backend, devices) as active:
        return _run(jobs, skipped, client=active, volumes={}, progress=progress, on_done=on_done)


def outputs_for(scene_files: Sequence[str | Path], out_dir: str | Path, fmt: str = "png") -> list[Path]:
    """``OUT_DIR/<scene stem>.<fmt>`` for each scene file; two scenes with one stem are refused."""
    if fmt not in IMAGE_FORMATS:
        raise GlvolError(f"--format: expected png or exr, got {fmt!r}")
    out_dir = Path(out_dir)
    by_stem: dict[str, Path] = {}
    outputs = []
    for scene_file in scene_files:
        stem = Path(scene_file).stem
        if stem in by_stem:
            raise GlvolError(f"{scene_file}: same name as {by_stem[stem]}; both would write {stem}.{fmt}")
        by_stem[stem] = Path(scene_file)
        outputs.append(out_dir / f"{stem}.{fmt}")
    return outputs

