"""The numba CPU ray caster.

One ray per pixel, 8x8-pixel tiles in parallel: the kernel is serial and ``nogil``, and each
thread of ``vomkit.pool`` runs it over its chunk of tiles (with ``parallel=True`` and
``prange`` instead, the kernel took three times longer to compile). The per-ray loop steps
sample by sample from the box entry to its exit; sample positions are fixed-point integers
(a sample's cell is a shift away) whose end points are fitted inside the volume, so no
sample needs a clamp. Empty-space skipping advances past boxes, blocks, bricks and cells the
transfer function makes transparent, without changing the compositing.

Every compiled variant costs about 5 s on first use, so what reaches the kernel is
normalised (``voxels``): one voxel type (int16, the scan's values or their 16-bit levels,
converted once per volume where they are not int16 already), every array read-only and
C-contiguous, labels in one of three fixed types and, like the skipping grids, chosen by a
runtime flag. That leaves three variants in all: lit (with or without the normal buffer),
flat, and flat with normals.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..params import LightingParams, RaycastParams
from ..pool import ROUNDS, Interrupted, interrupt_check, mark_busy, run_chunks
from ..pool import threads as pool_threads
from ..transfer import LookupTable
from .buffers import RayBuffers
from .setup import RaySetup
from .skipping import BRICK_SHIFT, brick_occupancy
from .voxels import KernelLabels, KernelVoxels, empty, fixed, to_kernel_labels, to_kernel_voxels


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def cell_value(data, i, j, k, fx, fy, fz):
    """Trilinear value in cell (i, j, k) at fractions (fx, fy, fz), all in range."""
    c00 = data[k, j, i] * (1.0 - fx) + data[k, j, i + 1] * fx
    c01 = data[k, j + 1, i] * (1.0 - fx) + data[k, j + 1, i + 1] * fx
    c10 = data[k + 1, j, i] * (1.0 - fx) + data[k + 1, j, i + 1] * fx
    c11 = data[k + 1, j + 1, i] * (1.0 - fx) + data[k + 1, j + 1, i + 1] * fx
    c0 = c00 * (1.0 - fy) + c01 * fy
    c1 = c10 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz


@njit(cache=True, nogil=True, inline="always")
def _octet(data, i0, i1, j0, j1, k0, k1):
    """The 8 voxels at x index i0 or i1, y j0 or j1, z k0 or k1 as floats, in the order
    (k, j, i bits) 000, 001, ..., 111."""
    return (
        float(data[k0, j0, i0]), float(data[k0, j0, i1]),
        float(data[k0, j1, i0]), float(data[k0, j1, i1]),
        float(data[k1, j0, i0]), float(data[k1, j0, i1]),
        float(data[k1, j1, i0]), float(data[k1, j1, i1]),
    )  # fmt: skip


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _cell_differences(data, i, j, k, a):
    """The central differences (times 2) at the 8 corners of cell (i, j, k), given its corner
    values ``a`` (``_octet``): 24 reads of the neighbours around the cell (edges clamped).

    In the order of ``_cell_gradient``: the x differences of corners 000, 001, ..., 111
    (bits k, j, i), then the y and the z differences. A corner's difference along an axis
    is (the voxel after - the voxel before), one of which is the other corner on that edge,
    the other a voxel of the octet beside the cell on that axis. A ray keeps them while it
    stays in the cell (about half its visible samples).
    """
    nz, ny, nx = data.shape
    im = max(i - 1, 0)
    ip = max(min(i + 2, nx - 1), 0)  # max: not negative, no wraparound
    jm = max(j - 1, 0)
    jp = max(min(j + 2, ny - 1), 0)
    km = max(k - 1, 0)
    kp = max(min(k + 2, nz - 1), 0)
    x = _octet(data, im, ip, j, j + 1, k, k + 1)
    y = _octet(data, i, i + 1, jm, jp, k, k + 1)
    z = _octet(data, i, i + 1, j, j + 1, km, kp)
    return (
        a[1] - x[0], x[1] - a[0], a[3] - x[2], x[3] - a[2],
        a[5] - x[4], x[5] - a[4], a[7] - x[6], x[7] - a[6],
        a[2] - y[0], a[3] - y[1], y[2] - a[0], y[3] - a[1],
        a[6] - y[4], a[7] - y[5], y[6] - a[4], y[7] - a[5],
        a[4] - z[0], a[5] - z[1], a[6] - z[2], a[7] - z[3],
        z[4] - a[0], z[5] - a[1], z[6] - a[2], z[7] - a[3],
    )  # fmt: skip


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _cell_gradient(d, fx, fy, fz):
    """Gradient (per voxel index) at fractions (fx, fy, fz) of a cell whose corner
    differences are ``d`` (``_cell_differences``): their trilinear interpolation.

    That equals the central difference of trilinear samples one voxel apart, but reads only
    the 24 neighbours around the cell (the corners are already in hand) instead of 6 extra
    samples (48 loads).
    """
    ux = 1.0 - fx
    uy = 1.0 - fy
    uz = 1.0 - fz
    w00 = uy * uz
    w01 = fy * uz
    w10 = uy * fz
    w11 = fy * fz
    w000 = ux * w00
    w001 = fx * w00
    w010 = ux * w01
    w011 = fx * w01
    w100 = ux * w10
    w101 = fx * w10
    w110 = ux * w11
    w111 = fx * w11
    dvx = d[0] * w000 + d[1] * w001 + d[2] * w010 + d[3] * w011
    dvx += d[4] * w100 + d[5] * w101 + d[6] * w110 + d[7] * w111
    dvy = d[8] * w000 + d[9] * w001 + d[10] * w010 + d[11] * w011
    dvy += d[12] * w100 + d[13] * w101 + d[14] * w110 + d[15] * w111
    dvz = d[16] * w000 + d[17] * w001 + d[18] * w010 + d[19] * w011
    dvz += d[20] * w100 + d[21] * w101 + d[22] * w110 + d[23] * w111
    return 0.5 * dvx, 0.5 * dvy, 0.5 * dvz


@njit(cache=True, nogil=True, inline="always")
def _box_exit(ox, oy, oz, dx, dy, dz, idx, idy, idz, bi, bj, bk, size):
    """Ray parameter t where the ray leaves the axis-aligned box (bi, bj, bk) of ``size``."""
    t_out = np.inf
    if dx > 0.0:
        t_out = min(t_out, ((bi + 1) * size - ox) * idx)
    elif dx < 0.0:
        t_out = min(t_out, (bi * size - ox) * idx)
    if dy > 0.0:
        t_out = min(t_out, ((bj + 1) * size - oy) * idy)
    elif dy < 0.0:
        t_out = min(t_out, (bj * size - oy) * idy)
    if dz > 0.0:
        t_out = min(t_out, ((bk + 1) * size - oz) * idz)
    elif dz < 0.0:
        t_out = min(t_out, (bk * size - oz) * idz)
    return t_out


_NO_DIFFERENCES = (0.0,) * 24
_NO_GRID = empty(np.uint8)  # the block grids and cells when skipping is off
_NO_NORMALS = np.zeros((0, 0, 3), dtype=np.float32)  # written to only when asked for
COARSE_SHIFT = 2  # a coarse box is 4 blocks a side
FIXED_BITS = 32  # fractional bits of the fixed-point sample positions (2**-32 voxel)
FIXED_MASK = (1 << FIXED_BITS) - 1
FIXED_ONE = float(1 << FIXED_BITS)
FIXED_STEP = 1.0 / FIXED_ONE
BRICK_SAFE = 1.0 - 2.0**-40  # below 1 by far more than a quotient's rounding (2**-52)


@njit(cache=True, nogil=True, inline="always")
def _fixed_line(p0, dp, n_steps, lim):
    """One axis of a ray's samples in fixed point: start and step, with all ``n_steps``
    samples in [0, lim] (a sample past the end by rounding gets a step shorter by a few
    2**-32 voxel; the float path would have clamped it to the face instead)."""
    start = min(max(int(round(p0 * FIXED_ONE)), 0), lim)
    step = int(round(dp * FIXED_ONE))
    n1 = n_steps - 1
    if n1 > 0:
        if start + n1 * step > lim:
            step = (lim - start) // n1
        elif start + n1 * step < 0:
            step = -(start // n1)
    return start, step


@njit(cache=True, nogil=True, inline="always")
def _axis_steps(p, dp, r):
    """Samples from fixed-point position ``p`` (step ``dp``, ``r`` = 1 / dp) to the first one
    outside its brick along this axis, or at most that many (never more: a sample the jump
    passes over is inside the brick). A large number when ``dp`` is 0."""
    if dp > 0:
        end = ((p >> (FIXED_BITS + BRICK_SHIFT)) + 1) << (FIXED_BITS + BRICK_SHIFT)
        q = (end - p) * r  # the first m with p + m dp >= end is ceil of it
        return int(math.ceil(q * BRICK_SAFE))
    if dp < 0:
        start = (p >> (FIXED_BITS + BRICK_SHIFT)) << (FIXED_BITS + BRICK_SHIFT)
        q = (start - p) * r  # >= 0; the first m with p + m dp < start is floor of it + 1
        return int(math.floor(q * BRICK_SAFE)) + 1
    return 1 << 40


@njit(cache=True, nogil=True, inline="always")
def _brick_steps(px, py, pz, dpx, dpy, dpz, rdx, rdy, rdz):
    """How many samples to advance from an empty brick: to the first whose fixed-point
    position leaves it along some axis (at least 1). The positions are integers below 2**41,
    exact as floats; ``BRICK_SAFE`` takes the rounding of the quotient down, so a jump
    never passes a sample outside the brick."""
    m = min(_axis_steps(px, dpx, rdx), _axis_steps(py, dpy, rdy), _axis_steps(pz, dpz, rdz))
    return max(m, 1)


def coarse_occupancy(occupancy: np.ndarray) -> np.ndarray:
    """Max-pool the block grid by 2**COARSE_SHIFT per axis (1 where any block is occupied)."""
    f = 1 << COARSE_SHIFT
    if occupancy.size == 0:
        return occupancy
    shape = tuple(-(-n // f) * f for n in occupancy.shape)
    padded = np.zeros(shape, dtype=np.uint8)
    padded[tuple(slice(0, n) for n in occupancy.shape)] = occupancy
    nz, ny, nx = (n // f for n in shape)
    return padded.reshape(nz, f, ny, f, nx, f).max(axis=(1, 3, 5))


@njit(cache=True, nogil=True, inline="always")
def _int_power(base, n):
    """base ** n for a whole n >= 0 by squaring: a float ``**`` costs a pow() call per sample,
    which measured as much as the whole gradient."""
    result = 1.0
    while n > 0:
        if n & 1:
            result *= base
        base *= base
        n >>= 1
    return result


def whole_exponent(value: float) -> int:
    """``value`` as an int when it is a whole number (fast specular path), else -1."""
    return int(value) if float(value).is_integer() and 0 <= value <= 1024 else -1


@njit(cache=True, nogil=True, inline="always")
def _nearest(labels, x, y, z):
    nz, ny, nx = labels.shape
    i = min(max(int(math.floor(x + 0.5)), 0), nx - 1)
    j = min(max(int(math.floor(y + 0.5)), 0), ny - 1)
    k = min(max(int(math.floor(z + 0.5)), 0), nz - 1)
    return int(labels[k, j, i])


@njit(cache=True, nogil=True, inline="always")
def _label_at(l8, l16, l32, label_kind, x, y, z):
    """The label id nearest to voxel point (x, y, z), from the array ``label_kind`` names
    (``voxels.KernelLabels``); called at the depth sample only."""
    if label_kind == 1:
        return _nearest(l8, x, y, z)
    if label_kind == 2:
        return _nearest(l16, x, y, z)
    return _nearest(l32, x, y, z)


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _raycast_kernel(
    data, l8, l16, l32, label_kind,
    lut, lut_lo, lut_inv, origin, direction, view_dir,
    t_enter, t_exit, z0, dz, step, threshold, termination, id_steps,
    lighting, gmat, light, skip, occupancy, coarse, cells, bricks, block, tile, tile_order,
    k0, k1, color, depth, ids, normal_wanted, normal,
):  # fmt: skip
    """The rays of tiles ``tile_order[k0:k1]`` (one thread's chunk, see ``raycast_numba``).

    ``data`` holds the voxels as ``voxels.KernelVoxels`` does (``lut_lo``, ``lut_inv`` over its
    values);
    the labels come from ``l8``, ``l16`` or ``l32`` as ``label_kind`` says (0: none), and
    ``skip`` says which grids to test (0 none, 1 the block grids, 2 also ``cells``): runtime
    flags, the arrays they leave unused 0-size. ``lighting`` (None: flat) and ``normal``
    (None: no normal buffer) are the two inputs numba specialises on, so that a flat frame
    has no gradient code in its loop; with lighting, ``normal`` is always an array (0-size
    where ``normal_wanted`` is false) and one kernel serves both.
    """
    height, width = t_enter.shape
    nz, ny, nx = data.shape
    nlut = lut.shape[0]
    if lighting is None:
        lit = False
        ka = kd = ks = shininess = 0.0
        shininess_int = -1
    else:
        lit = True
        ka, kd, ks, shininess, shininess_int = lighting
    want_normal = normal is not None and normal_wanted
    need_gradient = lit or want_normal
    inv_step = 1.0 / step
    # Table positions u at or below u_clear_below (above: u_clear_above) interpolate two
    # zero-opacity entries: the sample is transparent before any table read.
    u_clear_below = -1.0
    u_clear_above = float(nlut)
    for e in range(nlut):
        if lut[e, 3] > 0.0:
            u_clear_below = e - 1.0
            break
    for e in range(nlut - 1, -1, -1):
        if lut[e, 3] > 0.0:
            u_clear_above = e + 1.0
            break
    block_shift = 0
    while (1 << block_shift) < block:
        block_shift += 1
    pxlim = ((nx - 1) << FIXED_BITS) - 1  # the last fixed-point position in cell nx - 2
    pylim = ((ny - 1) << FIXED_BITS) - 1
    pzlim = ((nz - 1) << FIXED_BITS) - 1
    tiles_x = (width + tile - 1) // tile
    # Tiles in ``tile_order``: each thread takes one contiguous chunk of it, which holds
    # every T-th row of tiles, left to right (balanced work, and each ray finds most of the
    # cache lines it needs left there by the rays of the tile before).
    for k in range(k0, k1):
        tid = tile_order[k]
        row0 = (tid // tiles_x) * tile
        col0 = (tid % tiles_x) * tile
        for row in range(row0, min(row0 + tile, height)):
            for col in range(col0, min(col0 + tile, width)):
                acc_r = 0.0
                acc_g = 0.0
                acc_b = 0.0
                acc_a = 0.0
                hit_z = 1.0
                hit_id = 0
                hit = False
                t0 = t_enter[row, col]
                t1 = t_exit[row, col]
                ox = origin[row, col, 0]
                oy = origin[row, col, 1]
                oz = origin[row, col, 2]
                dx = direction[row, col, 0]
                dy = direction[row, col, 1]
                dzv = direction[row, col, 2]
                idx = 1.0 / dx if dx != 0.0 else 0.0
                idy = 1.0 / dy if dy != 0.0 else 0.0
                idz = 1.0 / dzv if dzv != 0.0 else 0.0
                vdx = view_dir[row, col, 0]
                vdy = view_dir[row, col, 1]
                vdz = view_dir[row, col, 2]
                hx = light[0] - vdx
                hy = light[1] - vdy
                hz = light[2] - vdz
                hn = math.sqrt(hx * hx + hy * hy + hz * hz)
                if hn > 0.0:
                    hx /= hn
                    hy /= hn
                    hz /= hn
                n_steps = int(math.floor((t1 - t0) / step)) + 1 if t1 >= t0 else 0
                # Sample positions in fixed point (FIXED_BITS fractional bits): sample s is at
                # p0 + s * dp exactly, its cell a shift away. The end points are made to lie
                # inside [0, n - 1) per axis (they do up to rounding), so no sample needs a
                # clamp: 9 integer instructions from s to the cell instead of ~22.
                px0, dpx = _fixed_line(ox + t0 * dx, step * dx, n_steps, pxlim)
                py0, dpy = _fixed_line(oy + t0 * dy, step * dy, n_steps, pylim)
                pz0, dpz = _fixed_line(oz + t0 * dzv, step * dzv, n_steps, pzlim)
                # Samples per fixed-point unit along each axis, for the jump out of an
                # empty brick (``_brick_steps``).
                rdx = 1.0 / dpx if dpx != 0 else 0.0
                rdy = 1.0 / dpy if dpy != 0 else 0.0
                rdz = 1.0 / dpz if dpz != 0 else 0.0
                s = 0
                oi_ = -(1 << 40)  # a cell of the occupied block an earlier sample was in
                oj_ = -(1 << 40)
                ok_ = -(1 << 40)
                li_ = -1  # the cell whose corners a000..a111 hold
                lj_ = -1
                lk_ = -1
                a000 = a001 = a010 = a011 = a100 = a101 = a110 = a111 = 0.0
                gi_ = -1  # the cell whose corner differences ``diffs`` holds
                gj_ = -1
                gk_ = -1
                diffs = _NO_DIFFERENCES
                px = px0  # sample s's position, stepped along with s
                py = py0
                pz = pz0
                while s < n_steps:
                    # The cell the trilinear sample reads (computed once: the skip tests
                    # and the sampling share it).
                    ci = max(px >> FIXED_BITS, 0)
                    cj = max(py >> FIXED_BITS, 0)
                    ck = max(pz >> FIXED_BITS, 0)
                    if skip != 0:
                        # Shifts, not //: an integer division by a runtime block size cost
                        # ~25 cycles each, three per sample (measured: a third of the frame).
                        # Still in the occupied block of an earlier sample when no cell
                        # index differs from that sample's above the block bits.
                        if ((ci ^ oi_) | (cj ^ oj_) | (ck ^ ok_)) >> block_shift != 0:
                            bi = ci >> block_shift
                            bj = cj >> block_shift
                            bk = ck >> block_shift
                            in_block = False
                            # Coarse level first (4^3 blocks), then the block itself.
                            size = block << COARSE_SHIFT
                            qi = bi >> COARSE_SHIFT
                            qj = bj >> COARSE_SHIFT
                            qk = bk >> COARSE_SHIFT
                            if coarse[qk, qj, qi] == 0:
                                bi, bj, bk = qi, qj, qk
                            else:
                                size = block
                                if occupancy[bk, bj, bi] != 0:
                                    in_block = True
                                    oi_ = ci
                                    oj_ = cj
                                    ok_ = ck
                            if not in_block:
                                # Jump to the first regular sample past this empty box.
                                t_out = _box_exit(
                                    ox, oy, oz, dx, dy, dzv, idx, idy, idz, bi, bj, bk, size
                                )
                                if t_out == np.inf:
                                    break
                                s_next = int(math.ceil((t_out - t0) * inv_step))
                                s = s_next if s_next > s else s + 1
                                px = px0 + s * dpx
                                py = py0 + s * dpy
                                pz = pz0 + s * dpz
                                continue
                        if skip == 2 and cells[ck, cj, ci] == 0:  # an empty cell
                            bri = ci >> BRICK_SHIFT
                            brj = cj >> BRICK_SHIFT
                            brk = ck >> BRICK_SHIFT
                            if bricks[brk, brj, bri] == 0:
                                # An empty brick (4^3 cells): on to the first sample outside
                                # it in one step instead of one cell test a sample.
                                s += _brick_steps(px, py, pz, dpx, dpy, dpz, rdx, rdy, rdz)
                                px = px0 + s * dpx
                                py = py0 + s * dpy
                                pz = pz0 + s * dpz
                                continue
                            s += 1
                            px += dpx
                            py += dpy
                            pz += dpz
                            continue
                    fx = (px & FIXED_MASK) * FIXED_STEP
                    fy = (py & FIXED_MASK) * FIXED_STEP
                    fz = (pz & FIXED_MASK) * FIXED_STEP
                    if (ci ^ li_) | (cj ^ lj_) | (ck ^ lk_) != 0:
                        # A new cell: read its corners. At 0.5 voxel a step, about half the
                        # samples fall in the cell of the sample before and reuse them.
                        li_ = ci
                        lj_ = cj
                        lk_ = ck
                        a000, a001, a010, a011, a100, a101, a110, a111 = _octet(
                            data, ci, ci + 1, cj, cj + 1, ck, ck + 1
                        )
                    ux = 1.0 - fx
                    uy = 1.0 - fy
                    v = ((a000 * ux + a001 * fx) * uy + (a010 * ux + a011 * fx) * fy) * (
                        1.0 - fz
                    ) + ((a100 * ux + a101 * fx) * uy + (a110 * ux + a111 * fx) * fy) * fz
                    u = (v - lut_lo) * lut_inv
                    u = min(max(u, 0.0), nlut - 1.0)
                    a = 0.0
                    li = 0
                    f = 0.0
                    if u_clear_below < u < u_clear_above:
                        li = max(min(int(u), nlut - 2), 0)
                        f = u - li
                        a = lut[li, 3] * (1.0 - f) + lut[li + 1, 3] * f
                    if a <= 0.0:
                        s += 1
                        px += dpx
                        py += dpy
                        pz += dpz
                        continue
                    cr = lut[li, 0] * (1.0 - f) + lut[li + 1, 0] * f
                    cg = lut[li, 1] * (1.0 - f) + lut[li + 1, 1] * f
                    cb = lut[li, 2] * (1.0 - f) + lut[li + 1, 2] * f
                    w = (1.0 - acc_a) * a
                    wx = wy = wz = 0.0
                    if need_gradient and (lit or not hit):
                        # The gradient only where the sample is visible.
                        if (ci ^ gi_) | (cj ^ gj_) | (ck ^ gk_) != 0:
                            gi_ = ci
                            gj_ = cj
                            gk_ = ck
                            diffs = _cell_differences(
                                data, ci, cj, ck,
                                (a000, a001, a010, a011, a100, a101, a110, a111),
                            )  # fmt: skip
                        gx, gy, gz = _cell_gradient(diffs, fx, fy, fz)
                        wx = gmat[0, 0] * gx + gmat[0, 1] * gy + gmat[0, 2] * gz
                        wy = gmat[1, 0] * gx + gmat[1, 1] * gy + gmat[1, 2] * gz
                        wz = gmat[2, 0] * gx + gmat[2, 1] * gy + gmat[2, 2] * gz
                        if want_normal and not hit:
                            # Each sample's gradient turned to face the viewer, weighted,
                            # summed in the buffer itself (summed in registers, it cost every
                            # lit frame 6-10%, normals or not; in the buffer 4-6%).
                            ws = -w if wx * vdx + wy * vdy + wz * vdz > 0.0 else w
                            normal[row, col, 0] += ws * wx
                            normal[row, col, 1] += ws * wy
                            normal[row, col, 2] += ws * wz
                    if lit:
                        gl = math.sqrt(wx * wx + wy * wy + wz * wz)
                        if gl > 1e-12:
                            inv_gl = 1.0 / gl
                            ndl = abs(wx * light[0] + wy * light[1] + wz * light[2]) * inv_gl
                            ndh = abs(wx * hx + wy * hy + wz * hz) * inv_gl
                            diff = ka + kd * ndl
                            if ks == 0.0:
                                spec = 0.0
                            elif shininess_int >= 0:
                                spec = ks * _int_power(ndh, shininess_int)
                            else:
                                spec = ks * ndh**shininess
                        else:
                            diff = ka + kd
                            spec = 0.0
                        cr = cr * diff + spec
                        cg = cg * diff + spec
                        cb = cb * diff + spec
                    acc_r += w * cr
                    acc_g += w * cg
                    acc_b += w * cb
                    acc_a += w
                    if not hit and acc_a >= threshold:
                        hit = True
                        t = t0 + s * step
                        hit_z = min(max(z0[row, col] + t * dz[row, col], 0.0), 1.0)
                        # The label at the depth sample, else at up to id_steps further
                        # samples (one call site: each is a compile of the lookup).
                        lx, ly, lz = ci + fx, cj + fy, ck + fz
                        m = 0
                        while label_kind != 0 and hit_id == 0 and m <= id_steps:
                            if m > 0:
                                tm = t + m * step
                                lx, ly, lz = ox + tm * dx, oy + tm * dy, oz + tm * dzv
                            hit_id = _label_at(l8, l16, l32, label_kind, lx, ly, lz)
                            m += 1
                    if acc_a >= termination:
                        break
                    s += 1
                    px += dpx
                    py += dpy
                    pz += dpz
                color[row, col, 0] = min(acc_r, 1.0)
                color[row, col, 1] = min(acc_g, 1.0)
                color[row, col, 2] = min(acc_b, 1.0)
                color[row, col, 3] = min(acc_a, 1.0)
                depth[row, col] = hit_z
                ids[row, col] = hit_id
                if want_normal:
                    nsx = float(normal[row, col, 0])
                    nsy = float(normal[row, col, 1])
                    nsz = float(normal[row, col, 2])
                    nl = math.sqrt(nsx * nsx + nsy * nsy + nsz * nsz)
                    if not hit:  # background: zeros
                        normal[row, col, 0] = normal[row, col, 1] = normal[row, col, 2] = 0.0
                    elif nl > 1e-12:
                        normal[row, col, 0] = nsx / nl
                        normal[row, col, 1] = nsy / nl
                        normal[row, col, 2] = nsz / nl
                    else:  # no gradient up to the depth sample: face the viewer
                        normal[row, col, 0] = -vdx
                        normal[row, col, 1] = -vdy
                        normal[row, col, 2] = -vdz


TILE = 8


def tile_order(height: int, width: int, tile: int = TILE, threads: int | None = None):
    """The order the kernel takes its tiles in: thread ``t`` of ``T`` (each takes one
    contiguous chunk of it, ``raycast_numba``) gets tile rows ``t, t + T, t + 2T, ...``, each
    left to right.

    Interleaved rows balance the threads whatever the image holds. Within a chunk, each tile
    is next to the one before, so its rays find the cache lines of the volume that the last
    tile's rays loaded: 13-18% faster than the shuffled tiles used before (benchmarks/README).
    """
    threads = pool_threads() if threads is None else int(threads)
    rows, cols = -(-height // tile), -(-width // tile)
    ids = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    return np.concatenate([ids[t::threads].ravel() for t in range(max(threads, 1))])


def id_search_steps(raycast_params: RaycastParams) -> int:
    """How many further samples may be looked at for a label (RaycastParams.id_search)."""
    return int(math.ceil(raycast_params.id_search / raycast_params.sample_distance - 1e-9))


def raycast_numba(
    data: np.ndarray | KernelVoxels,
    labels: np.ndarray | KernelLabels | None,
    lut: LookupTable,
    rays: RaySetup,
    raycast_params: RaycastParams,
    lighting: LightingParams,
    occupancy: np.ndarray | None = None,
    block: int = 8,
    cells: np.ndarray | None = None,
    normals: bool = False,
    bricks: np.ndarray | None = None,
) -> RayBuffers:
    """Run the kernel; ``data`` (z, y, x) of any real dtype, or already as the kernel reads
    it (``voxels.kernel_voxels``, built once per volume; an array is converted per call),
    ``labels`` likewise.

    ``normals`` also writes ``RayBuffers.normal`` (the gradient is then computed for the
    visible samples up to the depth sample even without lighting).

    ``occupancy`` (a block grid from ``skipping.classify_blocks``) turns on empty-space
    skipping, ``cells`` (``skipping.cell_occupancy``, with it) its per-cell level, and
    ``bricks`` (``skipping.brick_occupancy`` of ``cells``; None: made from them) the level
    between them; None samples every step.
    """
    voxels = data if isinstance(data, KernelVoxels) else to_kernel_voxels(data)
    if not isinstance(labels, KernelLabels):
        labels = to_kernel_labels(labels)
    height, width = rays.t_enter.shape
    color = np.zeros((height, width, 4), dtype=np.float32)
    depth = np.ones((height, width), dtype=np.float32)
    ids = np.zeros((height, width), dtype=np.int32)
    # Three compiled variants: lit (with or without normals: a runtime
    # flag, 4-6% of a lit frame), flat, and flat with normals. Lighting as a runtime flag
    # too made flat frames 9-17% slower (the gradient's code in their loop).
    normal = np.zeros((height, width, 3), dtype=np.float32) if normals else None
    lighting_terms = None
    if lighting.enabled:
        lighting_terms = (
            float(lighting.ambient), float(lighting.diffuse), float(lighting.specular),
            float(lighting.shininess), int(whole_exponent(lighting.shininess)),
        )  # fmt: skip
        normal = _NO_NORMALS if normal is None else normal
    skip = 0 if occupancy is None else (1 if cells is None else 2)
    grids = (_NO_GRID, _NO_GRID, _NO_GRID, _NO_GRID)
    if skip:
        occupancy = fixed(occupancy, np.uint8)
        if cells is not None:
            bricks = fixed(brick_occupancy(cells) if bricks is None else bricks, np.uint8)
            cells = fixed(cells, np.uint8)
        grids = (occupancy, fixed(coarse_occupancy(occupancy), np.uint8),
                 _NO_GRID if cells is None else cells,
                 _NO_GRID if cells is None else bricks)  # fmt: skip
    nthreads = pool_threads()
    order = tile_order(height, width, threads=nthreads)
    n = order.shape[0]
    f64 = np.float64
    args = (
        voxels.data, *labels.arrays,
        fixed(lut.table, np.float32), *voxels.table(lut),
        fixed(rays.origin, f64), fixed(rays.direction, f64), fixed(rays.view_dir, f64),
        fixed(rays.t_enter, f64), fixed(rays.t_exit, f64), fixed(rays.z0, f64),
        fixed(rays.dz, f64), float(rays.step_mm),
        float(raycast_params.opacity_threshold), float(raycast_params.termination),
        int(id_search_steps(raycast_params)), lighting_terms,
        fixed(rays.gradient_to_world, f64), fixed(rays.light, f64),
        skip, *grids, int(block), TILE, fixed(order, np.int64),
    )  # fmt: skip

    parts = nthreads if n >= nthreads else 1
    # Under pool.interruptible each thread casts its part in rounds, and asks the check
    # between them (the same image: each tile is cast alone; no barrier between rounds).
    check = interrupt_check()
    rounds = ROUNDS if check is not None and n >= ROUNDS * parts else 1

    def chunk(t: int) -> None:  # thread t's contiguous part of the tile order
        lo, hi = t * n // parts, (t + 1) * n // parts
        for r in range(rounds):
            if r and check():
                raise Interrupted
            k0, k1 = lo + r * (hi - lo) // rounds, lo + (r + 1) * (hi - lo) // rounds
            _raycast_kernel(*args, k0, k1, color, depth, ids, normals, normal)

    run_chunks(chunk, parts)
    mark_busy()
    return RayBuffers(color=color, depth=depth, ids=ids, normal=normal if normals else None)
