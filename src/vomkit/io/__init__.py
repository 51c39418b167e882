"""File formats -> :class:`~vomkit.volume.Volume` (and label volumes on the same grid).

``load`` picks a reader from :data:`READERS`, the registry of supported formats: the first
:class:`Reader` whose ``accepts(path)`` is true reads the file. A new format is one module
with a ``read_...(path) -> Volume`` function and one ``Reader`` entry below; a format that
is a folder (a DICOM series) gives its own ``matches`` predicate instead of suffixes.

Every reader returns ``data`` indexed ``(z, y, x)`` in the file's dtype (native byte order)
and an affine from voxel index ``(i, j, k)`` to RAS+ millimetres, and raises
:class:`~vomkit.errors.LoadError` (one line naming the file) for anything it cannot read.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..volume import Structure, Volume
from .nifti import read_nifti
from .nrrd_format import read_nrrd
from .numpy_format import read_npy

__all__ = ["READERS", "Reader", "load", "load_labels", "supported_formats"]

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class Reader:
    """One supported file format.

    Attributes:
        name: the format's name in messages, e.g. ``"NIfTI"``.
        suffixes: file-name endings, lower case, e.g. ``(".nii", ".nii.gz")``; shown in
            messages and stripped from file names to name structures.
        read: ``read(path) -> Volume``.
        matches: optional predicate on the path replacing the suffix test (for folders).
    """

    name: str
    suffixes: tuple[str, ...]
    read: Callable[[Path], Volume]
    matches: Callable[[Path], bool] | None = None

    def accepts(self, path: Path) -> bool:
        if self.matches is not None:
            return self.matches(path)
        return not path.is_dir() and path.name.lower().endswith(self.suffixes)


READERS: list[Reader] = [
    Reader("NIfTI", (".nii", ".nii.gz"), read_nifti),
    Reader("NRRD", (".nrrd", ".nhdr"), read_nrrd),
    Reader("NumPy", (".npy",), read_npy),
]


def supported_formats() -> str:
    """The supported formats for messages: ``"NIfTI (.nii, .nii.gz), NRRD (...), ..."``."""
    return ", ".join(
        f"{r.name} ({', '.join(r.suffixes)})" if r.suffixes else r.name for r in READERS
    )


def load(path: PathLike, *, labels: PathLike | None = None) -> Volume:
    """Read a volume file, and optionally a label volume on the same grid.

    Args:
        path: a file in one of the :func:`supported_formats`.
        labels: an optional label map or binary mask, read with :func:`load_labels`.

    Returns:
        A Volume indexed ``(z, y, x)`` with its RAS+ affine; ``source`` is ``str(path)``.

    Raises:
        LoadError: the file is missing, unreadable, of an unknown type, not 3-D, too large
            for the available memory, or holds NaNs or an unsupported voxel type.
    """
    p = Path(path)
    volume = _reader_for(p).read(p)
    if labels is not None:
        volume = load_labels(labels, volume)
    return volume


def load_labels(path: PathLike, image: Volume) -> Volume:
    """``image`` with the label volume in ``path`` (any supported format) attached.

    The labels must lie on the image grid and hold non-negative integer ids
    (float files with integer values, e.g. 0/1 masks, are accepted and cast to int32).
    A binary mask (0/1 or 0/255) becomes label id 1, named after the file
    (``aorta.nii.gz`` -> "aorta");
    in a multi-label map each id present is named ``"label <id>"``.

    Where both files place the same voxel grid in the world but store its axes in another
    order or direction (a mask written LPS-first next to a RAS NIfTI), the labels are
    reindexed through the two affines; otherwise voxels pair by index and the shapes must
    match.
    """
    p = Path(path)
    labels = _on_image_grid(_reader_for(p).read(p), image)
    if labels.shape != image.shape:
        raise LoadError(
            p,
            f"label volume of shape {labels.shape} (z, y, x) does not share the image grid "
            f"{image.shape} of {image.source}",
        )
    labels = _integer_labels(p, labels)
    ids = _ids_present(labels)
    if ids == [255]:  # a 0/255 mask, as image editors save them
        labels, ids = (labels != 0).astype(np.uint8), [1]
    if set(ids) <= {1}:
        structures: tuple[Structure, ...] = (Structure(id=1, name=_stem(p)),)
    else:
        structures = tuple(Structure(id=i, name=f"label {i}") for i in ids)
    return image.with_labels(labels, structures)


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


def _on_image_grid(label_volume: Volume, image: Volume) -> np.ndarray:
    """The label array indexed like the image's voxels, shape ``(z, y, x)``.

    ``inv(label.affine) @ image.affine`` maps image voxel indices to label voxel indices.
    When it is a signed permutation that maps the image's index box onto the label's, both
    files hold the same grid and the labels are transposed and flipped to match. Anything
    else (a label file without geometry, a ``.npy``) pairs voxels by index, unchanged.
    """
    labels = label_volume.data
    index_map = np.linalg.solve(label_volume.affine, image.affine)
    rotation, offset = index_map[:3, :3], index_map[:3, 3]
    axes = np.round(rotation)
    is_signed_permutation = (
        np.allclose(rotation, axes, atol=1e-3)
        and (np.abs(axes).sum(axis=0) == 1).all()
        and (np.abs(axes).sum(axis=1) == 1).all()
    )
    if not is_signed_permutation:
        return labels
    label_xyz = labels.T  # index (i, j, k) like the affine
    source_axis = np.abs(axes).argmax(axis=0)  # label axis that image axis a runs along
    flipped = axes[source_axis, np.arange(3)] < 0
    sizes = np.array(label_xyz.shape)[source_axis]
    expected_offset = np.where(flipped, sizes - 1, 0)
    if not np.allclose(offset[source_axis], expected_offset, atol=1e-2):
        return labels
    aligned = label_xyz.transpose(source_axis)
    aligned = aligned[tuple(slice(None, None, -1) if f else slice(None) for f in flipped)]
    return np.ascontiguousarray(aligned.T)


def _integer_labels(path: Path, labels: np.ndarray) -> np.ndarray:
    if np.issubdtype(labels.dtype, np.floating):
        if not np.array_equal(labels, np.round(labels)):
            raise LoadError(path, f"label volume must hold integer ids, got {labels.dtype} values")
        if labels.size and (labels.min() < 0 or labels.max() > np.iinfo(np.int32).max):
            raise LoadError(path, "label ids must lie in 0 .. 2**31 - 1")
        labels = labels.astype(np.int32)
    if labels.size and labels.min() < 0:
        raise LoadError(path, f"label ids must be >= 0, found {labels.min()}")
    return labels


def _ids_present(labels: np.ndarray) -> list[int]:
    """Nonzero label ids present, ascending (bincount when ids are small: a sort is slow)."""
    top = int(labels.max()) if labels.size else 0
    if top <= 65535:
        counts = np.bincount(labels.ravel().astype(np.intp, copy=False), minlength=top + 1)
        return [int(i) for i in np.flatnonzero(counts) if i != 0]
    return [int(i) for i in np.unique(labels) if i != 0]


def _stem(path: Path) -> str:
    """The file name without its format suffix: ``aorta.nii.gz`` -> ``aorta``."""
    name = path.name
    suffixes = sorted((s for r in READERS for s in r.suffixes), key=len, reverse=True)
    for suffix in suffixes:
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return path.stem
