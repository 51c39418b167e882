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

import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .bricks import level_value_range
from .errors import LoadError, VomkitError, VomkitWarning
from .volume import Structure, Volume, find_structure, grid_corners, grid_spacing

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
        return grid_spacing(self.affine)

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape)) * np.dtype(self.data.dtype).itemsize

    @property
    def nbytes_labels(self) -> int:
        if self.labels is None:
            return 0
        return int(np.prod(self.shape)) * np.dtype(self.labels.dtype).itemsize

    def bounds_world(self) -> np.ndarray:
        """The 8 corners (8, 3) in world mm of the box spanned by the voxel centres."""
        return grid_corners(self.shape, self.affine)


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
        memory_limit: the memory budget given when it was opened (bytes; ``memory_limit=``
            of :func:`vomkit.open`), None: the default of :func:`vomkit.memory.memory_budget`.
            A renderer sizes its cache of bricks by ``memory_budget(volume.memory_limit)``.
    """

    levels: tuple[Level, ...]
    structures: tuple[Structure, ...] = ()
    source: str = "<array>"
    key: str = ""
    world: str = "RAS+ mm"
    geometry_assumed: str | None = None
    memory_limit: int | None = None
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
    def spacing(self) -> tuple[float, float, float]:
        """Level 0's voxel size in mm along i, j, k."""
        return self.levels[0].spacing

    def bounds_world(self) -> np.ndarray:
        """Level 0's box of voxel centres (8, 3), world mm: the box every level frames and
        normalizes depth by, so that a picture does not move from one level to another."""
        return self.levels[0].bounds_world()

    def structure(self, sid: int) -> Structure | None:
        return find_structure(self.structures, sid)

    def label_ids(self) -> list[int]:
        """Label ids present (0 excluded), from the finest level whose labels fit 256 MiB
        (read once): a structure smaller than a voxel of that level may be missed."""
        found = self._memo.get("label-ids")
        if found is None:
            found = []
            for lvl in self.levels:
                if lvl.labels is not None and lvl.nbytes_labels <= 256 << 20:
                    everything = tuple(slice(0, n) for n in lvl.shape)
                    ids = np.unique(lvl.labels.read(everything))  # type: ignore[arg-type]
                    found = [int(v) for v in ids if v != 0]
                    break
            self._memo["label-ids"] = found
        return list(found)

    @property
    def value_range(self) -> tuple[float, float]:
        """Level 0's finite (min, max), from the pass that computes its brick ranges
        (:func:`vomkit.bricks.brick_ranges`): asked for first or after them, the data is
        read once for both (and not at all when they are in the disk cache)."""
        return level_value_range(self, 0)


def level_volume(volume: LazyVolume, level: int) -> Volume:
    """``volume``'s ``level`` read whole into memory, as a :class:`~vomkit.volume.Volume`."""
    lvl = volume.levels[level]
    everything = tuple(slice(0, n) for n in lvl.shape)
    labels = None if lvl.labels is None else lvl.labels.read(everything)  # type: ignore[arg-type]
    return Volume(
        data=lvl.data.read(everything),  # type: ignore[arg-type]
        affine=lvl.affine,
        labels=labels,
        structures=volume.structures,
        source=volume.source if level == 0 else f"{volume.source} (level {level})",
        geometry_assumed=volume.geometry_assumed,
    )


def finest_fitting(volume: LazyVolume, budget: int) -> int:
    """The finest level whose voxels (and labels) fit ``budget`` bytes (the coarsest when
    none does)."""
    for n, lvl in enumerate(volume.levels):
        labels = 0 if lvl.labels is None else np.dtype(lvl.labels.dtype).itemsize
        if int(np.prod(lvl.shape)) * (np.dtype(lvl.data.dtype).itemsize + labels) <= budget:
            return n
    return len(volume.levels) - 1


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


@dataclass(frozen=True, eq=False)
class DaskStore:
    """A :class:`Store` over a dask array: each window is computed on its own."""

    array: Any
    chunks: tuple[int, int, int] = (64, 64, 64)

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(n) for n in self.array.shape)  # type: ignore[return-value]

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.array.dtype)

    def read(self, box: Box) -> np.ndarray:
        return np.ascontiguousarray(self.array[box].compute())


