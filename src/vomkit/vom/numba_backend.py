"""The VOM on the CPU with numba: summed-area tables and both effects in one fused pass.

Same arithmetic as the numpy path in ``sat.py`` / ``effects.py`` (the oracle the tests compare
against), without the tables in main memory. A window sum is a difference of table rows, so it
does not change when a constant row is added to the whole table: each thread builds the tables
of its own band of image rows starting from zero ``size`` rows above the band. It keeps only the
``2 size + 2`` table rows a window reaches, in a ring that stays in cache, builds each table row
just before the first image row whose window needs it, and shades the image row in short passes
over row buffers (masks, the vicinity's excess depth, the halo's strength, the composition),
each a loop without branches that the compiler vectorises. Ring rows are padded (see
``_table_row``) so that no window needs a clamp at the image's edges. The frame's traffic
is the buffers read once and the image written once; the tables no longer go through memory
three times (built, summed down the columns, read back).

One int64 table holds both of the paper's sums (SAT_depth and SAT_Ndepth): a pixel adds
``(1 << COUNT_SHIFT) + round(d * 2^NEAR_BITS)``. A window of at most 513^2 pixels (size_px
<= 256) keeps its nearness sum below 2^43 and its count below 2^19, so both come back exact
from one four-lookup difference: ``count = v >> COUNT_SHIFT``, ``sum_d = (v & NEAR_MASK) /
2^NEAR_BITS``. The table may wrap around 2^64 on large bands; the differences of a wrapped
table are still exact, int64 arithmetic being modular. d is kept to 2^-24, the resolution of
the float32 depth it comes from. Per-structure halo colors add a float64 ring of three sums.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

from ..params import Color, HaloParams, VicinityParams

NEAR_BITS = 24
COUNT_SHIFT = 44
NEAR_MASK = (1 << COUNT_SHIFT) - 1
NEAR_SCALE = float(1 << NEAR_BITS)


@njit(cache=True, nogil=True, inline="always")
def _selected(z, i, selected):
    nsel = selected.shape[0]
    return z < 1.0 and (nsel == 0 or (0 <= i < nsel and selected[i]))


@njit(cache=True, nogil=True, inline="always")
def _table_row(depth, ids, selected, colors, use_colors, r, prev, cur, prev_c, cur_c):
    """Table row ``cur = prev + prefix sums of image row r``, in the padded layout.

    A ring row holds table column c (0..W, column 0 the zeros) at ``P + c``, with P pad columns
    either side: 0 on the left, column W repeated on the right, which is what a window clipped
    to the image reads there. Every lookup of a window of half-size <= P is then in the row,
    with no clamp. The left pad is written once, when the ring is set up. The colors' rows
    (``cur_c``, rarely used, read with clamps) are not padded.
    """
    w = depth.shape[1]
    pad = (cur.shape[0] - w - 1) // 2
    one = np.int64(1) << COUNT_SHIFT
    acc = np.int64(0)
    acc_r = 0.0
    acc_g = 0.0
    acc_b = 0.0
    for x in range(w):
        z = depth[r, x]
        i = ids[r, x]
        if _selected(z, i, selected):
            d = 1.0 - z
            acc += one + np.int64(d * NEAR_SCALE + 0.5)
            if use_colors:
                acc_r += d * colors[i, 0]
                acc_g += d * colors[i, 1]
                acc_b += d * colors[i, 2]
        cur[pad + x + 1] = prev[pad + x + 1] + acc
        if use_colors:
            cur_c[x + 1, 0] = prev_c[x + 1, 0] + acc_r
            cur_c[x + 1, 1] = prev_c[x + 1, 1] + acc_g
            cur_c[x + 1, 2] = prev_c[x + 1, 2] + acc_b
    last = cur[pad + w]
    for j in range(pad):
        cur[pad + w + 1 + j] = last


@njit(cache=True, nogil=True, inline="always")
def _row_mask(depth, ids, selected, y, mask):
    """mask[x] = pixel (y, x) is on the selected foreground."""
    if selected.shape[0] == 0:  # no selection: a loop without the table read, vectorised
        for x in range(depth.shape[1]):
            mask[x] = depth[y, x] < 1.0
    else:
        for x in range(depth.shape[1]):
            mask[x] = _selected(depth[y, x], ids[y, x], selected)


@njit(cache=True, nogil=True, inline="always")
def _window(top, bottom, x0, x1):
    """The window's packed sums from its first row - 1 and last row: four lookups."""
    return bottom[x1] - top[x1] - bottom[x0] + top[x0]


@njit(cache=True, nogil=True, inline="always")
def _window_views(top, bottom, s, w):
    """Views of a padded row pair whose index x reads columns ``x - s`` and ``x + s + 1``.

    Every index is then the loop counter: a negative index would make numba add a wraparound,
    and LLVM turn the loads into gathers.
    """
    pad = (top.shape[0] - w - 1) // 2
    return top[pad - s :], bottom[pad - s :], top[pad + s + 1 :], bottom[pad + s + 1 :]


