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
from . import hbao_smooth, reference, sat_operators, screen_space, volume_field
from .hbao_smooth import NORMAL_BLUR
from .inputs import READS, OperatorInput, operator_input
from .sat_operators import MEAN_TABLES, PLANE_TABLES
from .screen_space import HBAO_DIRECTIONS, HBAO_STEPS, SSAO_SAMPLES
from .volume_field import AHEAD as VOLUME_AHEAD
from .volume_field import NESTED, TRACE_STEPS, VolumeSource

#: A term function: the operator's term, (H, W) float64 >= 0 and 0 off the mask, of one
#: frame's :class:`~vomkit.occlusion.inputs.OperatorInput`.
TermFunction = Callable[[OperatorInput], np.ndarray]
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
        reads: the inputs it reads besides depth and the receivers (:data:`inputs.READS`):
            ``"normal"`` (the ray caster's normal buffer) and ``"volume"`` (the volume and
            transfer function). Only those reach it; the ray caster casts the normal buffer
            when the scene's operator reads it.
        fraction: whether the term is an occlusion fraction in [0, 1] (its factor is read as
            ``factor / 4``) rather than a nearness difference in depth-extent units.
        lookups: depth or table reads per receiving pixel (at most), fixed whatever the
            radius.
        note: a few words for the viewer's menu and the docs.
        ahead: the kernel group (``vomkit.precompile.AHEAD``) that the command line and the
            viewer compile in a second process ahead of the operator's first use (beside the
            load and the ray cast), or None.
    """

    name: str
    term: TermFunction
    reference: TermFunction
    reads: frozenset[str] = frozenset()
    fraction: bool = False
    lookups: int = 0
    note: str = ""
    ahead: str | None = None

    def __post_init__(self) -> None:
        unknown = set(self.reads) - READS
        if unknown:
            raise ParameterError(f"operator {self.name}: unknown inputs {sorted(unknown)}")


OPERATORS: dict[str, Operator] = {
    op.name: op
    for op in (
        Operator("vom", sat_operators.vom, reference.vom, lookups=4 * MEAN_TABLES,
                 note="the paper's"),
        Operator("vom-clamped", sat_operators.vom_clamped, reference.vom_clamped,
                 lookups=4 * MEAN_TABLES, note="bounded by the radius"),
        Operator("vom-plane", sat_operators.vom_plane, reference.vom_plane,
                 lookups=4 * PLANE_TABLES, note="local plane fit"),
        Operator("ssao", screen_space.ssao, reference.ssao, fraction=True,
                 lookups=_SCREEN_NORMAL_READS + SSAO_SAMPLES, note="hemisphere sampling"),
        Operator("hbao", screen_space.hbao, reference.hbao, fraction=True,
                 lookups=_SCREEN_NORMAL_READS + HBAO_DIRECTIONS * HBAO_STEPS,
                 note="horizon-based"),
        Operator(
            "hbao-smooth", hbao_smooth.hbao_smooth, reference.hbao_smooth, fraction=True,
            # + the normal window, separable (rows, then columns)
            lookups=_SCREEN_NORMAL_READS + 2 * (2 * NORMAL_BLUR + 1) + HBAO_DIRECTIONS * HBAO_STEPS,
            note="hbao, smoothed normals",
        ),
        Operator(
            "vom-volume", volume_field.vom_volume, reference.vom_volume,
            reads=frozenset({"normal", "volume"}), fraction=True,
            # depth, normal, at most 2 TRACE_STEPS trilinear lookups of the distance field (out
            # of the material, along the normal and the fallback) and one of each nested box's
            # filtered field
            lookups=1 + 3 + 8 * (2 * TRACE_STEPS + len(NESTED)),
            note="in the volume, closest to ground truth", ahead=VOLUME_AHEAD,
        ),
    )
}  # fmt: skip


def register_operator(operator: Operator) -> None:
    """Add ``operator`` to :data:`OPERATORS` (a name already there is a
    :class:`ParameterError`): the parameters, the command line, the viewer and
    ``vomkit compare`` take their lists from the registry."""
    if operator.name in OPERATORS:
        raise ParameterError(f"an occlusion operator named {operator.name!r} exists already")
    OPERATORS[operator.name] = operator


def operator_names() -> tuple[str, ...]:
    """The operators' names, in their order (the first, ``vom``, is the paper's)."""
    return tuple(OPERATORS)


def get_operator(name: str) -> Operator:
    """The registered operator ``name``; a :class:`ParameterError` lists the others."""
    try:
        return OPERATORS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown occlusion operator {name!r}; choose one of {', '.join(OPERATORS)}"
        ) from None


def check_operator(name: str) -> str:
    """``name`` when it is a registered operator (else :class:`ParameterError`)."""
    return get_operator(name).name


def reads(name: str) -> frozenset[str]:
    """The inputs operator ``name`` reads besides depth (``Operator.reads``)."""
    return get_operator(name).reads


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
    """The operator's term (eq. 6's place).

    Parameters
    ----------
    name : str
        A registered operator (:data:`OPERATORS`).
    depth : (H, W) float array
        The normalized depth ``z`` (0 near, 1 far side of the bounding box; background 1.0).
    mask : (H, W) bool array
        The receiving pixels (the selected foreground).
    geometry : ViewGeometry
        Pixels to millimetres for this frame (``camera.view_geometry``).
    size_px, size_mm : int, float or None
        The operator's size: ``size_mm`` when given, else ``size_px`` pixels at the focal
        plane (see :func:`~vomkit.occlusion.inputs.operator_sizes`).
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
    inp = operator_input(name, op.reads, depth, mask, geometry, size_px=size_px,
                         size_mm=size_mm, normal=normal, source=source)  # fmt: skip
    return (op.reference if reference else op.term)(inp)


def occlusion_term_reference(name: str, depth, mask, geometry: ViewGeometry, **kw) -> np.ndarray:
    """:func:`occlusion_term` with each operator's numpy reference (slow; tiny buffers)."""
    return occlusion_term(name, depth, mask, geometry, reference=True, **kw)


def term_darkening(term: np.ndarray, name: str, factor: float, power: float) -> np.ndarray:
    """``dark = factor * term ** power`` (eq. 7; ``factor / 4`` for the fraction operators)."""
    if get_operator(name).fraction:
        factor = factor / FRACTION_FACTOR_UNIT
    return factor * np.power(term, power)
