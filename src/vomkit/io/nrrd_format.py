"""NRRD (``.nrrd`` attached, ``.nhdr`` detached) through pynrrd.

:func:`read_nrrd` reads the whole volume; :func:`open_nrrd` reads the header only and gives a
store of windows (raw encoding: a memory map of the data) or, for gzip and bzip2, a source of
z slabs inflated one after another.

This module is not called ``nrrd.py`` so that ``import nrrd`` always finds pynrrd.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..lazy import LazyVolume, Level
from ..volume import Volume
from ._common import (
    check_memory,
    check_read_whole,
    check_voxel_type,
    downsample_affine,
    make_volume,
    one_line,
    reader_errors,
    take_axes,
    volume_axes,
)
from ._mapped import MappedStore
from ._stream import Inflater, SlabSource, StreamSource, StridedSlabs, native, strided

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


# numpy type of each NRRD type name (the NRRD spec's "type:" field, as pynrrd maps them).
_NUMPY = {
    name: np.dtype(kind)
    for kind, names in {
        "i1": "signed char, int8, int8_t",
        "u1": "uchar, unsigned char, uint8, uint8_t",
        "i2": "short, short int, signed short, signed short int, int16, int16_t",
        "u2": "ushort, unsigned short, unsigned short int, uint16, uint16_t",
        "i4": "int, signed int, int32, int32_t",
        "u4": "uint, unsigned int, uint32, uint32_t",
        "i8": "longlong, long long, long long int, signed long long, signed long long int, "
        "int64, int64_t",
        "u8": "ulonglong, unsigned long long, unsigned long long int, uint64, uint64_t",
        "f4": "float",
        "f8": "double",
    }.items()
    for name in names.split(", ")
}
_COMPRESSED = {"gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2"}


def open_nrrd(path: Path, *, downsample: int = 1) -> LazyVolume | SlabSource | None:
    """The volume of an NRRD file, read by windows: nothing but the header is read here.

    Raw encoding (attached or detached): a :class:`~vomkit.io._mapped.MappedStore` over
    the data; gzip or bzip2: a :class:`~vomkit.io._stream.StreamSource` of z slabs; values
    and geometry as :func:`read_nrrd`'s (big-endian data are swapped window by window).
    None for what only :func:`read_nrrd` reads (text encodings, and a compressed stream
    whose ``byte skip: -1`` puts the data at its unknown end).
    """
    with reader_errors(path, "NRRD"), open(path, "rb") as fh:
        header, shape = read_header(path, fh)
        header_end = fh.tell()
    axes = volume_axes(path, shape, spatial_axes(header, len(shape)))
    type_name = str(header["type"]).strip().lower()
    if type_name not in _NUMPY:
        raise LoadError(path, f"unsupported NRRD voxel type '{header['type']}'")
    encoding = str(header.get("encoding", "")).strip().lower()
    dtype = _NUMPY[type_name]
    if dtype.itemsize > 1:
        endian = str(header.get("endian", "")).strip().lower()
        if endian not in ("little", "big"):
            raise LoadError(path, f"the NRRD header gives no valid endian ({endian or 'none'})")
        dtype = dtype.newbyteorder("<" if endian == "little" else ">")
    check_voxel_type(path, dtype)
    affine = nrrd_affine(path, header, axes)
    line_skip = int(header.get("lineskip", header.get("line skip", 0)))
    byte_skip = int(header.get("byteskip", header.get("byte skip", 0)))
    data_name = header.get("datafile", header.get("data file"))
    data_path = path if data_name is None else Path(path.parent, str(data_name))
    start = header_end if data_name is None else 0
    if line_skip < 0 or byte_skip < -1:
        raise LoadError(path, f"invalid NRRD line skip {line_skip} or byte skip {byte_skip}")
    if line_skip:
        with reader_errors(data_path, "NRRD"), open(data_path, "rb") as fh:
            fh.seek(start)
            for _ in range(line_skip):
                fh.readline()
            start = fh.tell()
    nbytes = int(np.prod(shape)) * dtype.itemsize
    if encoding == "raw":
        if byte_skip == -1:
            with reader_errors(data_path, "NRRD"):
                start = data_path.stat().st_size - nbytes
        else:
            start += byte_skip
        store = MappedStore(data_path, dtype, max(start, 0), shape, axes=axes, format_name="NRRD")
        store.check_size(exact=True)  # pynrrd reads to the end and wants every byte a voxel
        level = Level(strided(store, downsample), downsample_affine(affine, downsample))
        return LazyVolume((level,), source=str(path))
    if encoding not in _COMPRESSED or byte_skip == -1:
        return None
    nx, ny, nz = (shape[a] for a in axes)

    @contextmanager
    def open_stream():
        with reader_errors(data_path, "NRRD"):
            fh = open(data_path, "rb")  # noqa: SIM115 - closed below, around the reads
        with fh:
            fh.seek(start, os.SEEK_SET)
            stream = Inflater(fh, _COMPRESSED[encoding], path=path, limit=byte_skip + nbytes)
            if byte_skip and len(stream.read(byte_skip)) != byte_skip:
                raise LoadError(path, "the compressed stream ends before the NRRD byte skip")
            yield stream

    source = StreamSource(
        path=path,
        shape=(nz, ny, nx),
        file_dtype=dtype,
        affine=affine,
        open_stream=open_stream,
        convert=native,
        dtype=dtype.newbyteorder("="),
    )
    return StridedSlabs(source, downsample) if downsample > 1 else source
