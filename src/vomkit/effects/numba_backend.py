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
is the buffers read once and the image written once; the tables never go through main memory
(built, summed down the columns and read back, they would cross it three times).

No loop reads a table by label id: vectorised, that is a gather, and a gather measured several
times a plain load on the x86 CPUs of a 2-core virtual machine (benchmarks/LOG.md). A selection
is a bitset over the ids (``_on``), per-structure colors are written into a row one structure
at a time (``_color_row``). The row buffers of the effects hold float32, the image's precision;
the composition computes in float64 like the reference, so with both effects off the image is
exactly the plain color over the background. The row passes are functions of their own,
compiled once each: inlined at their call sites they compiled 6 s longer for 1-3% of speed.

One int64 table holds both of the paper's sums (SAT_depth and SAT_Ndepth): a pixel adds
``(1 << COUNT_SHIFT) + round(d * 2^NEAR_BITS)``. A window of at most 513^2 pixels (size_px
<= 256) keeps its nearness sum below 2^43 and its count below 2^19, so both come back exact
from one four-lookup difference: ``count = v >> COUNT_SHIFT``, ``sum_d = (v & NEAR_MASK) /
2^NEAR_BITS``. The table may wrap around 2^64 on large bands; the differences of a wrapped
table are still exact, int64 arithmetic being modular. d is kept to 2^-24, the resolution of
the float32 depth it comes from. Per-structure halo colors add three int64 tables of
``d * color`` in fixed point (``_color_row``), exact like the first.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..params import Color, HaloParams, VicinityParams
from ..pool import mark_busy, recently_busy, run_chunks
from ..pool import threads as pool_threads

NEAR_BITS = 24
COUNT_SHIFT = 44
NEAR_MASK = (1 << COUNT_SHIFT) - 1
NEAR_SCALE = float(1 << NEAR_BITS)
COLOR_BITS = 40  # the colors' tables: d * color in fixed point, 2^-40 (see _color_row)
COLOR_TO_NEAR = float(1 << NEAR_BITS) / float(1 << COLOR_BITS)


@njit(cache=True, nogil=True, inline="always")
def _on(z, i, word):
    """Pixel on the selected foreground, for a selection of ids below 64 (one bitset word)."""
    return (z < 1.0) & (i >= 0) & (i < 64) & (((word >> (i & 63)) & 1) != 0)


@njit(cache=True, nogil=True, inline="always")
def _on_words(z, i, bits):
    """``_on`` for a selection of any ids: the bitset word is read at a clamped index."""
    n = bits.shape[0]
    word = bits[min(max(i >> 6, 0), n - 1)]
    return (z < 1.0) & (i >= 0) & (i < 64 * n) & (((word >> (i & 63)) & 1) != 0)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _foreground_row(z, ir, bits, mask):
    """mask[x] = pixel x of the row is on the selected foreground; ``bits`` is the selection
    as a bitset over the ids (``_selection_bits``), empty for every foreground pixel.

    Loops without branches or gathers (a table read by id would be one), which vectorise.
    """
    if bits.shape[0] == 0:
        for x in range(z.shape[0]):
            mask[x] = z[x] < 1.0
    elif bits.shape[0] == 1:
        word = bits[0]
        for x in range(z.shape[0]):
            mask[x] = _on(z[x], ir[x], word)
    else:
        for x in range(z.shape[0]):
            mask[x] = _on_words(z[x], ir[x], bits)


