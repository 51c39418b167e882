"""Any supported scan as a :class:`~vomkit.lazy.LazyVolume`, read by windows (``vomkit.open``).

Each :class:`~vomkit.io.Reader` with an ``open`` function says how its format reads by
windows. A random-access format (uncompressed NIfTI, raw NRRD and MetaImage, raw files,
``.npy``, TIFF) opens as a store: only its header is read here. A format that can only be
read front to back (``.nii.gz``, gzip and bzip2 NRRD, zlib MetaImage, a DICOM series) gives a
:class:`~vomkit.io._stream.SlabSource`: read into memory when it fits the memory budget
(:mod:`vomkit.memory`), else converted once, streaming, into an OME-Zarr level 0 in vomkit's
cache folder (``cache_dir()/converted/<key>/``), which then serves the windows. A format
without ``open`` (a ``.seg.nrrd``) is read into memory, as :func:`vomkit.io.load` reads it.

The memory budget refuses nothing here: it decides what is held whole, and a renderer sizes
its cache of bricks by it (``LazyVolume.memory_limit``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ..cache import cache_subdir, source_digest
from ..errors import LoadError, VomkitError, VomkitWarning
from ..lazy import ArrayStore, FiniteStore, LazyVolume, Level, Store, from_volume, level_volume
from ..memory import limit_memory, mebibytes, memory_budget
from ..volume import Structure, Volume
from . import remote
from ._common import check_downsample, make_volume
from ._memory import rendered_bytes
from ._stream import LevelSource, SlabSource
from .label_windows import (
    CastLabels,
    MaskStack,
    ResampledLabels,
    check_ids,
    is_default_affine,
)
from .registry import OME_ZARR, READERS, _stem, mask_files, reader_for

PathLike = str | os.PathLike[str]

# Bumped when the layout of a converted entry changes: older entries are not read.
_CONVERTED_VERSION = "1"
_IMAGE = "image.ome.zarr"
_META = "vomkit.json"


def open_lazy(
    path: PathLike,
    *,
    labels: PathLike | None = None,
    memory_limit: str | int | None = None,
    **options: object,
) -> LazyVolume:
    """Open a scan to be read by windows (the I/O of :func:`vomkit.open`).

    Args:
        path: a file or folder in one of :func:`vomkit.io.supported_formats`, or a URL
            (fetched into the cache folder once per remote version, as :func:`vomkit.io.load`
            fetches it).
        labels: a label map, binary mask, ``.seg.nrrd`` or folder of masks, paired with the
            scan as :func:`vomkit.io.load_labels` pairs it, window by window.
        memory_limit: the memory budget (``"8GB"``, bytes); default ``VOMKIT_MEMORY_LIMIT``,
            else half the available memory. Kept as ``LazyVolume.memory_limit``.
        options: the reader options of :func:`vomkit.io.load` (``spacing``, ``shape``,
            ``dtype``, ``series``, ``downsample``, ...).

    Returns:
        A one-level LazyVolume whose ``key`` identifies the content (path, size and
        modification time of its files, the options; a URL with its remote version).

    Raises:
        LoadError: as :func:`vomkit.io.load`, except that a scan larger than the memory
            limit is not refused; converting a large compressed scan needs the OME-Zarr
            writer (``vomkit.io.omezarr``, the ``zarr`` extra).
    """
    budget = memory_budget(memory_limit)
    if remote.is_url(path) and _zarr_url(path):  # read in place, by windows
        options = {k: v for k, v in options.items() if v is not None}
        lazy = _checked(path, _open(OME_ZARR, path, options))
        lazy = dataclasses.replace(lazy, memory_limit=None if memory_limit is None else budget)
        return lazy if labels is None else with_labels(lazy, labels)
    if remote.is_url(path):
        local = remote.fetch(path)
        with remote.reading(path, local):
            lazy = open_lazy(local, memory_limit=memory_limit, **options)
        key = source_digest("url", path, remote.stamp(path), _options_key(options))
        lazy = dataclasses.replace(lazy, source=path, key=key)
        return lazy if labels is None else with_labels(lazy, labels)
    p = Path(path)
    options = {k: v for k, v in options.items() if v is not None}
    reader = reader_for(p, **options)
    if "downsample" in options:
        options["downsample"] = check_downsample(p, options["downsample"])
    key = content_key(p, options)
    opened = _open(reader, p, options)
    if isinstance(opened, LazyVolume):
        lazy = _checked(p, opened)
    elif isinstance(opened, SlabSource) and not _fits(opened, budget):
        lazy = _converted(p, opened, key, budget)
    elif isinstance(opened, SlabSource):
        lazy = from_volume(_read_whole(p, opened))
    else:
        with limit_memory(memory_limit):
            lazy = from_volume(reader.read(p, **options))
    lazy = dataclasses.replace(
        lazy,
        source=str(p),
        key=lazy.key or key,  # a format's own key (OME-Zarr: its metadata) where it has one
        memory_limit=None if memory_limit is None else budget,
    )
    return lazy if labels is None else with_labels(lazy, labels)


def open_volume(
    path: PathLike,
    *,
    labels: PathLike | None = None,
    memory_limit: str | int | None = None,
    **options: object,
) -> Volume | LazyVolume:
    """The scan for rendering: a :class:`~vomkit.volume.Volume` in memory when it has one
    level that fits the memory budget (what :func:`vomkit.io.load` gives), else the
    :class:`~vomkit.lazy.LazyVolume` of :func:`open_lazy`, which the renderer casts brick by
    brick from the level the view needs; one level larger than memory gets a pyramid, built
    in the cache folder the first time (``io.pyramid.ensure_pyramid``, with a progress bar
    where someone watches). Nothing is refused for its size."""
    lazy = open_lazy(path, labels=labels, memory_limit=memory_limit, **options)
    if len(lazy.levels) > 1:
        return lazy
    level = lazy.levels[0]
    labels_bytes = 0 if level.labels is None else level.nbytes_labels
    budget = memory_budget(memory_limit)
    if isinstance(level.data, ArrayStore) or (
        budget is not None
        and rendered_bytes(level.shape, np.dtype(level.data.dtype).itemsize) + labels_bytes
        <= budget
    ):
        return level_volume(lazy, 0)
    from .pyramid import ensure_pyramid

    return ensure_pyramid(lazy)


def open_source(path: PathLike, **options: object) -> SlabSource | LevelSource:
    """What ``vomkit convert`` streams from: a random-access scan's level as a
    :class:`~vomkit.io._stream.LevelSource`, a sequential one's
    :class:`~vomkit.io._stream.SlabSource`, both with ``shape``, ``dtype``, ``affine`` and
    ``slabs(thickness)`` (a level also ``read(box)``); never the whole volume in memory,
    except for the formats that only read whole (a ``.seg.nrrd``)."""
    return _source(path, options)[0]


def _source(path: PathLike, options: dict) -> tuple[SlabSource | LevelSource, LazyVolume | None]:
    """:func:`open_source`'s source, and the volume it is level 0 of (None for a stream)."""
    if remote.is_url(path) and not _zarr_url(path):
        local = remote.fetch(path)
        with remote.reading(path, local):
            return _source(local, options)
    p = Path(path) if not remote.is_url(path) else path
    options = {k: v for k, v in options.items() if v is not None}
    reader = OME_ZARR if remote.is_url(path) else reader_for(p, **options)
    if "downsample" in options:
        options["downsample"] = check_downsample(p, options["downsample"])
    opened = _open(reader, p, options)
    if isinstance(opened, SlabSource):
        return opened, None
    if isinstance(opened, LazyVolume):
        lazy = _checked(p, opened)
    else:
        lazy = from_volume(reader.read(p, **options))
    return LevelSource(lazy.levels[0], str(p), lazy.geometry_assumed), lazy


