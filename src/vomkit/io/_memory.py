"""The memory guard: refuse, from the header alone, a volume too large to render here.

The estimate is of the volume *as rendered*: the voxel array in the type it is loaded as,
plus what the numba ray caster derives and keeps beside it, which is one byte a voxel (the
``uint8`` cell-occupancy grid of empty-space skipping, ``raycaster/skipping.py``); the block
grids on top of it are under 1% and are not counted. A label map loaded later adds its own
bytes and is checked by its own reader.

The limit is, first found: ``memory_limit=`` of :func:`vomkit.io.load`, the
``VOMKIT_MEMORY_LIMIT`` environment variable (``"8GB"``, ``"500MB"``, ``"2GiB"``, bytes), else
half of the memory available now (``MemAvailable`` of ``/proc/meminfo``, a container's cgroup
limit, psutil where neither answers): the other half is left to the file library's own copy
while reading, the renderer's frame buffers and everything else running.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

from ..errors import LoadError, ParameterError

ENV_VAR = "VOMKIT_MEMORY_LIMIT"
# Share of the available memory a volume may take when no limit is set.
DEFAULT_SHARE = 0.5
# Bytes a voxel that the ray caster keeps beside the data (the cell-occupancy grid).
RENDER_BYTES_PER_VOXEL = 1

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
    """(bytes a volume may take, where that limit comes from) - None: no limit known."""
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


def downsampled_shape(shape: Sequence[int], factor: int) -> tuple[int, ...]:
    """The size of each axis after keeping every ``factor``-th voxel (ceil division)."""
    return tuple(-(-int(n) // factor) for n in shape)


def rendered_bytes(shape: Sequence[int], itemsize: int) -> int:
    """The estimate of the module docstring: voxels x (bytes a voxel + what the renderer keeps)."""
    return math.prod(int(n) for n in shape) * (int(itemsize) + RENDER_BYTES_PER_VOXEL)


def check_memory(
    path: Path | str, shape: Sequence[int], itemsize: int, *, downsample: int = 1
) -> None:
    """Refuse a volume of ``shape`` (any axis order) whose rendered size passes the limit.

    ``downsample``: the factor the reader applies while reading (every ``downsample``-th
    voxel of each axis is kept), so that ``--downsample`` is a way out of this error.
    """
    limit, origin = memory_limit()
    if limit is None:
        return
    kept = downsampled_shape(shape, downsample)
    nbytes = rendered_bytes(kept, itemsize)
    if nbytes <= limit:
        return
    size = " x ".join(str(int(n)) for n in kept)
    factor = max(2, math.ceil((nbytes / limit) ** (1 / 3)) * downsample)
    smaller = rendered_bytes(downsampled_shape(shape, factor), itemsize)
    raise LoadError(
        path,
        f"the volume ({size} voxels) needs about {mebibytes(nbytes)} to render, over the "
        f"memory limit of {mebibytes(limit)} ({origin}); load it with --downsample {factor} "
        f"(downsample={factor}, about {mebibytes(smaller)}), crop it, or raise {ENV_VAR}",
    )
