"""Animations: the scenes of a turntable or of ``[[keyframe]]``s, and writing them.

Frame generation is separate from rendering: :func:`turntable` and
:func:`keyframe_scenes` return plain :class:`~glvol.scene.Scene` lists that
any renderer (or a frame farm) can render one by one; :func:`render_animation`
renders them with a progress bar and :func:`write_frames` writes them as an
``.mp4`` (H.264, the ``video`` extra), a ``.gif`` (ffmpeg from the same
extra) or numbered PNGs (a name with a printf field, ``frames/%04d.png``).
"""

from __future__ import annotations

import dataclasses
import os
import re
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from . import image_files
from .errors import GlvolError, SceneError
from .progress import progress
from .scene import ClipPlane, Keyframe, Scene
from .transfer import TransferFunction

VIDEO_EXTENSIONS = (".mp4", ".gif")


def _rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * (axis @ v) * (1 - np.cos(a))


def turntable(scene: Scene, frames: int, degrees: float = 360.0) -> list[Scene]:
    """``frames`` scenes whose eye turns about the camera's up axis through the
    target, frame ``n`` at ``n * degrees / frames`` (right-hand rule; 360
    degrees ends one step before the start, so the loop is seamless)."""
    if not (isinstance(frames, int) and frames >= 1):
        raise GlvolError(f"turntable: expected a number of frames >= 1, got {frames!r}")
    cam = scene.camera
    _, _, true_up = cam.basis()
    target = np.asarray(cam.target, dtype=np.float64)
    arm = np.asarray(cam.eye, dtype=np.float64) - target
    out = []
    for n in range(frames):
        eye = target + _rotate(arm, true_up, n * degrees / frames)
        out.append(scene.replace(camera=dataclasses.replace(cam, eye=tuple(eye))))
    return out


