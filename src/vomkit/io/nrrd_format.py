"""NRRD (``.nrrd`` attached, ``.nhdr`` detached): pynrrd parses the header, vomkit reads the data.

The data are read here rather than by ``nrrd.read_data``, which decompresses a whole gzip
or bzip2 stream (or reads a whole raw file) before comparing its size with the header's:
every encoding is read to the size the header declares and one byte past it
(:mod:`._bounded`), and the data file is opened through :func:`._datafiles.data_file`.
:func:`read_nrrd` reads the whole volume; :func:`open_nrrd` reads the header only and gives a
store of windows (raw encoding: a memory map of the data) or, for gzip and bzip2, a source of
z slabs inflated one after another, under the same rules.

This module is not called ``nrrd.py`` so that ``import nrrd`` always finds pynrrd.
"""

from __future__ import annotations

import math
import os
import re
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import LoadError, VomkitWarning
from ..lazy import LazyVolume
from ..volume import Volume
from . import _bounded
from ._common import (
    check_memory,
    check_read_whole,
    check_voxel_type,
    make_volume,
    one_line,
    reader_errors,
    take_axes,
    volume_axes,
)
from ._datafiles import count_in_range, data_file
from ._mapped import MappedStore
from ._stream import CHUNK_BYTES, Inflater, SlabSource, stream_source, window_volume

