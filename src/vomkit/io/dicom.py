"""DICOM series (a folder, a list of files) and multi-frame (enhanced) DICOM, through pydicom.

Reading goes in two passes. The first parses every file's header, locating but not reading
the pixel data (``defer_size``): files without the DICOM marker are skipped in a folder, the
images are grouped by SeriesInstanceUID and one series is chosen, its slices (or frames) are
sorted along the slice normal and their spacing checked (:mod:`._dicom_geometry`), and the
memory needed is checked. Only then are the pixel data decoded through pydicom's pixel-data
plugins (compressed syntaxes need the ``vomkit[dicom]`` extra), rescaled with
RescaleSlope/Intercept and stacked.

Slice spacing policy (see :func:`read_dicom`): duplicates and missing slices are refused
(``allow_gaps=True`` interpolates across gaps), uneven spacing is resampled linearly with a
:class:`~vomkit.errors.VomkitWarning`; a series is never stacked silently as if even.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LoadError, VomkitWarning
from ..volume import Volume
from . import _bounded, _memory
from ._common import check_downsample, check_memory, downsample_affine, make_volume, one_line
from ._dicom_assumed import assumed_stack, check_sizes, pixel_spacing, slice_step
from ._dicom_geometry import plan_stack, resample_slices
from ._stream import SlabSource
from .progress import ProgressLine

PathLike = str | os.PathLike[str]

INSTALL_HINT = "install vomkit[dicom]"
# pip packages that decode each family of compressed transfer syntaxes (pydicom 3 plugins).
_DECODER_PACKAGES = {
    "JPEG 2000": "pylibjpeg pylibjpeg-openjpeg",
    "JPEG": "pylibjpeg pylibjpeg-libjpeg",
    "RLE": "pylibjpeg pylibjpeg-rle",
}
# Values larger than this are read only when used (the pixel data, in the second pass).
_DEFER_BYTES = 4096
_PIXEL_TAGS = (0x7FE00010, 0x7FE00009, 0x7FE00008)  # Pixel Data, Double / Float Pixel Data
# Files checked by ``looks_like_dicom`` when it is given a folder.
_PROBE_FILES = 16


def looks_like_dicom(path: Path) -> bool:
    """The registry's test: a DICOM file (marker or ``.dcm``), or a folder holding some."""
    if path.is_dir():
        probed = 0
        for root, dirs, files in os.walk(path):
            dirs.sort()
            for name in sorted(files):
                if _has_dicom_marker(Path(root, name)) or name.lower().endswith(".dcm"):
                    return True
                probed += 1
                if probed >= _PROBE_FILES:
                    return False
        return False
    return path.name.lower().endswith(".dcm") or _has_dicom_marker(path)


