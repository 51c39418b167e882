"""napari layers as a vomkit volume: the Image layer's voxels, the Labels layers' structures.

- An Image layer of 3-D numpy data becomes a :class:`~vomkit.volume.Volume` over the same
  array (nothing is copied unless the voxel type needs converting); dask, zarr or other
  array-likes and napari's multiscale lists become a :class:`~vomkit.lazy.LazyVolume`
  (:func:`vomkit.lazy.from_array`, one level per scale), read a brick at a time by the renderer
  and never whole. Its geometry is the layer's data-to-world transform
  (:func:`~vomkit.napari.geometry.layer_affine`).
- Every 3-D Labels layer adds its label values as structures, named by the layer's ``name``
  feature where it has one (else ``"<layer> <value>"``) and colored as napari colors them: those
  colors are the structures' halo colors. A Labels layer on another grid is paired with the
  image through world space as :func:`vomkit.io.load_labels` pairs a label file
  (:func:`vomkit.io.labels_on_grid`). With several Labels layers, a value another layer already
  uses gets the next free id, and a layer later in napari's list wins where two overlap.
- The transfer function of an Image layer (:func:`layer_transfer_function`) follows its
  contrast limits, colormap, gamma and opacity.

Nothing here writes into a layer's data. Problems are :class:`~vomkit.errors.VomkitError` s of
one line naming the layer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import VomkitError
from ..lazy import LazyVolume, StridedStore, from_array
from ..lazy import Level as LazyLevel
from ..transfer import TransferFunction
from ..volume import Structure, Volume
from .geometry import layer_affine, layer_matrix, napari_affine

#: Points sampled along a layer's colormap for its transfer function.
COLORMAP_POINTS = 17
#: Structure ids travel through int32 buffers (``RayBuffers.ids``).
MAX_ID = np.iinfo(np.int32).max


@dataclass(frozen=True, eq=False)
class LayerVolume:
    """What the widget renders: the volume (with the label map) and where it came from.

    Attributes:
        volume: a Volume, or a LazyVolume for dask and multiscale data.
        structures: the structures, one per label value of the Labels layers (ids as in
            ``volume``'s labels), with napari's colors.
        labels: the label map on the image grid, or None (no Labels layer, or a volume read
            by windows whose labels live in its levels).
        notes: what was done to make it (a layer resampled, a layer left out), one line each.
    """

    volume: Volume | LazyVolume
    structures: tuple[Structure, ...] = ()
    labels: np.ndarray | None = None
    notes: tuple[str, ...] = ()


def layer_label(layer) -> str:
    return f"layer {getattr(layer, 'name', '?')!r}"


def check_image_layer(layer) -> None:
    """A VomkitError naming ``layer`` unless it is a 3-D scalar Image layer."""
    if getattr(layer, "rgb", False):
        raise VomkitError(
            f"{layer_label(layer)} is an RGB image: vomkit renders a scalar volume (one value "
            "per voxel)"
        )
    ndim = int(getattr(layer, "ndim", 0))
    if ndim != 3:
        raise VomkitError(
            f"{layer_label(layer)} has {ndim} dimensions: vomkit renders a 3-D (z, y, x) volume"
        )


def _is_numpy(array) -> bool:
    return isinstance(array, np.ndarray)


def _levels(layer) -> list:
    data = layer.data
    if getattr(layer, "multiscale", False):
        return list(data)
    return [data]


def _level_affine(affine: np.ndarray, shape0, shape) -> np.ndarray:
    """A coarser level's affine: its voxels ``shape0 / shape`` times level 0's, centred on
    the voxels they average (vomkit's pyramid convention)."""
    factor = np.array(shape0, dtype=np.float64)[::-1] / np.array(shape, dtype=np.float64)[::-1]
    scale = np.eye(4)
    scale[:3, :3] = np.diag(factor)
    scale[:3, 3] = (factor - 1.0) / 2.0
    return affine @ scale


def image_volume(layer) -> Volume | LazyVolume:
    """``layer``'s voxels and geometry: a Volume for numpy data, a LazyVolume otherwise."""
    check_image_layer(layer)
    source = f"napari {layer_label(layer)}"
    affine = layer_affine(layer)
    levels = _levels(layer)
    if len(levels) == 1 and _is_numpy(levels[0]):
        return Volume(data=levels[0], affine=affine, source=source)
    shape0 = tuple(int(n) for n in levels[0].shape)
    made = []
    for array in levels:
        shape = tuple(int(n) for n in array.shape)
        lazy = from_array(array, affine=_level_affine(affine, shape0, shape), source=source)
        made.append(lazy.levels[0])
    return LazyVolume(tuple(made), source=source)


def _ids_present(labels: np.ndarray) -> list[int]:
    top = int(labels.max()) if labels.size else 0
    if 0 <= top <= 65535 and labels.dtype.kind in "biu":
        counts = np.bincount(labels.ravel().astype(np.intp, copy=False), minlength=top + 1)
        return [int(i) for i in np.flatnonzero(counts) if i != 0]
    return [int(i) for i in np.unique(labels) if i != 0]


def _names(layer) -> dict[int, str]:
    """Label value -> name from a Labels layer's ``name`` feature (napari's ``index`` column
    says which value a row describes)."""
    features = getattr(layer, "features", None)
    try:
        if features is None or "name" not in features:
            return {}
        names = list(features["name"])
        index = list(features["index"]) if "index" in features else list(range(len(names)))
    except (TypeError, KeyError):
        return {}
    return {int(i): str(n) for i, n in zip(index, names, strict=False) if str(n)}


def label_colors(layer, values) -> dict[int, tuple[float, float, float]]:
    """napari's display color of each label value of a Labels layer, (r, g, b) in [0, 1]."""
    values = [int(v) for v in values]
    if not values:
        return {}
    rgba = np.asarray(layer.colormap.map(np.asarray(values)), dtype=np.float64).reshape(-1, 4)
    return {
        v: tuple(float(c) for c in np.clip(rgba[n, :3], 0.0, 1.0)) for n, v in enumerate(values)
    }


def _on_image_grid(layer, image: Volume) -> tuple[np.ndarray, str | None]:
    from .. import io  # the readers' pairing of labels with an image

    data = layer.data
    if getattr(layer, "multiscale", False):
        data = data[0]
    array = np.asarray(data)
    if array.dtype.kind not in "biu":
        if array.dtype.kind == "f" and np.array_equal(array, np.round(array)):
            array = array.astype(np.int32)
        else:
            raise VomkitError(f"{layer_label(layer)} holds {array.dtype} values, not label ids")
    matrix = layer_matrix(layer)
    same = array.shape == image.shape and np.allclose(matrix, napari_affine(image.affine))
    if same:
        return array, None
    on_grid = io.labels_on_grid(
        array, layer_affine(layer), image, source=f"napari {layer_label(layer)}"
    )
    return on_grid, f"{layer_label(layer)} is on another grid: resampled onto the image's"


def _lazy_labels(layers, volume: LazyVolume) -> tuple[LazyVolume, tuple[Structure, ...], list[str]]:
    """A volume read by windows takes one Labels layer on its level-0 grid; its coarser
    levels read every n-th label voxel of it."""
    notes = []
    usable = []
    for layer in layers:
        data = layer.data[0] if getattr(layer, "multiscale", False) else layer.data
        same = tuple(data.shape) == volume.shape and np.allclose(
            layer_matrix(layer), napari_affine(volume.affine)
        )
        if same:
            usable.append((layer, data))
        else:
            notes.append(
                f"{layer_label(layer)} left out: a volume read by windows takes Labels layers "
                "on its own grid only"
            )
    if not usable:
        return volume, (), notes
    if len(usable) > 1:
        notes += [f"{layer_label(layer)} left out: a volume read by windows takes one Labels layer"
                  for layer, _ in usable[1:]]  # fmt: skip
    layer, data = usable[0]
    lazy = from_array(data, source=f"napari {layer_label(layer)}")
    label_store = lazy.levels[0].data
    if label_store.dtype.kind not in "biu":
        notes.append(f"{layer_label(layer)} left out: it holds {label_store.dtype} values")
        return volume, (), notes
    levels = []
    shape0 = volume.levels[0].shape
    for n, level in enumerate(volume.levels):
        step = max(1, round(shape0[0] / level.shape[0]))
        strided = tuple(-(-s // step) for s in shape0)
        if n == 0:
            labels = label_store
        elif step > 1 and strided == level.shape:
            labels = StridedStore(label_store, step)
        else:
            notes.append(f"{layer_label(layer)}: level {n} is not a whole-number step of level 0")
            labels = None
        levels.append(LazyLevel(level.data, level.affine, labels))
    ids = LazyVolume(tuple(levels)).label_ids()  # from the finest level that fits 256 MiB
    names = _names(layer)
    colors = label_colors(layer, ids)
    structures = tuple(
        Structure(id=i, name=names.get(i, f"{layer.name} {i}"), color=colors[i]) for i in ids
    )
    lazy_volume = LazyVolume(tuple(levels), structures=structures, source=volume.source)
    return lazy_volume, structures, notes


def layers_volume(image_layer, labels_layers=()) -> LayerVolume:
    """The volume of ``image_layer`` with the structures of ``labels_layers`` (bottom to top,
    as napari lists them): see the module docstring. Raises VomkitError (one line)."""
    volume = image_volume(image_layer)
    notes: list[str] = []
    labels_layers = list(labels_layers)
    for layer in list(labels_layers):
        if int(getattr(layer, "ndim", 0)) != 3:
            notes.append(f"{layer_label(layer)} left out: it has {layer.ndim} dimensions, not 3")
            labels_layers.remove(layer)
    if not labels_layers:
        return LayerVolume(volume, notes=tuple(notes))
    if isinstance(volume, LazyVolume):
        lazy, structures, more = _lazy_labels(labels_layers, volume)
        return LayerVolume(lazy, structures, notes=tuple(notes + more))
    combined: np.ndarray | None = None
    own = False
    structures: list[Structure] = []
    used: set[int] = set()
    for layer in labels_layers:
        on_grid, note = _on_image_grid(layer, volume)
        if note:
            notes.append(note)
        ids = _ids_present(on_grid)
        if not ids:
            continue
        names = _names(layer)
        colors = label_colors(layer, ids)
        remap = {}
        next_id = max(used | set(ids)) + 1
        for value in ids:
            if value in used:
                remap[value] = next_id
                next_id += 1
            else:
                remap[value] = value
        if max(remap.values()) > MAX_ID:
            raise VomkitError(f"{layer_label(layer)}: label ids must stay below 2**31")
        for value in ids:
            sid = remap[value]
            used.add(sid)
            name = names.get(value, f"{layer.name} {value}")
            structures.append(Structure(id=sid, name=name, color=colors[value]))
        kept = all(k == v for k, v in remap.items())
        if combined is None and kept:
            combined = on_grid  # one layer, its ids as they are: not copied
            continue
        if not own:  # a map of this module's own, never written into a layer's data
            combined = (
                np.zeros(volume.shape, np.int32) if combined is None else combined.astype(np.int32)
            )
            own = True
        mask = on_grid != 0
        values = on_grid[mask]
        if not kept:
            keys = np.array(sorted(remap))
            values = np.array([remap[k] for k in keys], dtype=np.int32)[
                np.searchsorted(keys, values)
            ]
        combined[mask] = values
    if combined is None:
        return LayerVolume(volume, notes=tuple(notes))
    structures_t = tuple(structures)
    with_labels = volume.with_labels(combined, structures_t)
    return LayerVolume(with_labels, structures_t, with_labels.labels, tuple(notes))


def layer_transfer_function(layer) -> TransferFunction:
    """The transfer function an Image layer's display describes: from the low to the high
    contrast limit, the normalized value ``t`` bent by the layer's gamma (``s = t ** gamma``)
    gives the colormap's color at ``s`` and the opacity ``s`` times the layer's opacity (times
    the colormap's own alpha); below the low limit transparent, above the high one the high
    end's color and opacity."""
    lo, hi = (float(v) for v in layer.contrast_limits)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise VomkitError(f"{layer_label(layer)}: contrast limits {lo}, {hi} are not finite")
    if hi <= lo:
        hi = lo + max(abs(lo) * 1e-6, 1e-6)
    gamma = float(getattr(layer, "gamma", 1.0)) or 1.0
    opacity = float(np.clip(getattr(layer, "opacity", 1.0), 0.0, 1.0))
    t = np.linspace(0.0, 1.0, COLORMAP_POINTS)
    shown = t**gamma  # napari's gamma bends the normalized value before the colormap
    rgba = np.clip(np.asarray(layer.colormap.map(shown), dtype=np.float64).reshape(-1, 4), 0, 1)
    values = lo + t * (hi - lo)
    alpha = np.clip(rgba[:, 3] * shown * opacity, 0.0, 1.0)
    name = getattr(layer.colormap, "name", "colormap")
    return TransferFunction(
        color_points=tuple(
            (float(v), *map(float, c[:3])) for v, c in zip(values, rgba, strict=True)
        ),
        opacity_points=tuple((float(v), float(a)) for v, a in zip(values, alpha, strict=True)),
        name="napari layer",
        description=f"{name} from {lo:g} to {hi:g} (gamma {gamma:g}, opacity {opacity:g})",
    )
