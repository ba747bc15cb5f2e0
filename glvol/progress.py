"""Progress bars for long work (animations, light volumes, uploads, benchmarks, reads).

``progress(iterable, total=..., desc=...)`` iterates ``iterable`` and shows a
tqdm bar on stderr when stderr is a terminal and tqdm (the ``progress``
extra) is installed; otherwise it is a plain iteration that prints nothing,
so logs, pipes and tests stay clean.  ``enabled=True`` forces the bar (with
``file=`` where it goes), ``enabled=False`` silences it.

``with reading():`` counts the chunks a lazy volume's readers decode
(:func:`count_read`, called by :mod:`glvol.stores`) while the block runs, with
a bar on the same terms once the block has run ``READ_DELAY_S`` (a render whose
reads end sooner prints nothing); ``glvol render`` renders inside one.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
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


# Seconds of reading before its bar is drawn: reads faster than this stay silent.
READ_DELAY_S = 0.5


class ReadCount:
    """The chunks read inside one :func:`reading` block (``count``), drawn as a bar when enabled."""

    def __init__(self, desc: str, enabled: bool | None, file: IO[str] | None, delay: float) -> None:
        stream = sys.stderr if file is None else file
        if enabled is None:
            enabled = bool(getattr(stream, "isatty", lambda: False)())
        tqdm = _tqdm() if enabled else None
        self.count = 0
        self.delay = delay
        self._bar = None if tqdm is None else tqdm(total=None, desc=desc, unit=" chunks", file=stream, leave=False,
                                                   delay=delay, dynamic_ncols=True)

    def add(self, n: int = 1) -> None:
        self.count += n
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        bar, self._bar = self._bar, None
        if bar is not None:
            if time.time() - bar.start_t >= self.delay:
                bar.refresh()  # the final count, drawn before the bar is cleared
            bar.close()


_reading: ContextVar[ReadCount | None] = ContextVar("glvol_reading", default=None)


@contextmanager
def reading(desc: str = "reading chunks", *, enabled: bool | None = None, file: IO[str] | None = None,
            delay: float = READ_DELAY_S) -> Iterator[ReadCount]:
    """Count (and show, see the module docstring) the chunks read inside the block."""
    count = ReadCount(desc, enabled, file, delay)
    token = _reading.set(count)
    try:
        yield count
    finally:
        _reading.reset(token)
        count.close()


def count_read(n: int = 1) -> None:
    """``n`` chunks were read: counted by the innermost :func:`reading` block, if any."""
    count = _reading.get()
    if count is not None:
        count.add(n)
