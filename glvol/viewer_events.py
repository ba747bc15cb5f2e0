"""Scripted viewer sessions (``glvol view --events``, tests, demos): a JSON list of
events, each applied before the frame it names (the format is in
:mod:`glvol.viewer`'s docstring), validated here with one-line errors."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import GlvolError


@dataclass
class Event:
    frame: int
    kind: str
    data: dict[str, Any]


EVENT_KEYS = {
    "key": {"key", "mods"},
    "drag": {"from", "to", "button", "mods", "steps"},
    "scroll": {"dy", "dx"},
    "resize": {"size"},
    "close": set(),
}


def load_events(path: str | Path) -> list[Event]:
    """Read and validate a scripted event list (see the module docstring)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GlvolError(f"{path}: events file not found") from None
    except (OSError, ValueError) as exc:
        raise GlvolError(f"{path}: invalid events JSON ({exc})") from None
    if not isinstance(doc, list):
        raise GlvolError(f"{path}: expected a JSON list of events, got {type(doc).__name__}")
    events = []
    for index, item in enumerate(doc):
        where = f"{path}: event [{index}]"
        if not isinstance(item, dict):
            raise GlvolError(f"{where}: expected an object, got {item!r}")
        kind = item.get("type")
        if kind not in EVENT_KEYS:
            raise GlvolError(f"{where} type: expected one of {', '.join(EVENT_KEYS)}, got {kind!r}")
        frame = item.get("frame")
        if not (isinstance(frame, int) and not isinstance(frame, bool) and frame >= 0):
            raise GlvolError(f"{where} frame: expected an integer >= 0, got {frame!r}")
        unknown = set(item) - EVENT_KEYS[kind] - {"type", "frame"}
        if unknown:
            raise GlvolError(f"{where}: unknown key {sorted(unknown)[0]!r} for type {kind!r}")
        data = {k: v for k, v in item.items() if k not in ("type", "frame")}
        check_event(where, kind, data)
        events.append(Event(frame, kind, data))
    return sorted(events, key=lambda e: e.frame)


def check_event(where: str, kind: str, data: dict[str, Any]) -> None:
    import glfw

    def pair(key: str, positive: bool = False) -> None:
        v = data.get(key)
        ok = isinstance(v, list) and len(v) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
        )
        if not ok or (positive and not all(x >= 1 for x in v)):
            raise GlvolError(f"{where} {key}: expected [x, y] numbers{' >= 1' if positive else ''}, got {v!r}")

    for mod in data.get("mods", []):
        if mod not in MODS:
            raise GlvolError(f"{where} mods: expected names from {', '.join(MODS)}, got {mod!r}")
    if kind == "key":
        name = data.get("key")
        if not isinstance(name, str) or not hasattr(glfw, "KEY_" + name.upper()):
            raise GlvolError(f"{where} key: expected a GLFW key name (e.g. \"M\", \"EQUAL\"), got {name!r}")
    elif kind == "drag":
        pair("from")
        pair("to")
        if data.get("button", "left") not in BUTTONS:
            raise GlvolError(f"{where} button: expected left, right or middle, got {data.get('button')!r}")
        steps = data.get("steps", 4)
        if not (isinstance(steps, int) and not isinstance(steps, bool) and steps >= 1):
            raise GlvolError(f"{where} steps: expected an integer >= 1, got {steps!r}")
    elif kind == "scroll":
        for key in ("dx", "dy"):
            v = data.get(key, 0.0)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise GlvolError(f"{where} {key}: expected a number, got {v!r}")
    elif kind == "resize":
        pair("size", positive=True)


BUTTONS = {"left": 0, "right": 1, "middle": 2}  # GLFW_MOUSE_BUTTON_1..3
MODS = {"shift": 0x1, "control": 0x2, "alt": 0x4}  # GLFW_MOD_*
