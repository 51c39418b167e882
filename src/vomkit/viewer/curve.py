"""The opacity curve editor's model: the histogram it is drawn on and the points it edits.

The page shows the transfer function's opacity points over a histogram of the volume's
values; the user drags, adds and removes points (:file:`web/vk-curve.js`). The points the
page sends back are the transfer function's own ``opacity_points``, ``(value, alpha)`` in
data units *before* the shifts (the transfer function's ``shift`` and the scene's): the page
draws them at ``value + offset``. An edited curve makes a
:class:`~vomkit.transfer.TransferFunction` with the colors of the one it was edited from,
saved in the scene as that transfer function (``vomkit render --scene`` reads it).
No GUI import.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..render import tf_data
from ..transfer import TransferFunction
from ..volume import Volume
from .values import shown

#: The most points a curve may have (the page sends at most this many).
MAX_POINTS = 64
#: Bins of the histogram drawn under the curve.
HISTOGRAM_BINS = 128
#: Largest magnitude of a point's value (data units); beyond it a value is refused.
MAX_VALUE = 1e9
#: Voxels the histogram is computed from, at most (a regular subsample of the volume).
HISTOGRAM_VOXELS = 2_000_000


def check_points(value: Any, what: str = "opacity curve") -> tuple[tuple[float, float], ...]:
    """The opacity points the page sent: 1 to :data:`MAX_POINTS` pairs ``[value, alpha]`` of
    finite numbers, values not decreasing, alpha in [0, 1]. ParameterError (one line)
    otherwise."""
    if not isinstance(value, (list, tuple)) or not 1 <= len(value) <= MAX_POINTS:
        raise ParameterError(
            f"{what} must be a list of 1 to {MAX_POINTS} points, got {shown(value)}"
        )
    points = []
    for p in value:
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            raise ParameterError(f"{what}: each point must be [value, opacity], got {shown(p)}")
        pair = []
        for v in p:
            ok = not isinstance(v, bool) and isinstance(v, (int, float))
            try:
                ok = ok and math.isfinite(float(v)) and abs(float(v)) <= MAX_VALUE
            except OverflowError:
                ok = False
            if not ok:
                raise ParameterError(f"{what}: point {shown(p)} must hold two finite numbers")
            pair.append(float(v))
        if not 0.0 <= pair[1] <= 1.0:
            raise ParameterError(f"{what}: opacity {pair[1]:g} is not in [0, 1]")
        points.append((pair[0], pair[1]))
    if any(b[0] < a[0] for a, b in zip(points, points[1:], strict=False)):
        raise ParameterError(f"{what}: point values must not decrease")
    return tuple(points)


def edited(tf: TransferFunction, points: tuple[tuple[float, float], ...]) -> TransferFunction:
    """``tf`` with its opacity curve replaced by ``points`` (its colors and shift kept)."""
    if tuple(points) == tf.opacity_points:
        return tf
    name = tf.name if tf.name.endswith("(edited)") else f"{tf.name} (edited)"
    return replace(tf, opacity_points=tuple(points), name=name)


def sample_range(volume, data: np.ndarray) -> tuple[float, float]:
    """A volume read by windows' value range: its coarsest level's (from its brick ranges,
    cheap), widened to the sample's own."""
    from ..raycaster.streamed import value_range

    lo, hi, _ = value_range(volume, len(volume.levels) - 1)
    return min(lo, float(data.min())), max(hi, float(data.max()))


def histogram(volume: Volume, bins: int = HISTOGRAM_BINS) -> dict[str, Any]:
    """The histogram the curve is drawn on: ``{"lo", "hi", "counts"}``, ``bins`` counts of
    the volume's values over its range [lo, hi] (from a regular subsample of at most
    :data:`HISTOGRAM_VOXELS` voxels)."""
    data = tf_data(volume)  # a volume read by windows: a sample of its coarsest level
    step = max(1, round((data.size / HISTOGRAM_VOXELS) ** (1 / 3)))
    sample = data[::step, ::step, ::step]
    lo, hi = volume.value_range if isinstance(volume, Volume) else sample_range(volume, data)
    if hi <= lo:
        hi = lo + 1.0
    counts, _ = np.histogram(sample, bins=bins, range=(lo, hi))
    return {"lo": lo, "hi": hi, "counts": [int(c) for c in counts]}
