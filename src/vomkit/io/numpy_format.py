"""NumPy ``.npy`` arrays, indexed ``(z, y, x)``; pickled (object) arrays are refused."""

from __future__ import annotations

import tokenize
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..lazy import LazyVolume
from ..volume import Volume
from ._common import (
    check_memory,
    check_voxel_type,
    make_volume,
    one_line,
    reader_errors,
)
from ._mapped import MappedStore
from ._stream import window_volume


def read_npy(
    path: Path, *, spacing: Sequence[float] = (1.0, 1.0, 1.0), downsample: int = 1
) -> Volume:
    """Read a ``.npy`` array indexed ``(z, y, x)``; ``spacing`` is the (x, y, z) voxel size in mm.

    A ``.npy`` file has no geometry: the affine is ``diag(spacing)``, origin at voxel 0.
    ``downsample``: every n-th voxel, copied out of a memory map of the file.
    """
    shape, dtype, affine, _ = _header(path, spacing)
    check_memory(path, shape, dtype.itemsize, downsample=downsample)

    with reader_errors(path, "NumPy .npy"):
        if downsample > 1:
            mapped = np.load(path, mmap_mode="r", allow_pickle=False)
            data = np.array(mapped[::downsample, ::downsample, ::downsample])
            del mapped
        else:
            data = np.load(path, allow_pickle=False)
    return make_volume(path, data, affine, downsample=downsample, strided=True)


def _header(
    path: Path, spacing: Sequence[float]
) -> tuple[tuple[int, ...], np.dtype, np.ndarray, tuple[int, bool]]:
    """``(shape, dtype, affine, (data offset, Fortran order))`` from the ``.npy`` header."""
    sx, sy, sz = (float(v) for v in spacing)
    if not (np.isfinite([sx, sy, sz]).all() and min(sx, sy, sz) > 0):
        raise LoadError(path, f"voxel spacing must be positive, got {tuple(spacing)}")

    with reader_errors(path, "NumPy .npy"), open(path, "rb") as fh:
        version = np.lib.format.read_magic(fh)
        try:
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:  # version 3 only adds unicode field names, i.e. record arrays
                major, minor = version
                raise LoadError(path, f"unsupported .npy format version {major}.{minor}")
        except (SyntaxError, tokenize.TokenError, TypeError, KeyError) as exc:
            # numpy parses the header as a Python literal: corrupt bytes surface as these.
            raise LoadError(path, f"malformed .npy header ({one_line(exc)})") from None
        offset = fh.tell()
    if dtype.hasobject:
        raise LoadError(path, "the array holds Python objects (pickled data), which are not loaded")
    check_voxel_type(path, dtype)
    if len(shape) != 3:
        raise LoadError(path, f"expected a 3-D volume indexed (z, y, x), got shape {shape}")
    return tuple(int(n) for n in shape), dtype, np.diag([sx, sy, sz, 1.0]), (offset, fortran)


def open_npy(
    path: Path, *, spacing: Sequence[float] = (1.0, 1.0, 1.0), downsample: int = 1
) -> LazyVolume:
    """The ``.npy`` array of :func:`read_npy` as a store of windows over a memory map (the
    same checks; nothing but the header is read here)."""
    shape, dtype, affine, (offset, fortran) = _header(path, spacing)
    # A C-order (z, y, x) array is x fastest: the layout of the other formats' data.
    sizes, axes = (shape, (2, 1, 0)) if fortran else (shape[::-1], (0, 1, 2))
    store = MappedStore(path, dtype, offset, sizes, axes=axes, format_name=".npy")
    store.check_size()
    return window_volume(path, store, affine, downsample)