def _zarr_url(path) -> bool:
    from .omezarr import is_zarr_url

    return is_zarr_url(path)


def write_converted(
    scan: PathLike,
    output: PathLike,
    *,
    labels: PathLike | None = None,
    chunks: int | tuple[int, int, int] = 64,
    levels: int | None = None,
    version: str = "0.4",
    progress: bool | None = None,
    **options: object,
) -> tuple[tuple[int, int, int], bool]:
    """Write ``scan`` (and ``labels`` on its grid, else the scan's own) to the OME-Zarr
    ``output`` with its pyramid, streaming from :func:`open_source` into
    ``vomkit.io.omezarr.write_ome_zarr``: a scan larger than memory converts without being
    held whole. An OME-Zarr scan keeps its world statement. Returns the scan's shape
    ``(z, y, x)`` and whether labels were written."""
    source, lazy = _source(scan, dict(options))
    need = rendered_bytes(source.shape, np.dtype(source.dtype).itemsize)
    write = _ome_zarr_writer(Path(str(scan)), need, converting=False)
    label_store, structures, world = None, (), None
    if lazy is not None:
        world = lazy.world if lazy.world != "RAS+ mm" else None
        if lazy.levels[0].labels is not None:
            label_store, structures = lazy.levels[0].labels, lazy.structures
    if labels is not None:
        label_store, structures = labels_on_grid(labels, source.shape, source.affine, str(scan))
    write(Path(output), source, labels=label_store, structures=structures, chunks=chunks,
          levels=levels, version=version, progress=progress, world=world)  # fmt: skip
    return tuple(source.shape), label_store is not None


