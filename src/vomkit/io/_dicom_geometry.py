"""Slice geometry of a DICOM series: sort along the normal, check the spacing, build the affine.

Pure numpy, no pydicom: it takes each slice's ImagePositionPatient (IPP) and the series'
ImageOrientationPatient (IOP) and PixelSpacing, and says how to stack the slices.

Conventions (DICOM PS3.3 C.7.6.2.1.1): IOP holds the row direction cosine ``r`` (the
direction in which the column index ``i`` grows) then the column direction cosine ``c``
(the direction in which the row index ``j`` grows); PixelSpacing is ``(row spacing, column
spacing)``, i.e. ``(dy, dx)``. Slices are ordered along ``n = r x c``, so the slice index
``k`` grows along ``+n`` (with ``r``, ``c``, ``n`` right-handed, like dcm2niix and nibabel).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LoadError

# A step more than this many times the median step means slices are missing.
GAP_FACTOR = 1.5
# Steps that differ from the median by more than this fraction of it are "uneven".
UNEVEN_TOLERANCE = 0.01
# Slices closer than this (mm) along the normal are at the same position.
DUPLICATE_MM = 1e-3

_LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


@dataclass(frozen=True)
class StackPlan:
    """How to turn the slices into a uniform grid.

    Attributes:
        order: slice indices (into the caller's list) sorted along the slice normal.
        positions: each sorted slice's position along the normal (mm), ascending.
        grid: positions (mm) of the output slices when the input must be resampled onto a
            uniform grid (uneven spacing, or gaps that the caller allowed); None when the
            sorted slices are already uniform and are stacked as they are.
        affine: 4x4 voxel (i=column, j=row, k=slice) -> RAS+ mm for the output grid.
        notes: what was done that the user should hear about (one line each).
    """

    order: np.ndarray
    positions: np.ndarray
    grid: np.ndarray | None
    affine: np.ndarray
    notes: tuple[str, ...] = ()


def unit_axes(source: Path, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(r, c, n)`` from an IOP, normalised; a degenerate IOP is a LoadError."""
    iop = np.asarray(orientation, dtype=np.float64).reshape(6)
    r, c = iop[:3], iop[3:]
    nr, nc = np.linalg.norm(r), np.linalg.norm(c)
    if not (np.isfinite(iop).all() and nr > 0.5 and nc > 0.5):
        raise LoadError(source, f"invalid ImageOrientationPatient {list(iop)}")
    r, c = r / nr, c / nc
    if abs(r @ c) > 0.01:
        raise LoadError(
            source, f"ImageOrientationPatient {list(iop)}: row and column are not perpendicular"
        )
    n = np.cross(r, c)
    return r, c, n / np.linalg.norm(n)


def plan_stack(
    source: Path,
    positions: np.ndarray,
    orientation: np.ndarray,
    pixel_spacing: tuple[float, float],
    names: list[str],
    *,
    allow_gaps: bool = False,
) -> StackPlan:
    """Sort slices along the normal, check their spacing and build the output grid.

    Args:
        source: the series, for messages.
        positions: ``(n, 3)`` IPP of each slice, LPS mm.
        orientation: the series' IOP (6 values).
        pixel_spacing: PixelSpacing ``(row spacing, column spacing)`` mm.
        names: a short name for each slice (its file, and frame) for messages.
        allow_gaps: resample across missing slices instead of refusing.

    Policy: positions closer than :data:`DUPLICATE_MM` are duplicates (a LoadError: they
    are usually echoes, phases or repeated acquisitions in one series); a step over
    :data:`GAP_FACTOR` x the median step is a gap (a LoadError naming the two slices around
    it, unless ``allow_gaps``, which resamples at the median step); steps that are all
    present but differ by more than :data:`UNEVEN_TOLERANCE` of the step are resampled
    linearly onto the same number of evenly spaced slices. A gantry tilt (positions that
    drift in-plane along the stack, uniformly) is kept in the affine as a shear.
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if not np.isfinite(pos).all():
        raise LoadError(source, "a slice has a non-finite ImagePositionPatient")
    if len(pos) < 2:
        raise LoadError(source, "a single slice is not a volume")
    r, c, n = unit_axes(source, orientation)
    dy, dx = (float(v) for v in pixel_spacing)
    if not (np.isfinite([dx, dy]).all() and dx > 0 and dy > 0):
        raise LoadError(source, f"invalid PixelSpacing {list(pixel_spacing)}")

    along = pos @ n
    order = np.argsort(along, kind="stable")
    along, pos = along[order], pos[order]
    steps = np.diff(along)

    same = np.flatnonzero(steps < DUPLICATE_MM)
    if same.size:
        k = int(same[0])
        raise LoadError(
            source,
            f"{same.size} slice(s) lie at the position of another (e.g. {names[order[k]]} "
            f"and {names[order[k + 1]]} at {along[k]:.2f} mm along the slice normal): several "
            "echoes, phases or acquisitions in one series are not supported; load one of "
            "them as a list of files",
        )

    # In-plane drift of the positions along the stack: a gantry tilt if it is linear.
    rel = along - along[0]
    offsets = (pos - pos[0]) - np.outer(rel, n)
    drift = (rel @ offsets) / (rel @ rel)  # in-plane mm per mm along n
    residual = np.linalg.norm(offsets - np.outer(rel, drift), axis=1).max()
    if residual > 0.1 * min(dx, dy):
        raise LoadError(
            source,
            f"the slice positions do not lie on a line (off by up to {residual:.2f} mm): "
            "not one stack of parallel slices",
        )

    step = float(np.median(steps))
    extent = float(along[-1] - along[0])
    notes: list[str] = []
    grid = None
    gaps = np.flatnonzero(steps > GAP_FACTOR * step)
    if gaps.size:
        k = int(gaps[0])
        where = (
            f"between {names[order[k]]} and {names[order[k + 1]]} "
            f"({along[k]:.2f} and {along[k + 1]:.2f} mm along the slice normal)"
        )
        missing = int(round(float(steps[gaps].sum()) / step)) - gaps.size
        if not allow_gaps:
            more = f" and {gaps.size - 1} more gap(s)" if gaps.size > 1 else ""
            raise LoadError(
                source,
                f"missing slices: a gap of {steps[k]:.2f} mm {where}{more}, where the step "
                f"is {step:.2f} mm (about {missing} slice(s) missing); pass allow_gaps=True "
                "(--allow-gaps) to interpolate across",
            )
        count = int(round(extent / step)) + 1
        grid = along[0] + np.arange(count) * (extent / (count - 1))
        notes.append(
            f"{source}: about {missing} missing slice(s) (first gap {where}) interpolated "
            f"linearly: resampled onto {count} slices every {extent / (count - 1):.3f} mm"
        )
    elif np.abs(steps - step).max() > UNEVEN_TOLERANCE * step:
        grid = along[0] + np.arange(len(along)) * (extent / (len(along) - 1))
        notes.append(
            f"{source}: uneven slice spacing ({steps.min():.3f} to {steps.max():.3f} mm): "
            f"resampled linearly onto {len(along)} slices every "
            f"{extent / (len(along) - 1):.3f} mm"
        )

    count = len(along) if grid is None else len(grid)
    k_step = extent / (count - 1)
    lps = np.eye(4)
    lps[:3, 0] = r * dx
    lps[:3, 1] = c * dy
    lps[:3, 2] = (n + drift) * k_step
    lps[:3, 3] = pos[0]
    return StackPlan(
        order=order, positions=along, grid=grid, affine=_LPS_TO_RAS @ lps, notes=tuple(notes)
    )


def resample_slices(stack: np.ndarray, positions: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of a ``(k, y, x)`` stack at slice positions -> float32 ``(m, y, x)``.

    ``positions`` ascending, ``grid`` within ``[positions[0], positions[-1]]``.
    """
    out = np.empty((len(grid), *stack.shape[1:]), dtype=np.float32)
    upper = np.clip(np.searchsorted(positions, grid, side="right"), 1, len(positions) - 1)
    for m, (hi, z) in enumerate(zip(upper, grid, strict=True)):
        lo = hi - 1
        w = float(np.clip((z - positions[lo]) / (positions[hi] - positions[lo]), 0.0, 1.0))
        np.multiply(stack[lo], 1.0 - w, out=out[m], casting="unsafe")
        out[m] += w * stack[hi].astype(np.float32)
    return out
