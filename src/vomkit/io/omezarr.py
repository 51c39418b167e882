"""OME-Zarr (NGFF 0.4 on Zarr v2, 0.5 on Zarr v3) images: read by windows, or into memory.

:func:`open_ome_zarr` gives a :class:`~vomkit.lazy.LazyVolume` with every multiscale level
(finest first), each a :class:`~.zarr_store.ZarrStore` with its affine: the level's
``coordinateTransformations`` (scale, translation, and the multiscale-wide ones) composed,
in millimetres (a micrometre scale is multiplied by 1e-3). The world is NGFF's physical
space (:data:`~.ngff.NGFF_WORLD`): axes ``z, y, x`` are the volume's ``k, j, i``, with no
flip; an image vomkit wrote from a scan with rotation or flips has its full affine back
(the ``vomkit`` attribute), and one written from a RAS+ scan says it is RAS+.

NGFF label images (``labels/``) become the levels' ``labels`` stores, their ``image-label``
colors and names the volume's structures. :func:`read_ome_zarr` is the ``io.load`` reader:
one level into memory (the finest that fits the memory limit, or ``level=``).

The path is a folder or an fsspec URL (``s3://``, ``https://``, ``memory://``, ...; the
``remote`` extra with the protocol's driver); :func:`write_ome_zarr` writes one.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cache import source_digest
from ..errors import LoadError, VomkitError, VomkitWarning
from ..lazy import LazyVolume, Level
from ..volume import Volume
from . import _memory, ngff, remote
from ._common import check_voxel_type, downsample_affine, make_volume, one_line
from .ngff import is_ome_zarr
from .omezarr_write import INSTALL_HINT, write_ome_zarr
from .zarr_store import DEFAULT_CACHE_BYTES, ZarrStore

__all__ = ["describe_ome_zarr", "is_ome_zarr", "open_ome_zarr", "read_ome_zarr", "write_ome_zarr"]

SUFFIXES = ngff.SUFFIXES
OPTIONS = ("level", "label", "image", "channel", "time")


def is_zarr_url(url: str) -> bool:
    """Whether a URL names a Zarr folder (``.zarr`` at its end), read in place."""
    return url.rstrip("/").lower().endswith(SUFFIXES)


def _zarr(where: str):
    try:
        import zarr
    except ImportError:
        raise LoadError(where, f"reading OME-Zarr needs zarr-python 3: {INSTALL_HINT}") from None
    return zarr


def _store(where: str, path: str | os.PathLike[str]):
    """``(zarr store, local folder or None)`` for a path or URL."""
    _zarr(where)
    from zarr.storage import FsspecStore, LocalStore

    if remote.is_url(path):
        fs, inner = remote._filesystem(str(path))
        if remote._is_local(fs):
            return LocalStore(inner, read_only=True), Path(inner)
        try:
            return FsspecStore.from_url(str(path), read_only=True), None
        except ImportError as exc:
            raise LoadError(where, one_line(exc)) from None
        except Exception as exc:
            raise LoadError(
                where, f"cannot reach it ({type(exc).__name__}: {one_line(exc)})"
            ) from None
    local = Path(path)
    if not local.is_dir():
        raise LoadError(where, "no such folder" if not local.exists() else "not a folder")
    return LocalStore(local, read_only=True), local


def _open_group(where: str, store, path: str | None = None):
    zarr = _zarr(where)
    try:
        return zarr.open_group(store, mode="r", path=path)
    except FileNotFoundError:
        what = f"no Zarr group {path!r} in it" if path else "no Zarr group there (not an OME-Zarr)"
        raise LoadError(where, what) from None
    except Exception as exc:  # a driver's network or permission errors, broken JSON
        raise LoadError(where, f"cannot reach it ({type(exc).__name__}: {one_line(exc)})") from None


def _attrs(where: str, group) -> dict:
    try:
        return dict(group.attrs.asdict())
    except Exception as exc:
        raise LoadError(where, f"unreadable attributes ({one_line(exc)})") from None


@dataclass(frozen=True)
class _Image:
    """One multiscale image opened: its arrays per level and their geometry in mm."""

    multiscale: ngff.Multiscale
    arrays: tuple
    spatial: tuple[int, int, int]
    fixed: dict
    scales: tuple  # per level, (z, y, x) mm
    translations: tuple
    units_given: bool


def _axes_roles(where: str, ms: ngff.Multiscale) -> tuple[list[int], dict[str, int]]:
    """(the spatial axes in z, y, x order, {"time"|"channel": axis})."""
    spatial, other = [], {}
    for n, a in enumerate(ms.axes):
        kind = a.type or {
            "x": "space",
            "y": "space",
            "z": "space",
            "t": "time",
            "c": "channel",
        }.get(a.name.lower())
        if kind == "space":
            spatial.append(n)
        elif kind in ("time", "channel") and kind not in other:
            other[kind] = n
        else:
            raise LoadError(
                where,
                f"axis {a.name!r} of type {a.type!r} is not a spatial, time or channel axis "
                "vomkit can read (it renders z, y, x, with one t and one c selected)",
            )
    if len(spatial) != 3:
        raise LoadError(where, f"the image has {len(spatial)} spatial axes; a volume needs 3")
    names = [ms.axes[n].name.lower() for n in spatial]
    if sorted(names) == ["x", "y", "z"]:
        spatial = [spatial[names.index(c)] for c in "zyx"]
    return spatial, other


def _select(where: str, role: str, axis: int | None, length: int, chosen: int | None) -> int | None:
    option = {"time": "time", "channel": "channel"}[role]
    if axis is None:
        if chosen not in (None, 0):
            raise LoadError(where, f"{option}={chosen}: the image has no {role} axis")
        return None
    if chosen is None:
        if length == 1:
            return 0
        what = "channels" if role == "channel" else "time points"
        raise LoadError(
            where, f"the image has {length} {what}: choose one with {option}=N (0 .. {length - 1})"
        )
    if (
        isinstance(chosen, bool)
        or not isinstance(chosen, int | np.integer)
        or not 0 <= chosen < length
    ):
        raise LoadError(where, f"{option}={chosen!r}: expected 0 .. {length - 1}")
    return int(chosen)


def _open_image(
    where: str, group, attrs: dict, *, image=None, channel=None, time=None, is_label=False
) -> _Image:
    version, body = ngff.ngff_version(where, attrs)
    entries = body.get("multiscales")
    if not isinstance(entries, list) or not entries:
        raise LoadError(where, "the group holds no multiscales image")
    if image is None or is_label:
        index = 0
    elif isinstance(image, int | np.integer) and not isinstance(image, bool):
        index = int(image)
    else:
        named = [m.get("name") if isinstance(m, dict) else None for m in entries]
        if image not in named:
            raise LoadError(where, f"no image named {image!r} (images: {named})")
        index = named.index(image)
    if not 0 <= index < len(entries):
        raise LoadError(where, f"image={image!r}: the group has {len(entries)} multiscale images")
    ms = ngff.parse_multiscale(where, version, entries[index])
    spatial, other = _axes_roles(where, ms)
    arrays = []
    for p in ms.paths:
        try:
            array = group[p]
        except (KeyError, FileNotFoundError):
            raise LoadError(where, f"level {p!r} is missing (no array at that path)") from None
        except Exception as exc:
            raise LoadError(where, f"cannot open level {p!r} ({one_line(exc)})") from None
        if not hasattr(array, "chunks") or array.ndim != len(ms.axes):
            raise LoadError(where, f"level {p!r} is not an array of {len(ms.axes)} axes")
        arrays.append(array)
    check_voxel_type(Path(where), np.dtype(arrays[0].dtype))
    fixed = {}
    for role, axis in other.items():
        length = int(arrays[0].shape[axis])
        chosen = time if role == "time" else channel
        if is_label and length == 1:
            chosen = 0
        pick = _select(where, role, axis, length, chosen)
        fixed[axis] = pick
    for role, chosen in (("time", time), ("channel", channel)):
        if role not in other and not is_label:
            _select(where, role, None, 0, chosen)
    factors, given = [], []
    for axis in spatial:
        f, g = ngff.unit_mm(where, ms.axes[axis])
        factors.append(f)
        given.append(g)
    f = np.array(factors)
    scales = tuple(tuple(np.array(s)[spatial] * f) for s in ms.scales)
    translations = tuple(tuple(np.array(t)[spatial] * f) for t in ms.translations)
    shapes = [tuple(int(a.shape[n]) for n in spatial) for a in arrays]
    for n, shape in enumerate(shapes):
        if min(shape) < 2:
            raise LoadError(where, f"level {n} of shape {shape} (z, y, x) is thinner than 2 voxels")
    ngff.check_levels(where, shapes, scales, translations)
    return _Image(ms, tuple(arrays), tuple(spatial), fixed, scales, translations, all(given))  # type: ignore[arg-type]


def _labels(where: str, root, image: _Image, label, *, time=None) -> tuple:
    """``(label image name or None, its _Image or None, structures, names of all)``."""
    try:
        group = root["labels"]
    except (KeyError, FileNotFoundError):
        if label is not None:
            raise LoadError(where, f"label={label!r}: the image has no label images") from None
        return None, None, (), []
    attrs = _attrs(f"{where}/labels", group)
    body = attrs.get("ome", attrs) if isinstance(attrs.get("ome"), dict) else attrs
    names = [n for n in body.get("labels") or () if isinstance(n, str)]
    if not names:
        return None, None, (), []
    name = names[0] if label is None else label
    if name not in names:
        raise LoadError(where, f"no label image {name!r} (label images: {', '.join(names)})")
    at = f"{where}/labels/{name}"
    try:
        sub = group[name]
    except (KeyError, FileNotFoundError):
        raise LoadError(at, "the label image is listed but missing") from None
    sub_attrs = _attrs(at, sub)
    labels = _open_image(at, sub, sub_attrs, time=time, is_label=True)
    if np.dtype(labels.arrays[0].dtype).kind not in "biu":
        raise LoadError(at, f"label image of type {labels.arrays[0].dtype}: ids must be integers")
    if len(labels.arrays) < len(image.arrays):
        raise LoadError(
            at, f"has {len(labels.arrays)} levels, the image {len(image.arrays)}: they must match"
        )
    for n, array in enumerate(image.arrays):
        shape = tuple(int(array.shape[a]) for a in image.spatial)
        lshape = tuple(int(labels.arrays[n].shape[a]) for a in labels.spatial)
        same = np.allclose(labels.scales[n], image.scales[n], rtol=1e-5) and np.allclose(
            labels.translations[n], image.translations[n], rtol=1e-5,
            atol=1e-5 * max(image.scales[n]),
        )  # fmt: skip
        if lshape != shape or not same:
            raise LoadError(
                at, f"level {n} ({lshape}, z, y, x) does not match the image's grid {shape}"
            )
    _, body = ngff.ngff_version(at, sub_attrs)
    structures = tuple(ngff.parse_image_label(at, body))
    return name, labels, structures, names


def _key(where: str, local: Path | None, url: str | None, paths: tuple[str, ...]) -> str:
    """The content key: the metadata files' sizes and modification times (local), their
    versions (a URL); ``""`` for an in-memory store."""
    names = (".zattrs", "zarr.json", ".zgroup")
    if local is not None:
        stamps = [str(local.resolve())]
        for sub in ("", paths[0]):
            for n in names + (".zarray",):
                f = local / sub / n
                try:
                    st = f.stat()
                except OSError:
                    continue
                stamps.append(f"{sub}/{n}:{st.st_size}:{st.st_mtime_ns}")
        return source_digest(*stamps)
    if url is None or url.startswith("memory://"):
        return ""
    base = url.rstrip("/")
    stamps = [base] + [remote.stamp(f"{base}/{n}") for n in ("zarr.json", ".zattrs")]
    return source_digest(*stamps)


def _open(
    path, *, image=None, label=None, channel=None, time=None, cache_bytes=DEFAULT_CACHE_BYTES
):
    where = str(path)
    store, local = _store(where, path)
    root = _open_group(where, store)
    attrs = _attrs(where, root)
    body = attrs.get("ome", attrs) if isinstance(attrs.get("ome"), dict) else attrs
    if "multiscales" not in body and "bioformats2raw.layout" in body:
        series = "0" if image is None else str(image)
        root = _open_group(where, store, series)
        attrs, image = _attrs(where, root), None
        where = f"{where}/{series}"
    img = _open_image(where, root, attrs, image=image, channel=channel, time=time)
    label_name, lab, structures, label_names = _labels(where, root, img, label, time=time)
    _, own_body = ngff.ngff_version(where, attrs)
    is_label_image = lab is None and isinstance(own_body.get("image-label"), dict)
    if is_label_image:  # a label image opened itself: its ids are its labels too
        if np.dtype(img.arrays[0].dtype).kind not in "biu":
            raise LoadError(
                where, f"label image of type {img.arrays[0].dtype}: ids must be integers"
            )
        structures = tuple(ngff.parse_image_label(where, own_body))
    own = attrs.get(ngff.VOMKIT_KEY) if isinstance(attrs.get(ngff.VOMKIT_KEY), dict) else {}
    world = own.get("world") if isinstance(own.get("world"), str) else ngff.NGFF_WORLD
    restore = None
    if "affine" in own:
        try:
            restore = np.array(own["affine"], dtype=np.float64)
        except (TypeError, ValueError):
            restore = None
        if restore is None or restore.shape != (4, 4) or not np.isfinite(restore).all():
            raise LoadError(where, "the 'vomkit' attribute's affine is not a finite 4x4")
    first = ngff.level_affine(img.scales[0], img.translations[0])
    levels = []
    for n, array in enumerate(img.arrays):
        affine = ngff.level_affine(img.scales[n], img.translations[n])
        if restore is not None:
            affine = restore @ np.linalg.solve(first, affine)
        data = ZarrStore(array, img.spatial, img.fixed, cache_bytes=cache_bytes,
                         source=f"{where}/{img.multiscale.paths[n]}")  # fmt: skip
        labels = data if is_label_image else None
        if lab is not None:
            at = f"{where}/labels/{label_name}/{lab.multiscale.paths[n]}"
            labels = ZarrStore(
                lab.arrays[n], lab.spatial, lab.fixed, cache_bytes=cache_bytes, source=at
            )
        levels.append(Level(data, affine, labels))
    url = str(path) if remote.is_url(path) else None
    assumed = None if img.units_given else "the axes name no unit: their scale taken as millimetres"
    volume = LazyVolume(
        tuple(levels), structures=structures, source=str(path),
        key=_key(where, local, url, img.multiscale.paths), world=world, geometry_assumed=assumed,
    )  # fmt: skip
    details = {
        "ngff_version": img.multiscale.version,
        "image": img.multiscale.name,
        "label_image": label_name,
        "label_images": label_names,
    }
    return volume, details


def open_ome_zarr(
    path: str | os.PathLike[str],
    *,
    image: int | str | None = None,
    label: str | None = None,
    channel: int | None = None,
    time: int | None = None,
    cache_bytes: int = DEFAULT_CACHE_BYTES,
) -> LazyVolume:
    """The OME-Zarr image at ``path`` (a folder or a URL) read by windows.

    Args:
        image: which multiscale image of the group (index or name; default the first); in a
            bioformats2raw layout, the series folder (default ``"0"``).
        label: the label image under ``labels/`` to use (default the first listed).
        channel, time: the index along a ``c`` or ``t`` axis of length > 1 (required
            there); a singleton ``t`` or ``c`` is dropped.
        cache_bytes: the decompressed-chunk cache of each level's store.

    Raises:
        LoadError: one line naming the path: zarr-python missing, a store that cannot be
            reached, not an OME-Zarr, an NGFF version other than 0.4 and 0.5, levels whose
            scales do not refine level 0 over the same box, axes other than three spatial
            ones and a selected ``t`` / ``c``, label levels off the image's grids.
    """
    return _open(path, image=image, label=label, channel=channel, time=time,
                 cache_bytes=cache_bytes)[0]  # fmt: skip


def describe_ome_zarr(path: str | os.PathLike[str], **options) -> dict:
    """What ``vomkit info`` says of an OME-Zarr: its world, NGFF version, image, label
    images (and which is used) and each level's shape, voxel size, chunks and bytes."""
    known = {k: v for k, v in options.items() if k in ("image", "label", "channel", "time")}
    volume, details = _open(path, **known)
    levels = []
    for level in volume.levels:
        nz, ny, nx = level.shape
        levels.append(
            {
                "dimensions": [nx, ny, nz],
                "spacing": [round(s, 9) for s in level.spacing],
                "chunks": list(level.data.chunks[::-1]),
                "bytes": level.nbytes,
                "dtype": str(level.data.dtype),
            }
        )
    return {"world": volume.world, **details, "levels": levels}


