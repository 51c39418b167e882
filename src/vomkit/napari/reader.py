"""The npe2 reader: vomkit's formats that napari's own readers do not serve, as napari layers.

napari's built-in reader claims ``*.nrrd``, ``*.nii``, ``*.mha`` and any folder, but reads
NRRD, NIfTI and MetaImage only through ITK (absent unless installed), and a DICOM series
folder, a TIFF stack or an OME-Zarr without their geometry: no scale, origin or orientation.
This reader claims those (the manifest's ``filename_patterns`` and ``accepts_directories``):

- NRRD and detached NRRD (``.nrrd``, ``.nhdr``), 3D Slicer segmentations (``.seg.nrrd``),
  NIfTI (``.nii``, ``.nii.gz``), MetaImage (``.mha``, ``.mhd``);
- folders vomkit reads: a DICOM series, a folder of TIFF slices, an OME-Zarr (a pyramid opens
  as a napari multiscale layer, read a chunk at a time).

Single TIFF files and ``.npy`` are napari's own: its reader opens them, without a reader
choice for every such file.

Each scan opens as an Image layer in napari's world millimetres (:func:`placement`: ``scale``
and ``translate`` for a grid along the world axes, else the affine of
:mod:`~vomkit.napari.geometry` with its rotation), and a label map as a Labels
layer named after its structures (the ``name`` feature) in their colors. A file vomkit cannot
read gives one line in napari's notification area and no layer.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import VomkitError
from ..lazy import LazyVolume, Store
from ..volume import Structure, Volume
from .geometry import napari_affine

#: File names the reader claims (``napari.yaml`` says the same).
SUFFIXES = (".nrrd", ".nhdr", ".nii", ".nii.gz", ".mha", ".mhd")
#: The folder formats of ``vomkit.io.READERS`` the reader claims.
FOLDER_FORMATS = ("DICOM", "OME-Zarr", "TIFF folder")
#: The metadata key of the layers the reader makes: the path and vomkit's affine.
METADATA_KEY = "vomkit"


def _one_path(path) -> Path | None:
    if isinstance(path, (str, os.PathLike)):
        return Path(path)
    paths = list(path)
    return Path(paths[0]) if len(paths) == 1 else None


def _folder_reader(path: Path):
    from .. import io

    try:
        reader = io.reader_for(path)
    except VomkitError:
        return None
    return reader if reader.name in FOLDER_FORMATS else None


def get_reader(path):
    """npe2's ``get_reader``: :func:`read_layers` for a path this reader claims, else None."""
    p = _one_path(path)
    if p is None:
        return None
    if p.is_dir():
        return read_layers if _folder_reader(p) is not None else None
    return read_layers if p.name.lower().endswith(SUFFIXES) else None


def _notify(message: str) -> None:
    from napari.utils.notifications import show_error

    show_error(message)


def read_layers(path) -> list[tuple]:
    """The layers of the scan at ``path`` (napari's LayerData tuples). A file vomkit cannot
    read: one line in the notification area, and napari's "nothing read" (``[(None,)]``)."""
    p = _one_path(path)
    try:
        if p is None:
            raise VomkitError("vomkit reads one scan at a time")
        return scan_layers(p)
    except VomkitError as e:
        _notify(str(e))
        return [(None,)]


def scan_layers(path: Path) -> list[tuple]:
    """The LayerData of ``path``: a pyramid of an OME-Zarr as a multiscale layer, anything
    else read whole by :func:`vomkit.load`. Raises VomkitError."""
    from .. import io

    reader = io.reader_for(path)
    if reader is io.OME_ZARR:
        lazy = io.open_lazy(path)
        if len(lazy.levels) > 1:
            return multiscale_layers(lazy, path)
    return volume_layers(io.load(path), path, labels_only=reader.name.endswith("segmentation"))


def _stem(path: Path) -> str:
    from ..io import _stem as stem

    return stem(path) or path.name


def placement(affine: np.ndarray) -> dict:
    """napari's layer arguments that place voxels as vomkit's ``affine`` does: ``scale`` and
    ``translate`` for a grid along the world axes (positive voxel sizes), else the whole
    ``affine`` (rotation, flips); both in napari's ``(z, y, x)`` order."""
    m = napari_affine(affine)
    linear = m[:3, :3]
    diagonal = np.diag(linear)
    if np.array_equal(linear, np.diag(diagonal)) and (diagonal > 0).all():
        return {"scale": tuple(float(v) for v in diagonal),
                "translate": tuple(float(v) for v in m[:3, 3])}  # fmt: skip
    return {"affine": m}


def _metadata(path: Path, affine: np.ndarray, volume) -> dict:
    return {
        METADATA_KEY: {
            "path": str(path),
            "affine": np.asarray(affine, dtype=float).tolist(),
            "geometry_assumed": getattr(volume, "geometry_assumed", None),
        }
    }


