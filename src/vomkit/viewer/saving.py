"""Where "save PNG" and "save scene" write: one output folder fixed at launch.

The browser names a file, never a folder: :func:`check_name` accepts letters, digits and
``-_.`` with the right suffix, and nothing else (no separator, no ``..``, no leading dot,
no absolute path). :class:`OutputFolder` also refuses a name that is a link (it could point
out of the folder) and a name of an existing file that this viewer did not write, so a page
can neither escape the folder nor overwrite what was there before.
"""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path

from ..errors import VomkitError

_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
MAX_NAME = 128


def check_name(name, suffix: str) -> str:
    """``name`` if it is a plain file name ending in ``suffix`` (``.png``, ``.json``);
    VomkitError (one line) otherwise."""
    if not isinstance(name, str):
        raise VomkitError(f"the file name must be text, got {type(name).__name__}")
    if not name.lower().endswith(suffix) or len(name) <= len(suffix):
        raise VomkitError(f"{name!r}: the file name must end in {suffix}")
    if len(name) > MAX_NAME or not _NAME.fullmatch(name) or ".." in name:
        raise VomkitError(
            f"{name!r}: give a file name only (letters, digits, - _ .), not a folder or path"
        )
    return name


class OutputFolder:
    """The folder saved files go to, and the names this viewer wrote there."""

    def __init__(self, folder: str | os.PathLike):
        path = Path(folder).expanduser()
        if not path.is_dir():
            raise VomkitError(f"--output-dir {path}: not a folder")
        self.path = path.resolve()
        self._written: set[str] = set()
        self._lock = threading.Lock()

    def target(self, name, suffix: str) -> Path:
        """The path to write the file ``name`` to. VomkitError (one line) when the name is
        not a plain file name, is a link, or is an existing file this viewer did not write."""
        name = check_name(name, suffix)
        path = self.path / name
        if path.is_symlink():
            raise VomkitError(f"{name}: is a link in the output folder; it is never written")
        with self._lock:
            ours = name in self._written
        if os.path.lexists(path) and not ours:
            raise VomkitError(f"{name}: already exists in the output folder; choose a new name")
        if path.parent != self.path:
            raise VomkitError(f"{name}: not in the output folder")
        return path

    def wrote(self, path: Path) -> None:
        """Record that ``path`` (from :meth:`target`) was written by this viewer."""
        with self._lock:
            self._written.add(path.name)
