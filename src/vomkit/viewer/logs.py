"""What clients can make ``vomkit view`` write to its log: one short line at a time, a few a
second.

trame, wslink and aiohttp log what a client sends them (wslink copies each unexpected text
frame, up to the 4 MiB frame limit, into its message; trame logs a page's error reports as
they come) and a full traceback for each failed call or broken connection; with no logging
set up, Python prints each of those records on stderr. :class:`BoundedLog` is the handler
for those libraries' loggers instead: each record becomes one line of at most
:data:`MAX_LINE` characters (an exception is named, its traceback left out), and at most
:data:`BURST` lines are written at once, :data:`RATE` a second after that; the lines left
out are counted in the next line written. :func:`loop_errors` does the same for the errors
of the server's event loop (a refused ``accept()`` when file handles run out, for one).
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from typing import Any, TextIO

#: The longest line a log record becomes (characters).
MAX_LINE = 300
#: Lines written at once before the rate applies, and lines a second after that.
BURST = 20
RATE = 2.0
#: The loggers whose records clients can cause.
LIBRARY_LOGGERS = ("wslink", "trame", "trame_server", "trame_client", "trame_rca", "aiohttp")


def one_line(text: str, limit: int = MAX_LINE) -> str:
    """``text`` on one line (control characters as spaces), cut to ``limit`` characters."""
    flat = "".join(c if c.isprintable() else " " for c in text[: limit * 2]).strip()
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


class Budget:
    """A token bucket: :meth:`take` is True for ``burst`` calls at once, then ``rate`` a
    second; the refused calls are counted until the next allowed one."""

    def __init__(self, burst: int = BURST, rate: float = RATE, clock=time.monotonic):
        self.burst, self.rate, self.clock = burst, rate, clock
        self._tokens = float(burst)
        self._at = clock()
        self._lock = threading.Lock()
        self.dropped = 0

    def take(self) -> tuple[bool, int]:
        """(allowed, calls refused since the last allowed one)."""
        with self._lock:
            now = self.clock()
            self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate)
            self._at = now
            if self._tokens < 1.0:
                self.dropped += 1
                return False, 0
            self._tokens -= 1.0
            dropped, self.dropped = self.dropped, 0
            return True, dropped


class BoundedLog(logging.Handler):
    """Writes each record as one short line to ``stream``, within a :class:`Budget`."""

    def __init__(self, stream: TextIO | None = None, budget: Budget | None = None):
        super().__init__(logging.WARNING)
        self.stream = stream
        self.budget = budget or Budget()

    def line(self, record: logging.LogRecord) -> str:
        try:
            text = record.getMessage()
        except Exception:  # noqa: BLE001 - a malformed record still says where it came from
            text = str(record.msg)
        text = text.split("\n", 1)[0]
        if record.exc_info and record.exc_info[1] is not None:
            e = record.exc_info[1]
            text = f"{text}: {e.__class__.__name__}: {str(e).split(chr(10), 1)[0]}"
        return one_line(f"{record.name}: {record.levelname.lower()}: {text}")

    def emit(self, record: logging.LogRecord) -> None:
        ok, dropped = self.budget.take()
        if not ok:
            return
        try:
            stream = self.stream or sys.stderr
            if dropped:
                stream.write(f"vomkit view: {dropped} log lines left out\n")
            stream.write(self.line(record) + "\n")
            stream.flush()
        except Exception:  # noqa: BLE001 - logging must never fail the server
            pass


_HANDLER: BoundedLog | None = None


def bound_logs(stream: TextIO | None = None) -> BoundedLog:
    """Route the records of :data:`LIBRARY_LOGGERS` (warnings and above) through one
    :class:`BoundedLog` on ``stream`` (stderr), in place of Python's default output; the
    same handler on every call, so that all viewers of a process share its budget."""
    global _HANDLER
    if _HANDLER is None:
        _HANDLER = BoundedLog(stream)
    elif stream is not None:
        _HANDLER.stream = stream
    for name in LIBRARY_LOGGERS:
        logger = logging.getLogger(name)
        if _HANDLER not in logger.handlers:
            logger.addHandler(_HANDLER)
        logger.propagate = False
        if logger.level == logging.NOTSET or logger.level < logging.WARNING:
            logger.setLevel(logging.WARNING)
    return _HANDLER


def loop_errors(handler: BoundedLog):
    """An event loop exception handler writing one line per error through ``handler``."""

    def on_error(_loop, context: dict[str, Any]) -> None:
        e = context.get("exception")
        text = str(context.get("message") or "event loop error")
        record = logging.LogRecord("asyncio", logging.ERROR, "", 0, text, None, None)
        if e is not None:
            record.exc_info = (type(e), e, None)
        handler.handle(record)

    return on_error
