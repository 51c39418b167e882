"""Writing a volume (and its labels) as an OME-Zarr pyramid, streaming, whole or not at all.

:func:`write_ome_zarr` reads its source front to back in slabs of one chunk row, writes
level 0 as it comes and builds every coarser level in the same pass
(:class:`~vomkit.io.downsample.PyramidBuilder`): memory holds a few slabs, whatever the
volume's size. Zarr writes the arrays and the group metadata (the NGFF attributes are built
by :mod:`.ngff`). Everything goes into a temporary folder beside ``path``, renamed into
place at the end: an interrupted or failed write leaves nothing at ``path``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..errors import ParameterError, VomkitError, VomkitWarning
from ..lazy import LazyVolume, SlabSource, slab_source
from ..progress import progress_bar
from ..volume import Structure, Volume
from . import ngff
from .downsample import PyramidBuilder, level_geometry, pyramid_shapes

INSTALL_HINT = 'pip install "vomkit[zarr]"'
COMPRESSORS = ("zstd", "lz4", "gzip")
RAS_WORLD = "RAS+ mm"


def _zarr():
    try:
        import zarr
    except ImportError:
        raise VomkitError(f"OME-Zarr needs zarr-python 3: {INSTALL_HINT}") from None
    return zarr


def _compressors(compressor: object, zarr_format: int):
    """The Zarr codec(s) for a compressor name (Blosc with byte shuffle, level 5; gzip
    level 5), None (uncompressed) or a codec object passed as it is."""
    if compressor is None:
        return None
    if not isinstance(compressor, str):
        return compressor
    if compressor not in COMPRESSORS:
        raise ParameterError(
            f"compressor {compressor!r}: expected one of {', '.join(COMPRESSORS)}, None or a "
            "Zarr codec"
        )
    if zarr_format == 2:
        import numcodecs

        if compressor == "gzip":
            return numcodecs.GZip(level=5)
        return numcodecs.Blosc(cname=compressor, clevel=5, shuffle=numcodecs.Blosc.SHUFFLE)
    from zarr.codecs import BloscCodec, GzipCodec

    if compressor == "gzip":
        return GzipCodec(level=5)
    return BloscCodec(cname=compressor, clevel=5, shuffle="shuffle")


def _check_chunks(chunks: object) -> tuple[int, int, int]:
    values = (chunks,) * 3 if isinstance(chunks, int | np.integer) else chunks
    try:
        out = tuple(int(c) for c in values)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        out = ()
    if len(out) != 3 or min(out) < 1 or isinstance(chunks, bool):
        raise ParameterError(f"chunks must be one or three whole numbers >= 1, got {chunks!r}")
    return out  # type: ignore[return-value]


def grid_geometry(affine: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(scale, translation)`` along (z, y, x) in mm of a voxel-to-world affine, and
    whether NGFF's scale and translation express it (a positive diagonal)."""
    affine = np.asarray(affine, dtype=np.float64)
    m = affine[:3, :3]
    spacing = np.linalg.norm(m, axis=0)
    exact = bool(np.allclose(m, np.diag(np.diag(m)), rtol=0, atol=1e-9 * spacing.max()))
    exact = exact and bool((np.diag(m) > 0).all())
    return spacing[::-1], affine[:3, 3][::-1].copy(), exact


def _labels_reader(labels: object, shape: tuple[int, int, int]):
    """``labels`` (None, an array, a store with ``read``, or a :class:`SlabSource`) as a
    function ``(z0, z1) -> label planes`` of the data's grid."""
    if labels is None:
        return None
    if isinstance(labels, np.ndarray):
        array = labels
        read = lambda z0, z1: np.ascontiguousarray(array[z0:z1])  # noqa: E731
    elif hasattr(labels, "read"):
        store = labels
        read = lambda z0, z1: store.read(  # noqa: E731
            (slice(z0, z1), slice(0, shape[1]), slice(0, shape[2]))
        )
    elif hasattr(labels, "slabs"):
        return _stream_reader(labels)
    else:
        raise ParameterError(f"labels of type {type(labels).__name__}: expected an array or store")
    if tuple(labels.shape) != tuple(shape):  # type: ignore[union-attr]
        raise ParameterError(
            f"labels of shape {tuple(labels.shape)} do not share the data's grid {shape}"  # type: ignore[union-attr]
        )
    if np.dtype(labels.dtype).kind not in "biu":  # type: ignore[union-attr]
        raise ParameterError(f"labels must hold integers, got {labels.dtype}")  # type: ignore[union-attr]
    return read