def _open(reader, path: Path, options: dict) -> LazyVolume | SlabSource | None:
    """``reader.open``, a volume the model refuses (too thin) as a LoadError naming it."""
    if reader.open is None:
        return None
    try:
        return reader.open(path, **options)
    except LoadError:
        raise
    except VomkitError as exc:
        raise LoadError(path, str(exc).removeprefix(f"{path}: ")) from None


def _checked(path: Path, lazy: LazyVolume) -> LazyVolume:
    """A store-backed volume with the rules of ``make_volume``: every axis >= 2 voxels, NaN
    and infinite floats replaced (window by window)."""
    level = lazy.levels[0]
    if min(level.shape) < 2:
        raise LoadError(
            path,
            f"the volume of shape {level.shape} (z, y, x) is too thin to render; every axis "
            "needs at least 2 voxels",
        )
    if np.dtype(level.data.dtype).kind == "f":
        level = dataclasses.replace(level, data=FiniteStore(level.data, str(path)))
        lazy = dataclasses.replace(lazy, levels=(level, *lazy.levels[1:]))
    return lazy


def _fits(source: SlabSource, budget: int | None) -> bool:
    need = rendered_bytes(source.shape, np.dtype(source.dtype).itemsize)
    return budget is None or need <= budget


def _read_whole(path: Path, source: SlabSource):
    """A sequential source that fits, read slab by slab into one array: a Volume."""
    data = np.empty(source.shape, dtype=source.dtype)
    for z0, slab in source.slabs():
        data[z0 : z0 + len(slab)] = slab
    return make_volume(
        Path(source.source), data, source.affine, geometry_assumed=source.geometry_assumed
    )


def content_key(path: Path, options: dict) -> str:
    """A short key for the content of ``path`` and the options it is read with: the path,
    size and modification time of the file (a folder: of each file under it; a detached
    header: of its data files beside it too)."""
    resolved = path.resolve()
    parts = ["file", str(resolved), _options_key(options)]
    if resolved.is_dir():
        for root, dirs, files in os.walk(resolved):
            dirs.sort()
            for name in sorted(files):
                parts.append(_stat(Path(root, name), resolved))
    else:
        parts.append(_stat(resolved, resolved.parent))
        if resolved.suffix.lower() in (".nhdr", ".mhd"):
            for sibling in sorted(resolved.parent.iterdir()):
                if sibling != resolved and sibling.stem == resolved.stem:
                    parts.append(_stat(sibling, resolved.parent))
            for named in _named_data_files(resolved):
                parts.append(_stat(named, resolved.parent))
    return source_digest(*parts)


def _named_data_files(header: Path) -> list[Path]:
    """The data files a detached header names, parsed as its reader parses them."""
    try:
        names = remote.data_file_names(header)
    except (LoadError, OSError):
        return []
    return [header.parent / name for name in dict.fromkeys(names)]


def _stat(path: Path, base: Path) -> str:
    try:
        st = path.stat()
    except OSError:
        return f"{path.name}=missing"
    return f"{os.path.relpath(path, base)}={st.st_size}:{st.st_mtime_ns}"


def _options_key(options: dict) -> str:
    return json.dumps({k: repr(v) for k, v in sorted(options.items())})


# ---------------------------------------------------------------------------------------
# Converted scans: a sequential source written once into an OME-Zarr level 0.


def _ome_zarr_writer(path: Path, need: int, *, converting: bool = True):
    try:
        from .omezarr import write_ome_zarr
    except ImportError:
        if not converting:
            raise LoadError(
                path, 'writing OME-Zarr needs vomkit.io.omezarr (pip install "vomkit[zarr]")'
            ) from None
        raise LoadError(
            path,
            f"the volume needs about {mebibytes(need)} to hold whole, over the memory budget, "
            "and reading it by windows needs converting it to OME-Zarr, which needs the "
            'OME-Zarr writer (vomkit.io.omezarr, pip install "vomkit[zarr]"); raise '
            "VOMKIT_MEMORY_LIMIT to read it into memory instead",
        ) from None
    return write_ome_zarr