@dataclass(frozen=True, eq=False)
class StridedStore:
    """Every ``step``-th voxel of ``store`` along each axis, starting at voxel 0."""

    store: Store
    step: int

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(-(-int(n) // self.step) for n in self.store.shape)  # type: ignore[return-value]

    @property
    def dtype(self) -> np.dtype:
        return self.store.dtype

    @property
    def chunks(self) -> tuple[int, int, int]:
        return tuple(max(1, int(c) // self.step) for c in self.store.chunks)  # type: ignore[return-value]

    def read(self, box: Box) -> np.ndarray:
        s = self.step
        # The window of the fine grid that holds the kept voxels, then every s-th of it.
        fine = tuple(slice(b.start * s, (b.stop - 1) * s + 1) for b in box)
        return np.ascontiguousarray(self.store.read(fine)[::s, ::s, ::s])  # type: ignore[arg-type]


class FiniteStore:
    """A float :class:`Store` whose NaN and -inf read as the level's lowest finite value and
    +inf as its highest, window by window (the rule of :func:`vomkit.io` readers).

    ``finite_range``: the level's finite ``(lo, hi)`` where a pass over it has found them
    (with ``nonfinite``, the count of voxels replaced); without it, the first window that
    holds a non-finite voxel starts one streaming pass over the store that finds them. A
    :class:`~vomkit.errors.VomkitWarning` says what is replaced, once; a level without any
    finite value is a :class:`~vomkit.errors.LoadError`.
    """

    def __init__(
        self,
        store: Store,
        source: str,
        *,
        finite_range: tuple[float, float] | None = None,
        nonfinite: int | None = None,
    ) -> None:
        self.store, self.source = store, source
        self._range = None if finite_range is None else (finite_range, nonfinite)
        self._lock = threading.Lock()
        self._warned = False

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.store.shape

    @property
    def dtype(self) -> np.dtype:
        return self.store.dtype

    @property
    def chunks(self) -> tuple[int, int, int]:
        return self.store.chunks

    def read(self, box: Box) -> np.ndarray:
        window = self.store.read(box)
        if np.isfinite(window).all():
            return window
        lo, hi = self.finite_range()
        return np.nan_to_num(window, nan=lo, posinf=hi, neginf=lo)

    def finite_range(self) -> tuple[float, float]:
        """The level's lowest and highest finite values (one pass the first time)."""
        with self._lock:
            if self._range is None:
                self._range = finite_range(self.store, self.source)
            (lo, hi), count = self._range
            if not self._warned:
                self._warned = True
                what = (
                    "NaN or infinite voxels"
                    if count is None
                    else f"{count:,} NaN or infinite voxel(s)"
                )
                warnings.warn(
                    f"{self.source}: {what} of {int(np.prod(self.shape)):,} replaced (NaN and "
                    f"-inf by the lowest finite value {lo:g}, +inf by the highest {hi:g})",
                    VomkitWarning,
                    stacklevel=4,
                )
        return lo, hi


def finite_range(store: Store, source: str) -> tuple[tuple[float, float], int]:
    """``((lo, hi), count)``: the finite min and max of a float store and how many voxels are
    NaN or infinite, in one pass of z slabs of about 16 MiB."""
    nz, ny, nx = store.shape
    thickness = max(1, (16 << 20) // max(1, ny * nx * np.dtype(store.dtype).itemsize))
    lo, hi, count = np.inf, -np.inf, 0
    for _, slab in slabs(store, thickness):
        finite = np.isfinite(slab)
        count += slab.size - int(np.count_nonzero(finite))
        if finite.any():
            values = slab[finite]
            lo, hi = min(lo, float(values.min())), max(hi, float(values.max()))
    if lo > hi:
        raise LoadError(
            source, f"all {nz * ny * nx:,} voxels are NaN or infinite: nothing to render"
        )
    return (lo, hi), count


def from_array(
    array: Any,
    *,
    affine: Any = None,
    labels: Any = None,
    structures: tuple[Structure, ...] = (),
    source: str = "<array>",
    key: str = "",
    chunks: tuple[int, int, int] | None = None,
) -> LazyVolume:
    """A one-level volume over a ``(z, y, x)`` array: numpy (or a memory map), dask or zarr.

    Nothing is copied and nothing is read until a window is: a dask array computes each
    window on its own (``array[box].compute()``), a zarr array reads the chunks a window
    touches. ``affine``: voxel ``(i, j, k)`` to world mm (default: the identity, 1 mm voxels);
    ``labels``: an array of the same shape (any of the same kinds), with ``structures``
    naming its ids. A float array's NaN and infinite voxels read as its lowest and highest
    finite values (:class:`FiniteStore`). ``chunks``: the natural unit of reading (default:
    the array's own chunks, else 64 voxels a side).
    """
    data = _array_store(array, chunks, source)
    if data.dtype.kind not in "biuf":
        raise VomkitError(f"{source}: unsupported voxel type {data.dtype} (integers or floats)")
    if data.dtype.kind == "f":
        data = FiniteStore(data, source)
    label_store = None if labels is None else _array_store(labels, chunks, source)
    if label_store is not None and label_store.dtype.kind not in "biu":
        raise VomkitError(f"{source}: labels must hold integer ids, got {label_store.dtype}")
    level = Level(data, np.eye(4) if affine is None else affine, label_store)
    return LazyVolume((level,), structures=tuple(structures), source=source, key=key)


def _array_store(array: Any, chunks: tuple[int, int, int] | None, source: str) -> Store:
    if len(getattr(array, "shape", ())) != 3:
        shape = getattr(array, "shape", None)
        raise VomkitError(f"{source}: a volume needs a 3-D (z, y, x) array, got shape {shape}")
    own = getattr(array, "chunks", None)
    if chunks is None:
        chunks = _chunk_shape(own) or (64, 64, 64)
    chunks = tuple(int(c) for c in chunks)  # type: ignore[assignment]
    if hasattr(array, "dask") and hasattr(array, "compute"):  # a dask array, not imported
        return DaskStore(array, chunks)
    return ArrayStore(array, chunks)  # numpy, a memory map, zarr: sliced into numpy


def _chunk_shape(chunks: Any) -> tuple[int, int, int] | None:
    """A chunk shape from zarr's ``(cz, cy, cx)`` or dask's ``((cz0, cz1, ..), ...)``."""
    if chunks is None or len(chunks) != 3:
        return None
    if all(isinstance(c, tuple) for c in chunks):
        return tuple(int(max(c)) if c else 1 for c in chunks)  # type: ignore[return-value]
    return tuple(int(c) for c in chunks)  # type: ignore[return-value]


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
    "DaskStore",
    "FiniteStore",
    "LazyVolume",
    "Level",
    "SlabSource",
    "Store",
    "StoreSlabs",
    "StridedStore",
    "finite_range",
    "from_array",
    "finest_fitting",
    "from_volume",
    "level_volume",
    "slab_source",
    "slabs",
]