@njit(cache=True, nogil=True, inline="always")
def _running_sum(inc, above, right):
    """inc[x] <- above[x] + inc[0] + ... + inc[x] (a one-add dependency chain), then the right
    pad repeats the last column."""
    acc = np.int64(0)
    for x in range(inc.shape[0]):
        acc += inc[x]
        inc[x] = above[x] + acc
    last = inc[inc.shape[0] - 1]
    for j in range(right.shape[0]):
        right[j] = last


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _table_row(z, on, prev, cur):
    """Table row ``cur = prev + prefix sums of the row's packed terms``, in the padded layout.

    A ring row holds table column c (0..W, column 0 the zeros) at ``P + c``, with P pad columns
    either side: 0 on the left, column W repeated on the right, which is what a window clipped
    to the image reads there. Every lookup of a window of half-size <= P is then in the row,
    with no clamp. The left pad is written once, when the ring is set up.
    """
    w = z.shape[0]
    pad = (cur.shape[0] - w - 1) // 2
    one = np.int64(1) << COUNT_SHIFT
    inc = cur[pad + 1 : pad + 1 + w]
    for x in range(w):  # each pixel's packed term, without branches (vectorised)
        t = one + np.int64((1.0 - z[x]) * NEAR_SCALE + 0.5)
        inc[x] = t if on[x] else 0
    _running_sum(inc, prev[pad + 1 : pad + 1 + w], cur[pad + 1 + w :])


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _color_row(z, ir, on, color_ids, colors, prev, cur, col):
    """The three color tables' rows (``cur[c]``, padded like ``_table_row``): running sums of
    ``d * color[c]`` of each pixel's structure, in fixed point 2^-COLOR_BITS. A window of
    <= 513^2 pixels sums to < 2^59: exact in int64, and every band's tables give the same
    differences.

    ``colors[c, 0]`` is the halo color, ``colors[c, e]`` that of structure ``color_ids[e]``
    (e >= 1), both times 2^COLOR_BITS. The row of colors ``col`` is written one structure at
    a time, a compare and a select per pixel: reading a table by id would be a gather.
    """
    w = z.shape[0]
    pad = (cur.shape[1] - w - 1) // 2
    for c in range(3):
        v0 = colors[c, 0]
        for x in range(w):
            col[x] = v0
        for e in range(1, color_ids.shape[0]):
            sid = color_ids[e]
            v = colors[c, e]
            for x in range(w):
                col[x] = v if ir[x] == sid else col[x]
        inc = cur[c, pad + 1 : pad + 1 + w]
        for x in range(w):
            t = np.int64((1.0 - z[x]) * col[x] + 0.5)
            inc[x] = t if on[x] else 0
        _running_sum(inc, prev[c, pad + 1 : pad + 1 + w], cur[c, pad + 1 + w :])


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


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _vicinity_row(z, top, bottom, s, mask, excess):
    """excess[x] = max(avg - d, 0) of pixel x of the row on the mask, 0 elsewhere.

    One loop without branches or clamps, which LLVM vectorises.
    """
    w = z.shape[0]
    t0, b0, t1, b1 = _window_views(top, bottom, s, w)
    for x in range(w):
        excess[x] = _excess(b1[x] - t1[x] - b0[x] + t0[x], z[x], mask[x])


@njit(cache=True, nogil=True, inline="always")
def _strength(v, on, inv_res):
    """Halo strength avg * weight * N / resolution off the mask, where foreground is near."""
    return (v & NEAR_MASK) * inv_res if not on and v >> COUNT_SHIFT > 0 else 0.0


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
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
def _halo_color_row(w, top, bottom, ctop, cbottom, s, inv, hcol):
    """hcol[c, x]: the nearness-weighted color of the structures in x's window (sum of
    d * color / sum of d), from the color tables; finite everywhere, used where the strength
    is not 0."""
    t0, b0, t1, b1 = _window_views(top, bottom, s, w)
    for x in range(w):
        inv[x] = COLOR_TO_NEAR / max((b1[x] - t1[x] - b0[x] + t0[x]) & NEAR_MASK, 1)
    for c in range(3):
        c0, d0, c1, d1 = _window_views(ctop[c], cbottom[c], s, w)
        hc = hcol[c]
        for x in range(w):
            hc[x] = (d1[x] - c1[x] - d0[x] + c0[x]) * inv[x]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True, inline="always")
def _clamp(v):
    return min(max(v, 0.0), 1.0)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True, inline="always")