def _choose_level(where: str, volume: LazyVolume, level, downsample: int) -> int:
    n = len(volume.levels)
    if level is not None:
        if isinstance(level, bool) or not isinstance(level, int | np.integer | str):
            raise LoadError(where, f"level={level!r}: expected 0 .. {n - 1}")
        try:
            value = int(level)
        except ValueError:
            raise LoadError(where, f"level={level!r}: expected 0 .. {n - 1}") from None
        if not 0 <= value < n:
            raise LoadError(where, f"level {value} does not exist (levels 0 .. {n - 1})")
        return value
    limit, origin = _memory.memory_limit()
    if limit is None:
        return 0

    def need(lv: Level) -> int:
        shape = _memory.downsampled_shape(lv.shape, downsample)
        extra = 0 if lv.labels is None else np.dtype(lv.labels.dtype).itemsize
        return _memory.rendered_bytes(shape, np.dtype(lv.data.dtype).itemsize + extra)

    fits = [i for i, lv in enumerate(volume.levels) if need(lv) <= limit]
    chosen = fits[0] if fits else n - 1
    if chosen > 0 and fits:
        lv, top = volume.levels[chosen], volume.levels[0]
        warnings.warn(
            f"{where}: level 0 ({' x '.join(map(str, top.shape[::-1]))} voxels) needs about "
            f"{_memory.mebibytes(need(top))}, over the memory limit of "
            f"{_memory.mebibytes(limit)} ({origin}); reading level {chosen} "
            f"({' x '.join(map(str, lv.shape[::-1]))} voxels of "
            f"{' x '.join(f'{s:g}' for s in lv.spacing)} mm)",
            VomkitWarning,
            stacklevel=4,
        )
    return chosen


