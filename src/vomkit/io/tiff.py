"""TIFF stacks through tifffile: a multi-page ``.tif``/``.tiff``, or a folder of single pages.

A TIFF stack holds no position or orientation: the affine is ``diag(spacing)`` with the
origin at voxel 0. The spacing comes from, in order: the ``spacing`` option, OME-XML
``PhysicalSize{X,Y,Z}``, ImageJ's resolution tags and ``spacing`` entry, else 1 mm.
Pages are ``(y, x)`` rows; page ``k`` is slice ``z = k``.

tifffile asks each decoder for the bytes of one strip or tile (its ``out`` size). Without
the ``imagecodecs`` package, tifffile's own fallbacks for deflate, LZMA and PackBits ignore
that size and decompress whatever a strip holds (a 13 MB strip can hold gigabytes of
zeros); :func:`bounded_decoders` puts decoders that stop there in their place
(:mod:`._bounded`). imagecodecs' decoders write into a buffer of that size already.

:func:`read_tiff` reads the whole stack; :func:`open_tiff` reads the tags only and gives a
store of windows: an uncompressed stack stored in one run is a memory map of the file; any
other multi-page file is read through tifffile's Zarr view of it (``aszarr``, which reads
only the strips or tiles a window touches; needs the ``zarr`` extra); a folder of pages
reads only the pages of a window.
"""

from __future__ import annotations

import re
import struct
import threading
import weakref
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..lazy import Box, LazyVolume
from ..volume import Volume
from . import _bounded, _memory
from ._common import (
    check_memory,
    check_read_whole,
    check_voxel_type,
    make_volume,
    one_line,
    reader_errors,
)
from ._mapped import MappedStore
from ._stream import native, native_dtype, window_volume

SUFFIXES = (".tif", ".tiff")

# Millimetres per unit, for the units ImageJ and OME write.
_MM_PER_UNIT = {
    "mm": 1.0,
    "millimeter": 1.0,
    "millimetre": 1.0,
    "cm": 10.0,
    "m": 1000.0,
    "um": 1e-3,
    "µm": 1e-3,
    "\u03bcm": 1e-3,
    "micron": 1e-3,
    "microns": 1e-3,
    "micrometer": 1e-3,
    "nm": 1e-6,
}


@contextmanager
def _tiff_errors(path: Path) -> Iterator[None]:
    """reader_errors, plus what tifffile raises on corrupt files instead of TiffFileError."""
    import tifffile

    try:
        with reader_errors(path, "TIFF", invalid=(tifffile.TiffFileError, struct.error)):
            yield
    except LoadError:
        raise
    # tifffile trusts tag values: a corrupt tag surfaces as any of these (found by fuzzing).
    except (TypeError, RuntimeError, AssertionError, ArithmeticError, KeyError, IndexError,
            AttributeError) as exc:  # fmt: skip
        raise LoadError(path, f"not a readable TIFF file: {one_line(exc)}") from None


# TIFF compression codes whose tifffile fallback decoder ignores ``out``, and the codec.
_FALLBACK_CODECS = {8: "zlib", 32946: "zlib", 50013: "zlib", 34925: "lzma", 32773: "packbits"}


def _out_bytes(out) -> int:
    """The bytes tifffile asks a decoder for: ``out`` as a size, a buffer, or None (then
    the memory limit, the most any read may take)."""
    if isinstance(out, int | np.integer):
        return int(out)
    if out is not None:
        return memoryview(out).nbytes
    limit, _ = _memory.memory_limit()
    return limit if limit is not None else 1 << 40


def _bounded_decoder(codec: str):
    def decode(data, out=None, **_):
        limit = _out_bytes(out)
        if codec == "packbits":
            return _bounded.packbits_decode(bytes(data), limit)
        return _bounded.bounded_decode(codec, bytes(data), limit)

    return decode


def bounded_decoders(tifffile) -> None:
    """Replace tifffile's pure-Python fallback decoders by ones that stop at ``out``
    (nothing to do when tifffile decodes with imagecodecs)."""
    from tifffile import tifffile as module

    if getattr(module.imagecodecs, "__name__", "").rsplit(".", 1)[-1] != "_imagecodecs":
        return
    try:
        table = tifffile.TIFF.DECOMPRESSORS._codecs
    except AttributeError:  # another tifffile layout: its own decoders stay
        return
    for key, codec in _FALLBACK_CODECS.items():
        table[key] = _bounded_decoder(codec)


