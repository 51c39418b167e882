"""Progress bars for long loads and batch runs: tqdm's, in the terminal or in a notebook.

:func:`progress_bar` returns a ``tqdm.auto`` bar (a widget in a Jupyter notebook with
ipywidgets, text on stderr elsewhere) or, when nothing should be drawn, a :class:`NullBar`
with the same ``update`` / ``set_postfix`` / ``close``. What is drawn:

- ``enabled=True``: always;
- ``enabled=False``: never (``--quiet``);
- ``enabled=None`` (auto): only where someone watches (stderr is a terminal, or the code
  runs in a Jupyter kernel) and the job is long (``total >= min_total``), so pipes, logs and
  tests stay clean.
"""

from __future__ import annotations

import sys
import warnings
from typing import Any, TextIO


def in_notebook() -> bool:
    """Whether this code runs in a Jupyter kernel (IPython's ``IPKernelApp``)."""
    ipython = sys.modules.get("IPython")
    shell = getattr(ipython, "get_ipython", lambda: None)() if ipython else None
    return shell is not None and "IPKernelApp" in getattr(shell, "config", {})


def watched(stream: TextIO) -> bool:
    """Whether a bar drawn on ``stream`` is seen: a terminal, or a notebook's output."""
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty()) or in_notebook()


class NullBar:
    """A bar that draws nothing (counts only)."""

    def __init__(self, total: int) -> None:
        self.total, self.n = int(total), 0

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix(self, *args: Any, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self) -> NullBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(
    total: int,
    desc: str | None = None,
    *,
    unit: str = "it",
    enabled: bool | None = None,
    min_total: int = 1,
    stream: TextIO | None = None,
    leave: bool = True,
):
    """A tqdm bar of ``total`` steps (see the module's rules for when it is drawn), or a
    :class:`NullBar`. ``stream``: the terminal stream (default ``sys.stderr``); ``leave``:
    keep the finished bar (False: erase it)."""
    stream = sys.stderr if stream is None else stream
    if enabled is None:
        enabled = int(total) >= min_total and watched(stream)
    if not enabled or total <= 0:
        return NullBar(total)
    try:
        with warnings.catch_warnings():
            # tqdm.auto warns once when a notebook lacks ipywidgets; it then draws text.
            warnings.simplefilter("ignore")
            from tqdm.auto import tqdm
    except ImportError:
        return NullBar(total)
    options: dict[str, Any] = {"total": int(total), "desc": desc, "unit": unit, "leave": leave}
    if not in_notebook():
        options.update(file=stream, dynamic_ncols=True)
    return tqdm(**options)
