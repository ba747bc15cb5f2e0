"""Benchmarks: each suite prints a table and writes ``OUT/<suite>.csv``.

``glvol bench SUITE --out DIR``.  Compare ratios measured in one run, not
absolute times across runs (this is a shared machine).
"""

from __future__ import annotations

import importlib
from pathlib import Path

from ..errors import GlvolError

SUITES = ("render", "iso", "iso-dvr", "effects", "accuracy", "ess", "first", "farm", "memory", "startup", "edits",
          "bricks", "tf2d", "volumes", "farm-sortlast", "error")


# Suites that run others after themselves: bench farm ends with the sort-last tables.
FOLLOWED_BY = {"farm": ("farm-sortlast",)}


def run(suite: str, *, out: Path, backend: str = "egl", quick: bool = False) -> int:
    if suite not in SUITES:
        raise GlvolError(f"glvol bench: unknown suite {suite!r}; expected one of {', '.join(SUITES)}")
    out.mkdir(parents=True, exist_ok=True)
    for name in (suite, *FOLLOWED_BY.get(suite, ())):
        module = importlib.import_module(f".{name.replace('-', '_')}", __name__)
        module.run(out=out, backend=backend, quick=quick)
    return 0