def natural_key(path: Path) -> list:
    """Sort key that orders ``slice2`` before ``slice10`` (digit runs compare as numbers)."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def tiff_files(folder: Path) -> list[Path]:
    """The TIFF files in ``folder`` (not recursive, hidden files skipped), in natural order."""
    files = [
        p
        for p in folder.iterdir()
        if not p.name.startswith(".") and p.name.lower().endswith(SUFFIXES) and p.is_file()
    ]
    return sorted(files, key=natural_key)


def is_tiff_folder(path: Path) -> bool:
    """A folder whose visible files are all TIFFs (at least two)."""
    if not path.is_dir():
        return False
    try:
        visible = [p for p in path.iterdir() if not p.name.startswith(".") and p.is_file()]
    except OSError:
        return False
    return len(visible) >= 2 and all(p.name.lower().endswith(SUFFIXES) for p in visible)


def read_tiff(path: Path, *, spacing: Sequence[float] | None = None, downsample: int = 1) -> Volume:
    """Read a multi-page TIFF (or a folder of single-page TIFFs) as a ``(z, y, x)`` volume.

    ``spacing`` is the (x, y, z) voxel size in mm; it replaces what the file says.
    ``downsample``: every n-th voxel (a folder skips files; a multi-page file is read whole).
    """
    import tifffile

    bounded_decoders(tifffile)
    given = _checked_spacing(path, spacing)
    if path.is_dir():
        return _read_folder(path, given, downsample)
    with _tiff_errors(path), tifffile.TiffFile(path) as tif:
        series = tif.series[0]
        shape, dtype = _stack_shape(path, series)
        check_memory(path, shape, dtype.itemsize, downsample=downsample)
        check_read_whole(path, shape, dtype.itemsize, downsample)
        found = _file_spacing(tif)
        data = series.asarray().reshape(shape)
    return make_volume(path, data, _affine(given or found), downsample=downsample)


def _stack_shape(path: Path, series) -> tuple[tuple[int, ...], np.dtype]:
    """A TIFF series' shape ``(z, y, x)`` (singleton axes dropped beyond three) and voxel
    type, or a LoadError when it is not a 3-D stack of 2-D pages of a Volume's types."""
    shape, dtype = tuple(int(n) for n in series.shape), np.dtype(series.dtype)
    shape = tuple(n for n in shape if n != 1) if len(shape) > 3 else shape
    if len(shape) != 3:
        axes = getattr(series, "axes", "?")
        raise LoadError(path, f"expected a 3-D stack of 2-D pages, got shape {shape} (axes {axes})")
    check_voxel_type(path, dtype)
    return shape, dtype


def _read_folder(folder: Path, given: tuple[float, float, float] | None, downsample: int) -> Volume:
    import tifffile

    files, page_shape, dtype, found = _first_page(folder)
    kept = files[::downsample]
    check_memory(folder, (len(files), *page_shape), dtype.itemsize, downsample=downsample)
    step = slice(None, None, downsample)
    data = np.empty((len(kept), *(len(range(n)[step]) for n in page_shape)), dtype=dtype)
    for k, file in enumerate(kept):
        with _tiff_errors(file):
            page = tifffile.imread(file)
        if page.shape != page_shape or page.dtype != dtype:
            raise LoadError(
                file,
                f"page of shape {page.shape} and type {page.dtype} does not match the first "
                f"page {files[0].name} ({page_shape}, {dtype})",
            )
        data[k] = page[step, step]
    affine = _affine(given or (found[0], found[1], 1.0))
    return make_volume(folder, data, affine, downsample=downsample, strided=True)


def _checked_spacing(path: Path, spacing: Sequence[float] | None):
    if spacing is None:
        return None
    values = tuple(float(v) for v in spacing)
    if len(values) != 3 or not (np.isfinite(values).all() and min(values) > 0):
        raise LoadError(path, f"voxel spacing must be three positive numbers, got {spacing}")
    return values


def _affine(spacing: Sequence[float]) -> np.ndarray:
    return np.diag([*(float(v) for v in spacing), 1.0])


def _file_spacing(tif) -> tuple[float, float, float]:
    """(x, y, z) spacing in mm from OME or ImageJ metadata; 1 mm where they say nothing."""
    try:
        if tif.is_ome and tif.ome_metadata:
            ome = _ome_spacing(tif.ome_metadata)
            if ome is not None:
                return ome
        if tif.is_imagej:
            return _imagej_spacing(tif)
    except (ValueError, TypeError, KeyError, ET.ParseError, ZeroDivisionError) as exc:
        raise LoadError(tif.filehandle.path, f"malformed TIFF metadata ({one_line(exc)})") from None
    return (1.0, 1.0, 1.0)


def _ome_spacing(xml: str) -> tuple[float, float, float] | None:
    root = ET.fromstring(xml)
    pixels = next((e for e in root.iter() if e.tag.rsplit("}", 1)[-1] == "Pixels"), None)
    if pixels is None:
        return None
    out = []
    for axis in "XYZ":
        size = pixels.get(f"PhysicalSize{axis}")
        scale = _MM_PER_UNIT.get(pixels.get(f"PhysicalSize{axis}Unit", "µm").lower())
        value = float(size) * scale if size is not None and scale is not None else 1.0
        out.append(value if np.isfinite(value) and value > 0 else 1.0)
    return out[0], out[1], out[2]


def _imagej_spacing(tif) -> tuple[float, float, float]:
    meta = tif.imagej_metadata or {}
    scale = _MM_PER_UNIT.get(str(meta.get("unit", "")).strip().lower())
    if scale is None:  # no unit, or "pixel": the numbers are not lengths
        return (1.0, 1.0, 1.0)
    tags = tif.pages[0].tags
    out = []
    for name in ("XResolution", "YResolution"):
        tag = tags.get(name)
        num, den = tag.value if tag is not None else (1, 1)
        out.append(scale * den / num if num else 1.0)
    out.append(scale * float(meta.get("spacing", 1.0)))
    return tuple(v if np.isfinite(v) and v > 0 else 1.0 for v in out)  # type: ignore[return-value]