def _has_dicom_marker(path: Path) -> bool:
    """A DICOM Part 10 file: a 128-byte preamble then ``DICM``."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:] == b"DICM"


@dataclass
class _Header:
    """What the first pass keeps of one DICOM file."""

    path: Path
    ds: Any  # the pydicom Dataset, without pixel data
    series_uid: str
    series_number: int | None
    description: str
    modality: str
    kind: str  # the SOP class's name, e.g. "CT Image Storage"
    instance_uid: str
    frames: int  # 0 for a file without an image (SR, waveform, ...)
    has_pixels: bool
    transfer_syntax: str


@dataclass
class _Slice:
    """One 2-D image: a single-frame file, or one frame of a multi-frame file."""

    path: Path
    frame: int | None  # index in a multi-frame file
    name: str
    instance_uid: str
    size: tuple[int, int]  # (rows, columns)
    orientation: tuple[float, ...] | None  # None: the file gives none
    position: tuple[float, float, float] | None
    pixel_spacing: tuple[float, float] | None
    pixel_type: tuple[int, int, int, str]  # bits allocated, bits stored, signed, photometric
    slope: float = 1.0
    intercept: float = 0.0
    transfer_syntax: str = field(default="", repr=False)
    instance_number: int | None = None
    # (mm, keyword) from SpacingBetweenSlices or SliceThickness, for assumed geometry.
    slice_step: tuple[float, str] | None = None


def read_dicom(
    path: PathLike | Sequence[PathLike],
    *,
    series: str | int | None = None,
    allow_gaps: bool = False,
    workers: int | None = None,
    progress: bool | None = None,
    downsample: int = 1,
) -> Volume:
    """Read one DICOM series as a Volume indexed ``(z, y, x)`` = (slice, row, column).

    Args:
        path: a folder (searched recursively; files that are not DICOM are skipped), a
            single file (a multi-frame image), or a list of files.
        series: which series to read when there are several: its SeriesInstanceUID or its
            SeriesNumber. Without it, several series are a LoadError that lists them.
        allow_gaps: interpolate linearly across missing slices (a warning) instead of
            refusing the series.
        workers: processes decoding pixel data; None: every core for compressed series of
            at least ``PARALLEL_MIN_FILES`` files, else 1 (see ``_decode`` for why).
        progress: show a progress line on stderr; None = only on a terminal, for long series.
        downsample: keep every n-th slice, row and column; skipped slices are never decoded
            and rows and columns are strided before stacking (the affine follows).

    Returns:
        A Volume whose affine maps voxel (i=column, j=row, k=slice) to RAS+ mm (DICOM's LPS
        with x and y negated, as nibabel and dcm2niix do), k growing along the slice normal
        ``row cosine x column cosine``. Values are RescaleSlope * stored + RescaleIntercept
        (CT in HU): the stored integer type when slope is 1 and intercept 0, the smallest of
        int16/int32 holding the range when the slope is 1 and the intercepts whole numbers,
        float32 otherwise (and float32 when slices were resampled).

    Slices are sorted along the slice normal, never by file name or InstanceNumber. Uneven
    but complete spacing (steps differing by over 1% of the median step) is resampled
    linearly onto evenly spaced slices with a :class:`~vomkit.errors.VomkitWarning`; a gap
    over 1.5 x the median step is a LoadError naming the slices around it unless
    ``allow_gaps``; duplicate positions, mixed sizes, orientations, pixel spacings or pixel
    types, a single slice, color images and files without pixel data are LoadErrors.

    Images without plane positions load on an assumed geometry, with a warning: a
    multi-frame image without per-frame positions (frames in file order), or single-frame
    slices without ImagePositionPatient (ordered by InstanceNumber). The slice step is
    SpacingBetweenSlices, else SliceThickness, else 1 mm; the pixels are PixelSpacing
    (shared functional groups included), else 1 mm; the orientation the files' own, else
    the identity (``ImageOrientationPatient`` 1,0,0,0,1,0). ``Volume.geometry_assumed``
    says which.

    Raises:
        LoadError: for everything above, unreadable or truncated files, a folder without a
            DICOM image, a missing decoder (naming the package to install), or a volume that
            would not fit in memory.
    """
    series_plan = _plan_series(path, series=series, allow_gaps=allow_gaps, downsample=downsample)
    source, plan, step = series_plan.source, series_plan.plan, series_plan.step
    ordered = series_plan.ordered
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pydicom's warnings (see _plan_series)
        rows, cols = ordered[0].size
        itemsize = series_plan.itemsize
        if plan.grid is None:
            check_memory(source, (len(ordered), rows, cols), itemsize, downsample=step)
            ordered = ordered[::step]  # skipped slices are never decoded
        else:  # every slice is needed to interpolate; the output keeps every n-th
            check_memory(source, (len(plan.grid), rows, cols), 4, downsample=step)
            check_memory(source, (len(ordered) * step, rows, cols), 4, downsample=step)
        data = _decode(series_plan.datasets, ordered, workers=workers, progress=progress, step=step)
    if plan.grid is not None:
        data = resample_slices(data, plan.positions, plan.grid[::step])
    for note in series_plan.notes:
        warnings.warn(note, VomkitWarning, stacklevel=2)
    affine = downsample_affine(plan.affine, step)
    return make_volume(source, data, affine, geometry_assumed=series_plan.assumed)


@dataclass
class _SeriesPlan:
    """What the first pass decides: the series' slices in stacking order, and how to stack."""

    source: Path
    datasets: dict[Path, Any]  # each file's dataset, its pixel data not read yet
    ordered: list[_Slice]  # sorted along the slice normal (every slice, before downsample)
    plan: Any  # _dicom_geometry.StackPlan
    step: int  # downsample
    notes: list[str]
    assumed: str | None
    itemsize: int  # bytes a voxel after the rescale, for the memory guard


