"""Brute-force window statistics: the test oracle for the summed-area-table path.

Each window is summed pixel by pixel, with no table, so that it shares no code with sat.py.
"""

from __future__ import annotations

import numpy as np


def brute_window_stats(d: np.ndarray, m: np.ndarray, size: int):
    """(sum_d, N, resolution) per pixel by explicit summation over the clipped window."""
    h, w = d.shape
    sum_d = np.zeros((h, w))
    count = np.zeros((h, w))
    res = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            ys = slice(max(y - size, 0), min(y + size, h - 1) + 1)
            xs = slice(max(x - size, 0), min(x + size, w - 1) + 1)
            sum_d[y, x] = d[ys, xs].sum()
            count[y, x] = m[ys, xs].sum()
            res[y, x] = d[ys, xs].size
    return sum_d, count, res


def brute_vicinity(rc, depth, mask, size, factor, power, color):
    d = np.where(mask, 1.0 - depth, 0.0)
    sum_d, count, _ = brute_window_stats(d, mask.astype(float), size)
    out = rc.copy()
    for y, x in zip(*np.nonzero(mask & (count > 0)), strict=True):
        avg = sum_d[y, x] / count[y, x]
        dark = factor * max(avg - d[y, x], 0.0) ** power
        out[y, x] = rc[y, x] - dark * np.asarray(color)
    return np.clip(out, 0.0, 1.0)


def brute_halo(rc, depth, mask, size, weight, color, mode):
    d = np.where(mask, 1.0 - depth, 0.0)
    sum_d, count, res = brute_window_stats(d, mask.astype(float), size)
    out = rc.copy()
    for y, x in zip(*np.nonzero(~mask & (count > 0)), strict=True):
        dark = (sum_d[y, x] / count[y, x] - 0.0) * weight * count[y, x] / res[y, x]
        if mode == "additive":
            out[y, x] = rc[y, x] + dark * np.asarray(color)
        else:
            a = min(max(dark, 0.0), 1.0)
            out[y, x] = (1 - a) * rc[y, x] + a * np.asarray(color)
    return np.clip(out, 0.0, 1.0)
