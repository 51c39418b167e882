"""MetaImage (``.mha`` attached, ``.mhd`` detached) through metaimageio.

metaimageio is a small numpy-only reader of ITK's MetaIO format (raw, zlib-compressed, one or
several data files); ITK and SimpleITK read the same files but weigh hundreds of megabytes.
MetaImage world coordinates are ITK's: LPS millimetres, converted to RAS+ here.

The header is parsed here first, line by line as metaimageio parses it (the last value of a
field wins, ``ElementDataFile`` ends the header of attached data, ``LIST`` and name formats
give several data files): the memory guard, the data files (:mod:`._datafiles`) and the
geometry come from this parse. metaimageio reads uncompressed data, a slice size at a time
to the declared size; compressed data are read here instead, decompressed to the declared
size and one byte past it (:mod:`._bounded`), since metaimageio decompresses a whole stream.

:func:`read_metaimage` reads the whole volume; :func:`open_metaimage` reads the header only
and gives a store of windows (raw data in one file: a memory map) or, for zlib-compressed
data, a source of z slabs inflated one after another.
"""

from __future__ import annotations

import shlex
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..lazy import LazyVolume
from ..volume import Volume
from . import _bounded
from ._common import (
    check_memory,
    check_read_whole,
    make_volume,
    one_line,
    reader_errors,
)
from ._datafiles import MAX_DATA_FILES, data_file
from ._mapped import MappedStore
from ._stream import Inflater, SlabSource, stream_source, window_volume

# ITK MetaIO element types (the memory guard reads their sizes first).
_DTYPES = {
    "MET_CHAR": np.dtype(np.int8),
    "MET_UCHAR": np.dtype(np.uint8),
    "MET_SHORT": np.dtype(np.int16),
    "MET_USHORT": np.dtype(np.uint16),
    "MET_INT": np.dtype(np.int32),
    "MET_UINT": np.dtype(np.uint32),
    "MET_LONG": np.dtype(np.int64),
    "MET_ULONG": np.dtype(np.uint64),
    "MET_FLOAT": np.dtype(np.float32),
    "MET_DOUBLE": np.dtype(np.float64),
}
_LPS_TO_RAS = np.array([-1.0, -1.0, 1.0])


@dataclass(frozen=True)
class MetaHeader:
    """What the header says: its fields (metaimageio's spellings), the data files (None:
    the data follow the header in the same file), and the header's length in bytes."""

    fields: dict[str, str]
    data_files: list[str] | None
    header_bytes: int
    shape: tuple[int, int, int]  # DimSize, x first
    dtype: np.dtype  # in the file's byte order

    @property
    def compressed(self) -> bool:
        return self.fields.get("CompressedData", "").upper() == "TRUE"


def read_header(path: Path) -> MetaHeader:
    """The MetaImage header of ``path``, each line and the whole bounded; problems as
    LoadErrors. A header field after the data file, or among a LIST of data files (which
    metaimageio would read as both), is refused."""
    from metaimageio.reader import TAGS

    tags = {t.upper(): t for t in TAGS}
    fields: dict[str, str] = {}
    files: list[str] | None = None
    listing = ended = local = False
    size = 0
    with reader_errors(path, "MetaImage"), open(path, "rb") as fh:
        while True:
            raw = _bounded.header_line(path, fh, size, "a MetaImage header")
            size += len(raw)
            if not raw:
                break
            line = raw.decode()  # UTF-8, as metaimageio decodes it
            if line.startswith("#"):
                continue
            key, _, value = (part.strip() for part in line.partition("="))
            if not _:
                value = key
            tag = tags.get(key.upper(), key)
            if listing or ended:
                if tag in TAGS:
                    raise LoadError(path, f"the MetaImage field {tag} follows ElementDataFile")
                if listing:
                    files.append(line.strip())  # type: ignore[union-attr]
                continue
            fields[tag] = value
            if tag != "ElementDataFile":
                continue
            if value.upper() == "LIST":
                files, listing = [], True
            elif value.upper() == "LOCAL":
                local = True
                break
            else:
                files, ended = _named_files(path, value), True
    if "ElementDataFile" not in fields:
        raise LoadError(path, "not a MetaImage file: the header has no ElementDataFile")
    shape, dtype = _shape_and_type(path, fields)
    if files is not None and len(files) not in (1, shape[2]):
        raise LoadError(
            path, f"the header names {len(files)} data files for {shape[2]} slices (DimSize)"
        )
    return MetaHeader(fields, None if local else files, size, shape, dtype)