def _mix(c, a, bg, e, vc, t, hc, blend):
    """One channel of step 6 of docs/method.md: over the background, darkened, then the halo."""
    v = _clamp(_clamp(c + a * bg) - e * vc)
    return _clamp((1.0 - t) * v + t * hc) if blend else _clamp(v + t * hc)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True, inline="always")
def _compose(crow, excess, strength, hcol, per_pixel, blend, k, orow):
    """One row's composition (docs/method.md, step 6). ``k`` holds the background (0-2), the
    darkening color times the factor (3-5) and the halo color (6-8), or ``hcol`` (3, W) per
    pixel."""
    b0, b1, b2, v0, v1, v2, h0, h1, h2 = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
    for x in range(excess.shape[0]):
        a = 1.0 - crow[4 * x + 3]
        e = excess[x]
        t = _clamp(strength[x]) if blend else strength[x]
        if per_pixel:
            h0, h1, h2 = hcol[0, x], hcol[1, x], hcol[2, x]
        orow[3 * x] = _mix(crow[4 * x], a, b0, e, v0, t, h0, blend)
        orow[3 * x + 1] = _mix(crow[4 * x + 1], a, b1, e, v1, t, h1, blend)
        orow[3 * x + 2] = _mix(crow[4 * x + 2], a, b2, e, v2, t, h2, blend)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _compose_row(crow, excess, strength, hcol, per_pixel, blend, k, orow):
    """``_compose`` with its two switches as constants: four loops without branches.

    An effect that is off, or does not reach a pixel, has excess or strength 0 there and
    leaves the color as it is.
    """
    if per_pixel:
        if blend:
            _compose(crow, excess, strength, hcol, True, True, k, orow)
        else:
            _compose(crow, excess, strength, hcol, True, False, k, orow)
    elif blend:
        _compose(crow, excess, strength, hcol, False, True, k, orow)
    else:
        _compose(crow, excess, strength, hcol, False, False, k, orow)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=True)
