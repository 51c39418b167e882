"""The occlusion operators: one registered entry each (:data:`OPERATORS`).

An operator gives the term that vicinity shading puts where the paper has ``max(avg - d, 0)``
(eq. 6 of ``docs/method.md``): ``dark = factor * term ** power`` (eq. 7), then
``F = RC - dark * vicinity_color`` (eq. 5).

| name | term | units |
|---|---|---|
| ``vom`` | ``max(avg - d, 0)`` (the paper's eq. 6) | depth extent |
| ``vom-clamped`` | ``min(max(avg - d, 0), R / extent)`` | depth extent |
| ``vom-plane`` | ``min(max(plane - d, 0), R / extent)`` | depth extent |
| ``ssao`` | normal-oriented hemisphere sampling | occlusion in [0, 1] |
| ``hbao`` | horizon-based, cosine-weighted | occlusion in [0, 1] |
| ``hbao-smooth`` | ``hbao`` with 5x5-smoothed normals, receiver 0.5 mm off | occlusion in [0, 1] |
| ``vom-volume`` | ``1 - exp(-R * mean extinction)`` of nested boxes off the surface | [0, 1] |

The radius ``R`` is ``size_mm`` when given, else ``size_px`` pixels at the focal plane (the
volume's centre). The SAT operators use a window of half-size ``size_px`` (or ``size_mm``
converted at the focal plane); the screen-space ones convert ``R`` at each pixel's own depth.

Adding an operator is one :class:`Operator` entry in :data:`OPERATORS` (its term, its numpy
reference, what it reads, a note for the viewer) plus its test: the parameters, the command
line, the viewer and ``vomkit compare`` take their lists from here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..camera import ViewGeometry
from ..errors import ParameterError
from . import reference as ref
from .hbao_smooth import NORMAL_BLUR, hbao_smooth_term
from .sat_operators import MEAN_TABLES, PLANE_TABLES, sat_term
from .screen_space import HBAO_DIRECTIONS, HBAO_STEPS, SSAO_SAMPLES, screen_space_term
from .volume_field import AHEAD as VOLUME_AHEAD
from .volume_field import NESTED, TRACE_STEPS, VolumeSource, volume_term

#: Term functions take ``(depth, mask, geometry, window, radius, normal, source)``: the
#: depth buffer, the receivers, the view geometry, the window half-size in pixels, the radius
#: in mm, the normal buffer and the volume source (None unless the operator reads them).
TermFunction = Callable[..., np.ndarray]
#: The factor of the fraction operators is read as ``factor / 4``, so that the default factor
#: (4) darkens by exactly the estimated occlusion.
FRACTION_FACTOR_UNIT = 4.0
_SCREEN_NORMAL_READS = 5  # the pixel and four neighbours


@dataclass(frozen=True)
class Operator:
    """One occlusion operator.

    Attributes:
        name: its name on the command line, in scenes and in the viewer.
        term: the fast term (numba), a :data:`TermFunction`.
        reference: the slow, obvious numpy version of ``term``: the test oracle.
        reads: the buffers it reads besides depth: ``"normal"`` (the ray caster's normal
            buffer) and ``"volume"`` (the volume and transfer function).
        fraction: whether the term is an occlusion fraction in [0, 1] (its factor is read as
            ``factor / 4``) rather than a nearness difference in depth-extent units.
        lookups: depth or table reads per receiving pixel (at most), fixed whatever the
            radius.
        note: a few words for the viewer's menu and the docs.
        ahead: the ``vomkit.jit`` group of kernels a second process can compile ahead of the
            operator's first use (beside the load and the ray cast), or None.
    """

    name: str
    term: TermFunction
    reference: TermFunction
    reads: frozenset[str] = frozenset()
    fraction: bool = False
    lookups: int = 0
    note: str = ""
    ahead: str | None = None


def _clamp(geometry: ViewGeometry, radius: float) -> float:
    return radius / geometry.extent_mm


OPERATORS: dict[str, Operator] = {
    op.name: op
    for op in (
        Operator(
            "vom",
            lambda d, m, g, win, r, n, s: sat_term(d, m, win, plane=False),
            lambda d, m, g, win, r, n, s: ref.sat_term_reference(d, m, win, plane=False),
            lookups=4 * MEAN_TABLES,
            note="the paper's",
        ),
        Operator(
            "vom-clamped",
            lambda d, m, g, win, r, n, s: sat_term(d, m, win, plane=False, clamp=_clamp(g, r)),
            lambda d, m, g, win, r, n, s: ref.sat_term_reference(
                d, m, win, plane=False, clamp=_clamp(g, r)
            ),
            lookups=4 * MEAN_TABLES,
            note="bounded by the radius",
        ),
        Operator(
            "vom-plane",
            lambda d, m, g, win, r, n, s: sat_term(d, m, win, plane=True, clamp=_clamp(g, r)),
            lambda d, m, g, win, r, n, s: ref.sat_term_reference(
                d, m, win, plane=True, clamp=_clamp(g, r)
            ),
            lookups=4 * PLANE_TABLES,
            note="local plane fit",
        ),
        Operator(
            "ssao",
            lambda d, m, g, win, r, n, s: screen_space_term(d, m, g, r, hbao=False),
            lambda d, m, g, win, r, n, s: ref.screen_space_reference(d, m, g, r, hbao=False),
            fraction=True,
            lookups=_SCREEN_NORMAL_READS + SSAO_SAMPLES,
            note="hemisphere sampling",
        ),
        Operator(
            "hbao",
            lambda d, m, g, win, r, n, s: screen_space_term(d, m, g, r, hbao=True),
            lambda d, m, g, win, r, n, s: ref.screen_space_reference(d, m, g, r, hbao=True),
            fraction=True,
            lookups=_SCREEN_NORMAL_READS + HBAO_DIRECTIONS * HBAO_STEPS,
            note="horizon-based",
        ),
        Operator(
            "hbao-smooth",
            lambda d, m, g, win, r, n, s: hbao_smooth_term(d, m, g, r),
            lambda d, m, g, win, r, n, s: ref.hbao_smooth_reference(d, m, g, r),
            fraction=True,
            # + the normal window, separable (rows, then columns)
            lookups=_SCREEN_NORMAL_READS + 2 * (2 * NORMAL_BLUR + 1) + HBAO_DIRECTIONS * HBAO_STEPS,
            note="hbao, smoothed normals",
        ),
        Operator(
            "vom-volume",
            lambda d, m, g, win, r, n, s: volume_term(d, m, n, g, s, r),
            lambda d, m, g, win, r, n, s: ref.vom_volume_reference(d, m, n, g, s, r),
            reads=frozenset({"normal", "volume"}),
            fraction=True,
            # depth, normal, at most 2 TRACE_STEPS trilinear lookups of the distance field (out
            # of the material, along the normal and the fallback) and one of each nested box's
            # filtered field
            lookups=1 + 3 + 8 * (2 * TRACE_STEPS + len(NESTED)),
            note="in the volume, closest to ground truth",
            ahead=VOLUME_AHEAD,
        ),
    )
}
#: The operators' names, in their order (the first, ``vom``, is the paper's).
OPERATOR_NAMES: tuple[str, ...] = tuple(OPERATORS)


def get_operator(name: str) -> Operator:
    """The registered operator ``name``; a :class:`ParameterError` lists the others."""
    try:
        return OPERATORS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown occlusion operator {name!r}; choose one of {', '.join(OPERATOR_NAMES)}"
        ) from None


def check_operator(name: str) -> str:
    """``name`` when it is a registered operator (else :class:`ParameterError`)."""
    return get_operator(name).name


def operator_sizes(
    geometry: ViewGeometry, size_px: int, size_mm: float | None
) -> tuple[int, float]:
    """(window half-size in pixels at the focal plane, radius in mm) for one frame."""
    if size_mm is None:
        return int(size_px), float(size_px) * geometry.pixel_mm
    return max(1, int(round(size_mm / geometry.pixel_mm))), float(size_mm)


def needs_volume(name: str) -> bool:
    """Whether operator ``name`` reads the normal buffer and the volume."""
    return "volume" in get_operator(name).reads


def lookups_per_pixel(name: str) -> int:
    """Depth or table reads per receiving pixel: fixed by the operator, never by its radius."""
    return get_operator(name).lookups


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
    reference: bool = False,
) -> np.ndarray:
    """The operator's darkening term.

    Parameters
    ----------
    name : str
        A registered operator (:data:`OPERATOR_NAMES`).
    depth : (H, W) float array
        The normalized depth ``z`` (0 near, 1 far side of the bounding box; background 1.0).
    mask : (H, W) bool array
        The receiving pixels (the selected foreground).
    geometry : ViewGeometry
        Pixels to millimetres for this frame (``camera.view_geometry``).
    size_px, size_mm : int, float or None
        The operator's size: ``size_mm`` when given, else ``size_px`` pixels at the focal
        plane (see :func:`operator_sizes`).
    normal, source
        The ray caster's normal buffer and the volume source (``volume_field.VolumeSource``),
        for the operators that read them (``Operator.reads``).
    reference : bool
        Run the slow numpy oracle instead of the fast term.

    Returns
    -------
    (H, W) float64 array
        The term, >= 0, 0 off ``mask``.
    """
    op = get_operator(name)
    window, radius = operator_sizes(geometry, size_px, size_mm)
    if "volume" in op.reads and (normal is None or source is None or geometry.to_world is None):
        raise ParameterError(
            f"occlusion operator {name} reads the volume and the ray caster's normal "
            "buffer: render the frame with it (vomkit.render / raycast(normals=True))"
        )
    fn = op.reference if reference else op.term
    return fn(depth, mask, geometry, window, radius, normal, source)


def occlusion_term_reference(name: str, depth, mask, geometry: ViewGeometry, **kw) -> np.ndarray:
    """:func:`occlusion_term` with each operator's numpy reference (slow; tiny buffers)."""
    return occlusion_term(name, depth, mask, geometry, reference=True, **kw)


def darkening(term: np.ndarray, name: str, factor: float, power: float) -> np.ndarray:
    """``dark = factor * term ** power`` (eq. 7; ``factor / 4`` for the fraction operators)."""
    if get_operator(name).fraction:
        factor = factor / FRACTION_FACTOR_UNIT
    return factor * np.power(term, power)