ZARR_HINT = 'pip install "vomkit[zarr]"'


def open_tiff(
    path: Path, *, spacing: Sequence[float] | None = None, downsample: int = 1
) -> LazyVolume:
    """The stack of :func:`read_tiff` (the same spacing rules and checks) as a store of
    windows; only the tags are read here."""
    import tifffile

    given = _checked_spacing(path, spacing)
    if path.is_dir():
        store, found = _folder_store(path)
        affine = _affine(given or (found[0], found[1], 1.0))
    else:
        with _tiff_errors(path), tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            squeezed, dtype = _stack_shape(path, series)
            found = _file_spacing(tif)
            offset = series.dataoffset
            # tifffile gives the byte order of the file's data: a map reads it as it lies.
            byteorder = tif.byteorder
        affine = _affine(given or found)
        if offset is not None:
            sizes = squeezed[::-1]
            store = MappedStore(
                path, dtype.newbyteorder(byteorder), offset, sizes, format_name="TIFF"
            )
            store.check_size()
        else:
            store = TiffZarrStore(path, squeezed, dtype)
    return window_volume(path, store, affine, downsample)


class TiffZarrStore:
    """Windows of a compressed or tiled multi-page TIFF through ``TiffFile.aszarr()``.

    The file stays open while the store lives (closed when it is collected); windows are
    read one at a time (tifffile's file handle is shared).
    """

    def __init__(self, path: Path, shape: tuple[int, int, int], dtype: np.dtype) -> None:
        import tifffile

        try:
            import zarr
        except ImportError:
            raise LoadError(
                path,
                f"reading a compressed or tiled TIFF by windows needs zarr: {ZARR_HINT}",
            ) from None
        self.path, self.shape, self.dtype = path, shape, native_dtype(dtype)
        self._lock = threading.Lock()
        with _tiff_errors(path):
            tif = tifffile.TiffFile(path)
            weakref.finalize(self, tif.close)
            self._array = zarr.open(tif.series[0].aszarr(), mode="r")
        chunks = tuple(int(c) for c in self._array.chunks)
        self.chunks = chunks[-3:] if len(chunks) >= 3 else (1, *shape[1:])
        self._ndim = self._array.ndim

    def read(self, box: Box) -> np.ndarray:
        index = (0,) * (self._ndim - 3) + tuple(box)  # singleton axes before the stack's
        with self._lock, _tiff_errors(self.path):
            window = np.asarray(self._array[index])
        return np.ascontiguousarray(native(window.reshape([b.stop - b.start for b in box])))


def _first_page(
    folder: Path,
) -> tuple[list[Path], tuple[int, ...], np.dtype, tuple[float, float, float]]:
    """A folder of single-page TIFFs: its files in order, and the shape, voxel type and
    spacing of the first page (checked: at least two files, a 2-D page of a Volume's types)."""
    import tifffile

    files = tiff_files(folder)
    if len(files) < 2:
        raise LoadError(folder, "a TIFF folder needs at least two single-page TIFF files")
    with _tiff_errors(files[0]), tifffile.TiffFile(files[0]) as tif:
        page_shape = tuple(int(n) for n in tif.series[0].shape)
        dtype = np.dtype(tif.series[0].dtype)
        found = _file_spacing(tif)
    if len(page_shape) != 2:
        raise LoadError(files[0], f"expected a single 2-D page, got shape {page_shape}")
    check_voxel_type(files[0], dtype)
    return files, page_shape, dtype, found


def _folder_store(folder: Path) -> tuple[TiffFolderStore, tuple[float, float, float]]:
    files, page_shape, dtype, found = _first_page(folder)
    return TiffFolderStore(files, page_shape, dtype), found  # type: ignore[arg-type]


class TiffFolderStore:
    """Windows of a folder of single-page TIFFs: a window reads the pages of its z range."""

    def __init__(self, files: list[Path], page_shape: tuple[int, int], dtype: np.dtype) -> None:
        self.files, self.page_shape = files, page_shape
        self.dtype = native_dtype(dtype)
        self._file_dtype = np.dtype(dtype)
        self.shape = (len(files), *page_shape)
        self.chunks = (1, *page_shape)

    def read(self, box: Box) -> np.ndarray:
        import tifffile

        zs, ys, xs = box
        out = np.empty([b.stop - b.start for b in box], dtype=self.dtype)
        for k, file in enumerate(self.files[zs]):
            with _tiff_errors(file):
                page = tifffile.imread(file)
            if page.shape != self.page_shape or page.dtype != self._file_dtype:
                raise LoadError(
                    file,
                    f"page of shape {page.shape} and type {page.dtype} does not match the "
                    f"first page {self.files[0].name} ({self.page_shape}, {self._file_dtype})",
                )
            out[k] = page[ys, xs]
        return out