def _named_files(path: Path, value: str) -> list[str]:
    """One data file, or the files of a name format ``slice%03d.raw 1 120 1``."""
    if "%" not in value:
        return [value]
    try:
        args = shlex.split(value)
        first, last, step = int(args[1]), int(args[2]), int(args[3])
        if step == 0:
            raise ValueError("a step of 0")
        indices = range(first, last + step, step)  # metaimageio's range
        if len(indices) > MAX_DATA_FILES:
            raise LoadError(
                path, f"the header names {len(indices):,} data files, over {MAX_DATA_FILES:,}"
            )
        return [args[0] % i for i in indices]
    except (ValueError, IndexError, TypeError, OverflowError) as exc:
        raise LoadError(path, f"malformed MetaImage ElementDataFile {value!r} ({exc})") from None


def _shape_and_type(path: Path, fields: dict[str, str]) -> tuple[tuple[int, int, int], np.dtype]:
    if "DimSize" not in fields:
        raise LoadError(path, "not a MetaImage file: the header has no DimSize")
    try:
        shape = [int(v) for v in fields["DimSize"].split()]
        channels = int(fields.get("ElementNumberOfChannels", "1"))
    except ValueError:
        raise LoadError(path, f"malformed MetaImage DimSize {fields['DimSize']!r}") from None
    if len(shape) != 3 or min(shape) < 1 or channels != 1:
        detail = f"DimSize is {fields['DimSize']!r}" + (
            f" with {channels} channels" if channels != 1 else ""
        )
        raise LoadError(path, f"expected a 3-D scalar volume, {detail}")
    dtype = _DTYPES.get(fields.get("ElementType", "").upper())
    if dtype is None:
        raise LoadError(path, f"unsupported MetaImage ElementType {fields.get('ElementType')!r}")
    big = any(fields.get(k, "").upper() == "TRUE" for k in ("BinaryDataByteOrderMSB",
                                                            "ElementByteOrderMSB"))  # fmt: skip
    return (shape[0], shape[1], shape[2]), dtype.newbyteorder(">" if big else "<")


def read_metaimage(path: Path, *, downsample: int = 1) -> Volume:
    """Read a MetaImage; the affine is ``TransformMatrix``, ``ElementSpacing`` and ``Offset``.

    ``TransformMatrix`` lists the direction of each index axis in turn (ITK writes the
    direction matrix column by column); the LPS directions and origin become RAS+.
    ``downsample``: every n-th voxel (the whole file is read first).
    """
    try:
        import metaimageio
    except ModuleNotFoundError:  # a declared dependency; only a broken install lacks it
        raise LoadError(
            path, "reading MetaImage needs metaimageio: pip install metaimageio"
        ) from None

    header = read_header(path)
    itemsize = header.dtype.itemsize
    check_memory(path, header.shape, itemsize, downsample=downsample)
    check_read_whole(path, header.shape, itemsize, downsample)
    sources = [data_file(path, name) for name in header.data_files or ()]  # checked first
    affine = _affine(path, header.fields)
    with reader_errors(path, "MetaImage"):
        if header.compressed:
            data = _read_compressed(path, header, sources)
        else:
            try:
                data, _ = metaimageio.read(path)
            except (TypeError, AttributeError, KeyError, IndexError, OverflowError) as exc:
                # metaimageio trusts the header: a malformed field surfaces like this.
                raise LoadError(path, f"malformed MetaImage header ({one_line(exc)})") from None
    expected = header.shape[::-1]
    if data is None or data.shape != expected:
        got = "no data" if data is None else f"data of shape {data.shape}"
        raise LoadError(path, f"expected a 3-D scalar volume of shape {expected}, got {got}")
    return make_volume(path, data, affine, downsample=downsample)