def _effects_band(
    ys, ye, color, depth, ids, background,
    v_on, v_sel, v_size, v_factor, v_power, v_color, v_given, v_term,
    h_on, h_sel, h_separate, color_ids, colors, h_use_colors, h_size, h_weight, h_color,
    h_blend, rv, rh, rc, out,
):  # fmt: skip
    """Image rows ys..ye-1: their table rows in the rings, then each row shaded in passes.

    ``rv`` (R, W + 1 + 2 P) is the ring of the vicinity selection's padded table rows; the halos
    read ``rh`` when ``h_separate`` (their own selection or colors), else ``rv`` and its masks;
    ``v_given``: the vicinity's darkening is ``v_term`` (H, W), given (vicinity ``v_on`` off);
    ``rc`` (R, 3, W + 1 + 2 P) the color tables' rows. Each image row goes through short passes
    over row buffers (masks, excess, strength, halo colors, the composition), each a loop
    without branches that the compiler vectorises.
    """
    h, w = depth.shape
    R = rv.shape[0]
    s_max = max(v_size if v_on else 0, h_size if h_on else 0)
    build_v = v_on or (h_on and not h_separate)
    on = np.zeros(w, dtype=np.bool_)  # the foreground of the table row being built
    mask_v = np.zeros(w, dtype=np.bool_)
    mask_h = np.zeros(w, dtype=np.bool_) if h_separate else mask_v  # the same selection
    excess = np.zeros(w, dtype=np.float32)  # stays 0 where the vicinity is off
    strength = np.zeros(w, dtype=np.float32)  # stays 0 where the halos are off
    hcol = np.zeros((3, w), dtype=np.float32)  # per-structure halo colors, by channel
    inv = np.empty(w)  # 1 / each halo window's nearness sum
    col = np.empty(w)  # a table row's colors (see _color_row)
    p32 = np.float32(v_power)
    k = np.empty(9)  # the composition's constants (see _compose)
    for c in range(3):
        k[c] = background[c]
        k[3 + c] = v_factor * v_color[c]
        k[6 + c] = h_color[c]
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
            rc[:, :, : pad + 1] = 0
            rc[0] = 0
    built = r0  # next table row to build
    for y in range(ys, ye):
        last = min(y + s_max, h - 1)
        while built <= last:
            a = (built - r0) % R
            b = (built - r0 + 1) % R
            z = depth[built]
            if build_v:
                _foreground_row(z, ids[built], v_sel, on)
                _table_row(z, on, rv[a], rv[b])
            if h_separate:
                _foreground_row(z, ids[built], h_sel, on)
                _table_row(z, on, rh[a], rh[b])
                if h_use_colors:
                    _color_row(z, ids[built], on, color_ids, colors, rc[a], rc[b], col)
            built += 1
        z = depth[y]
        if v_on:
            _foreground_row(z, ids[y], v_sel, mask_v)
            vt = rv[(max(y - v_size, 0) - r0) % R]
            vb = rv[(min(y + v_size, h - 1) - r0 + 1) % R]
            _vicinity_row(z, vt, vb, v_size, mask_v, excess)
            if v_power != 1.0:  # pow is a call: only where there is an excess (0^p = 0)
                for x in range(w):
                    if excess[x] > 0.0:
                        excess[x] = excess[x] ** p32
        elif v_given:  # an occlusion operator's darkening, computed before (v_factor 1)
            for x in range(w):  # a loop: an array-to-slice copy compiles numba's shape
                excess[x] = v_term[y, x]  # check with its error message, 2 s of compile
        if h_on:
            if h_separate:
                _foreground_row(z, ids[y], h_sel, mask_h)
            hy0 = max(y - h_size, 0)
            hy1 = min(y + h_size, h - 1) + 1
            ht = rh[(hy0 - r0) % R]
            hb = rh[(hy1 - r0) % R]
            _halo_row(w, ht, hb, h_size, hy1 - hy0, h_weight, inv_cols, mask_h, strength)
            if h_use_colors:
                ct = rc[(hy0 - r0) % R]
                cb = rc[(hy1 - r0) % R]
                _halo_color_row(w, ht, hb, ct, cb, h_size, inv, hcol)
        _compose_row(color[y], excess, strength, hcol, h_use_colors, h_blend, k, out[y])


