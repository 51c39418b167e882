"""The crop box: a region of interest in world millimetres; outside it, space is empty.

A crop is six floats ``(x0, x1, y0, y1, z0, z1)``: an axis-aligned box in the volume's
**world frame** (the patient's RAS+ millimetres that ``Volume.affine`` maps the voxels to),
with ``x0 < x1``, ``y0 < y1``, ``z0 < z1``. ``None`` is no crop.

Why the world frame, not millimetres along the volume's own index axes: 3D Slicer's crop ROI
lives in RAS world coordinates, so a box read off Slicer (or off a point picked in any viewer
showing patient coordinates) is typed in as it is; its faces stay put when the scan is
resampled or re-read with another orientation, and they match the orientation letters
(R/L, A/P, S/I) around the picture. For an oblique scan the box cuts through the voxel grid at
an angle, as Slicer's does; that costs nothing more, since every ray is clipped against the
box in world coordinates.

The semantics every backend shares: a ray samples only where it is inside both the volume's
box of voxel centres and the crop box (its ``t`` interval is the intersection of the two),
so nothing outside the box reaches the color, depth or structure-id buffers; a sample just
inside a face still interpolates its neighbours beyond it (as in Slicer). The object-space
occlusion operators (``vom-volume``) count the voxels whose centres lie outside the box as
empty. A box that misses the volume leaves the picture empty (no error: the box is valid, the
region is simply empty; ``vomkit render`` warns).

The helpers here are pure functions of a :class:`~vomkit.volume.Volume` and a crop, for the
viewer's sliders among others: :func:`crop_bounds` (the slider ranges), :func:`crop_voxels`
(the index box the crop keeps), :func:`crop_mask` (voxel by voxel), :func:`crop_overlaps`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .errors import ParameterError
from .volume import Volume

#: ``(x0, x1, y0, y1, z0, z1)`` in world mm.
Crop = tuple[float, float, float, float, float, float]


def parse_crop(value: str | Sequence[float] | None, what: str = "crop") -> Crop | None:
    """A crop from ``"X0,X1,Y0,Y1,Z0,Z1"`` or six numbers (None stays None), checked.

    Raises:
        ParameterError: naming ``what``, when the text is not six numbers, a value is not a
            finite number, or a low bound is not below its high bound.
    """
    if value is None:
        return None
    if isinstance(value, str):
        parts = [p.strip() for p in value.split(",")]
        try:
            numbers = [float(p) for p in parts]
        except (ValueError, OverflowError):
            raise ParameterError(
                f"{what} must be six numbers X0,X1,Y0,Y1,Z0,Z1 (mm), got {value!r}"
            ) from None
    else:
        try:
            items = list(value)
        except TypeError:
            raise ParameterError(
                f"{what} must be six numbers [x0, x1, y0, y1, z0, z1] (mm) or null, got {value!r}"
            ) from None
        if any(isinstance(v, (bool, str)) or not isinstance(v, (int, float)) for v in items):
            raise ParameterError(f"{what} must hold six numbers (mm), got {value!r}")
        try:
            numbers = [float(v) for v in items]
        except OverflowError:
            raise ParameterError(f"{what} values must be finite numbers, got {value!r}") from None
    if len(numbers) != 6:
        raise ParameterError(
            f"{what} must be six numbers X0,X1,Y0,Y1,Z0,Z1 (mm), got {len(numbers)}: {value!r}"
        )
    if not all(math.isfinite(v) for v in numbers):
        raise ParameterError(f"{what} values must be finite numbers, got {value!r}")
    for axis, lo, hi in zip("xyz", numbers[0::2], numbers[1::2], strict=True):
        if not lo < hi:
            raise ParameterError(
                f"{what}: {axis}0 must be below {axis}1 (mm), got {axis}0={lo:g}, {axis}1={hi:g}"
            )
    return tuple(numbers)  # type: ignore[return-value]


def crop_bounds(volume: Volume) -> Crop:
    """The full extent of ``volume`` in the crop's frame: the world-axis bounding box of its
    box of voxel centres, ``(x0, x1, y0, y1, z0, z1)`` in mm (the ranges of crop sliders).
    A crop equal to it removes nothing."""
    corners = volume.bounds_world()
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    box = [float(v) for pair in zip(lo, hi, strict=True) for v in pair]
    return tuple(box)  # type: ignore[return-value]


def crop_arrays(crop: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The box as ``(lo, hi)``, two (3,) float64 arrays in (x, y, z) order."""
    c = np.asarray(crop, dtype=np.float64)
    return np.ascontiguousarray(c[0::2]), np.ascontiguousarray(c[1::2])


