"""A terminal progress bar (tqdm, when installed): done, failed, and the rate per second."""

from __future__ import annotations

import sys


class Progress:
    """``update(ok=True)`` per finished item; silent when ``enabled`` is False or tqdm is
    missing."""

    def __init__(self, total: int, unit: str, *, enabled: bool = True) -> None:
        self.failed = 0
        self.done = 0
        self._total, self._unit = total, unit
        self._enabled = enabled and total > 0
        self._bar = None

    def _open(self):
        # Drawn at the first finished item, so a run that fails before it prints one line.
        try:
            from tqdm import tqdm
        except ImportError:
            self._enabled = False
            return None
        bar = tqdm(total=self._total, unit=self._unit, file=sys.stderr, dynamic_ncols=True)
        return bar

    def update(self, n: int = 1, *, ok: bool = True) -> None:
        self.done += n
        if not ok:
            self.failed += n
        if self._bar is None and self._enabled:
            self._bar = self._open()
        if self._bar is not None:
            self._bar.update(n)
            if self.failed:
                self._bar.set_postfix(failed=self.failed, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