def _selection_bits(structures: tuple[int, ...] | None) -> np.ndarray:
    """The selection as a bitset over label ids, int64 words (bit i of word k: id 64 k + i);
    empty means "every foreground pixel"."""
    if structures is None:
        return np.zeros(0, dtype=np.int64)
    bits = np.zeros(max(structures) // 64 + 1, dtype=np.uint64)
    for sid in structures:
        bits[sid // 64] |= np.uint64(1) << np.uint64(sid % 64)
    return bits.view(np.int64)


def _color_table(halo: HaloParams) -> tuple[np.ndarray, np.ndarray]:
    """The per-structure halo colors for ``_color_row``: (ids, colors (3, ids) times
    2^COLOR_BITS), entry 0 the halo color (its id unused)."""
    items = sorted(halo.structure_colors.items())
    color_ids = np.array([-1] + [sid for sid, _ in items], dtype=np.int32)
    colors = np.array([halo.color] + [c for _, c in items], dtype=np.float64).T
    return color_ids, np.ascontiguousarray(colors * float(1 << COLOR_BITS))


def band_count(height: int, s_max: int) -> int:
    """Bands of image rows, one per thread; none thinner than the window (its overlap).

    One band, on the calling thread, when the kernel threads have been idle (``vomkit.pool``):
    waking them would cost more than they save.
    """
    if not recently_busy():
        return 1
    return max(1, min(pool_threads(), height // max(2 * s_max + 1, 16)))


def effects_numba(
    color: np.ndarray,
    depth: np.ndarray,
    ids: np.ndarray,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    *,
    darkening: np.ndarray | None = None,
) -> np.ndarray:
    """Steps 2-6 of ``docs/method.md`` on the buffers: the final (H, W, 3) float32 image.

    The arguments are those of :func:`vomkit.effects.effects_numpy`, its oracle: ``color`` (H, W, 4)
    premultiplied, ``depth`` (H, W) the normalized depth (0 near, 1 far, background 1.0),
    ``ids`` (H, W) structure ids, the effects' parameters and the background;
    ``darkening`` an occlusion operator's darkening (H, W), which then takes the place
    of eq. 6-7 in vicinity shading (eq. 5 with ``dark = darkening``).

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, eq. 5-7 (vicinity shading) and
    eq. 9-10 (halos).
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    ids = np.ascontiguousarray(ids, dtype=np.int32)
    color = np.ascontiguousarray(color, dtype=np.float32)
    h, w = depth.shape
    v_given = darkening is not None
    v_on, h_on = vicinity.enabled and not v_given, halo.enabled
    if v_given:
        v_term = np.ascontiguousarray(darkening, dtype=np.float32)
        if v_term.shape != depth.shape:
            raise ValueError(f"darkening is {v_term.shape}, the depth {depth.shape}")
    else:
        v_term = np.zeros((1, 1), dtype=np.float32)
    use_colors = h_on and bool(halo.structure_colors)
    color_ids, colors = _color_table(halo)
    # One table serves both effects when they select the same structures (and no colors).
    h_separate = h_on and (not v_on or use_colors or halo.structures != vicinity.structures)
    s_max = max(vicinity.size_px if v_on else 0, halo.size_px if h_on else 0)
    nb = band_count(h, s_max)
    rows = min(2 * s_max + 2, h + 1)
    width = w + 1 + 2 * s_max  # padded rows (see _table_row)
    ring_v = np.empty((nb, rows, width), dtype=np.int64)
    ring_h = np.empty((nb, rows if h_separate else 1, width), dtype=np.int64)
    ring_c = np.empty((nb, rows, 3, width) if use_colors else (nb, 1, 3, 1), dtype=np.int64)
    out = np.empty((h, w, 3), dtype=np.float32)
    c = color.reshape(h, 4 * w)
    o = out.reshape(h, 3 * w)
    args = (
        c, depth, ids, np.asarray(background, dtype=np.float64),
        v_on, _selection_bits(vicinity.structures), vicinity.size_px,
        1.0 if v_given else vicinity.factor, vicinity.power,
        np.asarray(vicinity.color, dtype=np.float64), v_given, v_term,
        h_on, _selection_bits(halo.structures), h_separate,
        color_ids, colors, use_colors,
        halo.size_px, halo.weight, np.asarray(halo.color, dtype=np.float64),
        halo.mode == "blend",
    )  # fmt: skip

    def band(k: int) -> None:  # band k's rows, with its own rings
        _effects_band(k * h // nb, (k + 1) * h // nb, *args, ring_v[k],
                    ring_h[k] if h_separate else ring_v[k], ring_c[k], o)  # fmt: skip

    run_chunks(band, nb)
    mark_busy()  # the next call soon after is part of a burst: worth waking the workers
    return out


def compile_now() -> None:
    """Compile (or load from numba's cache) the kernels of :func:`effects_numba`: its argument
    types are the same for every frame, so tiny buffers compile what any frame needs."""
    from ..params import HaloParams, VicinityParams

    color = np.zeros((4, 4, 4), np.float32)
    depth = np.ones((4, 4), np.float32)
    depth[1:3, 1:3] = 0.5
    ids = np.zeros((4, 4), np.int32)
    ids[1:3, 1:3] = 1
    halo = HaloParams(structures=(1,), structure_colors={1: (1.0, 0.0, 0.0)})
    effects_numba(color, depth, ids, VicinityParams(size_px=1), halo, (1.0, 1.0, 1.0))
    term = np.zeros((4, 4), np.float32)
    effects_numba(color, depth, ids, VicinityParams(), HaloParams(size_px=1), (1.0, 1.0, 1.0),
                darkening=term)  # fmt: skip
