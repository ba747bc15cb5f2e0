"""The closed set of compile-time features of the ray-casting program.

Structure goes in defines, values in uniforms: everything here changes which
code exists; nothing here changes when a slider moves.  Every flag is always
defined (0/1 or an enum integer) and tested with ``#if`` in ``glsl/``; a test
checks that the identifiers used there are exactly these.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .scene import Scene

# Enum-valued features: name -> allowed values (index = the integer in GLSL,
# spelled NAME_VALUE there, e.g. MODE_DVR).
ENUMS: dict[str, tuple[str, ...]] = {
    "MODE": ("dvr", "mip", "minip", "average", "iso", "ceiling"),
    "FILTER": ("nearest", "linear", "linear-exact", "cubic"),
    "SKIPPING": ("none", "proxy", "hierarchy", "segments"),
}

# Modes in which empty-space skipping is exact (glvol/skipping.py says why);
# "auto" resolves to AUTO_SKIPPING there and to "none" elsewhere.  iso joins
# once its GPU-vs-none equality test passes with skipping.
SKIPPING_EXACT_MODES: tuple[str, ...] = ("dvr", "mip", "minip")
# The fastest kind in `glvol bench ess` (docs/skipping.md).
AUTO_SKIPPING = "segments"

# Boolean features (0/1 in GLSL).
FLAGS: tuple[str, ...] = (
    "OPACITY_CORRECTION",
    "TERMINATION",
    "JITTER",
    "BACKGROUND",
    "DEPTH_OUTPUT",
    "AOV_STEPS",
)

# Integers derived from the flags (output locations).
DERIVED: tuple[str, ...] = ("LOC_DEPTH", "LOC_STEPS")


def enum_constant(feature: str, value: str) -> str:
    """GLSL spelling of an enum value, e.g. ``("FILTER", "linear-exact") -> FILTER_LINEAR_EXACT``."""
    return f"{feature}_{value.upper().replace('-', '_')}"


@dataclass(frozen=True)
class Features:
    """One program variant.  Hashable: programs are cached by it."""

    mode: str = "dvr"
    filter: str = "linear"
    skipping: str = "none"
    opacity_correction: bool = True
    termination: bool = True
    jitter: bool = False
    background: bool = False
    depth_output: bool = False
    aov_steps: bool = False

    def __post_init__(self) -> None:
        for name, allowed in ENUMS.items():
            value = getattr(self, name.lower())
            if value not in allowed:
                raise ValueError(f"feature {name.lower()}: expected one of {allowed}, got {value!r}")

    def defines(self) -> list[tuple[str, int]]:
        """All ``#define NAME VALUE`` pairs, enum constants first, in a fixed order."""
        out: list[tuple[str, int]] = []
        for name, allowed in ENUMS.items():
            for index, value in enumerate(allowed):
                out.append((enum_constant(name, value), index))
        for name, allowed in ENUMS.items():
            out.append((name, allowed.index(getattr(self, name.lower()))))
        for name in FLAGS:
            out.append((name, int(getattr(self, name.lower()))))
        location = 1
        loc_depth = location if self.depth_output else -1
        location += int(self.depth_output)
        loc_steps = location if self.aov_steps else -1
        out.append(("LOC_DEPTH", loc_depth))
        out.append(("LOC_STEPS", loc_steps))
        return out

    def summary(self) -> str:
        """Short human-readable form for error messages and ``--print-shader``."""
        parts = []
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool):
                if value:
                    parts.append(f.name)
            else:
                parts.append(f"{f.name}={value}")
        return " ".join(parts)


def all_identifiers() -> set[str]:
    """Every identifier the Python side defines for GLSL."""
    names = set(ENUMS) | set(FLAGS) | set(DERIVED)
    for name, allowed in ENUMS.items():
        names |= {enum_constant(name, v) for v in allowed}
    return names


def resolve_skipping(scene: Scene) -> str:
    """The skipping kind a scene asks for, with ``"auto"`` resolved (see SKIPPING_EXACT_MODES)."""
    requested = scene.render.skipping
    if requested != "auto":
        return requested
    return AUTO_SKIPPING if scene.render.mode in SKIPPING_EXACT_MODES else "none"


def features_for(scene: Scene, *, depth: bool = False, aov: tuple[str, ...] = ()) -> Features:
    """The features a scene uses: only what it calls for is compiled in."""
    settings = scene.render
    mode = settings.mode
    dvr = mode == "dvr"
    return Features(
        mode=mode,
        filter=settings.filter,
        skipping=resolve_skipping(scene),
        opacity_correction=dvr and settings.opacity_correction,
        termination=mode in ("dvr", "iso") and settings.termination < 1.0,
        jitter=settings.jitter,
        background=settings.background is not None,
        depth_output=depth,
        aov_steps="steps" in aov or "steps" in settings.aov,
    )
