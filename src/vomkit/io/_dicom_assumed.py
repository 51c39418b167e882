"""DICOM images without plane positions: the geometry assumed for them, and header look-ups.

An Enhanced MR file without per-frame plane positions, or single-frame slices without
ImagePositionPatient, still hold a stack of images; what they lack is its place in the
patient. They load on an assumed geometry, said in one warning and kept in
``Volume.geometry_assumed``:

- order: the frames in file order; single-frame slices by InstanceNumber (duplicates or a
  missing number are a LoadError: nothing else orders them);
- slice step: SpacingBetweenSlices, else SliceThickness, else 1 mm;
- pixel size: PixelSpacing (or ImagerPixelSpacing; in an enhanced image also from the
  functional groups), else 1 mm;
- orientation: the images' ImageOrientationPatient when they give one, else the identity
  (rows along +x, columns along +y in DICOM's LPS); origin: the first image's position if it
  has one, else 0.

Pure numpy on the values the DICOM reader extracted (no pydicom here).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LoadError
from ._dicom_geometry import StackPlan, unit_axes

_LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])
_IDENTITY_IOP = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
# Odd slices named in a message about mixed sizes.
_NAMED = 3


def pixel_spacing(path: Path, ds: Any) -> tuple[float, float] | None:
    """PixelSpacing (else ImagerPixelSpacing) as ``(dy, dx)`` mm; None when neither is there."""
    keyword = "PixelSpacing" if "PixelSpacing" in ds else "ImagerPixelSpacing"
    value = ds.get(keyword)
    if value is None:
        return None
    values = tuple(float(v) for v in (value if isinstance(value, Sequence) else [value]))
    if len(values) != 2 or not (np.isfinite(values).all() and min(values) > 0):
        raise LoadError(path, f"invalid {keyword} {list(values)}")
    return values[0], values[1]


def slice_step(path: Path, ds: Any) -> tuple[float, str] | None:
    """(mm, keyword) from SpacingBetweenSlices, else SliceThickness; None if neither is usable.

    Invalid values are ignored rather than refused: positioned series never use them.
    """
    for keyword in ("SpacingBetweenSlices", "SliceThickness"):
        value = ds.get(keyword)
        try:
            mm = float(value)
        except (TypeError, ValueError):
            continue
        if np.isfinite(mm) and mm > 0:
            return mm, keyword
    return None


def check_sizes(source: Path, sizes: Sequence[tuple[str, tuple[int, int]]]) -> None:
    """Refuse slices of differing Rows x Columns, naming a few odd ones and their sizes."""
    counts = Counter(size for _, size in sizes)
    if len(counts) < 2:
        return
    common = counts.most_common(1)[0][0]
    odd = [(name, size) for name, size in sizes if size != common]
    shown = ", ".join(f"{name} {r}x{c}" for name, (r, c) in odd[:_NAMED])
    more = f" and {len(odd) - _NAMED} more" if len(odd) > _NAMED else ""
    raise LoadError(
        source,
        f"one series mixes image sizes (rows x columns): {counts[common]} slice(s) are "
        f"{common[0]}x{common[1]} but {shown}{more}",
    )


def assumed_stack(source: Path, slices: Sequence[Any]) -> tuple[StackPlan, str]:
    """The plan and its one-line description for images lacking plane positions.

    ``slices``: the DICOM reader's ``_Slice`` records (frame, name, instance_number,
    position, orientation, pixel_spacing, slice_step).
    """
    if len(slices) < 2:
        raise LoadError(source, "a single slice is not a volume")
    order, how = _order(source, slices)
    first = slices[order[0]]
    dy, dx = first.pixel_spacing or (1.0, 1.0)
    pixels = "from PixelSpacing" if first.pixel_spacing else "1 mm, no PixelSpacing"
    dz, step_from = first.slice_step or (1.0, "")
    step_text = f"from {step_from}" if step_from else "1 mm, no SliceThickness"
    orientation = first.orientation or _IDENTITY_IOP
    turned = "from ImageOrientationPatient" if first.orientation else "identity"
    r, c, n = unit_axes(source, np.array(orientation))
    lps = np.eye(4)
    lps[:3, 0], lps[:3, 1], lps[:3, 2] = r * dx, c * dy, n * dz
    lps[:3, 3] = first.position or (0.0, 0.0, 0.0)
    missing = sum(s.position is None for s in slices)
    if first.frame is not None and missing == len(slices):
        why = f"a multi-frame image ({len(slices)} frames) without per-frame plane positions"
    else:
        why = f"{missing} of {len(slices)} slices have no ImagePositionPatient"
    description = (
        f"{how}, {dz:g} mm slice step {step_text}, {dx:g} x {dy:g} mm pixels {pixels}, "
        f"{turned} orientation"
    )
    plan = StackPlan(
        order=order,
        positions=np.arange(len(slices)) * dz,
        grid=None,
        affine=_LPS_TO_RAS @ lps,
        notes=(f"{source}: {why}; geometry assumed: {description}",),
    )
    return plan, description


def _order(source: Path, slices: Sequence[Any]) -> tuple[np.ndarray, str]:
    """Frames in file order; single-frame slices by InstanceNumber."""
    if all(s.frame is not None for s in slices) and len({s.path for s in slices}) == 1:
        return np.arange(len(slices)), "frames in file order"
    unnumbered = next((s for s in slices if s.instance_number is None), None)
    if unnumbered is not None:
        raise LoadError(
            source,
            f"{unnumbered.name} has neither ImagePositionPatient nor InstanceNumber: the "
            "slices cannot be ordered",
        )
    keys = [(s.instance_number, s.frame or 0) for s in slices]
    repeated = [k for k, count in Counter(keys).items() if count > 1]
    if repeated:
        names = [s.name for s, k in zip(slices, keys, strict=True) if k == repeated[0]]
        raise LoadError(
            source,
            f"{names[0]} and {names[1]} share InstanceNumber {repeated[0][0]} and have no "
            "ImagePositionPatient: the slices cannot be ordered",
        )
    return np.array(sorted(range(len(slices)), key=keys.__getitem__)), "InstanceNumber order"
