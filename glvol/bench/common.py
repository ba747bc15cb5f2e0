"""Shared benchmark helpers: timing on the GPU, tables, CSV."""

from __future__ import annotations

import csv
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


def time_frames(render: Callable[[], Any], ctx: Any, *, warmup: int = 1, repeats: int = 5) -> float:
    """Median wall time of ``render()`` in milliseconds, after ``ctx.finish()``."""
    for _ in range(warmup):
        render()
        ctx.finish()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        render()
        ctx.finish()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def time_interleaved(
    renders: dict[Any, Callable[[], Any]], ctx: Any, *, warmup: int = 1, repeats: int = 5
) -> dict[Any, float]:
    """Best wall time (ms) of each render, measured in interleaved rounds.

    On a shared machine the load changes from second to second; timing the
    variants in alternation and keeping each one's minimum compares them
    under the same conditions (the minimum is what the machine can do).
    """
    for _ in range(warmup):
        for render in renders.values():
            render()
        ctx.finish()
    best = {name: float("inf") for name in renders}
    for _ in range(repeats):
        for name, render in renders.items():
            start = time.perf_counter()
            render()
            ctx.finish()
            best[name] = min(best[name], (time.perf_counter() - start) * 1e3)
    return best


def write_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    if not rows:
        return
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0].keys()))
        writer.writeheader()
        writer.writerows(rows)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of ``rows`` (floats to 4 significant digits)."""
    if not rows:
        return ""
    keys = list(rows[0].keys())

    def fmt(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(keys) + " |", "|" + "|".join("---" for _ in keys) + "|"]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines)
