"""Steps every reader shares: the memory guard, error translation, downsampling, array -> Volume.

Readers hand arrays over indexed ``(z, y, x)``; file libraries (nibabel, pynrrd) index their
arrays ``(x, y, z)``, so the readers transpose (``.T``) before calling :func:`make_volume`.
"""

from __future__ import annotations

import gzip
import math
import warnings
import zlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .. import memory
from ..errors import LoadError, VomkitError, VomkitWarning
from ..volume import Volume
from ._memory import check_memory

__all__ = ["check_memory"]  # re-exported: every reader takes the guard from here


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
    except VomkitError:  # ours, e.g. a malformed VOMKIT_MEMORY_LIMIT: not the file's fault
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


def check_downsample(path: Path, factor: object) -> int:
    """The ``downsample`` reader option as an int >= 1, or a LoadError naming the file."""
    if isinstance(factor, bool) or not isinstance(factor, int | np.integer | str):
        raise LoadError(path, f"downsample must be a whole number >= 1, got {factor!r}")
    try:
        value = int(factor)
    except ValueError:
        raise LoadError(path, f"downsample must be a whole number >= 1, got {factor!r}") from None
    if value < 1:
        raise LoadError(path, f"downsample must be a whole number >= 1, got {value}")
    return value


def check_read_whole(path: Path, shape: Sequence[int], itemsize: int, downsample: int) -> None:
    """For readers that read the whole file before striding it: that read must fit too."""
    if downsample <= 1:
        return
    nbytes = math.prod(int(n) for n in shape) * int(itemsize)
    available = memory.available_memory()
    if available is not None and nbytes > available:
        raise LoadError(
            path,
            f"this format is read whole before downsampling: {memory.mebibytes(nbytes)}, "
            f"more than the {memory.mebibytes(available)} of memory available (convert it "
            "to NIfTI or crop it first)",
        )


def downsample_affine(affine: np.ndarray, factor: int) -> np.ndarray:
    """The affine of the grid that keeps every ``factor``-th voxel, starting at voxel 0."""
    out = np.array(affine, dtype=np.float64)
    out[:3, :3] *= factor
    return out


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


def make_volume(
    path: Path,
    data_zyx: np.ndarray,
    affine: np.ndarray,
    *,
    downsample: int = 1,
    strided: bool = False,
    geometry_assumed: str | None = None,
) -> Volume:
    """A Volume from a ``(z, y, x)`` array in the file's own dtype, with problems as LoadErrors.

    ``downsample``: keep every n-th voxel along each axis (``strided``: the reader already
    did, only the affine is left to scale). ``geometry_assumed``: see ``Volume``. NaN and
    infinite voxels are replaced (see :func:`replace_non_finite`).
    """
    data = np.asarray(data_zyx)
    check_voxel_type(path, data.dtype)
    if downsample > 1:
        if not strided:
            data = data[::downsample, ::downsample, ::downsample]
        affine = downsample_affine(affine, downsample)
    if data.dtype.kind == "f":
        data = replace_non_finite(path, data)
    if data.dtype == np.bool_:
        data = data.view(np.uint8)
    if not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    data = np.ascontiguousarray(data)
    source = str(path)
    try:
        return Volume(data=data, affine=affine, source=source, geometry_assumed=geometry_assumed)
    except VomkitError as exc:
        problem = str(exc).removeprefix(f"{source}: ")
        raise LoadError(path, problem) from None


def replace_non_finite(path: Path, data: np.ndarray) -> np.ndarray:
    """Float data with NaN and -inf set to the lowest finite value, +inf to the highest.

    The renderer needs finite samples; a NaN is most often "no measurement" (outside a
    reconstruction's field of view, a masked MR map), which the lowest value renders as
    empty space. A :class:`~vomkit.errors.VomkitWarning` says how many voxels changed;
    data without any finite value is a LoadError.
    """
    finite = np.isfinite(data)
    if finite.all():
        return data
    count = data.size - int(np.count_nonzero(finite))
    if count == data.size:
        raise LoadError(path, f"all {data.size:,} voxels are NaN or infinite: nothing to render")
    lo, hi = data[finite].min(), data[finite].max()
    fixed = np.nan_to_num(data, nan=lo, posinf=hi, neginf=lo)
    warnings.warn(
        f"{path}: {count:,} NaN or infinite voxel(s) of {data.size:,} replaced (NaN and -inf "
        f"by the lowest finite value {float(lo):g}, +inf by the highest {float(hi):g})",
        VomkitWarning,
        stacklevel=3,
    )
    return fixed
