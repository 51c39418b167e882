"""NIfTI-1/-2 (``.nii``, ``.nii.gz``) through nibabel."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..volume import Volume
from ._common import (
    check_memory,
    check_voxel_type,
    make_volume,
    reader_errors,
    take_axes,
    volume_axes,
)


def read_nifti(path: Path, *, downsample: int = 1) -> Volume:
    """Read a NIfTI file; the affine is nibabel's best one (sform, else qform), RAS+ in mm.

    The data keep the file's dtype unless the header asks for scaling (``scl_slope``), in
    which case nibabel returns the scaled floats. ``downsample``: every n-th voxel, read
    through nibabel's strided slicing (the full array is never in memory).
    """
    import nibabel as nib
    from nibabel.filebasedimages import ImageFileError
    from nibabel.spatialimages import HeaderDataError
    from nibabel.wrapstruct import WrapStructError

    invalid = (ImageFileError, HeaderDataError, WrapStructError)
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
