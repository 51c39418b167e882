"""The Vicinity Occlusion Map (SPEC step 2) and window statistics (step 3).

Depth convention: ``depth`` is SPEC's z in [0, 1], 0 at the near side of the bounding box,
1 at the far side; background pixels hold 1.0. From it, nearness ``d = 1 - z`` on the
selected foreground and 0 elsewhere, and the mask ``m`` (1 on the selected foreground).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def selection_mask(
    depth: np.ndarray, ids: np.ndarray | None = None, structures: tuple[int, ...] | None = None
) -> np.ndarray:
    """Foreground pixels (``depth < 1``), restricted to ``structures`` when given.

    Structure selection: pixels whose id is not selected count as background for the VOM.
    """
    mask = depth < 1.0
    if structures is not None:
        if ids is None:
            raise ValueError("structure selection needs the ids buffer")
        mask &= np.isin(ids, np.asarray(structures, dtype=ids.dtype))
    return mask


def nearness(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``d = 1 - z`` on the mask, 0 elsewhere (float64)."""
    return np.where(mask, 1.0 - depth.astype(np.float64), 0.0)


def summed_area_table(a: np.ndarray) -> np.ndarray:
    """``S[y, x] = sum(a[0..y, 0..x])`` (inclusive), in float64 over the last two axes.

    float64 keeps every window sum of a <= 8192^2 image of [0, 1] values exact to ~1e-9.
    """
    return np.cumsum(np.cumsum(np.asarray(a, dtype=np.float64), axis=0), axis=1)


@dataclass(frozen=True, eq=False)
class Vom:
    """The pair of summed-area tables of paper section 3.1 (SAT_depth and SAT_Ndepth).

    Attributes:
        sat_d: (H, W) float64 SAT of the nearness d.
        sat_m: (H, W) float64 SAT of the foreground mask m (exact integers).
        sat_c: optional (H, W, 3) float64 SAT of ``d * halo_color(id)``, for per-structure
            halo colors.
    """

    sat_d: np.ndarray
    sat_m: np.ndarray
    sat_c: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.sat_d.shape  # type: ignore[return-value]


def build_vom(depth: np.ndarray, mask: np.ndarray, colors: np.ndarray | None = None) -> Vom:
    """Build the VOM of a depth map (SPEC z; background 1.0) restricted to ``mask``.

    ``colors`` (H, W, 3), if given, is the per-pixel halo color of the structure seen there;
    its nearness-weighted SAT lets halos take the color of the structures they surround.
    """
    d = nearness(depth, mask)
    sat_c = None
    if colors is not None:
        sat_c = np.cumsum(np.cumsum(d[..., None] * colors, axis=0), axis=1)
    return Vom(sat_d=summed_area_table(d), sat_m=summed_area_table(mask), sat_c=sat_c)


def _window_bounds(n: int, s: int) -> tuple[np.ndarray, np.ndarray]:
    """For each index, (lo - 1, hi) of the window [i - s, i + s] clipped to [0, n - 1]."""
    i = np.arange(n)
    return np.maximum(i - s, 0) - 1, np.minimum(i + s, n - 1)


def window_sum(sat: np.ndarray, size: int) -> np.ndarray:
    """Sum over the clipped window [x-s, x+s] x [y-s, y+s] of every pixel: 4 lookups each."""
    h, w = sat.shape[:2]
    y0, y1 = _window_bounds(h, size)
    x0, x1 = _window_bounds(w, size)
    pad = np.zeros((h + 1, w + 1) + sat.shape[2:], dtype=sat.dtype)
    pad[1:, 1:] = sat  # pad[y + 1, x + 1] = sat[y, x]; pad[0, :] = pad[:, 0] = 0
    Y0, Y1 = (y0 + 1)[:, None], (y1 + 1)[:, None]
    X0, X1 = (x0 + 1)[None, :], (x1 + 1)[None, :]
    return pad[Y1, X1] - pad[Y0, X1] - pad[Y1, X0] + pad[Y0, X0]


def window_resolution(shape: tuple[int, int], size: int) -> np.ndarray:
    """Number of pixels in each clipped window (SPEC's ``resolution``)."""
    h, w = shape
    y0, y1 = _window_bounds(h, size)
    x0, x1 = _window_bounds(w, size)
    return ((y1 - y0)[:, None] * (x1 - x0)[None, :]).astype(np.float64)


@dataclass(frozen=True, eq=False)
class WindowStats:
    """Per-pixel statistics of the window of half-size ``size`` (SPEC step 3)."""

    sum_d: np.ndarray  # sum of nearness
    count: np.ndarray  # N: foreground pixels in the window
    resolution: np.ndarray  # pixels in the clipped window
    sum_c: np.ndarray | None = None  # (H, W, 3) sum of d * color

    @property
    def average(self) -> np.ndarray:
        """``avg = sum(d) / N``; NaN where N = 0 (no effect there)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.count > 0, self.sum_d / np.maximum(self.count, 1), np.nan)


def window_stats(vom: Vom, size: int) -> WindowStats:
    sum_c = window_sum(vom.sat_c, size) if vom.sat_c is not None else None
    # N is a sum of integers: round away float noise of the subtraction.
    count = np.rint(window_sum(vom.sat_m, size))
    return WindowStats(
        sum_d=window_sum(vom.sat_d, size),
        count=count,
        resolution=window_resolution(vom.shape, size),
        sum_c=sum_c,
    )
