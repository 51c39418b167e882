"""The progress of a long load (a DICOM series file by file): a tqdm bar, erased when done.

Drawn only where someone watches (stderr is a terminal, or a Jupyter notebook) and the job
is long (``total >= min_total``), so pipes, logs and tests stay clean
(:func:`vomkit.progress.progress_bar`). Not thread-safe: advance it from one thread (the one
collecting the workers' results).
"""

from __future__ import annotations

from typing import TextIO

from ..progress import NullBar, progress_bar


class ProgressLine:
    """A bar of ``label: done/total`` on stderr (or in the notebook), erased when closed.

    Args:
        label: what is being done, e.g. ``"reading DICOM series"``.
        total: the number of steps.
        min_total: show nothing for jobs shorter than this.
        enabled: force on or off; None = only where it is seen (a terminal, a notebook).
        stream: where to draw on a terminal (default ``sys.stderr``).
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
        self._bar = progress_bar(
            self.total, label, unit="file", enabled=enabled, min_total=min_total,
            stream=stream, leave=False,
        )  # fmt: skip

    @property
    def enabled(self) -> bool:
        """Whether a bar is drawn."""
        return not isinstance(self._bar, NullBar)

    def advance(self, steps: int = 1) -> None:
        self.done += steps
        self._bar.update(steps)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> ProgressLine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
