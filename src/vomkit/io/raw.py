"""Raw voxel files: no header, so the shape, voxel type and spacing are given explicitly.

The file holds ``x * y * z`` voxels, x fastest (the order of NRRD, NIfTI and MetaImage data
and of most scanners' raw exports), after ``offset`` bytes of header to skip.
"""

from __future__ import annotations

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
    reader_errors,
)
from ._mapped import MappedStore
from ._stream import window_volume

SUFFIXES = (".raw",)


def read_raw(
    path: Path,
    *,
    shape: Sequence[int] | None = None,
    dtype: str | np.dtype | None = None,
    endian: str = "little",
    spacing: Sequence[float] | None = None,
    offset: int = 0,
    downsample: int = 1,
) -> Volume:
    """Read a raw file of ``shape`` = (x, y, z) voxels of ``dtype``.

    Args:
        shape: voxels along x, y, z (required).
        dtype: a numpy type name such as ``"uint16"``, ``"int16"``, ``"float32"`` (required).
        endian: ``"little"`` or ``"big"`` byte order of multi-byte voxels.
        spacing: (x, y, z) voxel size in mm (default 1 mm); the affine is ``diag(spacing)``.
        offset: bytes to skip at the start of the file (a header).
        downsample: keep every n-th voxel, copied out of a memory map of the file.

    Raises:
        LoadError: an option is missing or malformed, or the file size is not
            ``offset + x * y * z * itemsize``.
    """
    (nx, ny, nz), voxel, affine = _layout(path, shape, dtype, endian, spacing, offset)
    offset = int(offset)
    check_memory(path, (nx, ny, nz), voxel.itemsize, downsample=downsample)
    with reader_errors(path, "raw"):
        if downsample > 1:
            mapped = np.memmap(path, dtype=voxel, mode="r", offset=offset, shape=(nz, ny, nx))
            data = np.array(mapped[::downsample, ::downsample, ::downsample])
            del mapped
        else:
            data = np.fromfile(path, dtype=voxel, count=nx * ny * nz, offset=offset)
            data = data.reshape(nz, ny, nx)
    return make_volume(path, data, affine, downsample=downsample, strided=True)


def _layout(
    path: Path,
    shape: Sequence[int] | None,
    dtype: str | np.dtype | None,
    endian: str,
    spacing: Sequence[float] | None,
    offset: int,
) -> tuple[tuple[int, int, int], np.dtype, np.ndarray]:
    """``((nx, ny, nz), voxel type with its byte order, affine)``, checked against the file."""
    if shape is None or dtype is None:
        raise LoadError(path, "a raw file needs --shape X,Y,Z and --dtype (e.g. uint16)")
    try:
        nx, ny, nz = (int(n) for n in shape)
    except (TypeError, ValueError):
        raise LoadError(path, f"raw shape must be three integers X,Y,Z, got {shape}") from None
    if min(nx, ny, nz) < 1:
        raise LoadError(path, f"raw shape must be positive, got {(nx, ny, nz)}")
    try:
        voxel = np.dtype(dtype)
    except TypeError:
        raise LoadError(
            path, f"unknown voxel type {dtype!r} (e.g. uint8, int16, float32)"
        ) from None
    check_voxel_type(path, voxel)
    if endian not in ("little", "big"):
        raise LoadError(path, f"endian must be 'little' or 'big', got {endian!r}")
    voxel = voxel.newbyteorder("<" if endian == "little" else ">")
    sx, sy, sz = (1.0, 1.0, 1.0) if spacing is None else (float(v) for v in spacing)
    if not (np.isfinite([sx, sy, sz]).all() and min(sx, sy, sz) > 0):
        raise LoadError(path, f"voxel spacing must be positive, got {tuple(spacing or ())}")
    offset = int(offset)
    if offset < 0:
        raise LoadError(path, f"offset must be >= 0 bytes, got {offset}")

    expected = offset + nx * ny * nz * voxel.itemsize
    with reader_errors(path, "raw"):
        size = path.stat().st_size
    if size != expected:
        raise LoadError(
            path,
            f"the file has {size:,} bytes but {nx}x{ny}x{nz} {voxel.name} voxels after "
            f"{offset} header bytes need {expected:,}",
        )
    return (nx, ny, nz), voxel, np.diag([sx, sy, sz, 1.0])


def open_raw(
    path: Path,
    *,
    shape: Sequence[int] | None = None,
    dtype: str | np.dtype | None = None,
    endian: str = "little",
    spacing: Sequence[float] | None = None,
    offset: int = 0,
    downsample: int = 1,
) -> LazyVolume:
    """The raw file of :func:`read_raw` (the same options and checks) as a store of windows
    over a memory map of the file: nothing is read here."""
    sizes, voxel, affine = _layout(path, shape, dtype, endian, spacing, offset)
    store = MappedStore(path, voxel, int(offset), sizes, format_name="raw")
    return window_volume(path, store, affine, downsample)
