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


def read_nifti(path: Path) -> Volume:
    """Read a NIfTI file; the affine is nibabel's best one (sform, else qform), RAS+ in mm.

    The data keep the file's dtype unless the header asks for scaling (``scl_slope``), in
    which case nibabel returns the scaled floats.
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
    check_memory(path, shape, max(dtype.itemsize, 8) if scaled else dtype.itemsize)
    with reader_errors(path, "NIfTI", invalid=invalid):
        data = np.asanyarray(proxy)
    return make_volume(path, take_axes(data, axes).T, affine)