def crop_overlaps(volume: Volume, crop: Sequence[float] | None) -> bool:
    """Whether any voxel centre of ``volume`` lies in the box (None: True)."""
    if crop is None:
        return True
    i0, i1, j0, j1, k0, k1 = crop_voxels(volume, crop)
    return i1 > i0 and j1 > j0 and k1 > k0


def crop_mask(volume: Volume, crop: Sequence[float] | None) -> np.ndarray | None:
    """(z, y, x) bool array: the voxels whose centres lie in the box (faces included);
    None when ``crop`` is None. Built a slice at a time (no full-size float temporaries)."""
    if crop is None:
        return None
    lo, hi = crop_arrays(crop)
    nz, ny, nx = volume.shape
    a = volume.affine
    inside = np.empty(volume.shape, dtype=bool)
    j, i = np.mgrid[:ny, :nx].astype(np.float64)
    for k in range(nz):
        keep = np.ones((ny, nx), dtype=bool)
        for axis in range(3):
            w = a[axis, 0] * i + a[axis, 1] * j + (a[axis, 2] * k + a[axis, 3])
            keep &= (w >= lo[axis]) & (w <= hi[axis])
        inside[k] = keep
    return inside


def crop_voxels(volume: Volume, crop: Sequence[float] | None) -> tuple[int, ...]:
    """The smallest index box ``(i0, i1, j0, j1, k0, k1)`` (half-open: ``data[k0:k1,
    j0:j1, i0:i1]``) holding every voxel whose centre lies in the box; the whole grid when
    ``crop`` is None, and ``i1 <= i0`` (an empty box) when no voxel centre lies in it.

    For a scan whose axes are the world's (any spacing, flips included) this is the crop
    exactly; for an oblique one, the index box around it.
    """
    nz, ny, nx = volume.shape
    if crop is None:
        return (0, nx, 0, ny, 0, nz)
    a = np.asarray(volume.affine, dtype=np.float64)
    m = a[:3, :3]
    if np.count_nonzero(m) == 3 and (m != 0).sum(axis=0).max() == 1:
        # Axes along the world's (any spacing, flips, permutation): exact, whatever the size.
        return _axis_aligned_voxels(a, (nx, ny, nz), crop)
    mask = crop_mask(volume, crop)
    assert mask is not None
    out: list[int] = []
    for axis in (2, 1, 0):  # i, j, k are the array's last, middle and first axes
        others = tuple(a for a in range(3) if a != axis)
        hit = np.flatnonzero(mask.any(axis=others))
        out += [int(hit[0]), int(hit[-1]) + 1] if hit.size else [0, 0]
    return tuple(out)


def _axis_aligned_voxels(affine: np.ndarray, sizes, crop) -> tuple[int, ...]:
    """:func:`crop_voxels` of a grid whose voxel axes map each onto one world axis."""
    lo, hi = crop_arrays(crop)
    out: list[int] = []
    for v in range(3):  # voxel axis i, j, k
        w = int(np.flatnonzero(affine[:3, v])[0])  # the world axis it runs along
        scale, offset = affine[w, v], affine[w, 3]
        a, b = (lo[w] - offset) / scale, (hi[w] - offset) / scale
        first = max(int(np.ceil(min(a, b) - 1e-9)), 0)
        last = min(int(np.floor(max(a, b) + 1e-9)), sizes[v] - 1)
        out += [first, last + 1] if last >= first else [0, 0]
    return tuple(out)


def clip_interval(
    origin: np.ndarray, direction: np.ndarray, crop: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """Where rays ``origin + t * direction`` (world mm, (..., 3)) are inside the box: the
    slab intersection ``(t_in, t_out)``, each (...); ``t_in > t_out`` where a ray misses it.
    The numpy form (the reference); ``raycaster/setup_kernel.py`` does the same per pixel."""
    lo, hi = crop_arrays(crop)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_d = 1.0 / direction
        ta = (lo - origin) * inv_d
        tb = (hi - origin) * inv_d
    tmin = np.minimum(ta, tb)
    tmax = np.maximum(ta, tb)
    parallel = direction == 0
    inside = (origin >= lo) & (origin <= hi)
    tmin = np.where(parallel, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(parallel, np.where(inside, np.inf, -np.inf), tmax)
    return tmin.max(axis=-1), tmax.min(axis=-1)


__all__ = [
    "Crop",
    "clip_interval",
    "crop_arrays",
    "crop_bounds",
    "crop_mask",
    "crop_overlaps",
    "crop_voxels",
    "parse_crop",
]
