"""The files a saved scene, or a turntable, reads: the widget's volume on disk.

``vomkit render --scene FILE`` and :func:`vomkit.batch.render_turntable` read a scan from a
path. The widget's volume is a napari layer's data, so :func:`scene_files` names, or writes,
the files that hold exactly what the widget renders:

- the scan: the file vomkit's reader opened it from (the layer's ``metadata["vomkit"]``, with
  the layer's transform still the one read), else the layer's voxels written as
  ``<stem>.volume.nrrd`` with its affine (a volume read by windows: ``<stem>.volume.ome.zarr``,
  level 0 streamed, its labels in it);
- the label map the widget made of the Labels layers (resampled onto the image grid, the ids
  of several layers made distinct), written as ``<stem>.labels.seg.nrrd`` with the structures'
  names and colors: the labels a user paints in napari are in it as they are now.

Every file is written whole or not at all (:mod:`vomkit.outputs`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import VomkitError
from ..lazy import LazyVolume
from ..scene import Scene, save_scene
from .geometry import layer_affine
from .layers import LayerVolume
from .reader import METADATA_KEY


@dataclass(frozen=True)
class SceneFiles:
    """The scan and label paths a scene names, and the files written to make them."""

    volume: str
    labels: str | None = None
    written: tuple[Path, ...] = ()


def layer_file(layer) -> str | None:
    """The file vomkit's reader read ``layer`` from, while the layer's transform is still the
    file's (a moved layer is another scan); None otherwise."""
    meta = (getattr(layer, "metadata", None) or {}).get(METADATA_KEY)
    if not isinstance(meta, dict) or not isinstance(meta.get("path"), str):
        return None
    try:
        read = np.asarray(meta["affine"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        return None
    if read.shape != (4, 4) or not np.array_equal(read, layer_affine(layer)):
        return None
    return meta["path"] if Path(meta["path"]).exists() else None


def scene_files(image_layer, made: LayerVolume, folder: Path, stem: str) -> SceneFiles:
    """The files that hold ``made`` (see the module docstring), written into ``folder`` as
    ``<stem>.*`` where they are needed. Raises VomkitError."""
    from ..io.writers import write_volume

    folder = Path(folder)
    if not folder.is_dir():
        raise VomkitError(f"{folder}: no such folder")
    own = layer_file(image_layer)
    volume = made.volume
    if isinstance(volume, LazyVolume):
        if own is not None and not volume.has_labels:
            return SceneFiles(volume=str(Path(own).resolve()))
        from ..io.omezarr import write_ome_zarr

        path = folder / f"{stem}.volume.ome.zarr"
        write_ome_zarr(path, volume, levels=1, progress=False)
        return SceneFiles(volume=str(path.resolve()), written=(path,))
    written = []
    if own is None:
        path = folder / f"{stem}.volume.nrrd"
        write_volume(path, volume.data, volume.affine)
        written.append(path)
        own = str(path)
    labels = None
    if volume.labels is not None:
        path = folder / f"{stem}.labels.seg.nrrd"
        write_volume(path, volume.labels, volume.affine, volume.structures)
        written.append(path)
        labels = str(path.resolve())
    return SceneFiles(volume=str(Path(own).resolve()), labels=labels, written=tuple(written))


def save_scene_with_files(scene: Scene, image_layer, made: LayerVolume, path: Path) -> SceneFiles:
    """Write ``scene`` to ``path`` (``.json``), naming the files :func:`scene_files` names or
    writes beside it: what ``vomkit render --scene PATH`` renders as the widget does."""
    path = Path(path)
    if path.suffix.lower() != ".json":
        raise VomkitError(f"{path}: a scene file ends in .json")
    stem = path.name[: -len(".json")]
    files = scene_files(image_layer, made, path.parent if str(path.parent) else Path("."), stem)
    save_scene(scene.replace(volume=files.volume, labels=files.labels), path)
    return SceneFiles(files.volume, files.labels, (*files.written, path))