def _stream_reader(source):
    """A sequential label source read in the data's slabs (same thickness, same order)."""
    state: dict = {"it": None, "buf": None, "z": 0}

    def read(z0: int, z1: int) -> np.ndarray:
        if state["it"] is None:
            state["it"] = source.slabs(z1 - z0)
        parts = [] if state["buf"] is None else [state["buf"]]
        have = sum(p.shape[0] for p in parts)
        while have < z1 - z0:
            _, slab = next(state["it"])
            parts.append(slab)
            have += slab.shape[0]
        block = np.concatenate(parts) if len(parts) > 1 else parts[0]
        state["buf"] = block[z1 - z0 :] if block.shape[0] > z1 - z0 else None
        return block[: z1 - z0]

    return read


def _replace_dir(tmp: Path, path: Path) -> None:
    """Move the finished folder ``tmp`` to ``path``, replacing an OME-Zarr there."""
    if not path.exists():
        os.replace(tmp, path)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
    os.replace(path, old / path.name)
    try:
        os.replace(tmp, path)
    except BaseException:
        os.replace(old / path.name, path)
        raise
    finally:
        shutil.rmtree(old, ignore_errors=True)


def _check_target(path: Path) -> None:
    if not path.parent.is_dir():
        raise VomkitError(f"{path}: the folder {path.parent} does not exist")
    if path.exists() and not (path.is_dir() and ngff.is_ome_zarr(path, metadata_only=True)):
        raise VomkitError(f"{path}: exists and is not an OME-Zarr; it is not replaced")


def write_ome_zarr(
    path: str | os.PathLike[str],
    source: object,
    *,
    labels: object = None,
    structures: Sequence[Structure] = (),
    chunks: int | tuple[int, int, int] = (64, 64, 64),
    levels: int | None = None,
    version: str = "0.4",
    compressor: object = "zstd",
    progress: bool | None = None,
    name: str | None = None,
    label_name: str = "labels",
    world: str | None = None,
) -> None:
    """Write ``source`` (and ``labels``) to ``path`` as an OME-Zarr image with its pyramid.

    Args:
        path: the folder to write (``.ome.zarr``); an OME-Zarr already there is replaced,
            anything else there is refused.
        source: a :class:`~vomkit.lazy.SlabSource`, a :class:`~vomkit.lazy.LazyVolume`
            (level 0) or a :class:`~vomkit.volume.Volume` (both with their labels and
            structures when ``labels`` is None), a :class:`~vomkit.lazy.Level`, or anything
            with ``shape``, ``dtype``, ``affine`` and a store's ``read(box)``.
        labels: the label ids on the same grid: an array, a store, or a SlabSource (read in
            the data's slabs); written as the label image ``labels/<label_name>``.
        structures: names and colors of the ids (NGFF ``image-label`` properties, colors).
        chunks: the chunk shape ``(z, y, x)`` of every level (clipped to its shape).
        levels: how many levels (level 0 included); default down to a level whose longest
            axis is at most 64 voxels.
        version: ``"0.4"`` (Zarr v2) or ``"0.5"`` (Zarr v3).
        compressor: ``"zstd"`` (Blosc, the default), ``"lz4"``, ``"gzip"``, None, or a
            Zarr codec.
        progress: a tqdm bar over the slices (None: where someone watches).
        name: the multiscale's name (default: the folder's, without ``.ome.zarr``).
        label_name: the label image's name under ``labels/``.
        world: what the source's world is, in words (default its ``world`` attribute, else
            ``"RAS+ mm"``); kept in the ``vomkit`` attribute unless it is NGFF's own.

    A source affine with rotation or flips is written as the voxel grid with its voxel
    sizes and the position of voxel 0, and the full affine in the ``vomkit`` attribute that
    vomkit's reader restores; a :class:`~vomkit.errors.VomkitWarning` says that other
    readers will not see the orientation.

    Raises:
        ParameterError: bad chunks, levels, version, compressor or labels.
        VomkitError: the folder cannot be written (nothing is left at ``path``).
    """
    write_pyramid(
        path, source, labels=labels, structures=structures, chunks=chunks, levels=levels,
        version=version, compressor=compressor, progress=progress, name=name,
        label_name=label_name, world=world,
    )  # fmt: skip