def _track(keys: Sequence[Keyframe], name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(times, values) of the keyframes that set ``name``, or None."""
    rows = [(k.time, np.asarray(getattr(k, name), dtype=np.float64)) for k in keys if getattr(k, name) is not None]
    if not rows:
        return None
    return np.array([t for t, _ in rows]), np.stack([v for _, v in rows])


def _at(track: tuple[np.ndarray, np.ndarray], time: float) -> np.ndarray:
    """Linear interpolation in time, constant beyond the ends."""
    times, values = track
    if time <= times[0]:
        return values[0]
    if time >= times[-1]:
        return values[-1]
    k = int(np.searchsorted(times, time, side="right")) - 1
    w = (time - times[k]) / (times[k + 1] - times[k])
    return values[k] * (1.0 - w) + values[k + 1] * w


def frame_times(scene: Scene, frames: int) -> np.ndarray:
    """``frames`` evenly spaced times from the first keyframe to the last (both included)."""
    if not scene.keyframes:
        raise GlvolError("animation: the scene has no [[keyframe]] entries")
    if not (isinstance(frames, int) and frames >= 1):
        raise GlvolError(f"animation: expected a number of frames >= 1, got {frames!r}")
    t0, t1 = scene.keyframes[0].time, scene.keyframes[-1].time
    return np.array([t0]) if frames == 1 else np.linspace(t0, t1, frames)


def scene_at(scene: Scene, time: float) -> Scene:
    """The scene at ``time``: every property a keyframe sets, interpolated."""
    keys = scene.keyframes
    changes: dict[str, object] = {}
    cam = scene.camera
    cam_changes = {name: tuple(float(x) for x in _at(track, time))
                   for name in ("eye", "target", "up") if (track := _track(keys, name)) is not None}
    if cam_changes:
        changes["camera"] = dataclasses.replace(cam, **cam_changes)
    if (track := _track(keys, "points")) is not None:
        assert scene.transfer is not None
        points = tuple(tuple(float(x) for x in row) for row in _at(track, time))
        changes["transfer"] = TransferFunction(points, reference_step=scene.transfer.reference_step)
    if (track := _track(keys, "iso")) is not None:
        first = dataclasses.replace(scene.isos[0], value=float(_at(track, time)))
        changes["isos"] = (first,) + scene.isos[1:]
    if (track := _track(keys, "clip")) is not None:
        c = _at(track, time)
        if not np.any(c[:3]):
            raise SceneError(f"[[keyframe]] clip: the interpolated normal is zero at time {time}")
        changes["clips"] = (ClipPlane(tuple(float(x) for x in c[:3]), float(c[3])),) + scene.clips[1:]
    return scene.replace(**changes) if changes else scene


def keyframe_scenes(scene: Scene, frames: int) -> list[Scene]:
    """The scenes of ``frames`` evenly spaced times over the keyframes (:func:`frame_times`)."""
    return [scene_at(scene, float(t)) for t in frame_times(scene, frames)]


class TimeSteps(Sequence):
    """The scenes of a time series, frame ``k`` = step ``k`` (:meth:`Scene.at_time`), each read from
    its file when asked for; the last one is kept, so that iterating twice in step (frames and their
    overlays) reads each step once."""

    def __init__(self, scene: Scene) -> None:
        if scene.source is None or scene.source.steps is None:
            raise GlvolError("glvol animate --time: the scene's [volume] is not a time series "
                             "(a 4-D .npy or NIfTI file, or [volume] paths, with time = k)")
        self.scene = scene
        self._last: tuple[int, Scene] | None = None

    def __len__(self) -> int:
        return int(self.scene.source.steps)

    def __getitem__(self, k: int) -> Scene:  # type: ignore[override]
        if not isinstance(k, int):
            raise TypeError("TimeSteps: integer indices only")
        if not 0 <= k < len(self):
            raise IndexError(k)
        if self._last is None or self._last[0] != k:
            self._last = (k, self.scene.at_time(k))
        return self._last[1]


def time_scenes(scene: Scene) -> TimeSteps:
    """One scene per time step of the scene's volume (``glvol animate --time``)."""
    return TimeSteps(scene)


def render_animation(scenes: Sequence[Scene], renderer: object) -> Iterable[np.ndarray]:
    """Render each scene (premultiplied linear RGBA), with a progress bar on a terminal."""
    for s in progress(scenes, total=len(scenes), desc="frames", unit="frame"):
        yield renderer.render(s)  # type: ignore[attr-defined]


def is_numbered(path: Path) -> bool:
    """Whether ``path`` is a numbered-frames pattern such as ``frames/%04d.png``."""
    return re.search(r"%0?\d*d", path.name) is not None


def check_output(path: Path) -> None:
    """Refuse an output name before any rendering starts."""
    suffix = path.suffix.lower()
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise GlvolError(f"{path}: output folder {folder} does not exist")
    if is_numbered(path):
        if suffix != ".png":
            raise GlvolError(f"{path}: numbered frames must be .png files (e.g. frames/%04d.png)")
        return
    if suffix not in VIDEO_EXTENSIONS:
        raise GlvolError(f"{path}: expected .mp4, .gif or a numbered .png name such as frames/%04d.png")
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise GlvolError(f"{path}: writing {suffix} needs imageio-ffmpeg, the 'video' extra: "
                         "pip install 'glvol[video]'") from None


def _display_rgb(rgba: np.ndarray) -> np.ndarray:
    """8-bit sRGB over black (a video has no alpha): the premultiplied colour, encoded."""
    return np.round(image_files.linear_to_srgb(rgba[..., :3].astype(np.float64)) * 255.0).astype(np.uint8)


def write_frames(path: str | Path, frames: Iterable[np.ndarray], fps: float = 24.0) -> list[Path]:
    """Write rendered frames to ``path`` (see the module docstring); returns the files written.

    Numbered PNGs are the frames exactly as ``glvol render`` writes them; video
    frames are composited over black.  A video is written to a temporary name
    and renamed, so a failed animation leaves no partial file.
    """
    path = Path(path)
    check_output(path)
    if not (np.isfinite(fps) and fps > 0):
        raise GlvolError(f"--fps: expected a number > 0, got {fps}")
    if is_numbered(path):
        written = []
        for n, rgba in enumerate(frames):
            target = path.with_name(path.name % n)
            image_files.write_image(target, rgba)
            written.append(target)
        return written
    import imageio_ffmpeg

    suffix = path.suffix.lower()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=suffix, dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    writer = None
    try:
        for rgba in frames:
            pixels = _display_rgb(rgba)
            if writer is None:
                height, width = pixels.shape[:2]
                if suffix == ".mp4" and (width % 2 or height % 2):
                    raise GlvolError(f"{path}: H.264 (yuv420p) needs an even width and height, got {width}x{height}")
                options = dict(codec="libx264", pix_fmt_out="yuv420p", quality=8) if suffix == ".mp4" else \
                    dict(codec="gif", pix_fmt_out="rgb8",
                         output_params=["-f", "gif"])
                writer = imageio_ffmpeg.write_frames(tmp, (width, height), fps=fps, macro_block_size=1,
                                                     ffmpeg_log_level="error", **options)
                writer.send(None)
            writer.send(np.ascontiguousarray(pixels))
        if writer is None:
            raise GlvolError(f"{path}: no frames to write")
        writer.close()
        writer = None
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if writer is not None:
            writer.close()
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return [path]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
