"""Operators built on summed-area tables: ``vom``, ``vom-clamped``, ``vom-plane``.

Every window sum costs four lookups per table whatever the window's size, so each operator's
cost is independent of its radius.

- ``vom`` is the paper's vicinity term ``max(avg - d, 0)`` (nearness ``d = 1 - z`` in units of the
  volume's depth extent), the paper's eq. 6.
- ``vom-clamped`` bounds that difference at the radius, converted from mm to depth units with
  the extent (``ViewGeometry.extent_mm``): a surface seen through an opening is not
  darkened without bound by a wall far in front of it.
- ``vom-plane`` replaces the masked mean by the least-squares plane through the window's
  foreground depths, evaluated at the pixel, then clamps like ``vom-clamped``. A slanted
  surface fits its own plane, so it gets no false outline; only what lies in front of the
  local plane darkens. The plane needs nine tables: ``m, d, x m, y m, x^2 m, x y m, y^2 m,
  x d, y d`` (image coordinates centred on the image, so float64 stays exact).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..pool import split
from .inputs import OperatorInput

MEAN_TABLES = 2
PLANE_TABLES = 9


@njit(cache=True, nogil=True)
def _row_sums_kernel(depth, mask, sat, r0, r1):
    """Rows r0..r1-1 of the padded tables ``sat[c, y + 1, x + 1]``: each channel's running sum
    along the row (the columns are summed by ``_column_sums_kernel``)."""
    nchan = sat.shape[0]
    h, w = depth.shape
    cx = 0.5 * (w - 1)
    cy = 0.5 * (h - 1)
    for y in range(r0, r1):
        for c in range(nchan):
            sat[c, y + 1, 0] = 0.0
        acc = np.zeros(PLANE_TABLES)
        yy = y - cy
        for x in range(w):
            if mask[y, x]:
                d = 1.0 - depth[y, x]
                acc[0] += 1.0
                acc[1] += d
                if nchan > MEAN_TABLES:
                    xx = x - cx
                    acc[2] += xx
                    acc[3] += yy
                    acc[4] += xx * xx
                    acc[5] += xx * yy
                    acc[6] += yy * yy
                    acc[7] += xx * d
                    acc[8] += yy * d
            for c in range(nchan):
                sat[c, y + 1, x + 1] = acc[c]


@njit(cache=True, nogil=True)
def _column_sums_kernel(sat, band, b0, b1):
    """The running sums down the columns of bands b0..b1-1 of ``band`` contiguous columns."""
    nchan, hp, wp = sat.shape
    h, w = hp - 1, wp - 1
    for xb in range(b0, b1):
        xa = 1 + xb * band
        xe = min(xa + band, w + 1)
        for c in range(nchan):
            for y in range(1, h + 1):
                for x in range(xa, xe):
                    sat[c, y, x] += sat[c, y - 1, x]


@njit(cache=True, nogil=True, inline="always")
def _box(sat, c, y0, x0, y1, x1):
    return sat[c, y1, x1] - sat[c, y0, x1] - sat[c, y1, x0] + sat[c, y0, x0]


@njit(cache=True, nogil=True)
def _term_kernel(depth, mask, sat, size, plane, clamp, out, r0, r1):
    """Per pixel: reference nearness (window mean, or the plane fit at the pixel) minus d."""
    h, w = depth.shape
    cx = 0.5 * (w - 1)
    cy = 0.5 * (h - 1)
    for y in range(r0, r1):  # image rows r0..r1-1
        for x in range(w):
            out[y, x] = 0.0
            if not mask[y, x]:
                continue
            y0 = max(y - size, 0)
            y1 = min(y + size, h - 1) + 1
            x0 = max(x - size, 0)
            x1 = min(x + size, w - 1) + 1
            n = np.rint(_box(sat, 0, y0, x0, y1, x1))
            if n <= 0:
                continue
            sd = _box(sat, 1, y0, x0, y1, x1)
            ref = sd / n
            if plane and n >= 3:
                # Sums in coordinates centred on the pixel: u = x' - x, v = y' - y.
                px = x - cx
                py = y - cy
                sx = _box(sat, 2, y0, x0, y1, x1)
                sy = _box(sat, 3, y0, x0, y1, x1)
                su = sx - px * n
                sv = sy - py * n
                suu = _box(sat, 4, y0, x0, y1, x1) - 2.0 * px * sx + px * px * n
                suv = _box(sat, 5, y0, x0, y1, x1) - px * sy - py * sx + px * py * n
                svv = _box(sat, 6, y0, x0, y1, x1) - 2.0 * py * sy + py * py * n
                sud = _box(sat, 7, y0, x0, y1, x1) - px * sd
                svd = _box(sat, 8, y0, x0, y1, x1) - py * sd
                # Solve [[n su sv] [su suu suv] [sv suv svv]] (a b c) = (sd sud svd) for a.
                m00 = suu * svv - suv * suv
                m01 = su * svv - suv * sv
                m02 = su * suv - suu * sv
                det = n * m00 - su * m01 + sv * m02
                if det > 1e-9 * n * n * n:
                    ref = (sd * m00 - sud * m01 + svd * m02) / det
            diff = ref - (1.0 - depth[y, x])
            if diff > 0.0:
                out[y, x] = min(diff, clamp)


def sat_term(
    depth: np.ndarray, mask: np.ndarray, size_px: int, *, plane: bool, clamp: float = np.inf
) -> np.ndarray:
    """The term of the SAT operators, (H, W) float64, 0 off the mask.

    ``depth``: the normalized depth z (0 near, 1 far side of the box; background 1.0). ``clamp``:
    bound on the difference, in depth units (``np.inf``: none, i.e. ``vom``).
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    h, w = depth.shape
    sat = np.empty((PLANE_TABLES if plane else MEAN_TABLES, h + 1, w + 1))
    split(h, lambda r0, r1: _row_sums_kernel(depth, mask, sat, r0, r1))
    sat[:, 0, :] = 0.0  # the padding row; the padding column is written by the row sums
    band = 64  # contiguous columns per band
    split((w + band - 1) // band, lambda b0, b1: _column_sums_kernel(sat, band, b0, b1))
    out = np.empty((h, w))
    size, plane, clamp = int(size_px), bool(plane), float(clamp)
    split(h, lambda r0, r1: _term_kernel(depth, mask, sat, size, plane, clamp, out, r0, r1))
    return out


def vom(i: OperatorInput) -> np.ndarray:
    """``vom``: the paper's ``max(avg - d, 0)`` (eq. 6) over the window."""
    return sat_term(i.depth, i.mask, i.window_px, plane=False)


def vom_clamped(i: OperatorInput) -> np.ndarray:
    """``vom-clamped``: eq. 6's difference, bounded by the radius."""
    return sat_term(i.depth, i.mask, i.window_px, plane=False, clamp=i.radius_depth)


def vom_plane(i: OperatorInput) -> np.ndarray:
    """``vom-plane``: the difference to the window's local plane fit, bounded by the radius."""
    return sat_term(i.depth, i.mask, i.window_px, plane=True, clamp=i.radius_depth)