def structure_features(structures: tuple[Structure, ...], ids) -> dict:
    """The ``features`` of a Labels layer: the ``index`` (label value) and ``name`` of each
    structure present."""
    names = {s.id: s.name for s in structures}
    ids = [int(i) for i in ids]
    return {
        "index": np.array(ids, dtype=np.int64),
        "name": [names.get(i, f"label {i}") for i in ids],
    }


def structure_colormap(structures: tuple[Structure, ...], ids) -> dict | None:
    """napari's direct label colormap of the structures' colors, or None (napari's own
    colors) when any structure present has none."""
    colors = {s.id: s.color for s in structures}
    ids = [int(i) for i in ids]
    if not ids or any(colors.get(i) is None for i in ids):
        return None
    cmap = {i: (*colors[i], 1.0) for i in ids}
    cmap[None] = (0.0, 0.0, 0.0, 0.0)
    return cmap


def _labels_kwargs(name: str, structures, ids, affine, metadata) -> dict:
    kwargs = {
        "name": name,
        **placement(affine),
        "features": structure_features(structures, ids),
        "metadata": metadata,
    }
    colormap = structure_colormap(structures, ids)
    if colormap is not None:
        kwargs["colormap"] = colormap
    return kwargs


def volume_layers(volume: Volume, path: Path, *, labels_only: bool = False) -> list[tuple]:
    """An Image layer of ``volume`` (unless ``labels_only``: a segmentation, whose data are
    its labels) and a Labels layer of its label map."""
    metadata = _metadata(path, volume.affine, volume)
    stem = _stem(path)
    layers = []
    if not labels_only:
        kwargs = {"name": stem, **placement(volume.affine), "metadata": metadata}
        layers.append((volume.data, kwargs, "image"))
    if volume.labels is not None:
        ids = volume.label_ids()
        name = stem if labels_only else f"{stem} labels"
        kwargs = _labels_kwargs(name, volume.structures, ids, volume.affine, metadata)
        layers.append((volume.labels, kwargs, "labels"))
    return layers


class StoreArray:
    """A vomkit :class:`~vomkit.lazy.Store` as the array-like napari slices: ``shape``,
    ``dtype``, ``ndim`` and ``[...]`` reading only the window asked for."""

    def __init__(self, store: Store):
        self.store = store
        self.shape = tuple(int(n) for n in store.shape)
        self.dtype = np.dtype(store.dtype)
        self.ndim = 3
        self.size = int(np.prod(self.shape))

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        if any(k is Ellipsis for k in key):
            at = key.index(Ellipsis)
            key = key[:at] + (slice(None),) * (3 - len(key) + 1) + key[at + 1 :]
        key = key + (slice(None),) * (3 - len(key))
        box, then, shape = [], [], []
        for k, n in zip(key, self.shape, strict=True):
            if isinstance(k, slice):
                start, stop, step = k.indices(n)
                if step < 0:
                    raise IndexError("a store reads windows with positive steps only")
                box.append(slice(start, max(start, stop)))
                then.append(slice(None, None, step))
                shape.append(len(range(start, stop, step)))
            else:
                i = int(k) + (n if int(k) < 0 else 0)
                if not 0 <= i < n:
                    raise IndexError(f"index {k} is out of bounds for an axis of size {n}")
                box.append(slice(i, i + 1))
                then.append(0)
        if 0 in shape:
            return np.zeros(tuple(shape), self.dtype)
        return self.store.read(tuple(box))[tuple(then)]

    def __array__(self, dtype=None, copy=None):
        whole = self.store.read(tuple(slice(0, n) for n in self.shape))
        return whole if dtype is None else whole.astype(dtype)


def multiscale_layers(lazy: LazyVolume, path: Path) -> list[tuple]:
    """A multiscale Image layer of every level of ``lazy`` (and a multiscale Labels layer of
    its labels), each level read a chunk at a time. napari places each level by the ratio of
    its shape to level 0's."""
    metadata = _metadata(path, lazy.affine, lazy)
    stem = _stem(path)
    image = [StoreArray(level.data) for level in lazy.levels]
    kwargs = {"name": stem, **placement(lazy.affine), "metadata": metadata, "multiscale": True}
    layers = [(image, kwargs, "image")]
    if lazy.has_labels and all(level.labels is not None for level in lazy.levels):
        labels = [StoreArray(level.labels) for level in lazy.levels]
        ids = lazy.label_ids()
        kwargs = _labels_kwargs(f"{stem} labels", lazy.structures, ids, lazy.affine, metadata)
        layers.append((labels, {**kwargs, "multiscale": True}, "labels"))
    return layers
