"""MetaImage (``.mha`` attached, ``.mhd`` detached) through metaimageio.

metaimageio is a small numpy-only reader of ITK's MetaIO format (raw, zlib-compressed, one or
several data files); ITK and SimpleITK read the same files but weigh hundreds of megabytes.
MetaImage world coordinates are ITK's: LPS millimetres, converted to RAS+ here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..volume import Volume
from ._common import check_memory, check_read_whole, make_volume, one_line, reader_errors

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
