"""The occlusion operators by name, each with its size in pixels or in millimetres.

``occlusion_term(name, depth, mask, geometry, size_px=..., size_mm=...)`` returns the term an
operator puts where vicinity shading has ``max(avg - d, 0)``:

| name | term | units |
|---|---|---|
| ``vom`` | ``max(avg - d, 0)`` (SPEC, the paper) | depth extent |
| ``vom-clamped`` | ``min(max(avg - d, 0), R / extent)`` | depth extent |
| ``vom-plane`` | ``min(max(plane - d, 0), R / extent)`` | depth extent |
| ``ssao`` | normal-oriented hemisphere sampling | occlusion in [0, 1] |
| ``hbao`` | horizon-based, cosine-weighted | occlusion in [0, 1] |
| ``hbao-smooth`` | ``hbao`` with 5x5-smoothed normals, receiver 0.5 mm off | occlusion in [0, 1] |
| ``vom-volume`` | ``1 - exp(-R * mean extinction)`` of a box in front of the surface | [0, 1] |

The radius ``R`` is ``size_mm`` when given, else ``size_px`` pixels at the focal plane (the
volume's centre). The SAT operators use a window of half-size ``size_px`` (or ``size_mm``
converted at the focal plane); the screen-space ones convert ``R`` at each pixel's own depth.

``vom-volume`` works in object space: it reads the ray caster's normal buffer and the
volume's extinction field (``source``, a ``volume_field.VolumeSource``) besides the depth.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..params import OCCLUSION_OPERATORS
from .geometry import ViewGeometry
from .hbao_smooth import NORMAL_BLUR, hbao_smooth_term
from .sat_operators import MEAN_TABLES, PLANE_TABLES, sat_term
from .screen_space import HBAO_DIRECTIONS, HBAO_STEPS, SSAO_SAMPLES, screen_space_term
from .volume_field import VolumeSource, volume_term

OPERATORS = OCCLUSION_OPERATORS
#: Operators whose term is an occlusion fraction; their factor is read as ``factor / 4``
#: so that the default factor (4) darkens by exactly the estimated occlusion.
FRACTION_OPERATORS = ("ssao", "hbao", "hbao-smooth", "vom-volume")
#: Operators that read the normal buffer and the volume (``RayBuffers.normal``, ``source``).
OBJECT_SPACE_OPERATORS = ("vom-volume",)
FRACTION_FACTOR_UNIT = 4.0


def check_operator(name: str) -> str:
    if name not in OPERATORS:
        raise ParameterError(f"unknown occlusion operator {name!r}; choose one of "
                             f"{', '.join(OPERATORS)}")  # fmt: skip
    return name


def operator_sizes(
    geometry: ViewGeometry, size_px: int, size_mm: float | None
) -> tuple[int, float]:
    """(window half-size in pixels at the focal plane, radius in mm) for one frame."""
    if size_mm is None:
        return int(size_px), float(size_px) * geometry.pixel_mm
    return max(1, int(round(size_mm / geometry.pixel_mm))), float(size_mm)


def needs_volume(name: str) -> bool:
    """Whether operator ``name`` reads the normal buffer and the volume."""
    return check_operator(name) in OBJECT_SPACE_OPERATORS


def lookups_per_pixel(name: str) -> int:
    """Depth or table reads per receiving pixel: fixed by the operator, never by its radius."""
    check_operator(name)
    if name == "vom-volume":
        return 1 + 3 + 8  # depth, normal, one trilinear lookup of the box-filtered field
    if name in ("vom", "vom-clamped"):
        return 4 * MEAN_TABLES
    if name == "vom-plane":
        return 4 * PLANE_TABLES
    normal = 5  # the pixel and four neighbours
    if name == "hbao-smooth":  # + the normal window, separable (rows, then columns)
        return normal + 2 * (2 * NORMAL_BLUR + 1) + HBAO_DIRECTIONS * HBAO_STEPS
    return normal + (SSAO_SAMPLES if name == "ssao" else HBAO_DIRECTIONS * HBAO_STEPS)


def occlusion_term(
    name: str,
    depth: np.ndarray,
    mask: np.ndarray,
    geometry: ViewGeometry,
    *,
    size_px: int = 10,
    size_mm: float | None = None,
    normal: np.ndarray | None = None,
    source: VolumeSource | None = None,
) -> np.ndarray:
    """The operator's darkening term, (H, W) float64 >= 0, 0 off ``mask``.

    ``depth``: SPEC's z (0 near, 1 far side of the bounding box; background 1.0). ``mask``:
    the receiving pixels (the selected foreground). ``normal`` (the ray caster's normal
    buffer) and ``source`` (the volume and transfer function): for ``vom-volume`` only.
    """
    check_operator(name)
    window, radius = operator_sizes(geometry, size_px, size_mm)
    if name == "vom-volume":
        if normal is None or source is None or geometry.to_world is None:
            raise ParameterError(
                "occlusion operator vom-volume reads the volume and the ray caster's normal "
                "buffer: render the frame with it (vomkit.render / raycast(normals=True))"
            )
        return volume_term(depth, mask, normal, geometry, source, radius)
    if name == "vom":
        return sat_term(depth, mask, window, plane=False)
    clamp = radius / geometry.extent_mm
    if name == "vom-clamped":
        return sat_term(depth, mask, window, plane=False, clamp=clamp)
    if name == "vom-plane":
        return sat_term(depth, mask, window, plane=True, clamp=clamp)
    if name == "hbao-smooth":
        return hbao_smooth_term(depth, mask, geometry, radius)
    return screen_space_term(depth, mask, geometry, radius, hbao=name == "hbao")


def darkening(term: np.ndarray, name: str, factor: float, power: float) -> np.ndarray:
    """``dark = factor * term ** power`` (``factor / 4`` for the fraction operators)."""
    if name in FRACTION_OPERATORS:
        factor = factor / FRACTION_FACTOR_UNIT
    return factor * np.power(term, power)
