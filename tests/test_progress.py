"""glvol.progress: a tqdm bar on terminals, nothing otherwise (issue 14, item 5)."""

from __future__ import annotations

import io as stdio

from glvol.progress import progress

from .helpers import require_module


def test_quiet_when_not_a_terminal(capsys):
    assert list(progress(range(5), total=5, desc="frames")) == [0, 1, 2, 3, 4]
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


def test_bar_when_asked():
    require_module("tqdm")
    sink = stdio.StringIO()
    assert list(progress(iter(range(3)), total=3, desc="frames", enabled=True, file=sink)) == [0, 1, 2]
    text = sink.getvalue()
    assert "frames" in text and "0/3" in text  # the bar is drawn (and cleared at the end: leave=False)


def test_terminal_detection():
    require_module("tqdm")

    class Tty(stdio.StringIO):
        def isatty(self) -> bool:
            return True

    sink = Tty()
    list(progress(range(2), total=2, file=sink))
    assert "0/2" in sink.getvalue()
