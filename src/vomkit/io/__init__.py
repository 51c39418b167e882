"""File formats -> :class:`~vomkit.volume.Volume` (and label volumes on the same grid).

``load`` picks a reader from :data:`READERS`, the registry of supported formats
(:mod:`.registry`): the first :class:`Reader` whose ``accepts(path)`` is true reads the file.
A new format is one module with a ``read_...(path) -> Volume`` function and one ``Reader``
entry in the registry; a format that is a folder (a DICOM series) gives its own ``matches``
predicate instead of suffixes. A reader checks the memory the volume needs from its header
(:func:`check_memory`) and hands its array to :func:`make_volume`, which every reader shares
(``docs/extending.md`` shows one, as tested code).
Reader options (``spacing``, ``shape``, ``series``, ...) are keywords of ``load`` passed to the
reader that declares them in ``Reader.options``; an option the format does not take is an error.
Every reader takes ``downsample`` (:data:`COMMON_OPTIONS`) and checks, from the header, the
memory the volume needs as rendered against the limit (:mod:`._memory`).

A reader's optional ``open(path, **options)`` reads by windows (:func:`open_lazy`, behind
:func:`vomkit.open`): it returns a :class:`~vomkit.lazy.LazyVolume` over a store (nothing but
the header read), a :class:`~vomkit.io._stream.SlabSource` for a format read front to back,
or None where the file's variant only reads whole.

Every reader returns ``data`` indexed ``(z, y, x)`` in the file's dtype (native byte order)
and an affine from voxel index ``(i, j, k)`` to RAS+ millimetres, and raises
:class:`~vomkit.errors.LoadError` (one line naming the file) for anything it cannot read.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..volume import Structure, Volume
from . import omezarr, remote
from ._common import check_downsample, check_memory, make_volume
from ._memory import limit_memory
from ._memory import memory_limit as memory_limit_in_force
from .label_windows import is_default_affine as _is_default_affine
from .lazy_open import open_lazy, open_source, open_volume, write_converted
from .registry import (  # noqa: F401  (COMMON_OPTIONS, RAW, OME_ZARR: re-exported)
    COMMON_OPTIONS,
    OME_ZARR,
    RAW,
    READERS,
    Reader,
    _stem,
    check_options,
    mask_files,
    reader_for,
    supported_formats,
)

__all__ = [
    "READERS",
    "Reader",
    "check_memory",
    "make_volume",
    "load",
    "load_labels",
    "labels_on_grid",
    "open_lazy",
    "open_source",
    "open_volume",
    "reader_for",
    "supported_formats",
    "write_converted",
]

PathLike = str | os.PathLike[str]


def load(
    path: PathLike,
    *,
    labels: PathLike | None = None,
    memory_limit: str | int | None = None,
    **options: object,
) -> Volume:
    """Read a volume file, and optionally a label volume on the same grid.

    Args:
        path: a file in one of the :func:`supported_formats`, or a URL (``s3://...``,
            ``https://...``; :mod:`vomkit.io.remote`) of one.
        labels: an optional label map or binary mask, read with :func:`load_labels`.
        options: reader options, e.g. ``spacing=(sx, sy, sz)`` for ``.npy``/TIFF/raw,
            ``shape=(x, y, z), dtype="uint16"`` for raw files (which they select whatever
            the suffix), ``series=...`` for DICOM, ``downsample=n`` for every format (keep
            every n-th voxel along each axis, applied while reading where the format allows;
            spacing and affine follow). Options set to None are ignored.
        memory_limit: the most memory the volume may take as rendered, e.g. ``"8GB"`` or
            bytes; default ``VOMKIT_MEMORY_LIMIT``, else half the available memory (see
            :mod:`vomkit.io._memory` for the estimate).

    Returns:
        A Volume indexed ``(z, y, x)`` with its RAS+ affine; ``source`` is ``str(path)``.

    Raises:
        LoadError: the file is missing, unreadable, of an unknown type, not 3-D, too large
            for the memory limit (the message gives the ``--downsample`` factor that fits),
            holds no finite value or an unsupported voxel type; or an option does not apply
            to the file's format. NaN and infinite voxels are replaced with a
            :class:`~vomkit.errors.VomkitWarning` (the lowest/highest finite value).
    """
    if remote.is_url(path) and omezarr.is_zarr_url(path):  # read in place, one level
        options = {k: v for k, v in options.items() if v is not None}
        check_options(OME_ZARR, path, options)
        if "downsample" in options:
            options["downsample"] = check_downsample(path, options["downsample"])
        with limit_memory(memory_limit):
            volume = omezarr.read_ome_zarr(path, **options)
        return volume if labels is None else load_labels(labels, volume)
    if remote.is_url(path):
        local = remote.fetch(path)
        with remote.reading(path, local):
            volume = load(local, memory_limit=memory_limit, **options)
        volume = dataclasses.replace(volume, source=path)
        return volume if labels is None else load_labels(labels, volume)
    p = Path(path)
    options = {k: v for k, v in options.items() if v is not None}
    reader = reader_for(p, **options)
    if "downsample" in options:
        options["downsample"] = check_downsample(p, options["downsample"])
    with limit_memory(memory_limit):
        memory_limit_in_force()  # a malformed VOMKIT_MEMORY_LIMIT is refused as such, first
        volume = reader.read(p, **options)
        if labels is not None:
            volume = load_labels(labels, volume)
    return volume


def load_labels(path: PathLike, image: Volume) -> Volume:
    """``image`` with the label volume in ``path`` (any supported format) attached.

    ``path`` is a label map, a binary mask, a 3D Slicer ``.seg.nrrd`` or a folder of binary
    masks. Labels hold non-negative integer ids (float files with integer values, e.g. 0/1
    masks, are accepted and cast to int32). A binary mask (0/1 or 0/255) becomes label id 1,
    named after the file (``aorta.nii.gz`` -> "aorta"); a ``.seg.nrrd`` brings its segment
    names and colors; in another multi-label map each id present is named ``"label <id>"``.
    A folder of masks becomes one map: ids 1..N in natural name order (``mask2`` before
    ``mask10``), named after the files; where masks overlap, the later file wins.

    Labels pair with the image through world coordinates: the label map is resampled onto
    the image grid, nearest neighbour, through the two affines (a permuted or mirrored copy
    of the grid, e.g. an LPS-first mask next to a RAS NIfTI, is reindexed exactly). Label
    files without geometry (``.npy``, raw, TIFF) pair by voxel index and must match the
    image's shape.

    Raises:
        LoadError: unreadable file, non-integer or negative ids, another shape (files
            without geometry), or label and image boxes that do not overlap in the world.
    """
    if remote.is_url(path):
        local = remote.fetch(path)
        with remote.reading(path, local):
            return load_labels(local, image)
    p = Path(path)
    if p.is_dir() and not any(r.accepts(p) for r in READERS):
        return _mask_folder(p, image)
    reader = reader_for(p)
    label_volume = reader.read(p)
    labels = _integer_labels(p, label_volume.data)
    labels = _on_image_grid(p, labels, label_volume.affine, image, by_index=not reader.geometry)
    if label_volume.labels is not None and label_volume.structures:
        return image.with_labels(labels, label_volume.structures)
    ids = _ids_present(labels)
    if ids == [255]:  # a 0/255 mask, as image editors save them
        labels, ids = (labels != 0).astype(np.uint8), [1]
    if set(ids) <= {1}:
        structures: tuple[Structure, ...] = (Structure(id=1, name=_stem(p)),)
    else:
        structures = tuple(Structure(id=i, name=f"label {i}") for i in ids)
    return image.with_labels(labels, structures)


def labels_on_grid(
    labels: np.ndarray, affine: np.ndarray, image: Volume, *, source: object = "labels"
) -> np.ndarray:
    """A label array ``(z, y, x)`` whose voxel-to-world ``affine`` is given, on ``image``'s
    grid, paired as :func:`load_labels` pairs a label file: a permuted or mirrored copy of
    the grid is reindexed exactly, any other grid resampled nearest neighbour through world
    space (0 outside the label box). ``labels`` is not changed; the result may share it.

    Raises:
        LoadError: naming ``source``, when the label box does not overlap the image's.
    """
    return _on_image_grid(source, np.asarray(labels), np.asarray(affine, float), image,
                          by_index=False)  # fmt: skip


def _mask_folder(folder: Path, image: Volume) -> Volume:
    """One label map from a folder of binary masks (see :func:`load_labels`)."""
    files = mask_files(folder)
    labels = np.zeros(image.shape, dtype=np.uint8 if len(files) < 256 else np.uint16)
    for sid, file in enumerate(files, start=1):
        reader = reader_for(file)
        mask = reader.read(file)
        on_grid = _on_image_grid(file, mask.data, mask.affine, image, by_index=not reader.geometry)
        labels[on_grid != 0] = sid  # later files win where masks overlap
    structures = tuple(Structure(id=i, name=_stem(f)) for i, f in enumerate(files, start=1))
    return image.with_labels(labels, structures)


def _on_image_grid(
    path: Path, labels: np.ndarray, affine: np.ndarray, image: Volume, *, by_index: bool
) -> np.ndarray:
    """The label array ``(z, y, x)`` resampled onto the image's voxels through world space.

    ``inv(label affine) @ image affine`` maps image voxel indices to label voxel indices.
    When it is (close to) the identity, or a signed permutation mapping one index box onto
    the other, both files hold the same grid and the labels are transposed and flipped to
    match (exact, no resampling). Otherwise each image voxel takes the label of the nearest
    label voxel centre, 0 outside the label box. ``by_index``: the label file has no
    geometry; voxels pair by index and the shapes must match. So do labels of the image's
    shape whose affine is what a file without geometry gets (a positive diagonal, origin 0:
    an NRRD without ``space directions``).
    """
    default_geometry = _is_default_affine(affine) and labels.shape == image.shape
    if by_index or default_geometry:
        if labels.shape != image.shape:
            raise LoadError(
                path,
                f"label volume of shape {labels.shape} (z, y, x) does not share the image grid "
                f"{image.shape} of {image.source} (the file has no world coordinates to "
                "resample through)",
            )
        return labels
    index_map = np.linalg.solve(affine, image.affine)
    aligned = _permuted_grid(labels, index_map, image.shape)
    if aligned is not None:
        return aligned
    resampled, inside = _resample_nearest(labels, index_map, image.shape)
    if not inside:
        raise LoadError(
            path,
            f"the label volume does not overlap the image {image.source} in world coordinates "
            "(check that both files come from the same scan)",
        )
    return resampled


def _permuted_grid(
    labels: np.ndarray, index_map: np.ndarray, image_shape: tuple[int, ...]
) -> np.ndarray | None:
    """The labels reindexed, when ``index_map`` permutes/flips one index box onto the other."""
    rotation, offset = index_map[:3, :3], index_map[:3, 3]
    axes = np.round(rotation)
    is_signed_permutation = (
        np.allclose(rotation, axes, atol=1e-3)
        and (np.abs(axes).sum(axis=0) == 1).all()
        and (np.abs(axes).sum(axis=1) == 1).all()
    )
    if not is_signed_permutation:
        return None
    label_xyz = labels.T  # index (i, j, k) like the affine
    source_axis = np.abs(axes).argmax(axis=0)  # label axis that image axis a runs along
    flipped = axes[source_axis, np.arange(3)] < 0
    sizes = np.array(label_xyz.shape)[source_axis]
    expected_offset = np.where(flipped, sizes - 1, 0)
    if not np.allclose(offset[source_axis], expected_offset, atol=1e-2):
        return None
    if tuple(sizes[::-1]) != tuple(image_shape):
        return None
    aligned = label_xyz.transpose(source_axis)
    aligned = aligned[tuple(slice(None, None, -1) if f else slice(None) for f in flipped)]
    return np.ascontiguousarray(aligned.T)


def _resample_nearest(
    labels: np.ndarray, index_map: np.ndarray, image_shape: tuple[int, ...]
) -> tuple[np.ndarray, bool]:
    """Nearest-neighbour labels at every image voxel, one z slice at a time (bounded memory).

    Returns the ``(z, y, x)`` array and whether any image voxel fell inside the label box.
    """
    nz, ny, nx = image_shape
    lz, ly, lx = labels.shape
    out = np.zeros(image_shape, dtype=labels.dtype)
    rotation, offset = index_map[:3, :3], index_map[:3, 3]
    i = np.arange(nx, dtype=np.float64)
    j = np.arange(ny, dtype=np.float64)[:, None]
    plane = [rotation[a, 0] * i + rotation[a, 1] * j + offset[a] for a in range(3)]  # (ny, nx)
    inside_any = False
    for k in range(nz):
        # floor(x + 0.5): ties go up, the same way on every axis; 1e-6 absorbs rounding.
        li, lj, lk = (np.floor(plane[a] + rotation[a, 2] * k + 0.5 + 1e-6) for a in range(3))
        inside = (li >= 0) & (li < lx) & (lj >= 0) & (lj < ly) & (lk >= 0) & (lk < lz)
        if not inside.any():
            continue
        inside_any = True
        out[k][inside] = labels[
            lk[inside].astype(np.intp), lj[inside].astype(np.intp), li[inside].astype(np.intp)
        ]
    return out, inside_any


def _integer_labels(path: Path, labels: np.ndarray) -> np.ndarray:
    if np.issubdtype(labels.dtype, np.floating):
        if not np.array_equal(labels, np.round(labels)):
            raise LoadError(path, f"label volume must hold integer ids, got {labels.dtype} values")
        if labels.size and (labels.min() < 0 or labels.max() > np.iinfo(np.int32).max):
            raise LoadError(path, "label ids must lie in 0 .. 2**31 - 1")
        labels = labels.astype(np.int32)
    if labels.size and labels.min() < 0:
        raise LoadError(path, f"label ids must be >= 0, found {labels.min()}")
    if labels.size and labels.max() > np.iinfo(np.int32).max:
        raise LoadError(path, f"label ids must lie in 0 .. 2**31 - 1, found {labels.max()}")
    return labels


def _ids_present(labels: np.ndarray) -> list[int]:
    """Nonzero label ids present, ascending (bincount when ids are small: a sort is slow)."""
    top = int(labels.max()) if labels.size else 0
    if top <= 65535:
        counts = np.bincount(labels.ravel().astype(np.intp, copy=False), minlength=top + 1)
        return [int(i) for i in np.flatnonzero(counts) if i != 0]
    return [int(i) for i in np.unique(labels) if i != 0]
