"""What ``vomkit info`` reports about a loaded volume, as a plain dict (JSON-ready) or text."""

from __future__ import annotations

import numpy as np

from ..volume import Volume


def orientation_codes(affine: np.ndarray) -> str:
    """Axis codes of the voxel axes i, j, k, e.g. ``"RAS"`` or ``"LPS"`` (nibabel's rule)."""
    from nibabel.orientations import aff2axcodes

    return "".join(str(c) for c in aff2axcodes(affine))


def describe(volume: Volume, *, format_name: str, labels_source: str | None = None) -> dict:
    """A JSON-ready summary of ``volume``: sizes x first, spacing in mm, labels by id."""
    nz, ny, nx = volume.shape
    lo, hi = volume.value_range
    info: dict = {
        "source": volume.source,
        "format": format_name,
        "dimensions": [nx, ny, nz],
        "spacing": [round(s, 6) for s in volume.spacing],
        "orientation": orientation_codes(volume.affine),
        "origin": [round(float(v), 4) for v in volume.affine[:3, 3]],
        "affine": [[round(float(v), 6) for v in row] for row in volume.affine],
        "dtype": str(volume.data.dtype),
        "value_range": [_number(lo), _number(hi)],
        "modality": getattr(volume, "modality", None),
        # None when the file gave the geometry; else what the reader assumed (one line).
        "geometry_assumed": getattr(volume, "geometry_assumed", None),
    }
    if volume.labels is not None:
        counts = np.bincount(volume.labels.ravel().astype(np.intp, copy=False))
        ids = sorted(
            {int(i) for i in np.flatnonzero(counts) if i} | {s.id for s in volume.structures}
        )
        info["labels"] = {
            "source": labels_source,
            "structures": [
                {
                    "id": sid,
                    "name": s.name if (s := volume.structure(sid)) else f"label {sid}",
                    "color": list(s.color) if s and s.color else None,
                    "voxels": int(counts[sid]) if sid < len(counts) else 0,
                }
                for sid in ids
            ],
        }
    return info


def _number(v: float) -> float | int:
    return int(v) if float(v).is_integer() else float(v)


def _size(nbytes: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:,.1f} {unit}"
    return f"{nbytes} bytes"


def _levels_text(info: dict) -> list[str]:
    """The lines of an OME-Zarr's NGFF version, levels and label images."""
    if "levels" not in info:
        return []
    image = f", image {info['image']!r}" if info.get("image") else ""
    lines = [f"ngff         {info['ngff_version']}{image}, {len(info['levels'])} levels"]
    for n, lv in enumerate(info["levels"]):
        x, y, z = lv["dimensions"]
        sx, sy, sz = lv["spacing"]
        cx, cy, cz = lv["chunks"]
        lines.append(
            f"  level {n:<3}  {x} x {y} x {z} voxels of {sx:g} x {sy:g} x {sz:g} mm, chunks "
            f"{cx} x {cy} x {cz}, {_size(lv['bytes'])} {lv['dtype']}"
        )
    if info.get("label_images"):
        others = ", ".join(info["label_images"])
        lines.append(f"label image  {info['label_image']} (of {others})")
    return lines


def format_text(info: dict) -> str:
    """``describe``'s dict as aligned lines for people."""
    x, y, z = info["dimensions"]
    sx, sy, sz = info["spacing"]
    lo, hi = info["value_range"]
    world = info.get("world")
    ras = world is None or world.startswith("RAS")
    lines = [
        f"file         {info['source']}",
        f"format       {info['format']}",
        f"dimensions   {x} x {y} x {z} (x, y, z)",
        f"spacing      {sx:g} x {sy:g} x {sz:g} mm",
    ]
    if world is not None:
        lines.append(f"world        {world}")
    if ras:
        lines.append(f"orientation  {info['orientation']} (voxel axes i, j, k towards)")
    origin = ", ".join(f"{v:g}" for v in info["origin"])
    lines += [
        f"origin       {origin} mm ({'RAS' if ras else 'world'})",
        f"data type    {info['dtype']}",
        f"value range  {lo:g} .. {hi:g}",
    ]
    lines += _levels_text(info)
    if info.get("modality"):
        lines.append(f"modality     {info['modality']}")
    if info.get("geometry_assumed"):
        lines.append(f"geometry     assumed ({info['geometry_assumed']})")
    labels = info.get("labels")
    if labels is not None:
        structures = labels["structures"]
        lines.append(f"labels       {labels['source']}: {len(structures)} structures")
        for s in structures:
            color = f"  color {','.join(f'{c:.3g}' for c in s['color'])}" if s["color"] else ""
            lines.append(f"  {s['id']:>5}  {s['name']:<28} {s['voxels']:>10,} voxels{color}")
    return "\n".join(lines)
