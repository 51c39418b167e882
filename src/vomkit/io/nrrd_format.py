"""NRRD (``.nrrd`` attached, ``.nhdr`` detached) through pynrrd.

This module is not called ``nrrd.py`` so that ``import nrrd`` always finds pynrrd.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..volume import Volume
from ._common import (
    check_memory,
    check_read_whole,
    make_volume,
    one_line,
    reader_errors,
    take_axes,
    volume_axes,
)

# Bytes per voxel for each NRRD type name (NRRD spec, "type:" field).
ITEMSIZE = {
    name: size
    for size, names in {
        1: "signed char, int8, int8_t, uchar, unsigned char, uint8, uint8_t",
        2: "short, short int, signed short, signed short int, int16, int16_t, "
        "ushort, unsigned short, unsigned short int, uint16, uint16_t",
        4: "int, signed int, int32, int32_t, uint, unsigned int, uint32, uint32_t, float",
        8: "longlong, long long, long long int, signed long long, signed long long int, "
        "int64, int64_t, ulonglong, unsigned long long, unsigned long long int, uint64, "
        "uint64_t, double",
    }.items()
    for name in names.split(", ")
}

# Sign of each world axis to turn an anatomical NRRD space into RAS+.
_TO_RAS = {
    "right-anterior-superior": (1.0, 1.0, 1.0),
    "ras": (1.0, 1.0, 1.0),
    "left-anterior-superior": (-1.0, 1.0, 1.0),
    "las": (-1.0, 1.0, 1.0),
    "left-posterior-superior": (-1.0, -1.0, 1.0),
    "lps": (-1.0, -1.0, 1.0),
}


def read_header(path: Path, fh) -> tuple[dict, tuple[int, ...]]:
    """The NRRD header of the open file ``fh`` and its ``sizes``, problems as LoadErrors."""
    import nrrd

    try:
        header = nrrd.read_header(fh)
    except StopIteration:  # pynrrd's way of saying the file ended inside the header
        raise LoadError(path, "the file ends inside the NRRD header (empty or truncated)") from None
    except (ValueError, TypeError, IndexError) as exc:  # a field pynrrd cannot parse
        raise LoadError(path, f"malformed NRRD header ({one_line(exc)})") from None
    for required in ("sizes", "type"):
        if required not in header:
            raise LoadError(path, f"the NRRD header has no '{required}' field")
    return header, tuple(int(n) for n in header["sizes"])


def read_nrrd(path: Path, *, downsample: int = 1) -> Volume:
    """Read an NRRD file, attached or detached (``data file:``), raw, gzip or bzip2 encoded.

    The affine comes from ``space directions`` and ``space origin`` converted to RAS+ (an LPS
    space flips the x and y rows); without them, ``spacings`` (default 1 mm) on the diagonal.
    ``downsample``: every n-th voxel (pynrrd reads the whole file first).
    """
    import nrrd

    with reader_errors(path, "NRRD", invalid=(nrrd.NRRDError,)), open(path, "rb") as fh:
        header, shape = read_header(path, fh)
        axes = volume_axes(path, shape, spatial_axes(header, len(shape)))
        itemsize = ITEMSIZE.get(str(header["type"]).strip().lower())
        if itemsize is None:
            raise LoadError(path, f"unsupported NRRD voxel type '{header['type']}'")
        check_memory(path, [shape[a] for a in axes], itemsize, downsample=downsample)
        check_read_whole(path, shape, itemsize, downsample)
        data = nrrd.read_data(header, fh, str(path), index_order="F")

    affine = nrrd_affine(path, header, axes)
    return make_volume(path, take_axes(data, axes).T, affine, downsample=downsample)


def spatial_axes(header: dict, ndim: int) -> list[int]:
    """Axes the header marks as spatial: a space direction, else a domain/space kind."""
    if "space directions" in header:
        directions = np.asarray(header["space directions"], dtype=np.float64)
        if directions.ndim == 2 and len(directions) == ndim:
            return [a for a in range(ndim) if np.isfinite(directions[a]).all()]
    kinds = header.get("kinds")
    if kinds is not None and len(kinds) == ndim:
        return [a for a in range(ndim) if str(kinds[a]).lower() in ("domain", "space")]
    return list(range(ndim))


def nrrd_affine(path: Path, header: dict, axes: tuple[int, int, int]) -> np.ndarray:
    affine = np.eye(4)
    if "space directions" in header:
        directions = np.asarray(header["space directions"], dtype=np.float64)
        try:
            columns = directions[list(axes)].T  # column a = world step along axis a
        except IndexError:
            columns = directions
        if columns.shape != (3, 3) or not np.isfinite(columns).all():
            raise LoadError(
                path, "the NRRD space directions of the volume axes are not three 3-D vectors"
            )
        origin = np.asarray(header.get("space origin", np.zeros(3)), dtype=np.float64)
        if origin.shape != (3,) or not np.isfinite(origin).all():
            raise LoadError(path, "the NRRD space origin is not a 3-D point")
        signs = np.asarray(_TO_RAS.get(str(header.get("space", "")).strip().lower(), (1, 1, 1)))
        affine[:3, :3] = signs[:, None] * columns
        affine[:3, 3] = signs * origin
        return affine + 0.0  # no -0.0 from the sign flips

    spacings = np.ones(3)
    if "spacings" in header:
        given = np.asarray(header["spacings"], dtype=np.float64)
        if given.shape == (len(header["sizes"]),):
            given = given[list(axes)]
            spacings = np.where(np.isfinite(given) & (given != 0), given, 1.0)
    affine[:3, :3] = np.diag(spacings)
    return affine