@njit(cache=True, nogil=True, inline="always")
def _excess(v, z, on):
    """max(avg - d, 0) where ``on`` and the window holds foreground, else 0 (eq. 6)."""
    n = v >> COUNT_SHIFT
    diff = (v & NEAR_MASK) / (NEAR_SCALE * max(n, 1)) - (1.0 - z)
    return diff if on and n > 0 and diff > 0.0 else 0.0


@njit(cache=True, nogil=True, inline="always")
def _vicinity_row(depth, y, top, bottom, s, mask, excess):
    """excess[x] = max(avg - d, 0) of pixel (y, x) on the mask, 0 elsewhere.

    One loop without branches or clamps, which LLVM vectorises.
    """
    w = depth.shape[1]
    t0, b0, t1, b1 = _window_views(top, bottom, s, w)
    z = depth[y]
    for x in range(w):
        excess[x] = _excess(b1[x] - t1[x] - b0[x] + t0[x], z[x], mask[x])


@njit(cache=True, nogil=True, inline="always")
def _strength(v, on, inv_res):
    """Halo strength avg * weight * N / resolution off the mask, where foreground is near."""
    return (v & NEAR_MASK) * inv_res if not on and v >> COUNT_SHIFT > 0 else 0.0


@njit(cache=True, nogil=True, inline="always")
def _halo_row(w, top, bottom, s, rows, weight, inv_cols, mask, strength):
    """strength[x] of the halo at pixel x of the row off the mask (eq. 8), 0 elsewhere.

    ``inv_cols[x]`` is 1 / the columns of x's window clipped to the image (its resolution is
    rows x columns); the lookups as in ``_vicinity_row``.
    """
    t0, b0, t1, b1 = _window_views(top, bottom, s, w)
    k = weight / (NEAR_SCALE * rows)
    for x in range(w):
        strength[x] = _strength(b1[x] - t1[x] - b0[x] + t0[x], mask[x], k * inv_cols[x])


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _shade_band(
    ys, ye, color, depth, ids, background,
    v_on, v_sel, v_size, v_factor, v_power, v_color,
    h_on, h_sel, h_separate, colors, h_use_colors, h_size, h_weight, h_color, h_blend,
    rv, rh, rc, out,
):  # fmt: skip
    """Image rows ys..ye-1: their table rows in the rings, then each row shaded in passes.

    ``rv`` (R, W + 1 + 2 P) is the ring of the vicinity selection's padded table rows; the halos
    read ``rh`` when ``h_separate`` (their own selection or colors), else ``rv`` and its masks.
    Each image row goes through short passes over row buffers (masks, excess, strength, the
    composition), each a loop without branches that the compiler vectorises.
    """
    h, w = depth.shape
    R = rv.shape[0]
    s_max = max(v_size if v_on else 0, h_size if h_on else 0)
    build_v = v_on or (h_on and not h_separate)
    mask_v = np.zeros(w, dtype=np.bool_)
    mask_h = np.zeros(w, dtype=np.bool_) if h_separate else mask_v  # the same selection
    excess = np.zeros(w)  # stays 0 where the vicinity is off
    strength = np.zeros(w)  # stays 0 where the halos are off
    hcol = np.empty(3 * w)  # the halo color of each pixel of the row, (r, g, b) in turn
    for x in range(w):
        hcol[3 * x : 3 * x + 3] = h_color
    inv_cols = np.empty(w)  # 1 / the columns of each pixel's halo window, clipped
    for x in range(w):
        inv_cols[x] = 1.0 / (min(x + h_size, w - 1) + 1 - max(x - h_size, 0))
    r0 = max(ys - s_max, 0)  # first table row of this band; slot 0 holds row r0 - 1
    pad = (rv.shape[1] - w - 1) // 2
    rv[:, : pad + 1] = 0  # the left pad and column 0, never written again
    rv[0, :] = 0
    if h_separate:
        rh[:, : pad + 1] = 0
        rh[0, :] = 0
        if h_use_colors:
            rc[:, 0, :] = 0.0
            rc[0, :, :] = 0.0
    built = r0  # next table row to build
    for y in range(ys, ye):
        last = min(y + s_max, h - 1)
        while built <= last:
            a = (built - r0) % R
            b = (built - r0 + 1) % R
            if build_v:
                _table_row(depth, ids, v_sel, colors, False, built, rv[a], rv[b], rc[0], rc[0])
            if h_separate:
                c_prev, c_cur = (rc[a], rc[b]) if h_use_colors else (rc[0], rc[0])
                _table_row(
                    depth, ids, h_sel, colors, h_use_colors, built, rh[a], rh[b], c_prev, c_cur
                )
            built += 1
        if v_on:
            _row_mask(depth, ids, v_sel, y, mask_v)
            vt = rv[(max(y - v_size, 0) - r0) % R]
            vb = rv[(min(y + v_size, h - 1) - r0 + 1) % R]
            _vicinity_row(depth, y, vt, vb, v_size, mask_v, excess)
            if v_power != 1.0:
                for x in range(w):
                    excess[x] = excess[x] ** v_power
        hy0 = max(y - h_size, 0)
        hy1 = min(y + h_size, h - 1) + 1
        ct = rc[(hy0 - r0) % R if h_use_colors else 0]
        cb = rc[(hy1 - r0) % R if h_use_colors else 0]
        if h_on:
            if h_separate:
                _row_mask(depth, ids, h_sel, y, mask_h)
            ht = rh[(hy0 - r0) % R]
            hb = rh[(hy1 - r0) % R]
            _halo_row(w, ht, hb, h_size, hy1 - hy0, h_weight, inv_cols, mask_h, strength)
        if h_use_colors:  # the nearness-weighted color of the structures around
            for x in range(w):
                if strength[x] > 0.0:
                    x0 = max(x - h_size, 0)
                    x1 = min(x + h_size, w - 1) + 1
                    inv = NEAR_SCALE / (_window(ht, hb, pad + x0, pad + x1) & NEAR_MASK)
                    for c in range(3):
                        hcol[3 * x + c] = (cb[x1, c] - ct[x1, c] - cb[x0, c] + ct[x0, c]) * inv
                else:
                    hcol[3 * x : 3 * x + 3] = h_color
        # The composition, without branches: an effect that is off, or does not reach a
        # pixel, has excess or strength 0 there and leaves the color as it is.
        crow = color[y]
        orow = out[y]
        for x in range(w):
            a = 1.0 - crow[4 * x + 3]
            dark = v_factor * excess[x]
            t = min(max(strength[x], 0.0), 1.0) if h_blend else strength[x]
            for c in range(3):
                v = min(max(crow[4 * x + c] + a * background[c], 0.0), 1.0)
                v = min(max(v - dark * v_color[c], 0.0), 1.0)
                if h_blend:
                    v = (1.0 - t) * v + t * hcol[3 * x + c]
                else:
                    v += t * hcol[3 * x + c]
                orow[3 * x + c] = min(max(v, 0.0), 1.0)


@njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _vom_kernel(
    color, depth, ids, background,
    v_on, v_sel, v_size, v_factor, v_power, v_color,
    h_on, h_sel, h_separate, colors, h_use_colors, h_size, h_weight, h_color, h_blend,
    ring_v, ring_h, ring_c, out,
):  # fmt: skip
    """Vicinity shading and halos of every pixel, one band of rows per thread (see the module
    docstring); ``ring_*[k]`` are band k's rings."""
    h = depth.shape[0]
    nbands = ring_v.shape[0]
    for k in prange(nbands):
        _shade_band(
            k * h // nbands, (k + 1) * h // nbands, color, depth, ids, background,
            v_on, v_sel, v_size, v_factor, v_power, v_color,
            h_on, h_sel, h_separate, colors, h_use_colors, h_size, h_weight, h_color, h_blend,
            ring_v[k], ring_h[k] if h_separate else ring_v[k], ring_c[k], out,
        )  # fmt: skip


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


def band_count(height: int, s_max: int) -> int:
    """Bands of image rows, one per thread; none thinner than the window (its overlap)."""
    return max(1, min(numba.get_num_threads(), height // max(2 * s_max + 1, 16)))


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
    h, w = depth.shape
    v_on, h_on = vicinity.enabled, halo.enabled
    colors = _color_table(ids, halo) if h_on and halo.structure_colors else None
    # One table serves both effects when they select the same structures (and no colors).
    h_separate = h_on and (not v_on or colors is not None or halo.structures != vicinity.structures)
    s_max = max(vicinity.size_px if v_on else 0, halo.size_px if h_on else 0)
    nb = band_count(h, s_max)
    rows = min(2 * s_max + 2, h + 1)
    width = w + 1 + 2 * s_max  # padded rows (see _table_row)
    ring_v = np.empty((nb, rows, width), dtype=np.int64)
    ring_h = np.empty((nb, rows if h_separate else 1, width), dtype=np.int64)
    use_colors = colors is not None
    ring_c = np.empty((nb, rows, w + 1, 3)) if use_colors else np.empty((nb, 1, 1, 3))
    out = np.empty((h, w, 3), dtype=np.float32)
    _vom_kernel(
        color.reshape(h, 4 * w), depth, ids, np.asarray(background, dtype=np.float64),
        v_on, _selection_table(vicinity.structures), vicinity.size_px, vicinity.factor,
        vicinity.power, np.asarray(vicinity.color, dtype=np.float64),
        h_on, _selection_table(halo.structures), h_separate,
        colors if use_colors else np.zeros((1, 3)), use_colors,
        halo.size_px, halo.weight, np.asarray(halo.color, dtype=np.float64),
        halo.mode == "blend", ring_v, ring_h, ring_c, out.reshape(h, 3 * w),
    )  # fmt: skip
    return out
