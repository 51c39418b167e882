"""NIfTI-1/-2 (``.nii``, ``.nii.gz``) through nibabel.

nibabel reports the header problems it repairs (``sizeof_hdr should be 348``, ``qform_code
99 not valid; setting to 0``) on its own logger, printed to stderr. While vomkit reads a
file those reports are collected instead (:func:`_nibabel_reports`): a file that loads
brings them as one :class:`~vomkit.errors.VomkitWarning` naming it; a file that fails is
one LoadError line, as every other.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import numpy as np

from ..errors import VomkitWarning
from ..volume import Volume
from ._common import (
    check_memory,
    check_voxel_type,
    make_volume,
    reader_errors,
    take_axes,
    volume_axes,
)

_reports: ContextVar[list[str] | None] = ContextVar("vomkit_nibabel_reports", default=None)


class _Collect(logging.Filter):
    """On nibabel's logger: a record logged while vomkit reads goes to its list, not stderr."""

    def filter(self, record: logging.LogRecord) -> bool:
        found = _reports.get()
        if found is None:
            return True
        found.append(" ".join(record.getMessage().split()))
        return False


_FILTER = _Collect()


@contextmanager
def _nibabel_reports() -> Iterator[list[str]]:
    """Collect what nibabel logs within the block (this thread and context only)."""
    from nibabel.imageglobals import logger

    if _FILTER not in logger.filters:
        logger.addFilter(_FILTER)
    found: list[str] = []
    token = _reports.set(found)
    try:
        yield found
    finally:
        _reports.reset(token)


def read_nifti(path: Path, *, downsample: int = 1) -> Volume:
    """Read a NIfTI file; the affine is nibabel's best one (sform, else qform), RAS+ in mm.

    The data keep the file's dtype unless the header asks for scaling (``scl_slope``), in
    which case nibabel returns the scaled floats. ``downsample``: every n-th voxel, read
    through nibabel's strided slicing (the full array is never in memory).
    """
    from nibabel.filebasedimages import ImageFileError
    from nibabel.spatialimages import HeaderDataError
    from nibabel.wrapstruct import WrapStructError

    invalid = (ImageFileError, HeaderDataError, WrapStructError)
    with _nibabel_reports() as reports:
        volume = _read(path, downsample, invalid)
    if reports:
        warnings.warn(
            f"{path}: nibabel repaired the header: {'; '.join(dict.fromkeys(reports))}",
            VomkitWarning,
            stacklevel=3,
        )
    return volume


def _read(path: Path, downsample: int, invalid: tuple) -> Volume:
    import nibabel as nib

    with reader_errors(path, "NIfTI", invalid=invalid):
        # mmap=False: read into memory, so the Volume never aliases (or locks) the file.
        img = nib.load(path, mmap=False)
        shape = tuple(int(n) for n in img.shape)
        dtype = np.dtype(img.get_data_dtype())
        affine = np.asarray(img.affine, dtype=np.float64)
        proxy = img.dataobj
        scaled = getattr(proxy, "slope", 1.0) != 1.0 or getattr(proxy, "inter", 0.0) != 0.0

    axes = volume_axes(path, shape)
    check_voxel_type(path, dtype)
    # Scaled data come back as floats, at most 8 bytes a voxel.
    itemsize = max(dtype.itemsize, 8) if scaled else dtype.itemsize
    check_memory(path, [shape[a] for a in axes], itemsize, downsample=downsample)
    with reader_errors(path, "NIfTI", invalid=invalid):
        if downsample > 1:
            step = slice(None, None, downsample)
            data = np.asanyarray(proxy[tuple(step if a in axes else 0 for a in range(len(shape)))])
        else:
            data = take_axes(np.asanyarray(proxy), axes)
    return make_volume(path, data.T, affine, downsample=downsample, strided=True)