class _Tracked:
    """A source passed to the writer that also finds the finite range of float data."""

    def __init__(self, source: SlabSource) -> None:
        self.inner = source
        self.shape, self.dtype, self.affine = source.shape, source.dtype, source.affine
        self.lo, self.hi, self.nonfinite = np.inf, -np.inf, 0

    def slabs(self, thickness: int | None = None):
        """The source's slabs, the finite range and NaN count kept on the way."""
        is_float = np.dtype(self.dtype).kind == "f"
        self.lo, self.hi, self.nonfinite = np.inf, -np.inf, 0
        for z0, slab in self.inner.slabs(thickness):
            if is_float:
                finite = np.isfinite(slab)
                self.nonfinite += slab.size - int(np.count_nonzero(finite))
                if finite.any():
                    values = slab[finite]
                    self.lo = min(self.lo, float(values.min()))
                    self.hi = max(self.hi, float(values.max()))
            yield z0, slab


def conversion_chunks(shape, dtype, budget: int | None) -> tuple[int, int, int]:
    """Chunks of the converted copy: 64 voxels a side, fewer slices where a run of chunk
    rows (what a streaming writer holds) would pass an eighth of the memory budget."""
    _, ny, nx = (int(n) for n in shape)
    cz = 64
    if budget is not None:
        cz = max(1, min(64, budget // (8 * ny * nx * np.dtype(dtype).itemsize)))
    return cz, min(64, ny), min(64, nx)


def _converted(path: Path, source: SlabSource, key: str, budget: int | None) -> LazyVolume:
    """``source`` converted into (or found in) the cache folder, as a store-backed volume."""
    root = cache_subdir("converted")
    entry = root / f"{key}-v{_CONVERTED_VERSION}"
    meta = _read_meta(entry)
    if meta is None:
        need = rendered_bytes(source.shape, np.dtype(source.dtype).itemsize)
        write = _ome_zarr_writer(path, need)
        part = Path(tempfile.mkdtemp(prefix=f".{entry.name}-", dir=root))
        try:
            tracked = _Tracked(source)
            chunks = conversion_chunks(source.shape, source.dtype, budget)
            with warnings.catch_warnings():  # vomkit's own copy: it keeps the whole affine
                warnings.filterwarnings("ignore", ".*its affine has rotation", VomkitWarning)
                write(part / _IMAGE, tracked, chunks=chunks, levels=1)
            float_data = np.dtype(source.dtype).kind == "f"
            if float_data and tracked.lo > tracked.hi:
                raise LoadError(
                    path,
                    f"all {int(np.prod(source.shape)):,} voxels are NaN or infinite: "
                    "nothing to render",
                )
            meta = {
                "shape": list(source.shape),
                "dtype": np.dtype(source.dtype).str,
                "affine": np.asarray(source.affine, dtype=np.float64).tolist(),
                "geometry_assumed": source.geometry_assumed,
                "finite_range": [tracked.lo, tracked.hi] if tracked.nonfinite else None,
                "nonfinite": tracked.nonfinite,
            }
            (part / _META).write_text(json.dumps(meta))  # written last: the entry is whole
            try:
                os.replace(part, entry)
            except OSError:  # another process converted the same scan first
                if _read_meta(entry) is None:
                    raise
        finally:
            shutil.rmtree(part, ignore_errors=True)
        meta = _read_meta(entry)
        if meta is None:
            raise LoadError(path, f"the converted copy in {entry} cannot be read back")
    return _open_converted(path, entry, meta)


def _read_meta(entry: Path) -> dict | None:
    try:
        return json.loads((entry / _META).read_text())
    except (OSError, ValueError):
        return None


def _open_converted(path: Path, entry: Path, meta: dict) -> LazyVolume:
    try:
        import zarr

        group = zarr.open_group(str(entry / _IMAGE), mode="r")
        attrs = dict(group.attrs)
        multiscales = attrs.get("ome", attrs)["multiscales"]
        array = group[multiscales[0]["datasets"][0]["path"]]
    except Exception as exc:  # noqa: BLE001 - any damage to the entry: one line
        raise LoadError(path, f"the converted copy in {entry} cannot be read ({exc})") from None
    if tuple(array.shape) != tuple(meta["shape"]):
        raise LoadError(path, f"the converted copy in {entry} has shape {array.shape}")
    store = ArrayStore(array, tuple(int(c) for c in array.chunks))
    data = store
    if meta.get("finite_range") is not None:
        lo, hi = meta["finite_range"]
        data = FiniteStore(store, str(path), finite_range=(lo, hi), nonfinite=meta["nonfinite"])
    level = Level(data, np.asarray(meta["affine"], dtype=np.float64))
    return LazyVolume((level,), source=str(path), geometry_assumed=meta.get("geometry_assumed"))


# ---------------------------------------------------------------------------------------
# Labels, window by window.


def with_labels(lazy: LazyVolume, path: PathLike) -> LazyVolume:
    """``lazy`` with the label map in ``path`` on its level-0 grid (the rules of
    :func:`vomkit.io.load_labels`, applied window by window)."""
    level = lazy.levels[0]
    store, structures = labels_on_grid(path, level.shape, level.affine, lazy.source)
    return _attach(lazy, store, structures)


def labels_on_grid(
    path: PathLike, shape: tuple[int, int, int], affine: np.ndarray, image: str
) -> tuple[Store, tuple[Structure, ...]]:
    """The label map in ``path`` as a store on the grid ``shape`` / ``affine`` (of the scan
    ``image``, for messages), with its structures: :func:`vomkit.io.load_labels`' rules."""
    if remote.is_url(path):
        local = remote.fetch(path)
        with remote.reading(path, local):
            return labels_on_grid(local, shape, affine, image)
    p = Path(path)
    grid = _Grid(tuple(int(n) for n in shape), np.asarray(affine, dtype=np.float64), image)
    if p.is_dir() and not any(r.accepts(p) for r in READERS):
        files = mask_files(p)
        masks = [_on_grid(f, grid, _label_level(f), reader_for(f).geometry) for f in files]
        structures = tuple(Structure(id=i, name=_stem(f)) for i, f in enumerate(files, start=1))
        return MaskStack(masks), structures
    label_lazy = _label_level(p)
    ids, is_float = check_ids(p, label_lazy.levels[0].data)
    label_level = label_lazy.levels[0]
    if is_float:
        label_level = dataclasses.replace(
            label_level, data=CastLabels(label_level.data, np.dtype(np.int32))
        )
        label_lazy = dataclasses.replace(label_lazy, levels=(label_level,))
    store = _on_grid(p, grid, label_lazy, reader_for(p).geometry, checked=True)
    if label_lazy.has_labels and label_lazy.structures:  # a .seg.nrrd: its names and colors
        return store, label_lazy.structures
    if ids == [255]:  # a 0/255 mask, as image editors save them
        store, ids = CastLabels(store, np.dtype(np.uint8), nonzero=True), [1]
    if set(ids) <= {1}:
        return store, (Structure(id=1, name=_stem(p)),)
    return store, tuple(Structure(id=i, name=f"label {i}") for i in ids)


@dataclasses.dataclass(frozen=True)
class _Grid:
    shape: tuple[int, int, int]
    affine: np.ndarray
    source: str


def _label_level(path: Path) -> LazyVolume:
    """The label file opened by windows; a ``.seg.nrrd``'s labels as its data."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # NaN in a label file is refused by check_ids
        opened = open_lazy(path)
    level = opened.levels[0]
    if level.labels is not None:  # a .seg.nrrd: its label map is the data to pair
        return dataclasses.replace(
            opened, levels=(Level(level.labels, level.affine, level.labels),)
        )
    data = level.data.store if isinstance(level.data, FiniteStore) else level.data
    return dataclasses.replace(opened, levels=(Level(data, level.affine),))


def _on_grid(path: Path, target: _Grid, labels: LazyVolume, geometry: bool, *, checked=False):
    """The label store of ``labels`` on the image's grid ``target``."""
    level = labels.levels[0]
    store = level.data
    if not checked and np.dtype(store.dtype).kind == "f":
        store = CastLabels(store, np.dtype(np.int32))
    same_shape = tuple(level.shape) == tuple(target.shape)
    if not geometry or (is_default_affine(level.affine) and same_shape):
        if not same_shape:
            raise LoadError(
                path,
                f"label volume of shape {level.shape} (z, y, x) does not share the image grid "
                f"{target.shape} of {target.source} (the file has no world coordinates to "
                "resample through)",
            )
        return store
    index_map = np.linalg.solve(level.affine, target.affine)
    resampled = ResampledLabels(store, index_map, target.shape)
    if not resampled.overlaps():
        raise LoadError(
            path,
            f"the label volume does not overlap the image {target.source} in world coordinates "
            "(check that both files come from the same scan)",
        )
    return resampled


def _attach(lazy: LazyVolume, store, structures: tuple[Structure, ...]) -> LazyVolume:
    level = lazy.levels[0]
    try:
        level = Level(level.data, level.affine, store)
    except VomkitError as exc:
        raise LoadError(lazy.source, str(exc)) from None
    return dataclasses.replace(lazy, levels=(level, *lazy.levels[1:]), structures=structures)