def write_pyramid(
    path: str | os.PathLike[str],
    source: object,
    *,
    labels: object = None,
    structures: Sequence[Structure] = (),
    chunks: int | tuple[int, int, int] = (64, 64, 64),
    levels: int | None = None,
    version: str = "0.4",
    compressor: object = "zstd",
    progress: bool | None = None,
    name: str | None = None,
    label_name: str = "labels",
    world: str | None = None,
    first_level: int = 0,
    on_slab: Callable[[int, int, np.ndarray], None] | None = None,
    replace: bool = True,
    description: str | None = None,
) -> None:
    """:func:`write_ome_zarr` with what the pyramid cache needs besides:

    Args:
        first_level: the first level written (0 or 1): levels above it are built from the
            source but not stored, and the multiscale starts at ``first_level`` with its
            geometry (a pyramid of coarser levels beside a level 0 that reads cheaply).
        on_slab: ``on_slab(level, z0, data)`` for every run of planes of every level (level
            0's included) as it is built, e.g. to compute brick ranges in the same pass.
        replace: False: an existing folder at ``path`` is kept (another process built it
            first) and this write is dropped.
        description: the progress bar's label (default ``writing <name>``).
    """
    zarr = _zarr()
    path = Path(path)
    if version not in ngff.VERSIONS:
        raise ParameterError(f"version {version!r}: expected one of {', '.join(ngff.VERSIONS)}")
    if first_level not in (0, 1):
        raise ParameterError(f"first_level must be 0 or 1, got {first_level!r}")
    chunks = _check_chunks(chunks)
    if labels is None and isinstance(source, LazyVolume) and source.has_labels:
        labels, structures = source.levels[0].labels, structures or source.structures
    elif labels is None and isinstance(source, Volume) and source.labels is not None:
        labels, structures = source.labels, structures or source.structures
    world = world or getattr(source, "world", RAS_WORLD)
    src: SlabSource = slab_source(source)
    shape = tuple(int(n) for n in src.shape)
    dtype = np.dtype(src.dtype)
    if len(shape) != 3 or dtype.kind not in "biuf":
        raise ParameterError(f"cannot write a grid of shape {shape} and type {dtype} as OME-Zarr")
    read_labels = _labels_reader(labels, shape)  # type: ignore[arg-type]
    shapes = pyramid_shapes(shape, levels)  # type: ignore[arg-type]
    if first_level >= len(shapes):
        raise ParameterError(f"{shape} has no level {first_level} to write")
    scale0, translation0, exact = grid_geometry(src.affine)
    geometry = [level_geometry(scale0, translation0, n) for n in range(len(shapes))]
    if replace:
        _check_target(path)
    elif not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
    name = name or path.name.removesuffix(".zarr").removesuffix(".ome")
    zarr_format = ngff.ZARR_FORMAT[version]
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.part-{os.getpid()}-", dir=path.parent))
    try:
        root = zarr.open_group(str(tmp), mode="w", zarr_format=zarr_format)
        kept = range(first_level, len(shapes))
        codecs = _compressors(compressor, zarr_format)
        data_arrays = _create_arrays(root, shapes, kept, dtype, chunks, codecs, version)
        label_arrays: dict = {}
        if read_labels is not None:
            group = root.create_group("labels").create_group(label_name)
            label_dtype = _label_dtype(labels)
            label_arrays = _create_arrays(group, shapes, kept, label_dtype, chunks, codecs, version)
        sinks = {n: _Sink(data_arrays[n], label_arrays.get(n)) for n in kept}

        def emit(level: int, z0: int, data: np.ndarray, lab: np.ndarray | None) -> None:
            if on_slab is not None:
                on_slab(level, z0, data)
            if level in sinks:
                sinks[level].push(z0, data, lab)

        builder = PyramidBuilder(shapes, emit)
        thickness = min(shape[0], chunks[0])
        label = description or f"writing {path.name}"
        with progress_bar(shape[0], label, unit="slice", enabled=progress,
                          min_total=2 * thickness) as bar:  # fmt: skip
            for z0, slab in src.slabs(thickness):
                slab = np.asarray(slab)
                lab = None if read_labels is None else read_labels(z0, z0 + slab.shape[0])
                builder.push(slab, lab)
                bar.update(slab.shape[0])
                del slab, lab  # before the next is read: one slab in memory, not two
            builder.finish()
        for sink in sinks.values():
            sink.close()
        # the affine of the first level written: level 0's through the index map between them
        first = np.asarray(src.affine, dtype=np.float64) @ np.linalg.solve(
            ngff.level_affine(*geometry[0]), ngff.level_affine(*geometry[first_level])
        )
        attrs = _image_metadata(version, name, geometry, kept, world, first, exact)
        root.attrs.update(attrs)
        if read_labels is not None:
            root["labels"].attrs.update(ngff.labels_group_attributes(version, [label_name]))
            ms = ngff.multiscale_entry(
                version, label_name, [geometry[n][0] for n in kept],
                [geometry[n][1] for n in kept], [str(n) for n in kept], "mode",
            )  # fmt: skip
            extra = {"image-label": ngff.image_label(version, tuple(structures))}
            root["labels"][label_name].attrs.update(ngff.image_attributes(version, ms, extra))
        if not exact:
            warnings.warn(
                f"{path}: its affine has rotation or flips, which NGFF {version} cannot "
                "express: written as the voxel grid (voxel size "
                f"{' x '.join(f'{v:g}' for v in scale0[::-1])} mm), the full affine kept in "
                "the 'vomkit' attribute; other readers will not see the orientation",
                VomkitWarning,
                stacklevel=3,
            )
        if replace:
            _replace_dir(tmp, path)
        else:
            try:
                os.replace(tmp, path)
            except OSError:  # another process put it there first: theirs is whole too
                if not path.is_dir():
                    raise
    except OSError as exc:
        raise VomkitError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _label_dtype(labels: object) -> np.dtype:
    dtype = np.dtype(getattr(labels, "dtype", np.uint32))
    return np.dtype(np.uint8) if dtype == np.bool_ else dtype.newbyteorder("=")


