"""A one-line progress counter on stderr, for long loads on a terminal.

Shown only when stderr is a TTY and the job is long (``total >= min_total``), so pipes,
logs and tests stay clean; redrawn at most ten times a second. Not thread-safe: advance it
from one thread (the one collecting the workers' results).
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressLine:
    """``label: done/total`` redrawn in place on stderr, erased when closed.

    Args:
        label: what is being done, e.g. ``"reading DICOM series"``.
        total: the number of steps.
        min_total: show nothing for jobs shorter than this.
        enabled: force on or off; None = only when ``stream`` is a terminal.
        stream: where to draw (default ``sys.stderr``).
    """

    def __init__(
        self,
        label: str,
        total: int,
        *,
        min_total: int = 50,
        enabled: bool | None = None,
        stream: TextIO | None = None,
    ) -> None:
        self.label, self.total, self.done = label, int(total), 0
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty()) and self.total >= min_total
        self.enabled = enabled
        self._last = 0.0

    def advance(self, steps: int = 1) -> None:
        self.done += steps
        now = time.monotonic()
        if self.enabled and (now - self._last >= 0.1 or self.done >= self.total):
            self._last = now
            self.stream.write(f"\r{self.label}: {self.done}/{self.total}")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self.enabled = False

    def __enter__(self) -> ProgressLine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
