"""The viewer's crop box: one range slider per world axis, and the scene's crop they make.

The crop is :mod:`vomkit.crop`'s: six numbers ``(x0, x1, y0, y1, z0, z1)`` in the volume's
world frame (RAS+ mm). The page holds it as three UI keys, :data:`CROP_KEYS`, each the pair
``[low, high]`` of one axis, moved on a range slider (its thumbs stay in order) or typed
into its two numbers. The sliders span the volume's full extent
(:func:`~vomkit.crop.crop_bounds`), widened to hold the starting scene's own crop and
rounded outwards to the slider's step; a box that holds the whole extent on every axis
crops nothing and is the scene's ``crop=None``. No GUI import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..crop import Crop
from .values import ordered_pair, required

#: UI key of each world axis's ``[low, high]``, in the crop's order (x, y, z).
CROP_KEYS = ("crop_x", "crop_y", "crop_z")
#: The slider labels: each world axis with the patient directions at its ends (RAS+).
CROP_LABELS = {
    "crop_x": "x: left to right (R+)",
    "crop_y": "y: posterior to anterior (A+)",
    "crop_z": "z: inferior to superior (S+)",
}


def crop_step(extent: Crop) -> float:
    """The crop sliders' step in mm: 0.5 for a volume larger than 100 mm on its longest
    side, 0.1 above 10 mm, else 0.01."""
    span = max(extent[1] - extent[0], extent[3] - extent[2], extent[5] - extent[4])
    return 0.5 if span > 100 else 0.1 if span > 10 else 0.01


@dataclass(frozen=True)
class CropSliders:
    """The crop sliders of one volume: its full ``extent`` and each key's (min, max, step)."""

    extent: Crop
    ranges: dict[str, tuple[float, float, float]]

    def state(self) -> dict[str, list[float]]:
        """The ranges as the page reads them: key -> [min, max, step]."""
        return {k: list(v) for k, v in self.ranges.items()}

    def full(self) -> dict[str, list[float]]:
        """The UI values of no crop: each slider at its two ends ("reset crop")."""
        return {k: [lo, hi] for k, (lo, hi, _) in self.ranges.items()}


def crop_sliders(extent: Crop, crop: Crop | None = None) -> CropSliders:
    """The sliders over ``extent`` (:func:`~vomkit.crop.crop_bounds` of the volume), widened
    to hold ``crop`` and rounded outwards to :func:`crop_step`."""
    step = crop_step(extent)
    ranges = {}
    for n, key in enumerate(CROP_KEYS):
        lo, hi = extent[2 * n], extent[2 * n + 1]
        if crop is not None:
            lo, hi = min(lo, crop[2 * n]), max(hi, crop[2 * n + 1])
        lo = round(math.floor(lo / step + 1e-9) * step, 6)
        hi = round(math.ceil(hi / step - 1e-9) * step, 6)
        ranges[key] = (lo, hi, step)
    return CropSliders(extent=tuple(float(v) for v in extent), ranges=ranges)  # type: ignore[arg-type]


def crop_ui(crop: Crop | None, sliders: CropSliders | None) -> dict[str, Any]:
    """The crop keys showing ``crop``: its pairs, or for no crop the sliders' ends (None
    without ``sliders``)."""
    if crop is not None:
        return {k: [float(crop[2 * n]), float(crop[2 * n + 1])] for n, k in enumerate(CROP_KEYS)}
    if sliders is not None:
        return sliders.full()
    return dict.fromkeys(CROP_KEYS)


def crop_from_ui(ui: Mapping[str, Any], sliders: CropSliders | None) -> Crop | None:
    """The scene's crop from the three pairs (browser-sent: checked by
    :func:`~vomkit.viewer.values.ordered_pair`, within the sliders' ranges when given). A
    box holding the whole extent is None; all three keys None (no sliders) is None too."""
    if sliders is None and all(required(ui, k, None) is None for k in CROP_KEYS):
        return None
    box: list[float] = []
    for key in CROP_KEYS:
        lo, hi = (-math.inf, math.inf) if sliders is None else sliders.ranges[key][:2]
        box += ordered_pair(ui, key, lo, hi)
    if sliders is not None:
        e = sliders.extent
        if all(box[2 * n] <= e[2 * n] and box[2 * n + 1] >= e[2 * n + 1] for n in range(3)):
            return None
    return tuple(box)  # type: ignore[return-value]
