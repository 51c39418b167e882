"""Steps every reader shares: a memory guard, error translation, and array -> Volume.

Readers hand arrays over indexed ``(z, y, x)``; file libraries (nibabel, pynrrd) index their
arrays ``(x, y, z)``, so the readers transpose (``.T``) before calling :func:`make_volume`.
"""

from __future__ import annotations

import gzip
import math
import os
import warnings
import zlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import LoadError, VomkitError
from ..volume import Volume


def one_line(exc: BaseException) -> str:
    """An exception's message on one line (library messages sometimes span several)."""
    return " ".join(str(exc).split()) or type(exc).__name__


@contextmanager
def reader_errors(
    path: Path, format_name: str, invalid: tuple[type[BaseException], ...] = ()
) -> Iterator[None]:
    """Re-raise what a file library throws while reading ``path`` as a one-line LoadError.

    ``invalid`` lists the library's own "this is not a valid file" exceptions (nibabel's
    ImageFileError, pynrrd's NRRDError). Wrap only library calls: a ValueError from our own
    code is a bug and should not be dressed up as a bad file.
    """
    try:
        with warnings.catch_warnings():
            # numpy's "invalid value encountered in cast" from a header like `sizes: nan`:
            # a bad file, not a warning to print and then crash on.
            warnings.simplefilter("error", RuntimeWarning)
            yield
    except LoadError:
        raise
    except PermissionError:
        raise LoadError(path, "permission denied") from None
    except (FileNotFoundError, NotADirectoryError) as exc:
        missing = exc.filename
        if missing is None or Path(missing) == path:
            raise LoadError(path, "no such file") from None
        raise LoadError(path, f"its data file {missing} does not exist") from None
    except (EOFError, zlib.error, gzip.BadGzipFile) as exc:
        problem = f"the {format_name} file is truncated or corrupt ({one_line(exc)})"
        raise LoadError(path, problem) from None
    except MemoryError:
        raise LoadError(path, "not enough memory to load the volume") from None
    except (*invalid, OSError, ValueError, RuntimeWarning) as exc:
        raise LoadError(path, f"not a readable {format_name} file: {one_line(exc)}") from None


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
    if not limits:
        try:
            limits.append(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))
        except (AttributeError, ValueError, OSError):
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
    return min(limits) if limits else None


def _megabytes(nbytes: int) -> str:
    return f"{nbytes / 2**20:,.0f} MiB"


def check_memory(path: Path, shape: Sequence[int], itemsize: int) -> None:
    """Refuse, from the header alone, a volume that would not fit in the available memory."""
    nbytes = math.prod(int(n) for n in shape) * int(itemsize)
    available = available_memory()
    if available is not None and nbytes > available:
        size = " x ".join(str(int(n)) for n in shape)
        raise LoadError(
            path,
            f"the volume ({size} voxels, {_megabytes(nbytes)}) does not fit in the "
            f"{_megabytes(available)} of memory available",
        )


def check_voxel_type(path: Path, dtype: np.dtype) -> None:
    """Refuse voxel types a Volume cannot hold (complex, RGB records, strings, objects)."""
    if dtype.kind not in "biuf":
        raise LoadError(path, f"unsupported voxel type {dtype} (expected integers or floats)")


def volume_axes(
    path: Path, shape: Sequence[int], spatial: Sequence[int] | None = None
) -> tuple[int, int, int]:
    """The three axes of a file's array (x first) that make up the volume.

    ``spatial`` lists the axes the header calls spatial (default: the first three). Beyond
    three axes, singleton non-spatial axes are dropped (NIfTI's ``(x, y, z, 1)``), then
    trailing singletons; anything still not 3-D is refused.
    """
    axes = list(range(len(shape)))
    spatial = axes[:3] if spatial is None else list(spatial)
    if len(axes) > 3:
        axes = [a for a in axes if a in spatial or shape[a] != 1]
    while len(axes) > 3 and shape[axes[-1]] == 1:
        axes.pop()
    if len(axes) != 3:
        size = " x ".join(str(int(n)) for n in shape)
        raise LoadError(
            path, f"expected a 3-D volume, got {len(shape)}-D data of size {size} (x first)"
        )
    return axes[0], axes[1], axes[2]


def take_axes(data: np.ndarray, axes: Sequence[int]) -> np.ndarray:
    """A view of ``data`` keeping ``axes`` (the others have length 1 and are indexed away)."""
    index = tuple(slice(None) if a in axes else 0 for a in range(data.ndim))
    return data[index]


def make_volume(path: Path, data_zyx: np.ndarray, affine: np.ndarray) -> Volume:
    """A Volume from a ``(z, y, x)`` array in the file's own dtype, with problems as LoadErrors."""
    data = np.asarray(data_zyx)
    check_voxel_type(path, data.dtype)
    if data.dtype == np.bool_:
        data = data.view(np.uint8)
    if not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    data = np.ascontiguousarray(data)
    source = str(path)
    try:
        return Volume(data=data, affine=affine, source=source)
    except VomkitError as exc:
        problem = str(exc).removeprefix(f"{source}: ")
        raise LoadError(path, problem) from None
