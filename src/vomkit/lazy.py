"""Volumes read by windows: a scan larger than memory, and its pyramid of coarser levels.

A :class:`LazyVolume` holds one or more :class:`Level` s, finest first. Each level is a voxel
grid with its own voxel-to-world affine (every level covers the same world box), whose data
(and labels) are read through a :class:`Store`: a window ``(z, y, x)`` of slices at a time,
never the whole grid unless asked. An in-memory :class:`~vomkit.volume.Volume` is the
one-level case (:func:`from_volume`, an :class:`ArrayStore`).

Conventions are those of :mod:`vomkit.volume`: arrays are indexed ``(z, y, x)``; the affine
maps the column ``(i, j, k, 1)`` (x index first) to world millimetres ``(x, y, z, 1)``.

A :class:`SlabSource` is what a writer of volumes takes: a grid with its affine, delivered
front to back in runs of z slices, so that a sequential reader (a gzip stream) can feed it;
:func:`slab_source` makes one from a store and an affine.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .bricks import level_value_range
from .errors import VomkitError
from .volume import Structure, Volume

Box = tuple[slice, slice, slice]


@runtime_checkable
class Store(Protocol):
    """One level's voxels (or labels), read a window at a time.

    Attributes:
        shape: ``(nz, ny, nx)``.
        dtype: the voxel type, native byte order.
        chunks: ``(cz, cy, cx)``, the natural unit of reading (a Zarr chunk; for a memory
            map or an in-memory array, a fixed block): windows aligned to it read cheapest.
        random_access: optional, True when absent: whether any window reads at the cost of
            its chunks. False for a store that decompresses a stream from its start to reach
            a window (a gzip file): passes over it read whole planes front to back, and
            :func:`vomkit.io.pyramid.ensure_pyramid` copies it into the pyramid cache.
    """

    shape: tuple[int, int, int]
    dtype: np.dtype
    chunks: tuple[int, int, int]

    def read(self, box: Box) -> np.ndarray:
        """The voxels of ``box`` (slices with steps of 1, inside ``shape``) as a new or
        read-only C-contiguous array of ``dtype``; safe to call from several threads."""
        ...


@dataclass(frozen=True, eq=False)
class ArrayStore:
    """A :class:`Store` over an array already in memory (or a ``numpy.memmap``)."""

    array: np.ndarray
    chunks: tuple[int, int, int] = (64, 64, 64)

    def __post_init__(self) -> None:
        if self.array.ndim != 3:
            raise VomkitError(f"a store needs a 3-D array, got shape {self.array.shape}")

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.array.shape)  # type: ignore[return-value]

    @property
    def dtype(self) -> np.dtype:
        return self.array.dtype

    def read(self, box: Box) -> np.ndarray:
        return np.ascontiguousarray(self.array[box])


@dataclass(frozen=True, eq=False)
class Level:
    """One level of a pyramid: its voxels, its labels (or None) and its affine."""

    data: Store
    affine: np.ndarray
    labels: Store | None = None

    def __post_init__(self) -> None:
        affine = np.asarray(self.affine, dtype=np.float64)
        if affine.shape != (4, 4) or not np.isfinite(affine).all():
            raise VomkitError("a level's voxel-to-world affine must be a finite 4x4")
        object.__setattr__(self, "affine", affine)
        if self.labels is not None and tuple(self.labels.shape) != tuple(self.data.shape):
            raise VomkitError(
                f"labels of shape {self.labels.shape} do not share the level's grid "
                f"{self.data.shape}"
            )

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.data.shape)  # type: ignore[return-value]

    @property
    def spacing(self) -> tuple[float, float, float]:
        """Voxel size in mm along i, j, k."""
        return tuple(float(v) for v in np.linalg.norm(self.affine[:3, :3], axis=0))  # type: ignore[return-value]

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape)) * np.dtype(self.data.dtype).itemsize


@dataclass(frozen=True, eq=False)
class LazyVolume:
    """A scan read by windows, with its pyramid (``levels[0]`` the finest).

    Attributes:
        levels: the levels, finest first; each covers the same world box.
        structures: names and colors of the label ids.
        source: where it came from (a path or URL), for messages.
        key: the identity of its content for vomkit's disk cache (a path with its size and
            modification time, a URL with its version); ``""``: nothing is cached on disk.
        world: what the world frame is, in words (``"RAS+ mm"``, or NGFF's physical space,
            which states no anatomical orientation).
        geometry_assumed: as :attr:`vomkit.volume.Volume.geometry_assumed`.
    """

    levels: tuple[Level, ...]
    structures: tuple[Structure, ...] = ()
    source: str = "<array>"
    key: str = ""
    world: str = "RAS+ mm"
    geometry_assumed: str | None = None
    _memo: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        levels = tuple(self.levels)
        if not levels:
            raise VomkitError(f"{self.source}: a volume needs at least one level")
        for n, level in enumerate(levels):
            if len(level.shape) != 3 or min(level.shape) < 2:
                raise VomkitError(
                    f"{self.source}: level {n} of shape {level.shape} (z, y, x) is too thin to "
                    "render; every axis needs at least 2 voxels"
                )
        object.__setattr__(self, "levels", levels)

    @property
    def shape(self) -> tuple[int, int, int]:
        """Level 0's shape (nz, ny, nx)."""
        return self.levels[0].shape

    @property
    def affine(self) -> np.ndarray:
        """Level 0's affine."""
        return self.levels[0].affine

    @property
    def has_labels(self) -> bool:
        return self.levels[0].labels is not None

    @property
    def value_range(self) -> tuple[float, float]:
        """Level 0's finite (min, max), from the pass that computes its brick ranges
        (:func:`vomkit.bricks.brick_ranges`): asked for first or after them, the data is
        read once for both (and not at all when they are in the disk cache)."""
        return level_value_range(self, 0)


