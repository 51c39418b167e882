"""What an occlusion operator reads: one typed input (:class:`OperatorInput`).

The pipeline builds it once per frame (:func:`operator_input`) from the ray caster's buffers,
the view geometry and the volume source, and hands an operator only what its registry entry
declares it reads (``Operator.reads``): the normal buffer for ``"normal"``, the volume and its
transfer function for ``"volume"``. A declared input that the frame lacks is one
:class:`~vomkit.errors.ParameterError` line, whatever the operator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..camera import ViewGeometry
from ..errors import ParameterError

#: ``volume_field.VolumeSource`` (named, not imported: the operators' modules import this one).
VolumeSource = Any

#: The inputs an operator may declare besides the depth buffer and the receivers.
READS = frozenset({"normal", "volume"})


@dataclass(frozen=True, eq=False)
class OperatorInput:
    """One frame's input to an operator's term.

    Attributes:
        depth: (H, W) float, the normalized depth ``z`` (0 near, 1 far side of the bounding
            box; background 1.0).
        mask: (H, W) bool, the receiving pixels (the selected foreground).
        geometry: pixels to millimetres for this frame (``camera.view_geometry``).
        window_px: the window half-size in pixels at the focal plane (the SAT operators).
        radius_mm: the radius in mm (``size_mm``, or ``size_px`` pixels at the focal plane).
        normal: (H, W, 3) float32 unit world normals (``RayBuffers.normal``) when the
            operator reads ``"normal"``, else None.
        source: the volume and transfer function (``volume_field.VolumeSource``) when the
            operator reads ``"volume"``, else None.
    """

    depth: np.ndarray
    mask: np.ndarray
    geometry: ViewGeometry
    window_px: int
    radius_mm: float
    normal: np.ndarray | None = None
    source: VolumeSource | None = None

    @property
    def radius_depth(self) -> float:
        """The radius in units of the depth extent (a bound on a nearness difference)."""
        return self.radius_mm / self.geometry.extent_mm


def operator_sizes(
    geometry: ViewGeometry, size_px: int, size_mm: float | None
) -> tuple[int, float]:
    """(window half-size in pixels at the focal plane, radius in mm) for one frame."""
    if size_mm is None:
        return int(size_px), float(size_px) * geometry.pixel_mm
    return max(1, int(round(size_mm / geometry.pixel_mm))), float(size_mm)


def operator_input(
    name: str,
    reads: frozenset[str],
    depth: np.ndarray,
    mask: np.ndarray,
    geometry: ViewGeometry,
    *,
    size_px: int,
    size_mm: float | None,
    normal: np.ndarray | None = None,
    source: VolumeSource | None = None,
) -> OperatorInput:
    """The input of operator ``name``, which declares ``reads``: only those inputs are passed;
    one that the frame lacks is a :class:`ParameterError` (:func:`check_reads`)."""
    window, radius = operator_sizes(geometry, size_px, size_mm)
    check_reads(name, reads, normal=normal, source=source, geometry=geometry)
    return OperatorInput(
        depth=depth, mask=mask, geometry=geometry, window_px=window, radius_mm=radius,
        normal=normal if "normal" in reads else None,
        source=source if "volume" in reads else None,
    )  # fmt: skip


def check_reads(
    name: str,
    reads: frozenset[str],
    *,
    normal: np.ndarray | None,
    source: VolumeSource | None,
    geometry: ViewGeometry | None,
) -> None:
    """A :class:`ParameterError` naming what operator ``name`` reads (``reads``) that the
    frame lacks."""
    missing = []
    if "normal" in reads and normal is None:
        missing.append("the ray caster's normal buffer")
    if "volume" in reads and (source is None or geometry is None or geometry.to_world is None):
        missing.append("the volume and its view geometry")
    if missing:
        raise ParameterError(
            f"occlusion operator {name} reads {' and '.join(missing)}: render the frame "
            "with them (vomkit.render casts what the scene's operator reads; "
            "raycast(normals=True) for the normal buffer)"
        )


__all__ = ["READS", "OperatorInput", "check_reads", "operator_input", "operator_sizes"]