def _plan_series(
    path: PathLike | Sequence[PathLike],
    *,
    series: str | int | None,
    allow_gaps: bool,
    downsample: int,
) -> _SeriesPlan:
    """The first pass of :func:`read_dicom`: headers, series, sort, spacing, decoders."""
    pydicom = _import_pydicom(path)
    source, files, explicit = _gather_files(path)
    step = check_downsample(source, downsample)
    notes: list[str] = []
    inflated = _InflateBudget(source)
    with warnings.catch_warnings():
        # pydicom warns about every oddity of real files; what matters is raised below.
        warnings.simplefilter("ignore")
        headers = [
            h for f in files if (h := _read_header(pydicom, f, explicit, inflated)) is not None
        ]
        chosen = _choose_series(source, headers, series, explicit)
        _refuse_broken_images(headers, chosen[0].series_uid)
        slices = [s for h in chosen for s in _slices_of(h)]
        _check_uniform(source, slices)
        slices, dropped = _drop_repeated_instances(slices)
        if dropped:
            notes.append(f"{source}: {dropped} file(s) repeat an instance already read; skipped")
        first = slices[0]
        assumed = None
        if any(s.position is None or s.orientation is None for s in slices):
            plan, assumed = assumed_stack(source, slices)
        else:
            if first.pixel_spacing is None:
                raise LoadError(first.path, "no PixelSpacing: the image has no size in mm")
            plan = plan_stack(
                source,
                np.array([s.position for s in slices]),
                np.array(first.orientation),
                first.pixel_spacing,
                [s.name for s in slices],
                allow_gaps=allow_gaps,
            )
        notes.extend(plan.notes)
        ordered = [slices[i] for i in plan.order]
        _check_decoders(pydicom, ordered)
        itemsize = max(first.pixel_type[0] // 8, 1)
        if any(s.slope != 1 or s.intercept != int(s.intercept) for s in ordered):
            itemsize = 4
        elif any(s.intercept != 0 for s in ordered):
            itemsize = max(itemsize, 2)
    datasets = {h.path: h.ds for h in chosen}
    return _SeriesPlan(source, datasets, ordered, plan, step, notes, assumed, itemsize)


def _import_pydicom(path: object) -> Any:
    try:
        import pydicom
        import pydicom.pixels  # noqa: F401  (pixel_array, get_decoder)
    except ImportError:
        where = path if isinstance(path, str | os.PathLike) else "DICOM"
        raise LoadError(where, f"reading DICOM needs pydicom: {INSTALL_HINT}") from None
    return pydicom


def _gather_files(path: PathLike | Sequence[PathLike]) -> tuple[Path, list[Path], bool]:
    """(source for messages, files to read, whether the user named the files)."""
    if isinstance(path, str | os.PathLike):
        source = Path(path)
        if source.is_dir():
            files = sorted(
                Path(root, name)
                for root, _, names in os.walk(source)
                for name in names
                if not name.startswith(".")
            )
            if not files:
                raise LoadError(source, "the folder is empty: no DICOM image in it")
            return source, files, False
        if not source.exists():
            raise LoadError(source, "no such file or directory")
        return source, [source], True
    files = [Path(p) for p in path]
    if not files:
        raise LoadError("DICOM", "an empty list of files")
    for f in files:
        if not f.is_file():
            raise LoadError(f, "no such file")
    parents = {f.parent for f in files}
    source = parents.pop() if len(parents) == 1 else Path(os.path.commonpath(files))
    return source, files, True


class _CorruptDeflate(Exception):
    """A deflated data set that does not inflate (corrupt or truncated)."""


class _InflateBudget:
    """What the deflated files of one series may inflate to, together: the memory limit.

    pydicom inflates a Deflated Explicit VR Little Endian file whole, in one call, before
    parsing it; each such file is inflated here first, a chunk at a time and discarded,
    and refused as soon as the series' deflated files pass the limit together.
    """

    def __init__(self, source: Path) -> None:
        self.source = source
        self.limit, self.origin = _memory.memory_limit()
        self.used = 0

    def check(self, path: Path, marked: bool) -> None:
        if self.limit is None:
            return
        with open(path, "rb") as fh:
            if not _skip_to_deflated_dataset(fh, marked):
                return
            left = self.limit - self.used
            try:
                size = _bounded.inflated_size(path, fh, "deflate", left)
            except LoadError:  # the stream itself is corrupt or truncated
                raise _CorruptDeflate from None
        if size > left:
            raise LoadError(
                path,
                "the deflated DICOM data inflate to more than the memory limit of "
                f"{_memory.mebibytes(self.limit)} ({self.origin}) for the series together",
            )
        self.used += size


_DEFLATED = "1.2.840.10008.1.2.1.99"  # Deflated Explicit VR Little Endian
# Explicit VRs whose length takes 4 bytes after 2 reserved ones (PS3.5 7.1.2).
_LONG_VRS = {b"OB", b"OD", b"OF", b"OL", b"OV", b"OW", b"SQ", b"SV", b"UC", b"UN", b"UR",
             b"UT", b"UV"}  # fmt: skip


def _skip_to_deflated_dataset(fh, marked: bool) -> bool:
    """Whether the file's meta information (group 0002, explicit VR little endian) names the
    deflated transfer syntax; ``fh`` is then at the start of the deflated data set."""
    import struct

    fh.seek(132 if marked else 0)
    syntax = b""
    while True:
        start = fh.tell()
        head = fh.read(8)
        if len(head) < 8:
            return False
        group, element = struct.unpack("<HH", head[:4])
        if group != 0x0002:
            fh.seek(start)
            return syntax.rstrip(b"\x00 ").decode("ascii", "replace") == _DEFLATED
        vr = head[4:6]
        if vr in _LONG_VRS:
            more = fh.read(4)
            if len(more) < 4:
                return False
            length = struct.unpack("<I", more)[0]
        else:
            length = struct.unpack("<H", head[6:8])[0]
        if element == 0x0010:  # TransferSyntaxUID
            syntax = fh.read(length)
        else:
            fh.seek(length, 1)


def _read_header(
    pydicom: Any, path: Path, explicit: bool, inflated: _InflateBudget | None = None
) -> _Header | None:
    """The header of a DICOM file; None for a file (in a folder) that is not DICOM."""
    marked = _has_dicom_marker(path)
    if not marked and not explicit and not path.name.lower().endswith(".dcm"):
        return None
    if inflated is not None:
        try:
            inflated.check(path, marked)
        except (OSError, _CorruptDeflate):
            if not marked and not explicit:
                return None
            raise LoadError(path, "the deflated DICOM data set is corrupt or truncated") from None
    try:
        # A file without the marker may still be DICOM (no preamble): read it by force, and
        # trust the result only if it names an SOP class or an image size.
        # defer_size: large values (the pixel data) are located but not read until used,
        # so the decoding pass reuses this parse (0.24 -> 0.18 s for mr-head-dicom, the
        # same as stop_before_pixels plus a second dcmread, without reading pixels here).
        ds = pydicom.dcmread(path, defer_size=_DEFER_BYTES, force=not marked)
        if not marked and "SOPClassUID" not in ds and "Rows" not in ds:
            raise pydicom.errors.InvalidDicomError("no DICOM marker and no DICOM elements")
        return _header_of(path, ds)
    except PermissionError:
        raise LoadError(path, "permission denied") from None
    except pydicom.errors.InvalidDicomError:
        if not explicit:
            return None
        raise LoadError(path, "not a DICOM file (no 'DICM' marker after the preamble)") from None
    except Exception as exc:
        # pydicom parses elements lazily: a corrupt header surfaces as any exception type,
        # at dcmread or at the first attribute access (in _header_of). In a folder, a file
        # without the marker that fails is not DICOM; one with the marker is a broken slice.
        if not marked and not explicit:
            return None
        raise LoadError(path, f"corrupt or truncated DICOM header ({one_line(exc)})") from None


def _header_of(path: Path, ds: Any) -> _Header:
    def text(keyword: str) -> str:
        value = ds.get(keyword)
        return "" if value is None else str(value).strip()

    number = ds.get("SeriesNumber")
    frames = 0
    if "Rows" in ds and "Columns" in ds:
        frames = int(ds.get("NumberOfFrames") or 1)
    meta = getattr(ds, "file_meta", None)
    sop_class = ds.get("SOPClassUID") or (meta.get("MediaStorageSOPClassUID") if meta else None)
    syntax = meta.get("TransferSyntaxUID") if meta is not None else None
    return _Header(
        path=path,
        ds=ds,
        series_uid=text("SeriesInstanceUID"),
        series_number=int(number) if number not in (None, "") else None,
        description=text("SeriesDescription"),
        modality=text("Modality"),
        kind=getattr(sop_class, "name", "") or str(sop_class or "DICOM object"),
        instance_uid=text("SOPInstanceUID"),
        frames=frames,
        has_pixels=any(tag in ds for tag in _PIXEL_TAGS),
        transfer_syntax=str(syntax or ""),
    )


def _choose_series(
    source: Path, headers: list[_Header], series: str | int | None, explicit: bool
) -> list[_Header]:
    images = [h for h in headers if h.frames > 0]
    if not images:
        if len(headers) == 1 and explicit:
            raise LoadError(
                source, f"a DICOM {headers[0].kind} object without pixel data, not an image"
            )
        kinds = sorted({h.kind for h in headers})
        found = f" (only {len(headers)} without pixel data: {', '.join(kinds)})" if kinds else ""
        raise LoadError(source, f"no DICOM image found{found}")
    groups: dict[str, list[_Header]] = {}
    for h in images:
        groups.setdefault(h.series_uid, []).append(h)
    if series is None:
        if len(groups) == 1:
            return images
        raise LoadError(
            source,
            f"{len(groups)} series found; pick one with --series UID|NUMBER: " + _describe(groups),
        )
    wanted = str(series).strip()
    if wanted in groups:
        return groups[wanted]
    matches = {
        uid: g
        for uid, g in groups.items()
        if g[0].series_number is not None and wanted == str(g[0].series_number)
    }
    if len(matches) == 1:
        return next(iter(matches.values()))
    if matches:
        raise LoadError(
            source, f"several series are numbered {wanted}; pick one by UID: {_describe(matches)}"
        )
    raise LoadError(source, f"no series {wanted!r} (UID or number); found: {_describe(groups)}")


def _refuse_broken_images(headers: list[_Header], series_uid: str) -> None:
    """An image-class file of the series with no image in it is a truncated slice."""
    for h in headers:
        same_series = h.series_uid in (series_uid, "")  # "": cut before its series UID
        if h.frames == 0 and same_series and "Image Storage" in h.kind:
            raise LoadError(h.path, f"a {h.kind} file without an image (a truncated file?)")


def _describe(groups: dict[str, list[_Header]]) -> str:
    def key(item: tuple[str, list[_Header]]) -> tuple[int, str]:
        number = item[1][0].series_number
        return (number if number is not None else -1, item[0])

    parts = []
    for uid, group in sorted(groups.items(), key=key):
        h = group[0]
        number = "#?" if h.series_number is None else f"#{h.series_number}"
        desc = f' "{h.description}"' if h.description else ""
        count = sum(g.frames for g in group)
        parts.append(f"{number}{desc} {h.modality or '?'}, {count} slices, UID {uid or '?'}")
    return "; ".join(parts)


def _slices_of(header: _Header) -> list[_Slice]:
    """The 2-D images of one file, with their geometry and rescale (as plain values)."""
    ds, path = header.ds, header.path
    if not header.has_pixels:
        raise LoadError(path, "the DICOM image has no pixel data (a truncated file?)")
    try:
        return _read_slices(header, ds, path)
    except LoadError:
        raise
    except Exception as exc:
        # Lazy parsing of a corrupt element: any exception type (see _read_header).
        raise LoadError(path, f"unreadable DICOM image header ({one_line(exc)})") from None


def _read_slices(header: _Header, ds: Any, path: Path) -> list[_Slice]:
    samples = int(ds.get("SamplesPerPixel") or 1)
    if samples != 1:
        raise LoadError(path, f"a color image ({samples} samples per pixel) is not a volume")
    size = (int(ds.Rows), int(ds.Columns))
    bits = int(ds.get("BitsAllocated") or 0)
    pixel_type = (
        bits,
        int(ds.get("BitsStored") or bits),
        int(ds.get("PixelRepresentation") or 0),
        str(ds.get("PhotometricInterpretation") or ""),
    )
    number = ds.get("InstanceNumber")
    common = dict(
        path=path,
        instance_uid=header.instance_uid,
        instance_number=int(number) if number not in (None, "") else None,
        size=size,
        pixel_type=pixel_type,
        transfer_syntax=header.transfer_syntax,
    )
    shared = _first_item(ds, "SharedFunctionalGroupsSequence")
    per_frame = ds.get("PerFrameFunctionalGroupsSequence")
    if header.frames == 1 and per_frame is None:
        return [
            _Slice(
                frame=None,
                name=path.name,
                orientation=_floats(path, ds, "ImageOrientationPatient", 6, required=False),
                position=_floats(path, ds, "ImagePositionPatient", 3, required=False),
                pixel_spacing=pixel_spacing(path, ds),
                slope=_rescale(path, ds, "RescaleSlope", 1.0),
                intercept=_rescale(path, ds, "RescaleIntercept", 0.0),
                slice_step=slice_step(path, ds),
                **common,
            )
        ]
    if per_frame is not None and len(per_frame) != header.frames:
        raise LoadError(
            path,
            f"NumberOfFrames is {header.frames} but there are {len(per_frame)} per-frame "
            "functional groups",
        )
    slices = []
    for f in range(header.frames):
        frame_group = per_frame[f] if per_frame is not None else None

        def find(sequence: str, keyword: str, frame_group: Any = frame_group) -> Any:
            """The item of a functional group holding ``keyword``: per-frame, shared, top."""
            for item in (_first_item(frame_group, sequence), _first_item(shared, sequence), ds):
                if item is not None and keyword in item:
                    return item
            return None

        plane = find("PlanePositionSequence", "ImagePositionPatient")
        orient = find("PlaneOrientationSequence", "ImageOrientationPatient")
        measures = find("PixelMeasuresSequence", "PixelSpacing")
        value = find("PixelValueTransformationSequence", "RescaleSlope")
        step = find("PixelMeasuresSequence", "SpacingBetweenSlices") or find(
            "PixelMeasuresSequence", "SliceThickness"
        )
        slices.append(
            _Slice(
                frame=f,
                name=f"{path.name} frame {f + 1}",
                orientation=None
                if orient is None
                else _floats(path, orient, "ImageOrientationPatient", 6),
                position=None if plane is None else _floats(path, plane, "ImagePositionPatient", 3),
                pixel_spacing=pixel_spacing(path, ds if measures is None else measures),
                slope=_rescale(path, value, "RescaleSlope", 1.0),
                intercept=_rescale(path, value, "RescaleIntercept", 0.0),
                slice_step=None if step is None else slice_step(path, step),
                **common,
            )
        )
    return slices


def _first_item(ds: Any, keyword: str) -> Any:
    if ds is None:
        return None
    seq = ds.get(keyword)
    return seq[0] if seq else None


def _floats(
    path: Path, ds: Any, keyword: str, count: int, *, required: bool = True
) -> tuple[float, ...] | None:
    value = ds.get(keyword)
    if value is None and not required:
        return None
    if value is None:
        raise LoadError(path, f"no {keyword}: the image has no place in the patient")
    values = tuple(float(v) for v in (value if isinstance(value, Sequence) else [value]))
    if len(values) != count or not np.isfinite(values).all():
        raise LoadError(path, f"invalid {keyword} {list(values)}")
    return values


def _rescale(path: Path, ds: Any, keyword: str, default: float) -> float:
    value = None if ds is None else ds.get(keyword)
    if value in (None, ""):
        return default
    number = float(value)
    if not np.isfinite(number) or (keyword == "RescaleSlope" and number == 0):
        raise LoadError(path, f"invalid {keyword} {value}")
    return number


def _check_uniform(source: Path, slices: list[_Slice]) -> None:
    """Refuse a series mixing image sizes, orientations, pixel spacings or pixel types."""
    if len(slices) < 2:
        raise LoadError(source, "a single slice is not a volume")
    check_sizes(source, [(s.name, s.size) for s in slices])
    first = slices[0]
    for what, get, same in (
        ("pixel types (bits, stored, signed, photometric)", lambda s: s.pixel_type, _equal),
        ("orientations", lambda s: s.orientation, _close(1e-4)),
        ("pixel spacings", lambda s: s.pixel_spacing, _close(1e-4)),
    ):
        odd = next((s for s in slices if not same(get(s), get(first))), None)
        if odd is not None:
            raise LoadError(
                source,
                f"one series mixes {what}: {first.name} has {_show(get(first))}, "
                f"{odd.name} has {_show(get(odd))}",
            )


def _equal(a: object, b: object) -> bool:
    return a == b


def _close(tol: float) -> Any:
    def close(a: Any, b: Any) -> bool:
        if a is None or b is None:
            return a is b
        return bool(np.allclose(a, b, rtol=0, atol=tol))

    return close


def _show(value: tuple | None) -> str:
    if value is None:
        return "none"
    if len(value) == 2 and all(isinstance(v, int) for v in value):
        return f"{value[0]}x{value[1]}"
    return str(tuple(round(v, 4) if isinstance(v, float) else v for v in value))


def _drop_repeated_instances(slices: list[_Slice]) -> tuple[list[_Slice], int]:
    """Keep one copy of each (SOPInstanceUID, frame): the same image saved twice."""
    seen: set[tuple[str, int | None]] = set()
    kept = []
    for s in slices:
        key = (s.instance_uid, s.frame)
        if s.instance_uid and key in seen:
            continue
        seen.add(key)
        kept.append(s)
    return kept, len(slices) - len(kept)


def _check_decoders(pydicom: Any, slices: list[_Slice]) -> None:
    """A LoadError naming the package to install when a compressed syntax has no decoder."""
    from pydicom.pixels import get_decoder
    from pydicom.uid import UID

    for syntax in sorted({s.transfer_syntax for s in slices if s.transfer_syntax}):
        uid = UID(syntax)
        path = next(s.path for s in slices if s.transfer_syntax == syntax)
        try:
            if not uid.is_compressed:
                continue
        except ValueError:  # pydicom: "UID is not a transfer syntax"
            raise LoadError(path, f"unknown transfer syntax {syntax}") from None
        try:
            available = get_decoder(uid).is_available
        except NotImplementedError:
            raise LoadError(
                path, f"pixel data in an unsupported transfer syntax: {uid.name or uid}"
            ) from None
        if not available:
            family = next((k for k in _DECODER_PACKAGES if k in uid.name), "JPEG")
            raise LoadError(
                path,
                f"no decoder for {uid.name} pixel data is installed: {INSTALL_HINT} "
                f"(pip install {_DECODER_PACKAGES[family]})",
            )


def _output_dtype(raw: np.dtype, slices: list[_Slice]) -> np.dtype:
    """The stored type when no rescale applies; an integer type when it stays whole; else f4."""
    slopes = {s.slope for s in slices}
    intercepts = {s.intercept for s in slices}
    if slopes == {1.0} and intercepts == {0.0}:
        return raw
    if slopes != {1.0} or any(b != int(b) for b in intercepts) or raw.kind not in "iu":
        return np.dtype(np.float32)
    bits, stored, signed = slices[0].pixel_type[:3]
    stored = min(stored or raw.itemsize * 8, raw.itemsize * 8)
    lo, hi = (-(2 ** (stored - 1)), 2 ** (stored - 1) - 1) if signed else (0, 2**stored - 1)
    lo, hi = lo + min(intercepts), hi + max(intercepts)
    for candidate in (np.int16, np.int32):
        info = np.iinfo(candidate)
        if info.min <= lo and hi <= info.max:
            return np.dtype(candidate)
    return np.dtype(np.float64)


def _decode(
    datasets: dict[Path, Any],
    ordered: list[_Slice],
    *,
    workers: int | None,
    progress: bool | None,
    step: int = 1,
) -> np.ndarray:
    """Decode every file once, in parallel, into a rescaled ``(k, rows, cols)`` stack.

    ``step``: keep every n-th row and column of each slice (``--downsample``).
    """
    by_file: dict[Path, list[tuple[int, _Slice]]] = {}
    for k, s in enumerate(ordered):
        by_file.setdefault(s.path, []).append((k, s))
    paths = list(by_file)

    # The first file fixes the output type (pixel_array's dtype, then the rescale).
    first = _pixels(datasets[paths[0]], paths[0], by_file[paths[0]])
    dtype = _output_dtype(first.dtype, ordered)
    rows, cols = (-(-n // step) for n in ordered[0].size)
    out = np.empty((len(ordered), rows, cols), dtype=dtype)

    def fill(path: Path, pixels: np.ndarray | None = None) -> None:
        if pixels is None:
            pixels = _pixels(datasets[path], path, by_file[path])
        for k, s in by_file[path]:
            _store(out, k, pixels[0 if s.frame is None else s.frame, ::step, ::step], s)

    # Threads do not pay with today's decoders, measured on 2 cores: pylibjpeg-openjpeg and
    # Pillow hold the GIL while decoding JPEG 2000 (ct-abdomen 0.47 s with 1, 2 or 4
    # threads), and uncompressed reads are Python parsing (mr-head 0.25 s with 1 thread,
    # 0.29 s with 2, 0.36 s with 4). Compressed series are decoded in worker *processes*
    # instead, which sidesteps the GIL; a process costs ~0.3 s to start, so only long series
    # (``PARALLEL_MIN_FILES``) or an explicit ``workers`` use them.
    n = _worker_count(workers, paths, ordered)
    with ProgressLine("reading DICOM", len(paths), enabled=progress) as bar:
        fill(paths[0], first)
        bar.advance()
        rest = paths[1:]
        if n <= 1 or len(rest) < 2:
            for p in rest:
                fill(p)
                bar.advance()
        else:
            done = 0
            try:
                for p, (pixels, problem) in zip(rest, _decode_in_processes(rest, n)):  # noqa: B905
                    if problem is not None:
                        raise LoadError(p, problem)
                    fill(p, _check_pixels(pixels, p, by_file[p]))
                    bar.advance()
                    done += 1
            except _PoolUnavailable:
                for p in rest[done:]:
                    fill(p)
                    bar.advance()
    return out


PARALLEL_MIN_FILES = 64


class _PoolUnavailable(Exception):
    """Worker processes cannot run here; decode in this process instead."""


def _decode_in_processes(paths: list[Path], n: int):
    """Yield ``(pixels, problem)`` per path, in order, decoded by ``n`` worker processes.

    Raises _PoolUnavailable when the pool breaks (e.g. from an interactive session whose
    main module a spawned worker cannot re-import); the caller decodes the rest itself.
    """
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    ctx = multiprocessing.get_context("spawn")  # fork is unsafe beside numba's threads
    try:
        with ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
            yield from pool.map(_decode_file, paths, chunksize=4)
    except (BrokenProcessPool, OSError, RuntimeError):
        raise _PoolUnavailable from None


def _worker_count(workers: int | None, paths: list[Path], ordered: list[_Slice]) -> int:
    """Processes for decoding: explicit ``workers``, else all cores for long compressed series."""
    if workers is not None:
        return max(int(workers), 1)
    compressed = any(_is_compressed(s.transfer_syntax) for s in ordered)
    if compressed and len(paths) >= PARALLEL_MIN_FILES:
        return min(os.cpu_count() or 1, 8)
    return 1


def _is_compressed(syntax: str) -> bool:
    from pydicom.uid import UID

    try:
        return bool(syntax) and UID(syntax).is_compressed
    except ValueError:
        return False


def _decode_file(path: Path) -> tuple[np.ndarray | None, str | None]:
    """Worker-process side: (pixels, None) or (None, problem). Errors travel as text, since a
    LoadError does not survive pickling."""
    import pydicom

    try:
        ds = pydicom.dcmread(path)
        return _raw_pixels(ds, path), None
    except LoadError as e:
        return None, e.problem
    except Exception as exc:  # noqa: BLE001 - any decoder failure is a bad file
        return None, f"cannot decode the pixel data ({one_line(exc)})"


def _pixels(ds: Any, path: Path, slices: list[tuple[int, _Slice]]) -> np.ndarray:
    """A file's decoded pixels as ``(frames, rows, cols)``, problems as LoadErrors."""
    return _check_pixels(_raw_pixels(ds, path), path, slices)


def _raw_pixels(ds: Any, path: Path, index: int | None = None) -> np.ndarray:
    """pydicom's pixel array of a dataset (or of the file ``ds``, only frame ``index`` of it
    when given), decoding problems as LoadErrors."""
    from pydicom.pixels import pixel_array

    try:
        pixels = pixel_array(ds, index=index)
        if not isinstance(ds, str | os.PathLike):
            for tag in _PIXEL_TAGS:  # the encoded bytes are not needed after decoding
                ds.pop(tag, None)
    except MemoryError:
        raise LoadError(path, "not enough memory to decode the pixel data") from None
    except Exception as exc:
        # pydicom and its plugins raise many types (AttributeError for no pixel data,
        # ValueError for a short one, RuntimeError from decoders...): each is a bad file.
        problem = one_line(exc)
        if "no 'Pixel Data'" in problem or "PixelData" in problem and "missing" in problem:
            raise LoadError(path, "the DICOM image has no pixel data") from None
        raise LoadError(path, f"cannot decode the pixel data ({problem})") from None
    return pixels


def _check_pixels(pixels: np.ndarray, path: Path, slices: list[tuple[int, _Slice]]) -> np.ndarray:
    """Decoded pixels as ``(frames, rows, cols)``, checked against the headers."""
    rows, cols = slices[0][1].size
    if pixels.ndim == 2:
        pixels = pixels[np.newaxis]
    frames = max(s.frame or 0 for _, s in slices) + 1
    if pixels.ndim != 3 or pixels.shape[1:] != (rows, cols) or len(pixels) < frames:
        raise LoadError(
            path, f"decoded pixels of shape {pixels.shape}, expected {frames} x {rows} x {cols}"
        )
    if pixels.dtype.kind not in "biuf":
        raise LoadError(path, f"unsupported pixel type {pixels.dtype}")
    return pixels


def _store(out: np.ndarray, k: int, pixels: np.ndarray, s: _Slice) -> None:
    """``out[k] = slope * pixels + intercept`` in ``out``'s type (integers clipped to it)."""
    if s.slope == 1.0 and s.intercept == 0.0 and pixels.dtype == out.dtype:
        out[k] = pixels
    elif out.dtype.kind in "iu":
        info = np.iinfo(out.dtype)
        shifted = pixels.astype(np.int64) + int(s.intercept)
        np.clip(shifted, info.min, info.max, out=shifted)
        out[k] = shifted
    else:
        np.multiply(pixels, s.slope, out=out[k], casting="unsafe")
        out[k] += out.dtype.type(s.intercept)


def open_dicom(
    path: PathLike | Sequence[PathLike],
    *,
    series: str | int | None = None,
    allow_gaps: bool = False,
    downsample: int = 1,
) -> DicomSource:
    """The series of :func:`read_dicom` (the same options, checks, order, rescale, geometry
    and resampling) as a :class:`DicomSource`: headers are read here, and one slice decoded
    to know the voxel type; the rest is decoded slab by slab."""
    return DicomSource(
        _plan_series(path, series=series, allow_gaps=allow_gaps, downsample=downsample)
    )


class DicomSource(SlabSource):
    """A DICOM series decoded one slice (one file, or one frame) at a time, front to back.

    Slabs hold the values :func:`read_dicom` returns: the rescaled slices in stacking
    order, or, where the spacing is uneven (or gaps are allowed), the float32 slices
    interpolated linearly from the two decoded slices around each; only those two are kept
    between slabs. The reader's notes (resampling, repeated files) are warned once, here.
    """

    def __init__(self, series_plan: _SeriesPlan) -> None:
        # Slices are decoded from their files: the first pass's datasets are not kept.
        self._series = series_plan = dataclasses.replace(series_plan, datasets={})
        plan, step = series_plan.plan, series_plan.step
        ordered = series_plan.ordered
        self.source = str(series_plan.source)
        self.geometry_assumed = series_plan.assumed
        self.affine = downsample_affine(plan.affine, step)
        self._grid = None if plan.grid is None else plan.grid[::step]
        # The slices the stack holds: every n-th, unless all are needed to interpolate.
        self._stacked = ordered[::step] if plan.grid is None else ordered
        first = self._raw(self._stacked[0])
        self._stack_dtype = _output_dtype(first.dtype, self._stacked)
        self.dtype = np.dtype(np.float32) if self._grid is not None else self._stack_dtype
        rows, cols = (-(-n // step) for n in ordered[0].size)
        nz = len(self._stacked) if self._grid is None else len(self._grid)
        self.shape = (nz, rows, cols)
        for note in series_plan.notes:
            warnings.warn(note, VomkitWarning, stacklevel=3)

    def _raw(self, s: _Slice) -> np.ndarray:
        """The decoded pixels of one slice, ``(1, rows, cols)``, read from its file now."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pixels = _raw_pixels(s.path, s.path, index=s.frame)
        return _check_pixels(pixels, s.path, [(0, dataclasses.replace(s, frame=None))])

    def _slice(self, k: int) -> np.ndarray:
        """Stacked slice ``k``, rescaled into the stack's type, rows and columns strided."""
        s, step = self._stacked[k], self._series.step
        out = np.empty((1, *self.shape[1:]), dtype=self._stack_dtype)
        _store(out, 0, self._raw(s)[0, ::step, ::step], s)
        return out[0]

    def slabs(self, thickness: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        k = int(thickness or self.default_thickness())
        nz = self.shape[0]
        kept: dict[int, np.ndarray] = {}  # decoded slices around the grid position
        positions = self._series.plan.positions
        for z0 in range(0, nz, k):
            out = np.empty((min(k, nz - z0), *self.shape[1:]), dtype=self.dtype)
            for m in range(len(out)):
                if self._grid is None:
                    out[m] = self._slice(z0 + m)
                    continue
                z = self._grid[z0 + m]
                hi = int(
                    np.clip(np.searchsorted(positions, z, side="right"), 1, len(positions) - 1)
                )
                lo = hi - 1
                for i in [i for i in kept if i < lo]:
                    del kept[i]
                pair = [kept[i] if i in kept else self._slice(i) for i in (lo, hi)]
                kept[lo], kept[hi] = pair
                out[m] = resample_slices(np.stack(pair), positions[[lo, hi]], np.array([z]))[0]
            yield z0, out
