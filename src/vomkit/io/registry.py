"""The registry of supported formats: one :class:`Reader` per format, in :data:`READERS`.

:func:`reader_for` picks the first reader whose ``accepts(path)`` is true (see
:mod:`vomkit.io` for what a reader gives). Adding a format is one ``Reader`` entry here.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import LoadError
from ..volume import Volume
from . import omezarr, remote, tiff
from .dicom import looks_like_dicom, open_dicom, read_dicom
from .metaimage import open_metaimage, read_metaimage
from .nifti import open_nifti, read_nifti
from .nrrd_format import open_nrrd, read_nrrd
from .numpy_format import open_npy, read_npy
from .raw import open_raw, read_raw
from .slicer_seg import read_seg_nrrd

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class Reader:
    """One supported file format.

    Attributes:
        name: the format's name in messages, e.g. ``"NIfTI"``.
        suffixes: file-name endings, lower case, e.g. ``(".nii", ".nii.gz")``; shown in
            messages and stripped from file names to name structures.
        read: ``read(path, **options) -> Volume``.
        matches: optional predicate on the path replacing the suffix test (for folders).
        options: the keyword options ``read`` takes (``"spacing"``, ``"series"``, ...).
        geometry: False for formats without world coordinates (``.npy``, raw, TIFF): their
            label maps pair with an image by voxel index, not through the affines.
        open: optional ``open(path, **options)`` reading by windows (see the module
            docstring); None: the format is read whole, by ``read``.
    """

    name: str
    suffixes: tuple[str, ...]
    read: Callable[..., Volume]
    matches: Callable[[Path], bool] | None = None
    options: tuple[str, ...] = ()
    geometry: bool = True
    open: Callable[..., object] | None = None

    def accepts(self, path: Path) -> bool:
        if self.matches is not None:
            return self.matches(path)
        return not path.is_dir() and path.name.lower().endswith(self.suffixes)


_RAW_OPTIONS = ("shape", "dtype", "endian", "spacing", "offset")
RAW = Reader("raw", (".raw",), read_raw, options=_RAW_OPTIONS, geometry=False, open=open_raw)


def _open_ome_zarr(path, *, level=None, **options):
    """Every level of an OME-Zarr (``level`` picks the one ``read`` loads: all are kept); the
    chunk cache of each level's store takes a 32nd of the memory budget at most (a frame reads
    one level; its data and labels)."""
    from ..memory import memory_budget

    budget = memory_budget()
    if budget is not None and "cache_bytes" not in options:
        options["cache_bytes"] = int(min(omezarr.DEFAULT_CACHE_BYTES, budget // 32))
    return omezarr.open_ome_zarr(path, **options)


OME_ZARR = Reader(
    "OME-Zarr", omezarr.SUFFIXES, omezarr.read_ome_zarr, matches=omezarr.is_ome_zarr,
    options=omezarr.OPTIONS, open=_open_ome_zarr,
)  # fmt: skip

READERS: list[Reader] = [
    Reader("NIfTI", (".nii", ".nii.gz"), read_nifti, open=open_nifti),
    Reader("3D Slicer segmentation", (".seg.nrrd",), read_seg_nrrd),
    Reader("NRRD", (".nrrd", ".nhdr"), read_nrrd, open=open_nrrd),
    Reader("MetaImage", (".mha", ".mhd"), read_metaimage, open=open_metaimage),
    Reader(
        "TIFF",
        tiff.SUFFIXES,
        tiff.read_tiff,
        options=("spacing",),
        geometry=False,
        open=tiff.open_tiff,
    ),
    OME_ZARR,  # a folder: before the other folder formats
    Reader(
        "TIFF folder",
        (),
        tiff.read_tiff,
        matches=tiff.is_tiff_folder,
        options=("spacing",),
        geometry=False,
        open=tiff.open_tiff,
    ),
    Reader("NumPy", (".npy",), read_npy, options=("spacing",), geometry=False, open=open_npy),
    Reader(
        "DICOM",
        (".dcm",),
        read_dicom,
        matches=looks_like_dicom,
        options=("series", "allow_gaps"),
        open=open_dicom,
    ),
    RAW,
]


def supported_formats() -> str:
    """The supported formats for messages: ``"NIfTI (.nii, .nii.gz), NRRD (...), ..."``."""
    return ", ".join(
        f"{r.name} ({', '.join(r.suffixes)})" if r.suffixes else r.name for r in READERS
    )


# Options every reader takes (each read function has the keyword).
COMMON_OPTIONS = ("downsample",)


def reader_for(path: PathLike, **options: object) -> Reader:
    """The :class:`Reader` for ``path`` that takes ``options`` (None values ignored).

    Raw options (``shape``, ``dtype``) select the raw reader for a file whose suffix no
    other format claims. A URL is fetched (:mod:`.remote`: a copy fetched before is reused)
    and its copy's reader returned.

    Raises:
        LoadError: missing or unreadable path, unknown format, or an option the format
            does not take.
    """
    if remote.is_url(path):
        if omezarr.is_zarr_url(path):  # read in place, never fetched whole
            check_options(OME_ZARR, path, {k: v for k, v in options.items() if v is not None})
            return OME_ZARR
        local = remote.fetch(path)
        with remote.named_as(path, local):
            return reader_for(local, **options)
    p = Path(path)
    given = sorted(k for k, v in options.items() if v is not None)
    try:
        reader = _reader_for(p)
    except LoadError:
        if not ({"shape", "dtype"} & set(given)) or p.is_dir() or not p.exists():
            raise
        reader = RAW
    check_options(reader, p, dict.fromkeys(given))
    return reader


def check_options(reader: Reader, path: object, options: dict) -> None:
    """A :class:`LoadError` for an option in ``options`` that ``reader`` does not take."""
    unknown = [k for k in sorted(options) if k not in (*reader.options, *COMMON_OPTIONS)]
    if unknown:
        takes = [f"{r.name}: {', '.join(r.options)}" for r in READERS if r.options]
        takes.append(f"all: {', '.join(COMMON_OPTIONS)}")
        raise LoadError(
            path,
            f"option {', '.join(unknown)} does not apply to {reader.name} files "
            f"(options by format: {'; '.join(takes)})",
        )


def _reader_for(path: Path) -> Reader:
    try:
        path.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise LoadError(path, "no such file or directory") from None
    except PermissionError:
        raise LoadError(path, "permission denied") from None
    except OSError as exc:
        raise LoadError(path, f"cannot access the file ({exc.strerror or exc})") from None
    for reader in READERS:
        if reader.accepts(path):
            return reader
    if path.is_dir():
        what = "is a directory, not a volume file"
    elif path.suffix:
        what = f"unsupported file type '{path.suffix}'"
    else:
        what = "unsupported file type (no suffix)"
    raise LoadError(path, f"{what}; supported formats: {supported_formats()}")


def mask_files(folder: Path) -> list[Path]:
    """The files of a folder of binary masks that a reader accepts, in natural order (hidden
    files and folders left out); a LoadError naming the folder when there are none."""
    try:
        entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    except OSError as exc:
        raise LoadError(folder, f"cannot list the folder ({exc.strerror or exc})") from None
    files = sorted(
        (p for p in entries if any(r.accepts(p) for r in READERS) and not p.is_dir()),
        key=tiff.natural_key,
    )
    if not files:
        raise LoadError(
            folder, f"the folder holds no mask files; supported formats: {supported_formats()}"
        )
    return files


def _stem(path: Path) -> str:
    """The file name without its format suffix: ``aorta.nii.gz`` -> ``aorta``."""
    name = path.name
    suffixes = sorted((s for r in READERS for s in r.suffixes), key=len, reverse=True)
    for suffix in suffixes:
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return path.stem
