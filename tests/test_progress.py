"""Progress bars (tqdm): drawn where someone watches, silent in pipes, logs and tests."""

from __future__ import annotations

import io

import pytest

from vomkit.batch.progress import Progress
from vomkit.io.progress import ProgressLine
from vomkit.progress import NullBar, in_notebook, progress_bar

pytest.importorskip("tqdm")


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_auto_draws_on_a_terminal_for_long_jobs_only():
    term = Terminal()
    with progress_bar(60, "reading", unit="file", min_total=50, stream=term) as bar:
        bar.update(60)
    assert "reading" in term.getvalue() and "60/60" in term.getvalue()
    short = Terminal()
    assert isinstance(progress_bar(10, "reading", min_total=50, stream=short), NullBar)
    assert short.getvalue() == ""


def test_auto_is_silent_in_a_pipe_and_forced_on_or_off():
    pipe = io.StringIO()  # not a terminal, not a notebook
    assert not in_notebook()
    assert isinstance(progress_bar(500, "x", stream=pipe), NullBar)
    bar = progress_bar(3, "x", enabled=True, stream=pipe)
    bar.update(3)
    bar.close()
    assert "3/3" in pipe.getvalue()
    assert isinstance(progress_bar(500, "x", enabled=False, stream=Terminal()), NullBar)


def test_the_load_bar_is_erased_when_closed():
    term = Terminal()
    with ProgressLine("reading DICOM", 3, enabled=True, stream=term) as line:
        for _ in range(3):
            line.advance()
    assert line.done == 3 and line.enabled
    text = term.getvalue()
    assert "reading DICOM" in text and "/3 " in text
    assert text.rstrip(" ").endswith("\r")  # leave=False: the last draw clears the line
    quiet = io.StringIO()
    with ProgressLine("reading", 300, stream=quiet) as line:
        line.advance()
    assert quiet.getvalue() == "" and not line.enabled


def test_the_batch_bar_counts_failures_and_opens_at_the_first_item():
    term = Terminal()
    with Progress(4, "case", enabled=None, stream=term) as bar:
        assert term.getvalue() == ""  # nothing before the first finished item
        bar.update(ok=True)
        bar.update(ok=False)
        bar.update(2)
    assert bar.done == 4 and bar.failed == 1
    assert "4/4" in term.getvalue() and "failed=1" in term.getvalue()
    pipe = io.StringIO()
    with Progress(4, "case", enabled=None, stream=pipe) as bar:
        bar.update(4)
    assert pipe.getvalue() == "" and bar.done == 4
