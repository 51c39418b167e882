"""The data files a header names (detached NRRD, MetaImage), and where they may be.

A header read from the local disk may name any file the user can read: it is the user's
own. A header fetched by URL is another's: the data files it names must sit beside it, in
the folder its copy was fetched into, named by a plain file name (no folder, no ``..``, no
absolute path, nothing hidden). :mod:`.remote` checks the names before it downloads them,
and every reader opens a data file through :func:`data_file`, which checks the same rule
again while a fetched copy is read (:func:`confined`): what is checked is what is opened.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

from ..errors import LoadError

# Data files one header may name (a file per slice: far more slices than any scan has).
MAX_DATA_FILES = 65536

_beside: ContextVar[Path | None] = ContextVar("vomkit_data_files_beside", default=None)


@contextmanager
def confined(folder: Path) -> Iterator[None]:
    """Within the block, headers under ``folder`` (a fetched copy) may name only the files
    beside them."""
    token = _beside.set(Path(os.path.realpath(folder)))
    try:
        yield
    finally:
        _beside.reset(token)


def is_plain_name(name: str) -> bool:
    """A file name alone: no folder part, not absolute, not hidden, not ``.`` or ``..``."""
    return (
        bool(name)
        and "/" not in name
        and "\\" not in name
        and not name.startswith(".")
        and "\x00" not in name
        and not (len(name) > 1 and name[1] == ":")  # a Windows drive
    )


def refuse_unless_beside(header: Path | str, name: str) -> None:
    """A LoadError naming ``header`` unless ``name`` is a plain file name."""
    if not is_plain_name(name):
        raise LoadError(
            header,
            f"the data file {name!r} is not beside the header (a header read from a URL may "
            "name only files in its own folder)",
        )


def data_file(header: Path, name: str) -> Path:
    """The path of the data file ``name`` that ``header`` names: relative names are read
    against the header's folder. While a fetched copy is read (:func:`confined`), ``name``
    must be a plain file name and the file must lie in the header's folder."""
    path = Path(name)
    if not path.is_absolute():
        path = header.parent / path
    root = _beside.get()
    if root is None:
        return path
    refuse_unless_beside(header, name)
    folder = Path(os.path.realpath(header.parent))
    inside = folder == root or root in folder.parents
    if not inside or Path(os.path.realpath(path)).parent != folder:  # e.g. through a link
        raise LoadError(header, f"the data file {name!r} leads out of the header's folder")
    return path


def count_in_range(path: Path | str, first: int, last: int, step: int) -> range:
    """The indices ``first, first + step, ..., last`` of a file name format (NRRD, MetaImage),
    at most :data:`MAX_DATA_FILES` of them."""
    if step == 0:
        raise LoadError(path, "a data file name format with a step of 0")
    indices = range(first, last + (1 if step > 0 else -1), step)
    if len(indices) > MAX_DATA_FILES:
        raise LoadError(
            path,
            f"the header names {len(indices):,} data files, more than {MAX_DATA_FILES:,}",
        )
    return indices
