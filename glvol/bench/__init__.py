"""Benchmarks: each suite prints a table and writes ``OUT/<suite>.csv``.

``glvol bench SUITE --out DIR``.  Compare ratios measured in one run, not
absolute times across runs (this is a shared machine).
"""

from __future__ import annotations

import importlib
from pathlib import Path

from ..errors import GlvolError

SUITES = ("render", "iso", "iso-dvr", "effects", "accuracy", "ess", "first", "farm", "memory", "startup", "edits",
          "bricks", "bricks-skipping", "tf2d", "volumes", "farm-sortlast", "error", "atlas")


# Suites that run others after themselves: bench farm ends with the sort-last tables.
FOLLOWED_BY = {"farm": ("farm-sortlast",)}


# Suites that write temporary files (``--scratch DIR``).
SCRATCH_SUITES = ("bricks",)


def run(suite: str, *, out: Path, backend: str = "egl", quick: bool = False, scratch: Path | None = None) -> int:
    if suite not in SUITES:
        raise GlvolError(f"glvol bench: unknown suite {suite!r}; expected one of {', '.join(SUITES)}")
    if scratch is not None and suite not in SCRATCH_SUITES:
        raise GlvolError(f"glvol bench {suite}: --scratch is only for {', '.join(SCRATCH_SUITES)}")
    if scratch is not None and not scratch.is_dir():
        raise GlvolError(f"glvol bench {suite}: --scratch {scratch}: not a folder")
    out.mkdir(parents=True, exist_ok=True)
    for name in (suite, *FOLLOWED_BY.get(suite, ())):
        module = importlib.import_module(f".{name.replace('-', '_')}", __name__)
        if name in SCRATCH_SUITES:
            module.run(out=out, backend=backend, quick=quick, scratch=scratch)
            continue
        module.run(out=out, backend=backend, quick=quick)
    return 0
