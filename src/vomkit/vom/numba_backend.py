"""The VOM on the CPU with numba: summed-area tables and both effects in two passes.

Same arithmetic as the numpy path in ``sat.py`` / ``effects.py`` (which is the oracle the tests
compare against), but with no temporaries: one pass builds the padded tables (row prefix sums
in parallel, then a column sweep that runs along contiguous rows), a second computes every
pixel's window sums with four lookups per table and applies vicinity shading and halos.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..params import Color, HaloParams, VicinityParams


@njit(cache=True, nogil=True, parallel=True)
def _tables_kernel(depth, ids, selected, colors, use_colors, sat_d, sat_m, sat_c):
    """Padded SATs: ``sat[y + 1, x + 1] = sum over [0..y] x [0..x]``; row/col 0 are zeros."""
    h, w = depth.shape
    nsel = selected.shape[0]
    for y in prange(h):
        acc_d = 0.0
        acc_m = 0.0
        acc_r = 0.0
        acc_g = 0.0
        acc_b = 0.0
        for x in range(w):
            z = depth[y, x]
            i = ids[y, x]
            on = z < 1.0 and (nsel == 0 or (0 <= i < nsel and selected[i]))
            if on:
                d = 1.0 - z
                acc_d += d
                acc_m += 1.0
                if use_colors:
                    acc_r += d * colors[i, 0]
                    acc_g += d * colors[i, 1]
                    acc_b += d * colors[i, 2]
            sat_d[y + 1, x + 1] = acc_d
            sat_m[y + 1, x + 1] = acc_m
            if use_colors:
                sat_c[y + 1, x + 1, 0] = acc_r
                sat_c[y + 1, x + 1, 1] = acc_g
                sat_c[y + 1, x + 1, 2] = acc_b
    # Column sums: each thread sweeps down a band of columns, reading along contiguous rows
    # (one parallel region; a prange per row cost ~10 us of launch each, 5 ms at 512 rows).
    band = 64
    for xb in prange((w + band - 1) // band):
        xa = 1 + xb * band
        xe = min(xa + band, w + 1)
        for y in range(1, h + 1):
            for x in range(xa, xe):
                sat_d[y, x] += sat_d[y - 1, x]
                sat_m[y, x] += sat_m[y - 1, x]
                if use_colors:
                    sat_c[y, x, 0] += sat_c[y - 1, x, 0]
                    sat_c[y, x, 1] += sat_c[y - 1, x, 1]
                    sat_c[y, x, 2] += sat_c[y - 1, x, 2]


@njit(cache=True, nogil=True, inline="always")
def _box(sat, y0, x0, y1, x1):
    """Sum over rows y0..y1-1, cols x0..x1-1 of a padded table: four lookups."""
    return sat[y1, x1] - sat[y0, x1] - sat[y1, x0] + sat[y0, x0]


@njit(cache=True, nogil=True, inline="always")
def _selected(z, i, selected):
    nsel = selected.shape[0]
    return z < 1.0 and (nsel == 0 or (0 <= i < nsel and selected[i]))


@njit(cache=True, nogil=True, parallel=True)
def _effects_kernel(
    color, depth, ids, background,
    v_on, v_sel, v_sat_d, v_sat_m, v_size, v_factor, v_power, v_color,
    h_on, h_sel, h_sat_d, h_sat_m, h_sat_c, h_use_colors, h_size, h_weight, h_color, h_blend,
    out,
):  # fmt: skip
    h, w = depth.shape
    for y in prange(h):
        for x in range(w):
            a = color[y, x, 3]
            r = color[y, x, 0] + (1.0 - a) * background[0]
            g = color[y, x, 1] + (1.0 - a) * background[1]
            b = color[y, x, 2] + (1.0 - a) * background[2]
            r = min(max(r, 0.0), 1.0)
            g = min(max(g, 0.0), 1.0)
            b = min(max(b, 0.0), 1.0)
            z = depth[y, x]
            i = ids[y, x]
            if v_on and _selected(z, i, v_sel):
                y0 = max(y - v_size, 0)
                y1 = min(y + v_size, h - 1) + 1
                x0 = max(x - v_size, 0)
                x1 = min(x + v_size, w - 1) + 1
                n = np.rint(_box(v_sat_m, y0, x0, y1, x1))
                if n > 0:
                    avg = _box(v_sat_d, y0, x0, y1, x1) / n
                    diff = avg - (1.0 - z)
                    if diff > 0.0:
                        # The paper's linear form without a pow() call per pixel.
                        dark = v_factor * (diff if v_power == 1.0 else diff**v_power)
                        r = min(max(r - dark * v_color[0], 0.0), 1.0)
                        g = min(max(g - dark * v_color[1], 0.0), 1.0)
                        b = min(max(b - dark * v_color[2], 0.0), 1.0)
            if h_on and not _selected(z, i, h_sel):
                y0 = max(y - h_size, 0)
                y1 = min(y + h_size, h - 1) + 1
                x0 = max(x - h_size, 0)
                x1 = min(x + h_size, w - 1) + 1
                n = np.rint(_box(h_sat_m, y0, x0, y1, x1))
                if n > 0:
                    sum_d = _box(h_sat_d, y0, x0, y1, x1)
                    resolution = (y1 - y0) * (x1 - x0)
                    dark = sum_d * h_weight / resolution  # = avg * weight * N / resolution
                    hr = h_color[0]
                    hg = h_color[1]
                    hb = h_color[2]
                    if h_use_colors and sum_d > 0.0:
                        hr = (
                            h_sat_c[y1, x1, 0] - h_sat_c[y0, x1, 0]
                            - h_sat_c[y1, x0, 0] + h_sat_c[y0, x0, 0]
                        ) / sum_d  # fmt: skip
                        hg = (
                            h_sat_c[y1, x1, 1] - h_sat_c[y0, x1, 1]
                            - h_sat_c[y1, x0, 1] + h_sat_c[y0, x0, 1]
                        ) / sum_d  # fmt: skip
                        hb = (
                            h_sat_c[y1, x1, 2] - h_sat_c[y0, x1, 2]
                            - h_sat_c[y1, x0, 2] + h_sat_c[y0, x0, 2]
                        ) / sum_d  # fmt: skip
                    if h_blend:
                        t = min(max(dark, 0.0), 1.0)
                        r = (1.0 - t) * r + t * hr
                        g = (1.0 - t) * g + t * hg
                        b = (1.0 - t) * b + t * hb
                    else:
                        r += dark * hr
                        g += dark * hg
                        b += dark * hb
                    r = min(max(r, 0.0), 1.0)
                    g = min(max(g, 0.0), 1.0)
                    b = min(max(b, 0.0), 1.0)
            out[y, x, 0] = r
            out[y, x, 1] = g
            out[y, x, 2] = b


def _selection_table(structures: tuple[int, ...] | None) -> np.ndarray:
    """Boolean table by label id; empty means "every foreground pixel"."""
    if structures is None:
        return np.zeros(0, dtype=np.bool_)
    table = np.zeros(max(structures) + 1, dtype=np.bool_)
    table[list(structures)] = True
    return table


def _color_table(ids: np.ndarray, halo: HaloParams) -> np.ndarray:
    top = max(int(ids.max(initial=0)), max(halo.structure_colors, default=0))
    table = np.tile(np.asarray(halo.color, dtype=np.float64), (top + 1, 1))
    for sid, c in halo.structure_colors.items():
        table[sid] = c
    return table


class _Tables:
    """Padded SATs of one selection (reused when both effects select the same)."""

    def __init__(self, depth, ids, structures, colors=None):
        h, w = depth.shape
        self.sat_d = np.empty((h + 1, w + 1))
        self.sat_m = np.empty((h + 1, w + 1))
        self.sat_d[0, :] = 0.0
        self.sat_d[:, 0] = 0.0
        self.sat_m[0, :] = 0.0
        self.sat_m[:, 0] = 0.0
        use = colors is not None
        if use:
            self.sat_c = np.zeros((h + 1, w + 1, 3))
        else:
            self.sat_c = np.zeros((1, 1, 3))
            colors = np.zeros((1, 3))
        self.use_colors = use
        self.selected = _selection_table(structures)
        _tables_kernel(depth, ids, self.selected, colors, use, self.sat_d, self.sat_m, self.sat_c)


def shade_numba(
    color: np.ndarray,
    depth: np.ndarray,
    ids: np.ndarray,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
) -> np.ndarray:
    """SPEC steps 2-6 on the buffers: the final (H, W, 3) float32 image."""
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    ids = np.ascontiguousarray(ids, dtype=np.int32)
    color = np.ascontiguousarray(color, dtype=np.float32)
    empty = np.zeros((1, 1))
    v = _Tables(depth, ids, vicinity.structures) if vicinity.enabled else None
    hv = None
    if halo.enabled:
        colors = _color_table(ids, halo) if halo.structure_colors else None
        if v is not None and colors is None and halo.structures == vicinity.structures:
            hv = v  # same selection: one VOM serves both effects
        else:
            hv = _Tables(depth, ids, halo.structures, colors)
    out = np.empty(depth.shape + (3,), dtype=np.float32)
    _effects_kernel(
        color, depth, ids, np.asarray(background, dtype=np.float64),
        v is not None, v.selected if v else np.zeros(0, np.bool_),
        v.sat_d if v else empty, v.sat_m if v else empty,
        vicinity.size_px, vicinity.factor, vicinity.power,
        np.asarray(vicinity.color, dtype=np.float64),
        hv is not None, hv.selected if hv else np.zeros(0, np.bool_),
        hv.sat_d if hv else empty, hv.sat_m if hv else empty,
        hv.sat_c if hv else np.zeros((1, 1, 3)), bool(hv.use_colors) if hv else False,
        halo.size_px, halo.weight, np.asarray(halo.color, dtype=np.float64),
        halo.mode == "blend", out,
    )  # fmt: skip
    return out
