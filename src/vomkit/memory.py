"""The memory budget: how many bytes vomkit may hold of a volume, here and now.

One number serves twice: :mod:`vomkit.io`'s guard refuses, from the header alone, a scan that
:func:`vomkit.io.load` would hold whole beyond it, and a renderer of volumes read by windows
(:mod:`vomkit.lazy`) sizes its cache of bricks by it. The budget is, first found: the limit
given in the call (``memory_limit=`` of :func:`vomkit.io.load` or :func:`vomkit.open`, held
for the duration of a :func:`limit_memory` block), the ``VOMKIT_MEMORY_LIMIT`` environment
variable (``"8GB"``, ``"500MB"``, ``"2GiB"``, bytes), else half of the memory available now
(``MemAvailable`` of ``/proc/meminfo``, a container's cgroup limit, psutil where neither
answers): the other half is left to a file library's own copy while reading, the renderer's
frame buffers and everything else running.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

from .errors import ParameterError

ENV_VAR = "VOMKIT_MEMORY_LIMIT"
# Share of the available memory a volume may take when no limit is set.
DEFAULT_SHARE = 0.5

_UNITS = {"": 1, "b": 1, "k": 10**3, "m": 10**6, "g": 10**9, "t": 10**12}
_limit: ContextVar[int | None] = ContextVar("vomkit_memory_limit", default=None)


def parse_size(text: str | int | float, what: str = "memory limit") -> int:
    """Bytes from ``8GB``, ``500MB``, ``2GiB``, ``1.5g`` or a plain number of bytes."""
    if isinstance(text, int | float) and not isinstance(text, bool):
        value, unit, binary = float(text), "", False
    else:
        match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kmgt]?)(i?)b?\s*", str(text).lower())
        if match is None:
            raise ParameterError(f"{what} {text!r}: expected a size such as 8GB or 500MB")
        value, unit, binary = float(match[1]), match[2], bool(match[3])
    factor = 1024 ** "bkmgt".index(unit or "b") if binary else _UNITS[unit]
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(f"{what} {text!r}: must be a positive size")
    return int(value * factor)


def available_memory() -> int | None:
    """Bytes this process could still allocate, or None where the system does not say."""
    limits = []
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    limits.append(int(line.split()[1]) * 1024)
                    break
    except (OSError, ValueError, IndexError):
        pass
    # A container's cgroup (v2) limit can be far below what the host's /proc/meminfo shows.
    try:
        cgroup = Path("/sys/fs/cgroup")
        limit = (cgroup / "memory.max").read_text().strip()
        if limit != "max":
            used = int((cgroup / "memory.current").read_text())
            limits.append(max(int(limit) - used, 0))
    except (OSError, ValueError):
        pass
    if not limits:
        try:
            import psutil

            limits.append(int(psutil.virtual_memory().available))
        except ImportError:
            pass
    return min(limits) if limits else None


def memory_limit() -> tuple[int | None, str]:
    """(the budget in bytes, where it comes from) - None: no limit known."""
    given = _limit.get()
    if given is not None:
        return given, "memory_limit"
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return parse_size(env, ENV_VAR), ENV_VAR
    available = available_memory()
    if available is None:
        return None, ""
    return int(available * DEFAULT_SHARE), f"half of the {mebibytes(available)} available"


def memory_budget(limit: str | int | float | None = None) -> int | None:
    """The budget in bytes: ``limit`` (a size, see :func:`parse_size`) when given, else
    :func:`memory_limit`'s; None where no limit is set and the system does not say."""
    if limit is not None:
        return parse_size(limit, "memory_limit")
    return memory_limit()[0]


@contextmanager
def limit_memory(limit: str | int | float | None) -> Iterator[None]:
    """Within the block, ``limit`` (a size, see :func:`parse_size`) replaces the default."""
    token = _limit.set(None if limit is None else parse_size(limit, "memory_limit"))
    try:
        yield
    finally:
        _limit.reset(token)


def mebibytes(nbytes: int) -> str:
    return f"{nbytes / 2**20:,.0f} MiB"


__all__ = [
    "ENV_VAR",
    "available_memory",
    "limit_memory",
    "mebibytes",
    "memory_budget",
    "memory_limit",
    "parse_size",
]