def from_volume(volume: Volume) -> LazyVolume:
    """``volume`` as the one-level case (its arrays are not copied)."""
    labels = None if volume.labels is None else ArrayStore(volume.labels)
    level = Level(ArrayStore(volume.data), volume.affine, labels)
    return LazyVolume(
        (level,),
        structures=volume.structures,
        source=volume.source,
        geometry_assumed=volume.geometry_assumed,
    )


@runtime_checkable
class SlabSource(Protocol):
    """A grid delivered front to back: what :func:`vomkit.io.omezarr.write_ome_zarr` reads.

    Attributes:
        shape: ``(nz, ny, nx)``.
        dtype: the voxel type, native byte order.
        affine: the 4x4 voxel-to-world affine, as :attr:`Level.affine`.
    """

    shape: tuple[int, int, int]
    dtype: np.dtype
    affine: np.ndarray

    def slabs(self, thickness: int) -> Iterator[tuple[int, np.ndarray]]:
        """``(z0, voxels)`` in runs of ``thickness`` z slices (the last may be thinner), in
        order from ``z0 = 0``; each array ``(t, ny, nx)`` of ``dtype``."""
        ...


@dataclass(frozen=True, eq=False)
class StoreSlabs:
    """A :class:`SlabSource` over a :class:`Store` and its affine (see :func:`slab_source`)."""

    store: Store
    affine: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.store.shape)  # type: ignore[return-value]

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.store.dtype)

    def slabs(self, thickness: int) -> Iterator[tuple[int, np.ndarray]]:
        return slabs(self.store, thickness)


def slab_source(source: object) -> SlabSource:
    """``source`` as a :class:`SlabSource`: one already, a :class:`LazyVolume` (level 0), a
    :class:`Level`, a :class:`~vomkit.volume.Volume`, or anything with ``shape``, ``dtype``,
    ``affine`` and a store's ``read(box)``.

    Raises:
        VomkitError: ``source`` is none of these.
    """
    if isinstance(source, LazyVolume):
        source = source.levels[0]
    if isinstance(source, Level):
        return StoreSlabs(source.data, source.affine)
    if isinstance(source, Volume):
        return StoreSlabs(ArrayStore(source.data), source.affine)
    if isinstance(source, SlabSource):
        return source
    if all(hasattr(source, a) for a in ("shape", "dtype", "affine", "read")):
        return StoreSlabs(source, np.asarray(source.affine, dtype=np.float64))  # type: ignore[arg-type]
    raise VomkitError(
        f"{type(source).__name__} is not a volume source (expected shape, dtype, affine and "
        "slabs(thickness) or read(box))"
    )


def slabs(store: Store, thickness: int) -> Iterator[tuple[int, np.ndarray]]:
    """``(z0, voxels)`` of ``store`` in runs of ``thickness`` z slices, front to back."""
    nz, ny, nx = store.shape
    for z0 in range(0, nz, max(1, int(thickness))):
        z1 = min(nz, z0 + thickness)
        yield z0, store.read((slice(z0, z1), slice(0, ny), slice(0, nx)))


__all__ = [
    "ArrayStore",
    "Box",
    "LazyVolume",
    "Level",
    "SlabSource",
    "Store",
    "StoreSlabs",
    "from_volume",
    "slab_source",
    "slabs",
]
