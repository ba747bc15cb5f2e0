"""Progress bars for long work (animations, light volumes, uploads, benchmarks).

``progress(iterable, total=..., desc=...)`` iterates ``iterable`` and shows a
tqdm bar on stderr when stderr is a terminal and tqdm (the ``progress``
extra) is installed; otherwise it is a plain iteration that prints nothing,
so logs, pipes and tests stay clean.  ``enabled=True`` forces the bar (with
``file=`` where it goes), ``enabled=False`` silences it.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

T = TypeVar("T")


def _tqdm() -> Any:
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm


def progress(
    iterable: Iterable[T],
    *,
    total: int | None = None,
    desc: str | None = None,
    unit: str = "it",
    enabled: bool | None = None,
    file: IO[str] | None = None,
) -> Iterator[T]:
    """Iterate ``iterable``, with a bar where that helps (see the module docstring)."""
    stream = sys.stderr if file is None else file
    if enabled is None:
        enabled = bool(getattr(stream, "isatty", lambda: False)())
    tqdm = _tqdm() if enabled else None
    if tqdm is None:
        yield from iterable
        return
    bar = tqdm(iterable, total=total, desc=desc, unit=unit, file=stream, leave=False, dynamic_ncols=True)
    try:
        yield from bar
    finally:
        bar.close()
