"""The Vicinity Occlusion Map (docs/method.md, step 2) and window statistics (step 3).

Depth convention: ``depth`` is the normalized depth z in [0, 1], 0 at the near side of the bounding
box, 1 at the far side; background pixels hold 1.0. From it, nearness ``d = 1 - z`` on the
selected foreground and 0 elsewhere, and the mask ``m`` (1 on the selected foreground).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def selection_mask(
    depth: np.ndarray, ids: np.ndarray | None = None, structures: tuple[int, ...] | None = None
) -> np.ndarray:
    """The VOM's mask ``m``: foreground pixels, restricted to ``structures`` when given.

    Parameters
    ----------
    depth : (H, W) float array
        The normalized depth ``z`` (0 near, 1 far side of the bounding box; background 1.0).
    ids : (H, W) int array, optional
        Structure ids at the depth sample; needed with ``structures``.
    structures : tuple of int, optional
        The selected label ids (None: every foreground pixel).

    Returns
    -------
    (H, W) bool array
        ``depth < 1`` and, with a selection, ``ids`` in ``structures``: pixels whose id is not
        selected count as background for the VOM (structure selection, ``docs/method.md``).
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
    """The summed-area table of ``a`` (eq. 4): ``S[y, x] = sum(a[0..y, 0..x])``, inclusive.

    Parameters
    ----------
    a : (H, W) array
        Values to sum (the nearness ``d`` or the mask ``m``).

    Returns
    -------
    (H, W) float64 array
        The table; any window sum is then four lookups (:func:`window_sum`). float64 keeps
        every window sum of a <= 8192^2 image of [0, 1] values exact to ~1e-9.

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, eq. 4 (after Crow, *Summed-area tables
    for texture mapping*, SIGGRAPH 1984).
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
    """The Vicinity Occlusion Map of a depth map: its two summed-area tables.

    Parameters
    ----------
    depth : (H, W) float array
        The normalized depth ``z`` (0 near, 1 far side of the bounding box; background 1.0).
    mask : (H, W) bool array
        The selected foreground ``m`` (:func:`selection_mask`).
    colors : (H, W, 3) float array, optional
        The per-pixel halo color of the structure seen there: its nearness-weighted table lets
        halos take the color of the structures they surround.

    Returns
    -------
    Vom
        ``sat_d`` of the nearness ``d = 1 - z`` on the mask (0 elsewhere), ``sat_m`` of the
        mask, and ``sat_c`` of ``d * colors`` when given.

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, section 4.1 and eq. 4, 7.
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
    """Number of pixels in each clipped window (``resolution`` of eq. 10)."""
    h, w = shape
    y0, y1 = _window_bounds(h, size)
    x0, x1 = _window_bounds(w, size)
    return ((y1 - y0)[:, None] * (x1 - x0)[None, :]).astype(np.float64)


@dataclass(frozen=True, eq=False)
class WindowStats:
    """Per-pixel statistics of the window of half-size ``size`` (docs/method.md, step 3)."""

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
    """The window statistics of every pixel (``docs/method.md``, step 3).

    Parameters
    ----------
    vom : Vom
        The tables (:func:`build_vom`).
    size : int
        The window half-size ``s`` in pixels: the window is ``[x-s, x+s] x [y-s, y+s]``,
        clipped to the image.

    Returns
    -------
    WindowStats
        ``sum_d``, ``count`` (N), ``resolution`` (pixels of the clipped window) and ``sum_c``;
        ``average`` is eq. 7's ``avg = sum(d) / N``.
    """
    sum_c = window_sum(vom.sat_c, size) if vom.sat_c is not None else None
    # N is a sum of integers: round away float noise of the subtraction.
    count = np.rint(window_sum(vom.sat_m, size))
    return WindowStats(
        sum_d=window_sum(vom.sat_d, size),
        count=count,
        resolution=window_resolution(vom.shape, size),
        sum_c=sum_c,
    )
