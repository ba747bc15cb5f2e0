"""Image files: PNG (8-bit sRGB, straight alpha) and EXR (linear float,
premultiplied) through OpenImageIO, each written to a temporary name in its
folder and renamed, so a failed write leaves no partial file; several
outputs of one render land together or not at all (:class:`StagedOutputs`)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import GlvolError

IMAGE_EXTENSIONS = (".png", ".exr")


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve (IEC 61966-2-1) on linear values in [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def to_png_pixels(rgba: np.ndarray) -> np.ndarray:
    """Premultiplied linear RGBA -> 8-bit sRGB RGBA with straight alpha (uint8)."""
    rgb, alpha = rgba[..., :3].astype(np.float64), rgba[..., 3:4].astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        straight = np.where(alpha > 0, rgb / np.maximum(alpha, 1e-12), 0.0)
    out = np.concatenate([linear_to_srgb(straight), np.clip(alpha, 0, 1)], axis=-1)
    return np.round(out * 255.0).astype(np.uint8)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# Temporary files are ``.glvol-XXXXXXXX<suffix>`` in the output's folder:
# short (19 bytes for .png/.exr), so an output name up to NAME_MAX (255
# bytes) still works, and on the same file system, so the rename is atomic.
TEMP_PREFIX = ".glvol-"
_live_temps: set[str] = set()  # temporaries not yet renamed or removed, for signal handlers


def remove_temporaries() -> None:
    """Remove every temporary output file this process still has (for SIGTERM/SIGINT handlers)."""
    for tmp in list(_live_temps):
        try:
            os.unlink(tmp)
        except OSError:
            pass
        _live_temps.discard(tmp)


def _output_folder(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def check_output_path(path: str | Path) -> None:
    """Refuse an output that cannot be written before anything is rendered.

    The folder must exist and be writable, and the name must not be a
    folder or a non-regular file; errors name ``path`` as given.
    """
    path = Path(path)
    folder = _output_folder(path)
    if not folder.is_dir():
        raise GlvolError(f"{path}: output folder {folder} does not exist")
    if len(os.fsencode(path.name)) > _name_max(folder):
        raise GlvolError(f"{path}: file name is {len(os.fsencode(path.name))} bytes, "
                         f"longer than this file system allows ({_name_max(folder)})")
    if os.path.lexists(path):
        if path.is_dir():
            raise GlvolError(f"{path}: output is a folder")
        if path.exists() and not path.is_file():
            raise GlvolError(f"{path}: output exists and is not a regular file")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise GlvolError(f"{path}: output folder {folder} is not writable")


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def check_distinct_outputs(paths: list[tuple[str, Path]]) -> None:
    """Refuse two outputs that name one file (same path, a symlink to it, a
    relative spelling, a hard link); ``paths`` are ``(flag, path)`` pairs."""
    seen: list[tuple[str, Path, str]] = []
    for flag, path in paths:
        real = os.path.realpath(path)
        for other_flag, other, other_real in seen:
            same = real == other_real
            if not same and os.path.exists(real) and os.path.exists(other_real):
                same = os.path.samefile(real, other_real)
            if same:
                raise GlvolError(f"{path}: {flag} and {other_flag} name the same file ({other}); "
                                 "give each output its own file")
        seen.append((flag, Path(path), real))


def _encode(pixels: np.ndarray, channel_names: list[str] | None, tmp: str, path: Path) -> None:
    import OpenImageIO as oiio

    if pixels.ndim == 2:
        pixels = pixels[..., None]
    height, width, channels = pixels.shape
    fmt = oiio.UINT8 if pixels.dtype == np.uint8 else oiio.FLOAT
    spec = oiio.ImageSpec(width, height, channels, fmt)
    if channel_names:
        spec.channelnames = tuple(channel_names)
    if channels == 4:
        spec.alpha_channel = 3
        if fmt == oiio.UINT8:  # we hand PNG straight alpha; OIIO must not divide again
            spec.attribute("oiio:UnassociatedAlpha", 1)

    def failed(detail: str) -> GlvolError:  # OIIO's message names the temporary: name the output
        return GlvolError(f"{path}: cannot write image ({' '.join(detail.replace(tmp, str(path)).split())})")

    out = oiio.ImageOutput.create(tmp)
    if out is None or not out.open(tmp, spec):
        raise failed(oiio.geterror())
    ok = out.write_image(np.ascontiguousarray(pixels))
    out.close()
    if not ok:
        raise failed(out.geterror())


class StagedOutputs:
    """Outputs written to temporaries first and renamed only when all succeeded.

    ``add`` encodes one image into a short hidden temporary in its output's
    folder; ``commit`` renames every temporary onto its output; leaving the
    ``with`` block without ``commit`` (an error, a signal turned into an
    exception) removes them, so no output is replaced or half-written.
    """

    def __init__(self) -> None:
        self._staged: list[tuple[str, Path]] = []

    def __enter__(self) -> StagedOutputs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()

    def add(self, path: str | Path, pixels: np.ndarray, channel_names: list[str] | None = None) -> None:
        path = Path(path)
        check_output_path(path)
        folder = _output_folder(path)
        try:
            fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=path.suffix.lower(), dir=folder)
        except OSError as exc:
            raise GlvolError(f"{path}: cannot write to folder {folder} ({exc.strerror or exc})") from None
        _live_temps.add(tmp)
        self._staged.append((tmp, path))
        os.close(fd)
        _encode(pixels, channel_names, tmp, path)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; an output file gets the usual mode

    def commit(self) -> None:
        """Rename every staged temporary onto its output (each rename is atomic)."""
        for tmp, path in self._staged:
            try:
                os.replace(tmp, path)
            except OSError as exc:
                raise GlvolError(f"{path}: cannot write image ({exc.strerror or exc})") from None
            _live_temps.discard(tmp)
        self._staged.clear()

    def discard(self) -> None:
        for tmp, _ in self._staged:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            _live_temps.discard(tmp)
        self._staged.clear()


def _atomic_write(path: Path, pixels: np.ndarray, channel_names: list[str] | None = None) -> None:
    with StagedOutputs() as staged:
        staged.add(path, pixels, channel_names)
        staged.commit()


def image_pixels(path: str | Path, rgba: np.ndarray) -> tuple[np.ndarray, list[str] | None]:
    """What :func:`write_image` stores for ``path``: PNG 8-bit sRGB pixels or EXR float RGBA."""
    suffix = Path(path).suffix.lower()
    if suffix == ".png":
        return to_png_pixels(rgba), None
    if suffix == ".exr":
        return rgba.astype(np.float32), ["R", "G", "B", "A"]
    raise GlvolError(f"{path}: output must end in .png or .exr")


def write_image(path: str | Path, rgba: np.ndarray) -> None:
    """Write a rendered image.

    ``.png``: 8-bit sRGB, alpha straight (opaque if the scene had a
    background, since it is then already composited).  ``.exr``: linear
    float32 premultiplied RGBA, as rendered.
    """
    _atomic_write(Path(path), *image_pixels(path, rgba))


def write_png8(path: str | Path, pixels: np.ndarray) -> None:
    """Write (H, W, 3 or 4) uint8 pixels, row 0 at the top, as a PNG (e.g. a window's pixels)."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise GlvolError(f"{path}: expected a .png file name")
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
        raise GlvolError(f"{path}: expected (H, W, 3|4) uint8 pixels, got {pixels.dtype} {pixels.shape}")
    _atomic_write(path, pixels)


def write_depth(path: str | Path, depth: np.ndarray) -> None:
    """Write a depth image as a one-channel float EXR (channel ``Z``; +inf where no hit)."""
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise GlvolError(f"{path}: depth output must be an .exr file")
    _atomic_write(path, depth.astype(np.float32), ["Z"])


def write_normals(path: str | Path, normal: np.ndarray) -> None:
    """Write an (H, W, 3) normal image as a float EXR (channels X, Y, Z; 0 where no hit)."""
    path = Path(path)
    if path.suffix.lower() != ".exr":
        raise GlvolError(f"{path}: normal output must be an .exr file")
    _atomic_write(path, normal.astype(np.float32), ["X", "Y", "Z"])


def read_image(path: str | Path) -> np.ndarray:
    """Read an image back as float32 (H, W, C), channel values as stored
    (PNG alpha stays straight, not premultiplied on read)."""
    import OpenImageIO as oiio

    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise GlvolError(f"{path}: cannot read image ({oiio.geterror()})")
    try:
        pixels = inp.read_image(oiio.FLOAT)
    finally:
        inp.close()
    return np.asarray(pixels, dtype=np.float32)
