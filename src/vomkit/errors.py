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
