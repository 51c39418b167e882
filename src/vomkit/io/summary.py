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


def format_text(info: dict) -> str:
    """``describe``'s dict as aligned lines for people."""
    x, y, z = info["dimensions"]
    sx, sy, sz = info["spacing"]
    lo, hi = info["value_range"]
    lines = [
        f"file         {info['source']}",
        f"format       {info['format']}",
        f"dimensions   {x} x {y} x {z} (x, y, z)",
        f"spacing      {sx:g} x {sy:g} x {sz:g} mm",
        f"orientation  {info['orientation']} (voxel axes i, j, k towards)",
        f"origin       {', '.join(f'{v:g}' for v in info['origin'])} mm (RAS)",
        f"data type    {info['dtype']}",
        f"value range  {lo:g} .. {hi:g}",
    ]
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