# numpy type of each NRRD type name (NRRD spec, "type:" field).
DTYPES = {
    name: np.dtype(code)
    for code, names in {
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
# Bytes per voxel for each NRRD type name.
ITEMSIZE = {name: dtype.itemsize for name, dtype in DTYPES.items()}

# Sign of each world axis to turn an anatomical NRRD space into RAS+.
_TO_RAS = {
    "right-anterior-superior": (1.0, 1.0, 1.0),
    "ras": (1.0, 1.0, 1.0),
    "left-anterior-superior": (-1.0, 1.0, 1.0),
    "las": (-1.0, 1.0, 1.0),
    "left-posterior-superior": (-1.0, -1.0, 1.0),
    "lps": (-1.0, -1.0, 1.0),
}

# The spellings of the fields pynrrd reads the data with (the NRRD spec allows both).
DATA_FILE_FIELDS = ("data file", "datafile")
_SKIP_FIELDS = {"line skip": ("line skip", "lineskip"), "byte skip": ("byte skip", "byteskip")}
# The file names after ``data file: LIST`` (a key no header line can produce: pynrrd
# splits field names at the first colon).
LISTED = "vomkit: listed data files"
_FIELD = re.compile(r":=?")
# The compressed encodings (both spellings) and their codec.
_CODECS = {"gzip": "gzip", "gz": "gzip", "bzip2": "bzip2", "bz2": "bzip2"}


def read_header(path: Path, fh: BinaryIO) -> tuple[dict, tuple[int, ...]]:
    """The NRRD header of the open file ``fh`` and its ``sizes``, problems as LoadErrors.

    The header's lines are read here, each and all of them bounded, and parsed by pynrrd;
    ``fh`` is left at the first byte after the header (attached data). The file names
    after ``data file: LIST`` are kept under :data:`LISTED`.
    """
    import nrrd

    lines, listed = _header_lines(path, fh)
    try:
        header = nrrd.read_header(lines)
    except StopIteration:  # pynrrd's way of saying the file ended inside the header
        raise LoadError(path, "the file ends inside the NRRD header (empty or truncated)") from None
    except (ValueError, TypeError, IndexError) as exc:  # a field pynrrd cannot parse
        raise LoadError(path, f"malformed NRRD header ({one_line(exc)})") from None
    for required in ("sizes", "type"):
        if required not in header:
            raise LoadError(path, f"the NRRD header has no '{required}' field")
    if listed is not None:
        header[LISTED] = listed
    return header, tuple(int(n) for n in header["sizes"])


def _header_lines(path: Path, fh: BinaryIO) -> tuple[list[bytes], list[str] | None]:
    """The header's lines up to its blank line (and the LIST of data files, if any)."""
    lines: list[bytes] = []
    listed: list[str] | None = None
    total = 0
    while True:
        line = _bounded.header_line(path, fh, total, "an NRRD header")
        total += len(line)
        if not line:
            break
        text = line.decode("ascii", "ignore").rstrip()
        if listed is not None:
            if not text:
                break
            if not text.startswith("#"):
                listed.append(text.strip())
            continue
        lines.append(line)
        if len(lines) > 1 and not text:
            break
        parts = _FIELD.split(text, maxsplit=1)
        if len(parts) == 2 and parts[0].strip() in DATA_FILE_FIELDS:
            words = parts[1].split()
            if words and words[0] == "LIST":
                listed = []
    if listed is not None:
        lines.append(b"\n")
    return lines, listed


def data_files(path: Path, header: dict) -> list[str] | None:
    """The data files the header names, in order; None when the data follow the header.

    Both spellings of the field (``data file:``, ``datafile:``) are read, and a header
    with both is refused. ``LIST`` gives the names on the lines after it; a format
    (``slice%03d.raw 1 120 1``) gives one name per index, at most
    :data:`~._datafiles.MAX_DATA_FILES`.
    """
    given = [f for f in DATA_FILE_FIELDS if f in header]
    if not given:
        return None
    if len(given) > 1:
        raise LoadError(path, "the NRRD header names its data file twice (data file:, datafile:)")
    value = str(header[given[0]]).strip()
    words = value.split()
    if words and words[0] == "LIST":
        return list(header.get(LISTED, ()))
    if len(words) >= 4 and "%" in words[0] and all(_is_int(w) for w in words[1:4]):
        first, last, step = (int(w) for w in words[1:4])
        try:
            return [words[0] % i for i in count_in_range(path, first, last, step)]
        except (TypeError, ValueError, OverflowError) as exc:
            raise LoadError(path, f"malformed NRRD data file format {value!r} ({exc})") from None
    if not value:
        raise LoadError(path, "the NRRD header's data file field is empty")
    return [value]


def _is_int(text: str) -> bool:
    try:
        int(text)
    except ValueError:
        return False
    return True


def _skip(path: Path, header: dict, name: str) -> int:
    given = [f for f in _SKIP_FIELDS[name] if f in header]
    if len(given) > 1:
        raise LoadError(path, f"the NRRD header gives its {name} twice")
    try:
        return int(header[given[0]]) if given else 0
    except (TypeError, ValueError):
        raise LoadError(path, f"malformed NRRD {name} {header[given[0]]!r}") from None


def _skips(path: Path, header: dict) -> tuple[int, int]:
    """``(line skip, byte skip)``: each field in either spelling, checked."""
    line_skip, byte_skip = _skip(path, header, "line skip"), _skip(path, header, "byte skip")
    if line_skip < 0 or byte_skip < -1:
        raise LoadError(path, f"invalid NRRD line skip {line_skip} or byte skip {byte_skip}")
    return line_skip, byte_skip


def _data_path(path: Path, header: dict) -> Path | None:
    """The one data file the header names, through :func:`._datafiles.data_file`; None when
    the data follow the header. Data in several files are refused."""
    files = data_files(path, header)
    if files is None:
        return None
    if len(files) != 1:
        raise LoadError(
            path,
            f"NRRD data in {len(files)} files (data file: LIST or a name format) are not "
            "supported: convert the scan to one file",
        )
    return data_file(path, files[0])


def voxel_dtype(path: Path, header: dict) -> np.dtype:
    """The numpy type of the voxels, in the byte order the header gives."""
    name = str(header["type"]).strip().lower()
    dtype = DTYPES.get(name)
    if dtype is None:
        raise LoadError(path, f"unsupported NRRD voxel type '{header['type']}'")
    if dtype.itemsize == 1 or _encoding(header) in ("ascii", "text", "txt"):
        return dtype
    endian = str(header.get("endian", "")).strip().lower()
    if endian not in ("little", "big"):
        raise LoadError(path, "the NRRD header gives no endian (little or big) for its data")
    return dtype.newbyteorder("<" if endian == "little" else ">")


def _encoding(header: dict) -> str:
    return str(header.get("encoding", "")).strip().lower()


def read_data(path: Path, fh: BinaryIO, header: dict) -> np.ndarray:
    """The voxels of ``header`` as an array indexed ``(x, y, z, ...)`` like the header's sizes.

    ``fh`` is the header's file at the first byte after the header (attached data). The
    data file (if any), line skip, byte skip and encoding (raw, gzip, bzip2, ascii) are the
    header's; exactly the declared bytes are read (see the module docstring).
    """
    for required in ("dimension", "encoding"):
        if required not in header:
            raise LoadError(path, f"the NRRD header has no '{required}' field")
    dtype = voxel_dtype(path, header)
    sizes = [int(n) for n in header["sizes"]]
    if int(header["dimension"]) != len(sizes) or min(sizes, default=0) < 1:
        raise LoadError(
            path, f"the NRRD sizes {sizes} do not give {header['dimension']} positive sizes"
        )
    count = math.prod(sizes)
    encoding = _encoding(header)
    line_skip, byte_skip = _skips(path, header)
    data_path = _data_path(path, header)
    source = open(data_path, "rb") if data_path is not None else fh  # noqa: SIM115
    try:
        _bounded.skip_lines(source, line_skip)
        flat = _read_encoded(path, source, encoding, dtype, count, byte_skip)
    finally:
        if source is not fh:
            source.close()
    return flat.reshape(sizes[::-1]).T


def _read_encoded(
    path: Path, fh: BinaryIO, encoding: str, dtype: np.dtype, count: int, byte_skip: int
) -> np.ndarray:
    nbytes = count * dtype.itemsize
    if encoding == "raw":
        if byte_skip == -1:
            size = os.fstat(fh.fileno()).st_size
            if size < nbytes:
                raise LoadError(
                    path, f"the data hold {size:,} bytes, fewer than the {nbytes:,} declared"
                )
            fh.seek(-nbytes, os.SEEK_END)
        else:
            fh.seek(byte_skip, os.SEEK_CUR)
        return _bounded.read_declared(path, fh, nbytes).view(dtype)
    codec = _CODECS.get(encoding)
    if codec is not None:
        raw = _bounded.decompress_declared(path, fh, codec, nbytes, skip=byte_skip)
        return raw.view(dtype)
    if encoding in ("ascii", "text", "txt"):
        if byte_skip == -1:
            raise LoadError(path, "byte skip -1 needs raw, gzip or bzip2 NRRD data, not text")
        fh.seek(byte_skip, os.SEEK_CUR)
        return _read_text(path, fh, dtype, count)
    raise LoadError(path, f"unsupported NRRD encoding '{encoding}'")


def _read_text(path: Path, fh: BinaryIO, dtype: np.dtype, count: int) -> np.ndarray:
    """``count`` whitespace-separated numbers, converted a chunk at a time."""
    out = np.empty(count, dtype=dtype)
    got, rest = 0, b""
    while True:
        chunk = fh.read(CHUNK_BYTES)
        text = rest + chunk
        words = text.split()
        if chunk and words and not text[-1:].isspace():
            rest = words.pop()  # may continue in the next chunk
            if len(rest) > _bounded.MAX_HEADER_LINE:
                raise LoadError(
                    path, f"a text value longer than {_bounded.MAX_HEADER_LINE:,} characters"
                )
        else:
            rest = b""
        if got + len(words) > count:
            raise LoadError(path, f"the text data hold more than the {count:,} values declared")
        try:
            out[got : got + len(words)] = np.array(words).astype(dtype)
        except (ValueError, OverflowError):
            raise LoadError(path, "the text data hold something other than numbers") from None
        got += len(words)
        if not chunk:
            break
    if got < count:
        raise LoadError(
            path, f"the text data hold {got:,} values, fewer than the {count:,} declared"
        )
    return out


def read_nrrd(path: Path, *, downsample: int = 1) -> Volume:
    """Read an NRRD file, attached or detached (``data file:``), raw, gzip, bzip2 or text.

    The affine comes from ``space directions`` and ``space origin`` converted to RAS+ (an LPS
    space flips the x and y rows); without them, ``spacings`` (1 mm where an axis has none)
    on the diagonal. ``downsample``: every n-th voxel (the whole file is read first).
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
        data = read_data(path, fh, header)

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
    """Voxel index -> RAS+ mm, from ``space directions`` and ``space origin``, else from
    ``spacings``: a spacing of 0 or infinity, or a count other than the axes', is refused;
    an unknown (NaN) or missing spacing is 1 mm, with a VomkitWarning for NaN."""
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
        origin = _origin(path, header)
        signs = np.asarray(_TO_RAS.get(str(header.get("space", "")).strip().lower(), (1, 1, 1)))
        affine[:3, :3] = signs[:, None] * columns
        affine[:3, 3] = signs * (origin if origin is not None else 0.0)
        return affine + 0.0  # no -0.0 from the sign flips

    if "space origin" in header:
        _origin(path, header)  # malformed or infinite: refused, as with space directions
        warnings.warn(
            f"{path}: the NRRD space origin is ignored: without space directions the header "
            "does not place the grid in space (NRRD), so voxel 0 is at the origin",
            VomkitWarning,
            stacklevel=3,
        )
    spacings = np.ones(3)
    if "spacings" in header:
        given = np.asarray(header["spacings"], dtype=np.float64).reshape(-1)
        ndim = len(header["sizes"])
        if given.shape != (ndim,):
            raise LoadError(path, f"the NRRD spacings give {given.size} values for {ndim} axes")
        given = given[list(axes)]
        if (np.isinf(given) | (given == 0)).any():
            shown = " ".join(f"{v:g}" for v in given)
            raise LoadError(path, f"the NRRD spacings of the volume axes ({shown}) hold 0 or inf")
        unknown = np.isnan(given)
        if unknown.any():
            names = ", ".join("xyz"[a] for a in np.flatnonzero(unknown))
            warnings.warn(
                f"{path}: the NRRD spacing of axis {names} is unknown (nan): 1 mm assumed",
                VomkitWarning,
                stacklevel=3,
            )
        spacings = np.where(unknown, 1.0, given)
    affine[:3, :3] = np.diag(spacings)
    return affine


def _origin(path: Path, header: dict) -> np.ndarray | None:
    if "space origin" not in header:
        return None
    origin = np.asarray(header["space origin"], dtype=np.float64)
    if origin.shape != (3,) or not np.isfinite(origin).all():
        raise LoadError(path, "the NRRD space origin is not a finite 3-D point")
    return origin


def open_nrrd(path: Path, *, downsample: int = 1) -> LazyVolume | SlabSource | None:
    """The volume of an NRRD file, read by windows: nothing but the header is read here.

    Raw encoding (attached or detached): a :class:`~vomkit.io._mapped.MappedStore` over
    the data; gzip or bzip2: a :class:`~vomkit.io._stream.StreamSource` of z slabs; values
    and geometry as :func:`read_nrrd`'s (big-endian data are swapped window by window), the
    data file, line skip and byte skip read by the same rules (:func:`data_files`).
    None for what only :func:`read_nrrd` reads (text encodings, and a compressed stream
    whose ``byte skip: -1`` puts the data at its unknown end).
    """
    with reader_errors(path, "NRRD"), open(path, "rb") as fh:
        header, shape = read_header(path, fh)
        header_end = fh.tell()
    axes = volume_axes(path, shape, spatial_axes(header, len(shape)))
    encoding = _encoding(header)
    dtype = voxel_dtype(path, header)
    check_voxel_type(path, dtype)
    affine = nrrd_affine(path, header, axes)
    line_skip, byte_skip = _skips(path, header)
    named = _data_path(path, header)
    data_path, start = (path, header_end) if named is None else (named, 0)
    if line_skip:
        with reader_errors(data_path, "NRRD"), open(data_path, "rb") as fh:
            fh.seek(start)
            _bounded.skip_lines(fh, line_skip)
            start = fh.tell()
    nbytes = math.prod(shape) * dtype.itemsize
    if encoding == "raw":
        if byte_skip == -1:
            with reader_errors(data_path, "NRRD"):
                start = data_path.stat().st_size - nbytes
        else:
            start += byte_skip
        store = MappedStore(data_path, dtype, max(start, 0), shape, axes=axes, format_name="NRRD")
        store.check_size(exact=True)  # every byte a voxel, as read_nrrd reads them
        return window_volume(path, store, affine, downsample)
    if encoding not in _CODECS or byte_skip == -1:
        return None
    _bounded.check_compressed_skip(path, byte_skip, nbytes)
    nx, ny, nz = (shape[a] for a in axes)

    @contextmanager
    def open_stream():
        with reader_errors(data_path, "NRRD"):
            fh = open(data_path, "rb")  # noqa: SIM115 - closed below, around the reads
        with fh:
            fh.seek(start, os.SEEK_SET)
            stream = Inflater(fh, _CODECS[encoding], path=path, limit=byte_skip + nbytes)
            if byte_skip and len(stream.read(byte_skip)) != byte_skip:
                raise LoadError(path, "the compressed stream ends before the NRRD byte skip")
            yield stream

    return stream_source(path, (nz, ny, nx), dtype, affine, open_stream, downsample)
