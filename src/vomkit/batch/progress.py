"""The progress of a batch or a movie: a tqdm bar (terminal or notebook) of items done, the
failed ones, and the rate per second (:func:`vomkit.progress.progress_bar`)."""

from __future__ import annotations

from typing import TextIO

from ..progress import progress_bar


class Progress:
    """``update(ok=True)`` per finished item.

    ``enabled``: True draws the bar, False never (``--quiet``), None only where it is seen
    (stderr a terminal, or a Jupyter notebook).
    """

    def __init__(
        self, total: int, unit: str, *, enabled: bool | None = True, stream: TextIO | None = None
    ) -> None:
        self.failed = 0
        self.done = 0
        self._total, self._unit = total, unit
        self._enabled, self._stream = enabled, stream
        self._bar = None

    def _open(self):
        # Drawn at the first finished item, so a run that fails before it prints one line.
        return progress_bar(
            self._total, unit=self._unit, enabled=self._enabled, stream=self._stream
        )

    def update(self, n: int = 1, *, ok: bool = True) -> None:
        self.done += n
        if not ok:
            self.failed += n
        if self._bar is None:
            self._bar = self._open()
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
