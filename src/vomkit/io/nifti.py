"""NIfTI-1/-2 (``.nii``, ``.nii.gz``) through nibabel.

nibabel reports the header problems it repairs (``sizeof_hdr should be 348``, ``qform_code
99 not valid; setting to 0``) on its own logger, printed to stderr. While vomkit reads a
file those reports are collected instead (:func:`_nibabel_reports`): a file that loads
brings them as one :class:`~vomkit.errors.VomkitWarning` naming it; a file that fails is
one LoadError line, as every other.

:func:`read_nifti` reads the whole volume; :func:`open_nifti` reads the header only and gives
a store of windows (``.nii``: a memory map of the file) or, for ``.nii.gz``, a source of z
slabs inflated one after another (NIfTI stores voxels x fastest, z slowest).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import numpy as np

from ..errors import LoadError, VomkitWarning
from ..lazy import LazyVolume
from ..volume import Volume
from ._common import (
    check_memory,
    check_voxel_type,
    make_volume,
    reader_errors,
    take_axes,
    volume_axes,
)
from ._mapped import MappedStore
from ._stream import Inflater, SlabSource, native, stream_source, window_volume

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


def open_nifti(path: Path, *, downsample: int = 1) -> LazyVolume | SlabSource:
    """The volume of a NIfTI file, read by windows: nothing but the header is read here.

    A ``.nii`` is a :class:`~vomkit.io._mapped.MappedStore` over a memory map of the file;
    a ``.nii.gz`` a :class:`~vomkit.io._stream.StreamSource` of z slabs. Values are those of
    :func:`read_nifti`: the file's dtype, or with ``scl_slope``/``scl_inter`` the floats
    nibabel's scaling gives (float32 for a float32 slope and 8- or 16-bit data, float64
    where float32 would overflow), applied window by window.
    """
    import nibabel as nib
    from nibabel.filebasedimages import ImageFileError
    from nibabel.spatialimages import HeaderDataError
    from nibabel.wrapstruct import WrapStructError

    invalid = (ImageFileError, HeaderDataError, WrapStructError)
    with reader_errors(path, "NIfTI", invalid=invalid):
        img = nib.load(path, mmap=False)  # the header only: the data stay in the file
        proxy = img.dataobj
        shape = tuple(int(n) for n in img.shape)
        file_dtype = np.dtype(proxy.dtype)
        affine = np.asarray(img.affine, dtype=np.float64)
        offset = int(proxy.offset)
        order = getattr(proxy, "order", "F")
    axes = volume_axes(path, shape)
    check_voxel_type(path, file_dtype)
    if order != "F":
        raise LoadError(path, f"unexpected NIfTI array order {order!r}")
    scaling = _Scaling(proxy.slope, proxy.inter)
    nx, ny, nz = (shape[a] for a in axes)
    dtype = scaling.dtype(file_dtype)
    if not path.name.lower().endswith(".gz"):
        store = MappedStore(
            path, file_dtype, offset, shape, axes=axes, convert=scaling.apply, dtype=dtype,
            format_name="NIfTI",
        )  # fmt: skip
        store.check_size()
        return window_volume(path, store, affine, downsample)

    @contextmanager
    def open_stream():
        with reader_errors(path, "NIfTI"):
            fh = open(path, "rb")  # noqa: SIM115 - closed below, around the consumer's reads
        with fh:
            stream = Inflater(
                fh, "gzip", path=path, limit=offset + nx * ny * nz * file_dtype.itemsize
            )
            skip = offset
            while skip:
                part = stream.read(min(skip, 1 << 20))
                if not part:
                    raise LoadError(path, "the gzip stream ends before the NIfTI data start")
                skip -= len(part)
            yield stream

    return stream_source(
        path, (nz, ny, nx), file_dtype, affine, open_stream, downsample,
        convert=lambda raw: native(scaling.apply(raw)), dtype=dtype,
    )  # fmt: skip


class _Scaling:
    """``scl_slope`` and ``scl_inter`` applied as nibabel's ``ArrayProxy`` applies them."""

    def __init__(self, slope: object, inter: object) -> None:
        self.slope, self.inter = slope, inter

    def apply(self, raw: np.ndarray) -> np.ndarray:
        from nibabel.volumeutils import apply_read_scaling

        # As ArrayProxy._get_scaled: the factors in their own type, then nibabel's upcast.
        slope, inter = np.asanyarray(self.slope), np.asanyarray(self.inter)
        if np.can_cast(inter, slope.dtype):
            inter = inter.astype(slope.dtype)
        return apply_read_scaling(raw, slope, inter)

    def dtype(self, file_dtype: np.dtype) -> np.dtype:
        probe = self.apply(np.zeros((1, 1, 1), dtype=file_dtype))
        out = np.dtype(probe.dtype)
        return np.dtype(np.uint8) if out == np.bool_ else out.newbyteorder("=")
