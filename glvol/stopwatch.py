"""Start-up stage timings for ``glvol render --timings`` (stdlib only: imported by the CLI).

Stages, in seconds of wall time: ``import`` from the process's start (the
kernel's start time, 10 ms resolution) to the first timed stage --
interpreter, numpy, glvol; then each block timed with ``with stopwatch(name):``
and whatever the renderer adds to :attr:`Stopwatch.stages` (``features``,
``compile``, ``upload``, ``skipping``, ``frame``: glvol.renderer).  On
llvmpipe the shader is JIT-compiled at its first draw, so ``frame`` includes
that; ``frame again`` is the same render repeated.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator

# The order stages are printed in (others follow in the order they came).
ORDER = ("import", "scene load", "context", "features", "compile", "upload", "skipping", "frame", "frame again",
         "write")


def process_age() -> float | None:
    """Seconds since this process started (Linux ``/proc``), or None where unknown."""
    try:
        with open("/proc/self/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        start_ticks = int(fields[19])  # field 22, starttime, after the name's closing paren
        return time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


@contextlib.contextmanager
def timed(stages: dict[str, float] | None, name: str, sync: Callable[[], None] | None = None) -> Iterator[None]:
    """Add the block's wall time in seconds to ``stages[name]``; nothing when ``stages`` is None.

    ``sync`` runs before the clock stops (the renderer's ``ctx.finish``, so
    that GPU work the block queued counts).
    """
    if stages is None:
        yield
        return
    start = time.perf_counter()
    try:
        yield
    finally:
        if sync is not None:
            sync()
        stages[name] = stages.get(name, 0.0) + time.perf_counter() - start


class Stopwatch:
    """Accumulates named stage times; does nothing unless ``enabled``."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.stages: dict[str, float] = {}
        if enabled:
            age = process_age()
            if age is not None:
                self.stages["import"] = age

    def __call__(self, name: str) -> contextlib.AbstractContextManager[None]:
        return timed(self.stages if self.enabled else None, name)

    def table(self) -> str:
        names = [n for n in ORDER if n in self.stages] + [n for n in self.stages if n not in ORDER]
        total = sum(v for k, v in self.stages.items() if k != "frame again")
        lines = ["stage          seconds"] + [f"{n:<14} {self.stages[n]:7.3f}" for n in names]
        lines.append(f"{'total':<14} {total:7.3f}  (without frame again)")
        return "\n".join(lines)

    def report(self) -> None:
        if self.enabled:
            print(self.table(), file=sys.stderr)
