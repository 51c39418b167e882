"""Errors a user can act on.

Every problem with user input (a file, a parameter, a preset name) is raised as a
:class:`VomkitError` whose message is one line that names the thing and the problem. The CLI
prints that line and exits non-zero; it never shows a traceback for these.
"""

from __future__ import annotations


class VomkitError(Exception):
    """A problem with the user's input, explained in one line."""


class LoadError(VomkitError):
    """A file could not be read as a volume or label map."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ParameterError(VomkitError, ValueError):
    """A parameter is out of range or malformed."""


class VomkitWarning(UserWarning):
    """Something the user should hear about that did not stop the work (one line).

    E.g. a DICOM series with uneven slice spacing, resampled onto a regular grid.
    """


def renamed(old: str, new: str, stacklevel: int = 2) -> None:
    """Warn that ``old``, a name of the previous release, is deprecated for ``new``.

    ``stacklevel`` counts from the caller of this function, as :func:`warnings.warn` does.
    """
    import warnings

    warnings.warn(f"{old} is deprecated; use {new}", DeprecationWarning, stacklevel=stacklevel + 1)


def rename_keywords(kw: dict, names: dict[str, str], where: str, stacklevel: int = 2) -> None:
    """Move each old keyword in ``kw`` (``names``: old -> new) to its new name, with the
    warning of :func:`renamed`; both names given is a :class:`ParameterError`."""
    for old, new in names.items():
        if old in kw:
            renamed(f"{where}({old}=...)", f"{new}=...", stacklevel + 1)
            if kw.get(new) is not None:
                raise ParameterError(f"{where}: give {new}= or {old}=, not both")
            kw[new] = kw.pop(old)