def _read_all(store, downsample: int) -> np.ndarray:
    nz, ny, nx = store.shape
    shape = _memory.downsampled_shape(store.shape, downsample)
    out = np.empty(shape, dtype=store.dtype)
    step = max(1, store.chunks[0] // downsample) * downsample
    for z0 in range(0, nz, step):
        z1 = min(nz, z0 + step)
        slab = store.read((slice(z0, z1), slice(0, ny), slice(0, nx)))
        out[z0 // downsample : -(-z1 // downsample)] = slab[
            ::downsample, ::downsample, ::downsample
        ]
    return out


def read_ome_zarr(
    path: str | os.PathLike[str],
    *,
    level: int | None = None,
    label: str | None = None,
    image: int | str | None = None,
    channel: int | None = None,
    time: int | None = None,
    downsample: int = 1,
) -> Volume:
    """One level of an OME-Zarr image in memory, with its labels (the ``io.load`` reader).

    ``level``: which (default the finest whose voxels, labels and the renderer's own grid
    fit the memory limit of :mod:`._memory`; a :class:`~vomkit.errors.VomkitWarning` names
    the level chosen when it is not level 0). Other options as :func:`open_ome_zarr`.
    """
    where = str(path)
    volume = open_ome_zarr(path, image=image, label=label, channel=channel, time=time)
    chosen = _choose_level(where, volume, level, downsample)
    lv = volume.levels[chosen]
    _memory.check_memory(where, lv.shape, np.dtype(lv.data.dtype).itemsize, downsample=downsample)
    data = _read_all(lv.data, downsample)
    affine = downsample_affine(lv.affine, downsample) if downsample > 1 else lv.affine
    out = make_volume(Path(where), data, affine, geometry_assumed=volume.geometry_assumed)
    out = dataclasses.replace(out, source=where)  # a URL as given (a Path folds its "//")
    if lv.labels is None:
        return out
    labels = _read_all(lv.labels, downsample)
    try:
        return out.with_labels(labels, volume.structures)
    except VomkitError as exc:  # ids out of range
        raise LoadError(where, str(exc).removeprefix(f"{where}: ")) from None