def _create_arrays(group, shapes, kept, dtype, chunks, codecs, version) -> dict:
    arrays = {}
    for n in kept:
        shape = shapes[n]
        options: dict = {"compressors": codecs, "fill_value": 0}
        if version == "0.4":
            options["chunk_key_encoding"] = {"name": "v2", "separator": "/"}
        else:
            options["dimension_names"] = ("z", "y", "x")
        arrays[n] = group.create_array(
            str(n),
            shape=shape,
            chunks=tuple(min(c, s) for c, s in zip(chunks, shape, strict=True)),
            dtype=dtype,
            **options,
        )
    return arrays


def _image_metadata(version, name, geometry, kept, world, affine, exact) -> dict:
    scales = [geometry[n][0] for n in kept]
    translations = [geometry[n][1] for n in kept]
    ms = ngff.multiscale_entry(version, name, scales, translations, [str(n) for n in kept], "mean")
    attrs = ngff.image_attributes(version, ms)
    own: dict = {"world": world}
    if not exact:
        own["affine"] = [[float(v) for v in row] for row in np.asarray(affine)]
    if world != ngff.NGFF_WORLD or not exact:
        attrs[ngff.VOMKIT_KEY] = own
    return attrs


class _Sink:
    """One level's arrays, written a chunk row at a time (its planes buffered until then)."""

    def __init__(self, data, labels) -> None:
        self.data, self.labels = data, labels
        self.rows = int(data.chunks[0])
        self.parts: list[tuple[np.ndarray, np.ndarray | None]] = []
        self.start = self.buffered = 0

    def push(self, z0: int, data: np.ndarray, labels: np.ndarray | None) -> None:
        self.parts.append((data, labels))
        self.buffered += data.shape[0]
        if self.buffered >= self.rows:
            self._flush(self.buffered - self.buffered % self.rows)

    def _flush(self, count: int) -> None:
        data = (
            np.concatenate([p[0] for p in self.parts]) if len(self.parts) > 1 else self.parts[0][0]
        )
        labels = None
        if self.labels is not None:
            parts = [p[1] for p in self.parts]
            labels = np.concatenate(parts) if len(parts) > 1 else parts[0]
        z0, band = self.start, int(self.data.chunks[1])
        for y0 in range(0, data.shape[1], band):  # a band of chunks at a time: Zarr's copies
            y1 = y0 + band  # of what it encodes stay the size of a band, not of the slab
            self.data[z0 : z0 + count, y0:y1] = data[:count, y0:y1]
            if self.labels is not None:
                self.labels[z0 : z0 + count, y0:y1] = labels[:count, y0:y1]  # type: ignore[index]
        self.start += count
        self.buffered -= count
        rest = data[count:].copy()
        rest_labels = None if labels is None else labels[count:].copy()
        self.parts = [(rest, rest_labels)] if len(rest) else []

    def close(self) -> None:
        if self.buffered:
            self._flush(self.buffered)
