"""3D Slicer segmentations (``.seg.nrrd``): a label map with segment names and colors.

Slicer stores segments as an NRRD with ``Segment{i}_Name``, ``_Color`` ("r g b" in [0, 1]),
``_LabelValue`` and ``_Layer`` header fields. Non-overlapping segments share one 3-D layer;
overlapping ones go to further layers along a leading ``list`` axis (4-D data).
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..volume import Structure, Volume
from ._common import check_memory, check_read_whole, make_volume, reader_errors
from .nrrd_format import ITEMSIZE, nrrd_affine, read_data, read_header, spatial_axes

SUFFIXES = (".seg.nrrd",)
_SEGMENT_FIELD = re.compile(r"^segment(\d+)_(name|color|labelvalue|layer)$", re.IGNORECASE)


def read_seg_nrrd(path: Path, *, downsample: int = 1) -> Volume:
    """Read a Slicer ``.seg.nrrd`` as a Volume whose data and labels are the label map.

    With one layer, the ids are the segments' ``LabelValue``. With several layers they are
    combined into one map and renumbered 1..N in segment order; where layers overlap, the
    later segment wins and a warning says how many voxels were given up.
    ``structures`` carries each segment's name and color. ``downsample``: every n-th voxel.
    """
    import nrrd

    with reader_errors(path, "NRRD", invalid=(nrrd.NRRDError,)), open(path, "rb") as fh:
        header, shape = read_header(path, fh)
        spatial = spatial_axes(header, len(shape))
        if len(spatial) != 3 or len(shape) not in (3, 4):
            raise LoadError(path, f"expected 3-D segments (optionally in layers), got {shape}")
        itemsize = ITEMSIZE.get(str(header["type"]).strip().lower())
        if itemsize is None or str(header["type"]).strip().lower() in ("float", "double"):
            raise LoadError(path, f"segment layers must hold integers, not '{header['type']}'")
        volume_shape = [shape[a] for a in spatial]
        check_memory(path, volume_shape, max(itemsize, 2), downsample=downsample)
        check_memory(path, shape, itemsize)  # every layer is read before they are combined
        check_read_whole(path, shape, itemsize, downsample)
        data = read_data(path, fh, header)

    axes = (spatial[0], spatial[1], spatial[2])
    affine = nrrd_affine(path, header, axes)
    segments = _segments(path, header)
    if len(shape) == 3:
        layers = data[np.newaxis]
    else:
        (layer_axis,) = (a for a in range(4) if a not in axes)
        layers = np.moveaxis(data, layer_axis, 0)
    layers_zyx = [layer.T for layer in layers]  # (x, y, z) -> (z, y, x)

    if len(layers_zyx) == 1 and len({s["value"] for s in segments}) == len(segments):
        labels = layers_zyx[0]
        structures = tuple(Structure(s["value"], s["name"], s["color"]) for s in segments)
        if labels.size and labels.min() < 0:  # a signed layer type: ids are never negative
            raise LoadError(path, f"label ids must be >= 0, found {labels.min()}")
    else:
        labels = np.zeros(layers_zyx[0].shape, dtype=np.uint16 if len(segments) > 255 else np.uint8)
        overlap = 0
        for new_id, s in enumerate(segments, start=1):
            if not 0 <= s["layer"] < len(layers_zyx):
                raise LoadError(path, f"segment {s['name']!r} is in layer {s['layer']}, absent")
            mask = layers_zyx[s["layer"]] == s["value"]
            overlap += int(np.count_nonzero(mask & (labels != 0)))
            labels[mask] = new_id
        if overlap:
            warnings.warn(
                f"{path}: segments overlap in {overlap} voxels; each such voxel keeps the "
                "last segment listed",
                stacklevel=3,
            )
        structures = tuple(
            Structure(i, s["name"], s["color"]) for i, s in enumerate(segments, start=1)
        )
    volume = make_volume(path, labels, affine, downsample=downsample)
    return Volume(
        data=volume.data,
        affine=volume.affine,
        labels=volume.data,
        structures=structures,
        source=volume.source,
    )


def _segments(path: Path, header: dict) -> list[dict]:
    """Each segment's name, color, label value and layer, in segment order."""
    fields: dict[int, dict[str, str]] = {}
    for key, value in header.items():
        match = _SEGMENT_FIELD.match(str(key))
        if match:
            fields.setdefault(int(match.group(1)), {})[match.group(2).lower()] = str(value)
    segments = []
    for index in sorted(fields):
        f = fields[index]
        try:
            value = int(f.get("labelvalue", index + 1))
            layer = int(f.get("layer", 0))
            color = tuple(float(c) for c in f["color"].split()) if "color" in f else None
        except ValueError:
            raise LoadError(path, f"malformed Segment{index} fields in the header") from None
        if color is not None and (len(color) != 3 or not all(0 <= c <= 1 for c in color)):
            raise LoadError(path, f"Segment{index}_Color must be three numbers in [0, 1]")
        if value < 1:
            raise LoadError(path, f"Segment{index}_LabelValue must be >= 1, got {value}")
        name = f.get("name", f"segment {index}")
        segments.append({"name": name, "color": color, "value": value, "layer": layer})
    if not segments:
        raise LoadError(path, "a .seg.nrrd without Segment0_... fields; read it as plain NRRD")
    return segments