def _read_compressed(path: Path, header: MetaHeader, sources: list[Path]) -> np.ndarray:
    """zlib-compressed data, each data file decompressed to its declared size (metaimageio's
    layout: ``HeaderSize`` and ``HeaderSizesPerDataFile`` skipped; each zlib stream ends
    itself, so ``CompressedDataSize`` is only required, as metaimageio requires it)."""
    fields = header.fields
    nx, ny, nz = header.shape
    try:
        int(fields["CompressedDataSize"])
        skip = max(int(fields.get("HeaderSize", "0")), 0)
        per_file = [int(v) for v in fields.get("HeaderSizesPerDataFile", "").split()]
    except KeyError:
        raise LoadError(path, "CompressedData needs a CompressedDataSize") from None
    except ValueError:
        raise LoadError(path, "malformed MetaImage header sizes") from None
    if "HeaderSizePerSlice" in fields:
        raise LoadError(path, "HeaderSizePerSlice is not supported with compressed data")
    files = sources or [path]
    if per_file and len(per_file) != len(files):
        raise LoadError(path, "HeaderSizesPerDataFile does not give one size per data file")
    each = nx * ny * (nz if len(files) == 1 else 1) * header.dtype.itemsize
    starts = per_file or [0] * len(files)
    first = header.header_bytes if not sources else 0  # attached: the data follow the header
    flat = np.empty(each * len(files), dtype=np.uint8)
    for i, file in enumerate(files):
        with open(file, "rb") as fh:
            fh.seek(first + skip + starts[i])
            flat[i * each : (i + 1) * each] = _bounded.decompress_declared(path, fh, "zlib", each)
    return flat.view(header.dtype).reshape(nz, ny, nx)


def _affine(path: Path, fields: dict[str, str]) -> np.ndarray:
    try:
        spacing = np.array(fields.get("ElementSpacing", "1 1 1").split(), dtype=float)
        direction = np.array(fields.get("TransformMatrix", "1 0 0 0 1 0 0 0 1").split(), float)
        direction = direction.reshape(3, 3).T  # metaimageio's reading of the matrix
        origin = np.array(fields.get("Offset", "0 0 0").split(), dtype=float)
    except ValueError:
        raise LoadError(
            path, "the MetaImage geometry (ElementSpacing, Offset) is not 3-D"
        ) from None
    if spacing.shape != (3,) or origin.shape != (3,):
        raise LoadError(path, "the MetaImage geometry (ElementSpacing, Offset) is not 3-D")
    affine = np.eye(4)
    affine[:3, :3] = _LPS_TO_RAS[:, None] * direction * spacing[None, :]
    affine[:3, 3] = _LPS_TO_RAS * origin
    return affine + 0.0  # no -0.0 from the sign flips


def open_metaimage(path: Path, *, downsample: int = 1) -> LazyVolume | SlabSource | None:
    """The volume of a MetaImage, read by windows: nothing but the header is read here.

    One raw data file (``LOCAL`` or a file): a :class:`~vomkit.io._mapped.MappedStore`;
    ``CompressedData = True``: a :class:`~vomkit.io._stream.StreamSource` inflating the
    zlib stream. Header, data file and geometry are :func:`read_header`'s, as
    :func:`read_metaimage` reads them. None for what only :func:`read_metaimage` reads
    (several data files, per-slice or per-file headers).
    """
    header = read_header(path)
    fields = header.fields
    files = header.data_files
    if files is not None and len(files) != 1:
        return None
    if "HeaderSizePerSlice" in fields or "HeaderSizesPerDataFile" in fields:
        return None
    data_path = path if files is None else data_file(path, files[0])
    try:
        skip = max(int(fields.get("HeaderSize", "0")), 0)  # -1 reads as 0, as metaimageio does
    except ValueError:
        raise LoadError(path, f"malformed MetaImage HeaderSize {fields['HeaderSize']!r}") from None
    start = (header.header_bytes if files is None else 0) + skip
    affine = _affine(path, fields)
    nx, ny, nz = header.shape
    dtype = header.dtype
    nbytes = nx * ny * nz * dtype.itemsize
    if not header.compressed:
        store = MappedStore(data_path, dtype, start, (nx, ny, nz), format_name="MetaImage")
        store.check_size()
        return window_volume(path, store, affine, downsample)

    @contextmanager
    def open_stream():
        with reader_errors(data_path, "MetaImage"):
            fh = open(data_path, "rb")  # noqa: SIM115 - closed below, around the reads
        with fh:
            fh.seek(start)
            yield Inflater(fh, "zlib", path=path, limit=nbytes)

    return stream_source(path, (nz, ny, nx), dtype, affine, open_stream, downsample)
