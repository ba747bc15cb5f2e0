"""Real viewer windows for the tests: a private Xvfb server, scripted ``glvol view`` runs and
Python snippets on its display, and the window-versus-offscreen pixel comparison.

A test module takes the server as a module fixture::

    @pytest.fixture(scope="module")
    def display():
        with xvfb.server() as name:
            yield name
"""

from __future__ import annotations

import json
import os
import select
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from glvol import io
from glvol.scene import Scene

from .helpers import missing

# The window is 8-bit sRGB, the expected image is float: rounding (0.5/255)
# plus GL's float -> unorm conversion and the GPU pow() in the sRGB curve
# (a few ulp, which can cross a rounding boundary): 2 levels of 255.
WINDOW_TOLERANCE = 2

RUN_SECONDS = 120  # one window's run, at most


@contextmanager
def server() -> Iterator[str]:
    """A private Xvfb server (display number chosen by Xvfb itself via -displayfd): its
    ``DISPLAY`` name, e.g. ``":3"``; terminated on exit."""
    exe = shutil.which("Xvfb")
    if exe is None:
        missing("Xvfb is not installed (apt-get install xvfb)")
    read_fd, write_fd = os.pipe()
    proc = subprocess.Popen(
        [exe, "-displayfd", str(write_fd), "-screen", "0", "320x240x24", "-nolisten", "tcp"],
        pass_fds=(write_fd,), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    os.close(write_fd)
    number = b""
    try:
        while not number.endswith(b"\n"):
            ready, _, _ = select.select([read_fd], [], [], 10.0)
            if not ready:
                pytest.fail("Xvfb did not report a display number within 10 s")
            chunk = os.read(read_fd, 16)
            if not chunk:
                pytest.fail(f"Xvfb exited (code {proc.poll()}) before reporting a display")
            number += chunk
        yield f":{number.decode().strip()}"
    finally:
        os.close(read_fd)
        proc.terminate()
        proc.wait(timeout=10)


def run_on(display: str, folder: Path, args: list[str]) -> str:
    """Run ``python ARGS`` in ``folder`` with its windows on ``display``; its stdout (it must exit 0)."""
    env = {k: v for k, v in os.environ.items() if k != "WAYLAND_DISPLAY"}
    env["DISPLAY"] = display
    result = subprocess.run([sys.executable, *args], cwd=folder, env=env, capture_output=True, text=True,
                            timeout=RUN_SECONDS)
    assert result.returncode == 0, result.stderr
    return result.stdout


def view(display: str, folder: Path, events: list[dict], frames: int, scene_text: str) -> tuple[np.ndarray, str]:
    """``glvol view scene.toml --frames N --screenshot out.png --events events.json`` in
    ``folder`` (``scene_text`` and ``events`` written there first): the last frame's window
    pixels as (H, W, 3) int32 sRGB levels, and the run's stdout (no GL object leaked)."""
    (folder / "scene.toml").write_text(scene_text)
    (folder / "events.json").write_text(json.dumps(events))
    stdout = run_on(display, folder, ["-m", "glvol.cli", "view", "scene.toml", "--frames", str(frames),
                                      "--screenshot", "out.png", "--events", "events.json"])
    assert "leaked GL objects: 0" in stdout, stdout
    shot = io.read_image(folder / "out.png")
    return np.round(shot[..., :3] * 255.0).astype(np.int32), stdout


def expected_pixels(renderer, scene: Scene) -> np.ndarray:
    """The offscreen render of ``scene`` as the window shows it: over black, sRGB levels."""
    rgb = renderer.render(scene)[..., :3]  # premultiplied: over black is rgb itself
    return np.round(io.linear_to_srgb(rgb) * 255.0).astype(np.int32)


def compare(actual: np.ndarray, expected: np.ndarray, output_dir: Path) -> int:
    """Max level difference, at most WINDOW_TOLERANCE (else both images are written to ``output_dir``)."""
    assert actual.shape == expected.shape, (actual.shape, expected.shape)
    error = int(np.abs(actual - expected).max())
    if error > WINDOW_TOLERANCE:
        io.write_png8(output_dir / "window.png", actual.astype(np.uint8))
        io.write_png8(output_dir / "offscreen.png", expected.astype(np.uint8))
    assert error <= WINDOW_TOLERANCE, f"window vs offscreen: max {error} levels of 255"
    return error
