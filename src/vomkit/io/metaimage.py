"""MetaImage (``.mha`` attached, ``.mhd`` detached) through metaimageio.

metaimageio is a small numpy-only reader of ITK's MetaIO format (raw, zlib-compressed, one or
several data files); ITK and SimpleITK read the same files but weigh hundreds of megabytes.
MetaImage world coordinates are ITK's: LPS millimetres, converted to RAS+ here.

:func:`read_metaimage` reads the whole volume; :func:`open_metaimage` reads the header only
and gives a store of windows (raw data in one file: a memory map) or, for zlib-compressed
data, a source of z slabs inflated one after another.
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..lazy import LazyVolume, Level
from ..volume import Volume
from ._common import (
    check_memory,
    check_read_whole,
    downsample_affine,
    make_volume,
    one_line,
    reader_errors,
)
from ._mapped import MappedStore
from ._stream import Inflater, SlabSource, StreamSource, StridedSlabs, native, strided

# ITK MetaIO element types and their sizes in bytes (the memory guard reads them first).
_ITEMSIZE = {
    "MET_CHAR": 1,
    "MET_UCHAR": 1,
    "MET_SHORT": 2,
    "MET_USHORT": 2,
    "MET_INT": 4,
    "MET_UINT": 4,
    "MET_LONG": 8,
    "MET_ULONG": 8,
    "MET_FLOAT": 4,
    "MET_DOUBLE": 8,
}
_LPS_TO_RAS = np.array([-1.0, -1.0, 1.0])


def read_metaimage(path: Path, *, downsample: int = 1) -> Volume:
    """Read a MetaImage; the affine is ``TransformMatrix``, ``ElementSpacing`` and ``Offset``.

    ``TransformMatrix`` lists the direction of each index axis in turn (ITK writes the
    direction matrix column by column); the LPS directions and origin become RAS+.
    ``downsample``: every n-th voxel (metaimageio reads the whole file first).
    """
    try:
        import metaimageio
    except ModuleNotFoundError:  # a declared dependency; only a broken install lacks it
        raise LoadError(
            path, "reading MetaImage needs metaimageio: pip install metaimageio"
        ) from None

    shape, itemsize = _header_size(path)
    check_memory(path, shape, itemsize, downsample=downsample)
    check_read_whole(path, shape, itemsize, downsample)
    with reader_errors(path, "MetaImage"):
        try:
            data, meta = metaimageio.read(path)
        except (TypeError, AttributeError, KeyError, IndexError, OverflowError) as exc:
            # metaimageio trusts the header: a missing or malformed field surfaces like this.
            raise LoadError(path, f"malformed MetaImage header ({one_line(exc)})") from None
    if data is None or data.ndim != 3:
        got = "no data" if data is None else f"{data.ndim}-D data of shape {data.shape}"
        raise LoadError(path, f"expected a 3-D scalar volume, got {got}")
    return make_volume(path, data, _affine(path, meta), downsample=downsample)


def _header_size(path: Path) -> tuple[tuple[int, ...], int]:
    """``DimSize`` (x first, times channels) and the element size, from the header alone."""
    fields: dict[str, str] = {}
    with reader_errors(path, "MetaImage"), open(path, "rb") as fh:
        for raw in fh:
            key, sep, value = raw.decode("latin-1").partition("=")
            if not sep:
                continue
            key = key.strip().lower()
            fields[key] = value.strip()
            if key == "elementdatafile":
                break
    if "dimsize" not in fields:
        raise LoadError(path, "not a MetaImage file: the header has no DimSize")
    try:
        shape = [int(v) for v in fields["dimsize"].split()]
        channels = int(fields.get("elementnumberofchannels", "1"))
    except ValueError:
        raise LoadError(path, f"malformed MetaImage DimSize {fields['dimsize']!r}") from None
    if len(shape) != 3 or min(shape) < 1 or channels < 1:
        raise LoadError(path, f"expected a 3-D scalar volume, DimSize is {fields['dimsize']!r}")
    itemsize = _ITEMSIZE.get(fields.get("elementtype", "").upper())
    if itemsize is None:
        raise LoadError(path, f"unsupported MetaImage ElementType {fields.get('elementtype')!r}")
    return (*shape, channels), itemsize


def _affine(path: Path, meta: dict) -> np.ndarray:
    spacing = np.asarray(meta.get("ElementSpacing", np.ones(3)), dtype=np.float64)
    direction = np.asarray(meta.get("TransformMatrix", np.eye(3)), dtype=np.float64)
    origin = np.asarray(meta.get("Offset", np.zeros(3)), dtype=np.float64)
    if spacing.shape != (3,) or direction.shape != (3, 3) or origin.shape != (3,):
        raise LoadError(path, "the MetaImage geometry (ElementSpacing, Offset) is not 3-D")
    affine = np.eye(4)
    affine[:3, :3] = _LPS_TO_RAS[:, None] * direction * spacing[None, :]
    affine[:3, 3] = _LPS_TO_RAS * origin
    return affine + 0.0  # no -0.0 from the sign flips


_DTYPES = {
    "MET_CHAR": "i1",
    "MET_UCHAR": "u1",
    "MET_SHORT": "i2",
    "MET_USHORT": "u2",
    "MET_INT": "i4",
    "MET_UINT": "u4",
    "MET_LONG": "i8",
    "MET_ULONG": "u8",
    "MET_FLOAT": "f4",
    "MET_DOUBLE": "f8",
}


def open_metaimage(path: Path, *, downsample: int = 1) -> LazyVolume | SlabSource | None:
    """The volume of a MetaImage, read by windows: nothing but the header is read here.

    One raw ``ElementDataFile`` (``LOCAL`` or a file): a
    :class:`~vomkit.io._mapped.MappedStore`; ``CompressedData = True``: a
    :class:`~vomkit.io._stream.StreamSource` inflating the zlib stream. Values and geometry
    are :func:`read_metaimage`'s, fields read the way metaimageio reads them. None for what
    only :func:`read_metaimage` reads (a ``LIST`` or pattern of files, per-slice headers).
    """
    shape, _ = _header_size(path)
    if shape[3] != 1:
        raise LoadError(path, f"expected a 3-D scalar volume, got {shape[3]} channels a voxel")
    fields, header_bytes = _header_fields(path)
    dtype = np.dtype(_DTYPES[fields["ElementType"].upper()])
    if _flag(fields, "BinaryDataByteOrderMSB") or _flag(fields, "ElementByteOrderMSB"):
        dtype = dtype.newbyteorder(">")
    elif dtype.itemsize > 1:
        dtype = dtype.newbyteorder("<")
    name = fields.get("ElementDataFile", "")
    if not name or name.upper() == "LIST" or "%" in name or "HeaderSizePerSlice" in fields:
        return None
    if "HeaderSizesPerDataFile" in fields:
        return None
    local = name.upper() == "LOCAL"
    data_path = path if local else Path(name) if Path(name).is_absolute() else path.parent / name
    try:
        skip = max(int(fields.get("HeaderSize", "0")), 0)  # -1 reads as 0, as metaimageio does
    except ValueError:
        raise LoadError(path, f"malformed MetaImage HeaderSize {fields['HeaderSize']!r}") from None
    start = (header_bytes if local else 0) + skip
    affine = _affine(path, _geometry(path, fields))
    nx, ny, nz = shape[:3]
    nbytes = nx * ny * nz * dtype.itemsize
    if not _flag(fields, "CompressedData"):
        store = MappedStore(data_path, dtype, start, (nx, ny, nz), format_name="MetaImage")
        store.check_size()
        level = Level(strided(store, downsample), downsample_affine(affine, downsample))
        return LazyVolume((level,), source=str(path))

    @contextmanager
    def open_stream():
        with reader_errors(data_path, "MetaImage"):
            fh = open(data_path, "rb")  # noqa: SIM115 - closed below, around the reads
        with fh:
            fh.seek(start)
            yield Inflater(fh, "zlib", path=path, limit=nbytes)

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


def _header_fields(path: Path) -> tuple[dict[str, str], int]:
    """The header's fields (names spelled as metaimageio's tags) and its length in bytes, up to
    and including the ``ElementDataFile`` line (where attached data start)."""
    import metaimageio.reader as mr

    tags = {t.upper(): t for t in mr.TAGS}
    fields: dict[str, str] = {}
    size = 0
    with reader_errors(path, "MetaImage"), open(path, "rb") as fh:
        for raw in fh:
            size += len(raw)
            line = raw.decode("latin-1")
            if not line or line.startswith("#"):
                continue
            key, _, value = line.partition("=")
            key = tags.get(key.strip().upper(), key.strip())
            fields[key] = value.strip()
            if key == "ElementDataFile":
                break
    return fields, size


def _flag(fields: dict[str, str], key: str) -> bool:
    return fields.get(key, "").strip().upper() == "TRUE"


def _geometry(path: Path, fields: dict[str, str]) -> dict[str, np.ndarray]:
    """ElementSpacing, TransformMatrix and Offset as metaimageio parses them."""
    meta = {}
    try:
        if "ElementSpacing" in fields:
            meta["ElementSpacing"] = np.array(fields["ElementSpacing"].split(), dtype=float)
        if "Offset" in fields:
            meta["Offset"] = np.array(fields["Offset"].split(), dtype=float)
        if "TransformMatrix" in fields:
            matrix = np.array(fields["TransformMatrix"].split(), dtype=float)
            meta["TransformMatrix"] = matrix.reshape(3, 3).transpose()
    except ValueError as exc:
        raise LoadError(path, f"malformed MetaImage header ({one_line(exc)})") from None
    return meta
