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
flat, and flat with normals; pre-integrated sampling (``seg`` an array, not None) has three of
its own, compiled only when used, so that point sampling carries none of its code. Depth
refinement (``RaycastParams.refine_depth``) is a kernel of its own run after each brick
(``_refine_kernel``), likewise compiled only when used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..params import LightingParams, RaycastParams
from ..pool import ROUNDS, interrupt_check, mark_busy, run_pieces, split
from ..pool import threads as pool_threads
from ..transfer import LookupTable
from .buffers import RayBuffers
from .hull import HULL_SHIFT
from .normals import frame_half, phong_table, phong_terms, voxel_codes, whole_exponent
from .setup import RaySetup
from .skipping import BLOCK, BRICK_SHIFT, brick_occupancy, full_blocks, pool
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
def _corner_terms(codes, terms, i, j, k):
    """The Phong terms (``normals.phong_table``) of the 8 corners of window cell (i, j, k),
    from their normal codes: the diffuse factors of corners 000 .. 111 (bits k, j, i), then
    the specular terms."""
    c0 = codes[k, j, i]
    c1 = codes[k, j, i + 1]
    c2 = codes[k, j + 1, i]
    c3 = codes[k, j + 1, i + 1]
    c4 = codes[k + 1, j, i]
    c5 = codes[k + 1, j, i + 1]
    c6 = codes[k + 1, j + 1, i]
    c7 = codes[k + 1, j + 1, i + 1]
    return (
        terms[c0, 0], terms[c1, 0], terms[c2, 0], terms[c3, 0],
        terms[c4, 0], terms[c5, 0], terms[c6, 0], terms[c7, 0],
        terms[c0, 1], terms[c1, 1], terms[c2, 1], terms[c3, 1],
        terms[c4, 1], terms[c5, 1], terms[c6, 1], terms[c7, 1],
    )  # fmt: skip


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _trilinear8(t, o, fx, fy, fz):
    """The trilinear interpolation at (fx, fy, fz) of the 8 corner values ``t[o:o + 8]``
    (corners 000 .. 111, bits k, j, i)."""
    ux = 1.0 - fx
    uy = 1.0 - fy
    return ((t[o] * ux + t[o + 1] * fx) * uy + (t[o + 2] * ux + t[o + 3] * fx) * fy) * (
        1.0 - fz
    ) + ((t[o + 4] * ux + t[o + 5] * fx) * uy + (t[o + 6] * ux + t[o + 7] * fx) * fy) * fz


_NO_TERMS = (0.0,) * 16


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
#: Pre-integration: a change of value below this (in table entries) along a segment takes the
#: entry's own slopes (reference.py does the same).
SEGMENT_FLAT = 1e-3
#: Depth refinement (``RaycastParams.refine_depth``): its finest samples a voxel.
REFINE_PER_VOXEL = 32
REFINE_COARSE = 2  # the first round's samples a voxel (``_refined_crossing``)
REFINE_SPLIT = 4  # each later round's samples in the length of one of the round before
REFINE_MAX = 256  # the first round's samples a step, at most
#: The carried sample before, in pre-integration: its table position u, integrals (T, K_r,
#: K_g, K_b) and Phong terms (diffuse factor, < 0 where not taken; specular).
PREV_FIELDS = 7
_NO_PREV = np.zeros((0, 0, PREV_FIELDS))  # the carried sample, likewise
_NO_PREV_INDEX = np.zeros((0, 0), np.int64)
# each ray's own step, where point sampling has none: read-only as the steps it stands for,
# so that the lines kernel compiles once for both
_NO_STEPS = empty(np.float64, 2)
_NO_CROSSING = np.zeros((0, 0, 2))
_NO_FIRST = empty(np.float64, 2)  # no distances: each ray from its entry
#: Samples taken before the one at a tile's distance (``_lines_kernel``), against the
#: rounding of the distance and of the fixed-point positions (2**-32 voxel a step).
HULL_MARGIN = 1


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _terms_at(codes, terms, px, py, pz, ai, aj, ak):
    """The diffuse factor and specular term at the fixed-point sample (px, py, pz) (in the
    brick's cells; ``ai, aj, ak``: the window's offset), as a sample in its cell takes them."""
    fx = (px & FIXED_MASK) * FIXED_STEP
    fy = (py & FIXED_MASK) * FIXED_STEP
    fz = (pz & FIXED_MASK) * FIXED_STEP
    corner = _corner_terms(codes, terms, (px >> FIXED_BITS) + ai, (py >> FIXED_BITS) + aj,
                           (pz >> FIXED_BITS) + ak)  # fmt: skip
    return _trilinear8(corner, 0, fx, fy, fz), _trilinear8(corner, 8, fx, fy, fz)


@njit(cache=True, nogil=True, inline="always")
def _same_entry(seg, a, b):
    """Whether entries ``a`` and ``b`` of the segment integrals are equal in every channel."""
    return (seg[a, 0] == seg[b, 0] and seg[a, 1] == seg[b, 1] and seg[a, 2] == seg[b, 2]
            and seg[a, 3] == seg[b, 3])  # fmt: skip


@njit(cache=True, nogil=True, inline="always")
def _ends_mean(diff, spec, front_diff, front_spec):
    """A segment's Phong terms, the mean of its two ends' (``diff, spec`` its back's), and the
    back's, which the next segment's front takes."""
    return 0.5 * (front_diff + diff), 0.5 * (front_spec + spec), diff, spec


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _gradient_at(data, gmat, px, py, pz, ai, aj, ak):
    """The world gradient at the fixed-point sample (px, py, pz) (in the brick's cells;
    ``ai, aj, ak``: the window's offset), as a sample in its cell takes it."""
    fx = (px & FIXED_MASK) * FIXED_STEP
    fy = (py & FIXED_MASK) * FIXED_STEP
    fz = (pz & FIXED_MASK) * FIXED_STEP
    i = (px >> FIXED_BITS) + ai
    j = (py >> FIXED_BITS) + aj
    k = (pz >> FIXED_BITS) + ak
    diffs = _cell_differences(data, i, j, k, _octet(data, i, i + 1, j, j + 1, k, k + 1))
    gx, gy, gz = _cell_gradient(diffs, fx, fy, fz)
    return (gmat[0, 0] * gx + gmat[0, 1] * gy + gmat[0, 2] * gz,
            gmat[1, 0] * gx + gmat[1, 1] * gy + gmat[1, 2] * gz,
            gmat[2, 0] * gx + gmat[2, 1] * gy + gmat[2, 2] * gz)  # fmt: skip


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
    return occupancy if occupancy.size == 0 else pool(occupancy, 1 << COARSE_SHIFT)


@njit(cache=True, nogil=True, inline="always")
def _nearest(labels, x, y, z, gnx, gny, gnz, wi, wj, wk):
    """The label of the voxel nearest to global voxel point (x, y, z), clamped to the volume
    (``gn*``), from a window that starts at global voxel (wi, wj, wk)."""
    nz, ny, nx = labels.shape
    i = min(max(int(math.floor(x + 0.5)), 0), gnx - 1) - wi
    j = min(max(int(math.floor(y + 0.5)), 0), gny - 1) - wj
    k = min(max(int(math.floor(z + 0.5)), 0), gnz - 1) - wk
    return int(labels[min(max(k, 0), nz - 1), min(max(j, 0), ny - 1), min(max(i, 0), nx - 1)])


@njit(cache=True, nogil=True, inline="always")
def _label_at(l8, l16, l32, label_kind, x, y, z, gnx, gny, gnz, wi, wj, wk):
    """The label id nearest to voxel point (x, y, z), from the array ``label_kind`` names
    (``voxels.KernelLabels``); called at the depth sample only."""
    if label_kind == 1:
        return _nearest(l8, x, y, z, gnx, gny, gnz, wi, wj, wk)
    if label_kind == 2:
        return _nearest(l16, x, y, z, gnx, gny, gnz, wi, wj, wk)
    return _nearest(l32, x, y, z, gnx, gny, gnz, wi, wj, wk)


@njit(cache=True, nogil=True, fastmath=True)
def _depth_sample_id(l8, l16, l32, label_kind, x, y, z, t, step, id_steps, ox, oy, oz, dx, dy,
                     dz, gshape, window):  # fmt: skip
    """The id at the depth sample, voxel point (x, y, z) at ray parameter ``t``, else at up to
    ``id_steps`` further samples along the ray ``o + t d`` (0: none found, or no labels). A
    call of its own, once a ray, shared by :func:`_brick_kernel` and :func:`_refine_kernel`
    (one compile of the lookups)."""
    gnz, gny, gnx = gshape
    wi, wj, wk = window
    m = 0
    hit_id = 0
    while label_kind != 0 and hit_id == 0 and m <= id_steps:
        if m > 0:
            tm = t + m * step
            x, y, z = ox + tm * dx, oy + tm * dy, oz + tm * dz
        hit_id = _label_at(l8, l16, l32, label_kind, x, y, z, gnx, gny, gnz, wi, wj, wk)
        m += 1
    return hit_id


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _brick_kernel(
    data, window, owned, gshape, l8, l16, l32, label_kind,
    lut, lut_lo, lut_inv, seg, seg_len, origin, direction, view_dir, t_enter, z0, dz, lines,
    step, ray_step, threshold, termination, id_steps, crossing,
    lighting, gmat, light, codes, terms, skip, occupancy, coarse, cells, bricks, block, tile,
    tile_order,
    k0, k1, acc, hit_state, depth, ids, prev, prev_index, normal_wanted, normal,
):  # fmt: skip
    """One brick's samples of the rays of tiles ``tile_order[k0:k1]`` (one thread's chunk,
    see :func:`cast_brick`), carried on from and back into the rays' state.

    A brick owns the cells ``owned`` = ``(i0, j0, k0, i1, j1, k1)`` (global cell indices,
    ``[i0, i1)`` ...); ``data`` and the labels hold the voxels of the window that starts at
    global voxel ``window`` = ``(wi, wj, wk)`` and covers those cells, their far corners and the
    apron the gradient and the label search read (``bricks.BrickGrid``). ``gshape`` is the
    whole volume's ``(nz, ny, nx)``. A ray's samples are the global fixed-point ``lines``
    (``fixed_lines``); the brick takes the run of them whose cell it owns, so every sample of
    a ray is taken by exactly one brick and, the bricks being cast front to back, in the
    order of one pass through the whole volume. The state (``acc``: premultiplied RGB and
    accumulated alpha in float64; ``hit_state``; ``depth`` and ``ids`` at the depth sample;
    the ``normal`` sums) is what a single pass keeps in registers.

    ``data`` holds the voxels as ``voxels.KernelVoxels`` does (``lut_lo``, ``lut_inv`` over its
    values); the labels come from ``l8``, ``l16`` or ``l32`` as ``label_kind`` says (0: none),
    and ``skip`` says which grids to test (0 none, 1 the block grids, 2 also ``cells``): runtime
    flags, the arrays they leave unused 0-size. The grids are the brick's own, indexed from its
    first owned cell; with the cells, ``occupancy`` holds 2 for a block with no empty cell,
    whose samples skip the cell test (``skip_grids``). ``lighting`` (None: flat) and
    ``normal`` (None: no normal buffer) are the two inputs numba specialises on, so that a
    flat frame has no gradient code in its loop; with lighting, ``normal`` is always an array
    (0-size where ``normal_wanted`` is false) and one kernel serves both.

    ``codes`` and ``terms`` (None: flat, or Phong at the samples from the interpolated
    gradient, a variant of its own) light at the voxels: ``codes`` are the window's normal
    codes (``normals.encode_normals``), ``terms`` each code's diffuse factor and specular
    term this frame; a sample's terms are the trilinear interpolation of its cell's
    corners' (read once a cell, as the octet).

    ``crossing`` (0-size: off) asks for depth refinement: at the depth sample, the ray's
    sample number and the opacity accumulated before it go there for
    :func:`_refine_kernel`, which finds the depth and id again after the brick's pass (a
    kernel of its own: compiled only when used).

    Pre-integrated sampling (``seg`` not None: the table's ``segment_integrals``, segments of
    ``seg_len`` voxels of opacity unit) composites each segment between two samples instead
    of each sample: its opacity and color from the two values at its ends, the depth where
    the accumulated opacity crosses the threshold inside it. The value at a segment's front
    is the sample before, kept while the ray goes on (``prev``: its table position,
    integrals and Phong terms, ``PREV_FIELDS``; ``prev_index``: its sample
    number, carried from brick to brick); where that sample was skipped (its grids empty),
    the ray steps back to take it, through the same code as every sample. The grids are then
    those of the segments (``skipping.segment_grids``): a sample in an empty cell ends a
    transparent segment. Lit, a segment takes the mean of its two ends' Phong terms. Each
    pre-integrated ray has its own step (``ray_step``: its path through the box in whole
    segments, ``rays.whole_segments``), ``seg_len`` being the frame's step's; point sampling
    passes a 0-size ``ray_step`` and steps ``step``.
    """
    height, width = t_enter.shape
    wi, wj, wk = window
    lo_i, lo_j, lo_k, hi_i, hi_j, hi_k = owned
    nlut = lut.shape[0]
    if lighting is None:
        lit = False
        ka = kd = ks = shininess = 0.0
        shininess_int = -1
    else:
        lit = True
        ka, kd, ks, shininess, shininess_int = lighting
    want_normal = normal is not None and normal_wanted
    # numba specialises on it: each variant holds the code of one lighting only (a literal
    # here, so that numba prunes the other's branches; codes come only with lighting)
    if codes is None:
        at_voxels = False
    else:
        at_voxels = True  # Phong at the voxels (``normals``)
    need_gradient = (lit and not at_voxels) or want_normal
    inv_step = 1.0 / step
    refine = crossing.shape[0] > 0
    if seg is None:  # numba specialises on it: no pre-integration code in point sampling
        preint = False
    else:
        preint = True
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
    # Pre-integration: table positions u at or below seg_flat_below (at or above
    # seg_flat_above) interpolate entries whose integrals are all those of the table's first
    # (last) entry: a segment with both ends there is transparent, and its back end's
    # integrals are its front's, before any table read.
    seg_flat_below = -1.0
    seg_flat_above = np.inf
    if preint:
        e = 0
        while e + 1 < nlut and _same_entry(seg, e + 1, 0):
            e += 1
        seg_flat_below = float(e)
        e = nlut - 1
        while e - 1 >= 0 and _same_entry(seg, e - 1, nlut - 1):
            e -= 1
        if e <= nlut - 2:
            seg_flat_above = float(e)
    block_shift = 0
    while (1 << block_shift) < block:
        block_shift += 1
    # The brick's grids start at its first owned cell (a whole number of coarse boxes).
    # The loop runs in the brick's own cells (global cell - lo), so the grid tests need no
    # offset (with offsets, point sampling took 10% longer); the window's voxels are ``a*``
    # further on. A box's exit and the labels are found in global cells, off the hot path.
    ai = lo_i - wi
    aj = lo_j - wj
    ak = lo_k - wk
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
                acc_a = acc[row, col, 3]
                if acc_a >= termination:
                    continue  # the ray ended in a brick before
                px0 = lines[row, col, 0]
                py0 = lines[row, col, 1]
                pz0 = lines[row, col, 2]
                dpx = lines[row, col, 3]
                dpy = lines[row, col, 4]
                dpz = lines[row, col, 5]
                # The run of samples whose cell this brick owns, from the first that may be
                # occupied (``fixed_lines``): [s, s_end).
                s, s_end = _owned_span(lines, row, col, owned, gshape)
                if s >= s_end:
                    continue
                px0 -= lo_i << FIXED_BITS  # in the brick's own cells (whole ones: exact)
                py0 -= lo_j << FIXED_BITS
                pz0 -= lo_k << FIXED_BITS
                acc_r = acc[row, col, 0]
                acc_g = acc[row, col, 1]
                acc_b = acc[row, col, 2]
                hit = hit_state[row, col] != 0
                t0 = t_enter[row, col]
                ox = origin[row, col, 0]
                oy = origin[row, col, 1]
                oz = origin[row, col, 2]
                dx = direction[row, col, 0]
                dy = direction[row, col, 1]
                dzv = direction[row, col, 2]
                # The ray's step: pre-integrated rays have their own (whole segments from
                # the entry to the exit, ``ray_step``), point sampling the frame's.
                rstep = step
                if preint:
                    rstep = ray_step[row, col]
                inv_rstep = 1.0 / rstep
                seg_len_r = seg_len * (rstep * inv_step)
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
                # Samples per fixed-point unit along each axis, for the jump out of an
                # empty brick (``_brick_steps``).
                rdx = 1.0 / dpx if dpx != 0 else 0.0
                rdy = 1.0 / dpy if dpy != 0 else 0.0
                rdz = 1.0 / dpz if dpz != 0 else 0.0
                oi_ = -(1 << 40)  # a cell of the occupied block an earlier sample was in
                full = False  # whether every cell of that block is occupied
                oj_ = -(1 << 40)
                ok_ = -(1 << 40)
                li_ = -(1 << 40)  # the cell whose corners a000..a111 hold
                lj_ = -(1 << 40)
                lk_ = -(1 << 40)
                a000 = a001 = a010 = a011 = a100 = a101 = a110 = a111 = 0.0
                gi_ = -(1 << 40)  # the cell whose corner differences ``diffs`` holds
                gj_ = -(1 << 40)
                gk_ = -(1 << 40)
                diffs = _NO_DIFFERENCES
                ti_ = -(1 << 40)  # the cell whose corners' Phong terms ``corner`` holds
                tj_ = -(1 << 40)
                tk_ = -(1 << 40)
                corner = _NO_TERMS
                # Pre-integration: the sample before (its table position, integrals and
                # number), carried from the bricks before.
                pu = pt = pkr = pkg = pkb = 0.0
                pdf = -1.0  # the sample before's Phong terms (< 0: not taken)
                psp = 0.0
                pidx = -2
                if preint:
                    pu = prev[row, col, 0]
                    pt = prev[row, col, 1]
                    pkr = prev[row, col, 2]
                    pkg = prev[row, col, 3]
                    pkb = prev[row, col, 4]
                    pdf = prev[row, col, 5]
                    psp = prev[row, col, 6]
                    pidx = prev_index[row, col]
                back = False  # stepping back to take the value of a skipped sample
                front_read = False
                sigma = 0.0
                px = px0 + s * dpx  # sample s's position, stepped along with s
                py = py0 + s * dpy
                pz = pz0 + s * dpz
                while s < s_end:
                    # The cell the trilinear sample reads (computed once: the skip tests
                    # and the sampling share it), in the brick's cells. Not negative (so
                    # numba's indexing leaves out its wraparound), except for the front of a
                    # segment taken from the brick before (``back``), which reads its own.
                    ci = max(px >> FIXED_BITS, 0)
                    cj = max(py >> FIXED_BITS, 0)
                    ck = max(pz >> FIXED_BITS, 0)
                    if back:
                        back = False  # the front of a segment: no test, no step back
                        front_read = True
                        li_ = -(1 << 40)
                    else:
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
                                box_shift = block_shift + COARSE_SHIFT
                                if coarse[qk, qj, qi] != 0:
                                    size = block
                                    box_shift = block_shift
                                    occupied = occupancy[bk, bj, bi]
                                    if occupied != 0:
                                        in_block = True
                                        oi_ = ci
                                        oj_ = cj
                                        ok_ = ck
                                        full = occupied == 2  # no empty cell in it
                                if not in_block:
                                    # Jump to the first regular sample past this empty box
                                    # (its global index: the same arithmetic in every brick).
                                    t_out = _box_exit(
                                        ox, oy, oz, dx, dy, dzv, idx, idy, idz,
                                        (ci + lo_i) >> box_shift, (cj + lo_j) >> box_shift,
                                        (ck + lo_k) >> box_shift, size,
                                    )  # fmt: skip
                                    if t_out == np.inf:
                                        break
                                    s_next = int(math.ceil((t_out - t0) * inv_rstep))
                                    s = s_next if s_next > s else s + 1
                                    px = px0 + s * dpx
                                    py = py0 + s * dpy
                                    pz = pz0 + s * dpz
                                    continue
                            if skip == 2 and not full and cells[ck, cj, ci] == 0:  # an empty cell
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
                        if preint and s > 0 and pidx != s - 1:
                            # The front of this sample's segment was skipped: take it first
                            # (through the same code as every sample).
                            back = True
                            s -= 1
                            px -= dpx
                            py -= dpy
                            pz -= dpz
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
                        di = ci + ai  # the cell in the window's own indices
                        dj = cj + aj
                        dk = ck + ak
                        if front_read:  # its own cell, and none the next sample may reuse
                            front_read = False
                            li_ = -(1 << 40)
                            di = (px >> FIXED_BITS) + ai
                            dj = (py >> FIXED_BITS) + aj
                            dk = (pz >> FIXED_BITS) + ak
                        a000, a001, a010, a011, a100, a101, a110, a111 = _octet(
                            data, di, di + 1, dj, dj + 1, dk, dk + 1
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
                    if preint:
                        slope = dt = dkr = dkg = dkb = 0.0
                        if pidx == s - 1 and (
                            (u <= seg_flat_below and pu <= seg_flat_below)
                            or (u >= seg_flat_above and pu >= seg_flat_above)
                        ):
                            # Both ends where the integrals do not change: a transparent
                            # segment, the front's integrals the back's (no table read).
                            pu = u
                            pidx = s
                        else:
                            # The segment from the sample before to this one (Engel, Kraus
                            # and Ertl 2001): the integrals at both ends of the value's path.
                            li = max(min(int(u), nlut - 2), 0)
                            f = u - li
                            tu = seg[li, 0] + f * (seg[li + 1, 0] - seg[li, 0])
                            kr = seg[li, 1] + f * (seg[li + 1, 1] - seg[li, 1])
                            kg = seg[li, 2] + f * (seg[li + 1, 2] - seg[li, 2])
                            kb = seg[li, 3] + f * (seg[li + 1, 3] - seg[li, 3])
                            du = u - pu
                            dt = tu - pt
                            dkr = kr - pkr
                            dkg = kg - pkg
                            dkb = kb - pkb
                            front = pidx == s - 1
                            pu = u
                            pt = tu
                            pkr = kr
                            pkg = kg
                            pkb = kb
                            pidx = s
                            if front:
                                if abs(du) < SEGMENT_FLAT:
                                    # No change of value to speak of: the entry's own slopes
                                    # (the quotient of two near-equal differences would lose
                                    # digits).
                                    dt = seg[li + 1, 0] - seg[li, 0]
                                    dkr = seg[li + 1, 1] - seg[li, 1]
                                    dkg = seg[li + 1, 2] - seg[li, 2]
                                    dkb = seg[li + 1, 3] - seg[li, 3]
                                    slope = dt
                                else:
                                    slope = dt / du
                        if not slope > 0.0:  # no front yet, or a transparent segment
                            pdf = -1.0
                            s += 1
                            px += dpx
                            py += dpy
                            pz += dpz
                            continue
                        sigma = seg_len_r * slope
                        # 1 - exp, not -expm1: 0.95-0.96x the frame (step 1, flat), and
                        # in float64 the two differ far below the float32 picture
                        a = 1.0 - math.exp(-sigma)
                        inv_dt = 1.0 / dt
                        cr = dkr * inv_dt
                        cg = dkg * inv_dt
                        cb = dkb * inv_dt
                    else:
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
                    acc_a0 = acc_a
                    w = (1.0 - acc_a) * a
                    wx = wy = wz = 0.0
                    if need_gradient and ((lit and not at_voxels) or not hit):
                        # The gradient only where the sample is visible.
                        if (ci ^ gi_) | (cj ^ gj_) | (ck ^ gk_) != 0:
                            gi_ = ci
                            gj_ = cj
                            gk_ = ck
                            diffs = _cell_differences(
                                data, ci + ai, cj + aj, ck + ak,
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
                    if at_voxels:
                        if (ci ^ ti_) | (cj ^ tj_) | (ck ^ tk_) != 0:
                            ti_ = ci
                            tj_ = cj
                            tk_ = ck
                            corner = _corner_terms(codes, terms, ci + ai, cj + aj, ck + ak)
                        diff = _trilinear8(corner, 0, fx, fy, fz)
                        spec = _trilinear8(corner, 8, fx, fy, fz)
                        if preint:
                            # The segment's terms: the mean of its two ends' (the trapezoid
                            # rule; the back end's alone shifts the shading half a step).
                            # The front's are the sample before's, taken here where that
                            # sample was transparent or skipped.
                            if pdf < 0.0:
                                pdf, psp = _terms_at(codes, terms, px - dpx, py - dpy, pz - dpz,
                                                     ai, aj, ak)  # fmt: skip
                            diff, spec, pdf, psp = _ends_mean(diff, spec, pdf, psp)
                        cr = cr * diff + spec
                        cg = cg * diff + spec
                        cb = cb * diff + spec
                    elif lit:
                        diff, spec = phong_terms(wx, wy, wz, light, hx, hy, hz, ka, kd, ks,
                                                 shininess, shininess_int)  # fmt: skip
                        if preint:  # the same, the front's terms from its own gradient
                            if pdf < 0.0:
                                fwx, fwy, fwz = _gradient_at(data, gmat, px - dpx, py - dpy,
                                                             pz - dpz, ai, aj, ak)  # fmt: skip
                                pdf, psp = phong_terms(fwx, fwy, fwz, light, hx, hy, hz, ka, kd,
                                                       ks, shininess, shininess_int)  # fmt: skip
                            diff, spec, pdf, psp = _ends_mean(diff, spec, pdf, psp)
                        cr = cr * diff + spec
                        cg = cg * diff + spec
                        cb = cb * diff + spec
                    acc_r += w * cr
                    acc_g += w * cg
                    acc_b += w * cb
                    acc_a += w
                    if not hit and acc_a >= threshold:
                        hit = True
                        lx, ly, lz = (ci + lo_i) + fx, (cj + lo_j) + fy, (ck + lo_k) + fz
                        back_x = 0.0  # how far before the sample, in steps, it crossed (< 0: after)
                        if preint:
                            # Where inside the segment the opacity crossed the threshold,
                            # its extinction taken as even along it.
                            rest = 1.0 - threshold
                            if rest > 0.0:
                                x = math.log((1.0 - acc_a0) / rest) / sigma
                                back_x = 1.0 - min(x, 1.0)
                        elif refine:
                            # Point sampling, refined: the sample and the opacity before it,
                            # for the pass after this brick (``_refine_kernel``), which takes
                            # the depth and the id.
                            crossing[row, col, 0] = s
                            crossing[row, col, 1] = acc_a0
                        if preint or not refine:
                            t = t0 + (s - back_x) * rstep
                            lx -= back_x * dpx * FIXED_STEP
                            ly -= back_x * dpy * FIXED_STEP
                            lz -= back_x * dpz * FIXED_STEP
                            depth[row, col] = min(max(z0[row, col] + t * dz[row, col], 0.0), 1.0)
                            ids[row, col] = _depth_sample_id(
                                l8, l16, l32, label_kind, lx, ly, lz, t, rstep, id_steps, ox,
                                oy, oz, dx, dy, dzv, gshape, window,
                            )  # fmt: skip
                    if acc_a >= termination:
                        break
                    s += 1
                    px += dpx
                    py += dpy
                    pz += dpz
                acc[row, col, 0] = acc_r
                acc[row, col, 1] = acc_g
                acc[row, col, 2] = acc_b
                acc[row, col, 3] = acc_a
                hit_state[row, col] = 1 if hit else 0
                if preint:
                    prev[row, col, 0] = pu
                    prev[row, col, 1] = pt
                    prev[row, col, 2] = pkr
                    prev[row, col, 3] = pkg
                    prev[row, col, 4] = pkb
                    prev[row, col, 5] = pdf
                    prev[row, col, 6] = psp
                    prev_index[row, col] = pidx


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _refine_kernel(
    data, window, gshape, l8, l16, l32, label_kind, lut, lut_lo, lut_inv, origin, direction,
    t_enter, z0, dz, lines, step, threshold, id_steps, per_voxel, tile, tile_order, k0, k1,
    crossing, depth, ids,
):  # fmt: skip
    """Depth refinement of the rays of tiles ``tile_order[k0:k1]`` that took their depth
    sample in the brick just cast (``crossing[row, col, 0]``: its number, -1 for none; ``1``:
    the opacity before it): the depth and the id from :func:`_refined_crossing`, the id
    looked up there and at up to ``id_steps`` further samples as the brick kernel does; the
    ray's entry is then -1. ``data`` and the labels are the brick's window (``window``: its
    first global voxel), which holds the fine samples' voxels (the apron)."""
    height, width = t_enter.shape
    wi, wj, wk = window
    tiles_x = (width + tile - 1) // tile
    for k in range(k0, k1):
        tid = tile_order[k]
        row0 = (tid // tiles_x) * tile
        col0 = (tid % tiles_x) * tile
        for row in range(row0, min(row0 + tile, height)):
            for col in range(col0, min(col0 + tile, width)):
                if crossing[row, col, 0] < 0.0:
                    continue
                s = int(crossing[row, col, 0])
                acc0 = crossing[row, col, 1]
                crossing[row, col, 0] = -1.0
                dpx = lines[row, col, 3] * FIXED_STEP
                dpy = lines[row, col, 4] * FIXED_STEP
                dpz = lines[row, col, 5] * FIXED_STEP
                # The sample's global voxel point, as the brick kernel had it (exact).
                lx = (lines[row, col, 0] + s * lines[row, col, 3]) * FIXED_STEP
                ly = (lines[row, col, 1] + s * lines[row, col, 4]) * FIXED_STEP
                lz = (lines[row, col, 2] + s * lines[row, col, 5]) * FIXED_STEP
                ahead = _refined_crossing(data, lut, lut_lo, lut_inv, lx - wi, ly - wj, lz - wk,
                                          dpx, dpy, dpz, acc0, threshold, per_voxel,
                                          1 if s > 0 else 0)  # fmt: skip
                t = t_enter[row, col] + (s + ahead) * step
                lx += ahead * dpx
                ly += ahead * dpy
                lz += ahead * dpz
                depth[row, col] = min(max(z0[row, col] + t * dz[row, col], 0.0), 1.0)
                ids[row, col] = _depth_sample_id(
                    l8, l16, l32, label_kind, lx, ly, lz, t, step, id_steps,
                    origin[row, col, 0], origin[row, col, 1], origin[row, col, 2],
                    direction[row, col, 0], direction[row, col, 1], direction[row, col, 2],
                    gshape, window,
                )  # fmt: skip


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _opacity_at(data, lut, lut_lo, lut_inv, x, y, z):
    """The table opacity (a step's) of the trilinear value at window point (x, y, z), clamped
    inside the window (``int`` for the floor: the clamps and the fractions agree)."""
    nz, ny, nx = data.shape
    nlut = lut.shape[0]
    i = min(max(int(x), 0), nx - 2)
    j = min(max(int(y), 0), ny - 2)
    k = min(max(int(z), 0), nz - 2)
    v = cell_value(data, i, j, k, min(max(x - i, 0.0), 1.0), min(max(y - j, 0.0), 1.0),
                   min(max(z - k, 0.0), 1.0))  # fmt: skip
    u = min(max((v - lut_lo) * lut_inv, 0.0), nlut - 1.0)
    li = max(min(int(u), nlut - 2), 0)
    f = u - li
    return lut[li, 3] * (1.0 - f) + lut[li + 1, 3] * f


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _fine_round(data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, need, ext, base, per, count):
    """One round of :func:`_fine_crossing`: ``count`` samples, ``per`` a step, from ``base``
    steps past the point on, with ``ext`` summed before them. The number of the first whose
    length reaches ``need`` (-1: none), where its length starts and the extinction summed
    there, its middle (``ahead``), and the start and sum of the length before it.

    The samples' transparencies are multiplied, not their logarithms summed: reaching
    ``need`` is the product falling to ``exp(-(need - ext) per)``, so a round takes one
    exponential and two logarithms, not one a sample."""
    target = math.exp(-(need - ext) * per)
    product = 1.0  # of the transparencies 1 - a before sample m
    last = 1.0  # the product before the sample before
    ahead = base
    last_start = base
    for m in range(count):
        start = base + m / per  # this sample's length starts here, in steps
        ahead = start + 0.5 / per
        a = _opacity_at(data, lut, lut_lo, lut_inv, x + ahead * vx, y + ahead * vy,
                        z + ahead * vz)  # fmt: skip
        clear = 1.0 - min(max(a, 0.0), 1.0)
        if product * clear <= target:
            return (m, start, ext - math.log(product) / per, ahead, last_start,
                    ext - math.log(last) / per)  # fmt: skip
        last, last_start = product, start
        product *= clear
    return -1, base, ext, ahead, last_start, ext


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _fine_crossing(data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, need, first, steps, n,
                   finest):  # fmt: skip
    """The first fine sample from ``first`` steps past window point ``(x, y, z)`` (step
    ``(vx, vy, vz)``) on, over ``steps`` steps, at which the extinction summed from there
    reaches ``need``: how far past the point, in steps, and whether one does.

    The samples are taken ``n`` a step, and the length of the one that reaches it again in
    :data:`REFINE_SPLIT` samples, and so on down to ``finest`` a step. A fine sample of
    ``1/N`` of a step and table opacity ``a`` has extinction ``-log(1 - a) / N`` (its opacity
    ``1 - (1 - a) ** (1 / N)``, the table's opacity correction); one of opacity 1 reaches it
    at once. A sample sees its value at its middle only, so a surface in the back half of a
    length is seen in the next one: where the first of the finer samples already reaches it,
    the round is taken again from the length before."""
    m, start, ext, ahead, last_start, last_ext = _fine_round(
        data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, need, 0.0, first, n, n * steps
    )
    if m < 0:
        return 0.0, False
    per = n
    while per < finest:
        before = m > 0  # a length before the one found, at this round
        per *= REFINE_SPLIT
        m, start2, ext2, ahead2, ls2, le2 = _fine_round(
            data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, need, ext, start, per, REFINE_SPLIT
        )
        if m == 0 and before:  # reached at once: it may lie in the length before
            m, start2, ext2, ahead2, ls2, le2 = _fine_round(
                data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, need, last_ext, last_start,
                per, 2 * REFINE_SPLIT,
            )  # fmt: skip
        if m < 0:
            return ahead2, True  # short of it by rounding: the last sample
        start, ext, ahead, last_start, last_ext = start2, ext2, ahead2, ls2, le2
    return ahead, True


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _refined_crossing(data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, acc0, threshold,
                      per_voxel, back):  # fmt: skip
    """Where the accumulated opacity crosses ``threshold`` near the sample at window point
    ``(x, y, z)``, whose step is ``(vx, vy, vz)`` voxels and before which ``acc0`` had
    accumulated, taken again in samples ``per_voxel`` a voxel apart: how far past the sample,
    in steps, the first fine sample that reaches it lies, in (-3/2, 3/2) (0 where none does).

    A sample's opacity (its table opacity, corrected to a step) stands for the step around
    it, the midpoint rule of the volume rendering integral, so the opacity crossed the
    threshold inside this sample's step as the coarse samples see it. The fine samples go
    through that step, the one after (for a crossing the coarse samples placed a step early)
    and the one before (``back``: 1 where there is a sample before; one placed a step late),
    with the sample before taken out again (its step's extinction added back to what is
    needed, 0 where it was skipped: the coarse samples' error there is the largest). Each
    fine sample stands for its own length, the midpoint rule at the fine step: the crossing
    a cast at the fine step finds there (:func:`_fine_crossing`). They are taken in rounds:
    :data:`REFINE_COARSE` a voxel, then :data:`REFINE_SPLIT` times finer through the length of
    the one that reaches the threshold, down to ``per_voxel`` a voxel: about 10-20 samples
    in all. Once per ray at most, from :func:`_refine_kernel`."""
    rest = 1.0 - threshold
    if rest <= 0.0 or acc0 >= threshold:
        return 0.0
    length = math.sqrt(vx * vx + vy * vy + vz * vz)
    n = min(max(int(math.ceil(length * REFINE_COARSE - 1e-3)), 1), REFINE_MAX)  # a step's, round 1
    finest = n * max(per_voxel // REFINE_COARSE, 1)
    # The extinction (in steps) from the start of the first step taken again to the crossing.
    need = math.log((1.0 - acc0) / rest)
    if back > 0:
        a = _opacity_at(data, lut, lut_lo, lut_inv, x - vx, y - vy, z - vz)
        if 0.0 < a < 1.0:
            need -= math.log1p(-a)
    ahead, found = _fine_crossing(data, lut, lut_lo, lut_inv, x, y, z, vx, vy, vz, need,
                                  -0.5 - back, 2 + back, n, finest)  # fmt: skip
    return ahead if found else 0.0


@njit(cache=True, nogil=True, inline="always")
def _first_at_or_past(p0, dp, bound, s0, s1):
    """The first ``s`` in ``[s0, s1]`` with ``p0 + s dp >= bound`` (``dp > 0``; ``s1`` when
    none): a float estimate, then exact integer steps to it (an integer division costs about
    as much as all of this)."""
    s = int(math.ceil((bound - p0) / float(dp)))
    s = min(max(s, s0), s1)
    while s > s0 and p0 + (s - 1) * dp >= bound:
        s -= 1
    while s < s1 and p0 + s * dp < bound:
        s += 1
    return s


@njit(cache=True, nogil=True, inline="always")
def _owned_run(p0, dp, lo, hi, s0, s1):
    """``[s0, s1)`` narrowed to the samples ``s`` whose cell ``(p0 + s dp) >> FIXED_BITS`` lies
    in ``[lo, hi)``: exact (the positions are integers below 2**48, their products with a
    sample count below 2**62)."""
    if s0 >= s1:
        return s0, s0
    low = lo << FIXED_BITS
    high = hi << FIXED_BITS
    if dp > 0:
        return _first_at_or_past(p0, dp, low, s0, s1), _first_at_or_past(p0, dp, high, s0, s1)
    if dp < 0:  # the same along the reversed axis: -p grows
        return (_first_at_or_past(-p0, -dp, 1 - high, s0, s1),
                _first_at_or_past(-p0, -dp, 1 - low, s0, s1))  # fmt: skip
    if low <= p0 < high:
        return s0, s1
    return s0, s0


@njit(cache=True, nogil=True)
def _owned_span(lines, row, col, owned, gshape):
    """The ray at ``row, col``'s samples ``[s0, s1)`` this brick takes: from the first that
    may lie in an occupied block (``fixed_lines``), the run whose cells the brick owns
    (:func:`_owned_run` along each axis in turn). A call of its own, once a ray and brick,
    that keeps the brick kernel's code (and its compile) small. A brick that owns every cell
    of the volume ``gshape`` (one in memory) owns every sample: tested here, not in the kernel
    (a branch there changed the lit loop's code, 10-35% slower)."""
    s0 = lines[row, col, 7]
    s1 = lines[row, col, 6]
    gnz, gny, gnx = gshape
    if owned[0] == 0 and owned[1] == 0 and owned[2] == 0:
        if owned[3] == gnx - 1 and owned[4] == gny - 1 and owned[5] == gnz - 1:
            return s0, s1
    for a in range(3):
        s0, s1 = _owned_run(lines[row, col, a], lines[row, col, 3 + a], owned[a], owned[3 + a],
                            s0, s1)  # fmt: skip
    return s0, s1


@njit(cache=True, nogil=True)
def _lines_kernel(origin, direction, t_enter, t_exit, step, ray_step, lims, t_first, shift,
                  lines, r0, r1):  # fmt: skip
    """Each ray's samples in fixed point (FIXED_BITS fractional bits) for rows r0..r1-1:
    ``lines[row, col]`` = (px0, py0, pz0, dpx, dpy, dpz, n_steps, s_first); sample s is at
    p0 + s dp exactly, its cell a shift away. ``s_first`` is the first sample that may lie in
    an occupied block: ``HULL_MARGIN`` before the one at the ray's tile's distance in
    ``t_first`` (``hull.first_distances``, tiles of ``2**shift`` pixels; 0-size: 0), or
    ``n_steps`` (none) where the tile's rays meet no occupied block. The end points are made
    to lie inside [0, n - 1) per axis (they do up to rounding), so no sample needs a clamp: 9
    integer instructions from s to the cell instead of ~22. ``ray_step`` (0-size: ``step``
    for every ray) holds each ray's step where its path is whole segments
    (``rays.whole_segments``): its last sample at the exit (``RaySetup.sample_counts``)."""
    height, width = t_enter.shape
    whole = ray_step.shape[0] > 0
    for row in range(r0, r1):
        for col in range(width):
            t0 = t_enter[row, col]
            t1 = t_exit[row, col]
            if whole:
                step = ray_step[row, col]
                n_steps = int(np.rint((t1 - t0) / step)) + 1 if t1 >= t0 else 0
            else:
                n_steps = int(math.floor((t1 - t0) / step)) + 1 if t1 >= t0 else 0
            for a in range(3):
                p0, dp = _fixed_line(origin[row, col, a] + t0 * direction[row, col, a],
                                     step * direction[row, col, a], n_steps, lims[a])  # fmt: skip
                lines[row, col, a] = p0
                lines[row, col, 3 + a] = dp
            lines[row, col, 6] = n_steps
            first = 0
            if t_first.shape[0] > 0:
                t_lo = t_first[row >> shift, col >> shift]
                if t_lo == np.inf:
                    first = n_steps
                else:
                    s = math.floor((t_lo - t0) / step) - HULL_MARGIN
                    first = int(min(max(s, 0.0), float(n_steps)))
            lines[row, col, 7] = first


@njit(cache=True, nogil=True, fastmath=True)  # as the pass whose normals it finishes
def _finish_kernel(acc, hit_state, view_dir, color, normal_wanted, normal, r0, r1):
    """The buffers of rows r0..r1-1 from the rays' state: color clamped to [0, 1] as float32,
    the normal sums made unit (``-view direction`` where they vanish, zeros on background)."""
    height, width = hit_state.shape
    for row in range(r0, r1):
        for col in range(width):
            color[row, col, 0] = min(acc[row, col, 0], 1.0)
            color[row, col, 1] = min(acc[row, col, 1], 1.0)
            color[row, col, 2] = min(acc[row, col, 2], 1.0)
            color[row, col, 3] = min(acc[row, col, 3], 1.0)
            if normal_wanted:
                nsx = float(normal[row, col, 0])
                nsy = float(normal[row, col, 1])
                nsz = float(normal[row, col, 2])
                nl = math.sqrt(nsx * nsx + nsy * nsy + nsz * nsz)
                if hit_state[row, col] == 0:  # background: zeros
                    normal[row, col, 0] = normal[row, col, 1] = normal[row, col, 2] = 0.0
                elif nl > 1e-12:
                    normal[row, col, 0] = nsx / nl
                    normal[row, col, 1] = nsy / nl
                    normal[row, col, 2] = nsz / nl
                else:  # no gradient up to the depth sample: face the viewer
                    normal[row, col, 0] = -view_dir[row, col, 0]
                    normal[row, col, 1] = -view_dir[row, col, 1]
                    normal[row, col, 2] = -view_dir[row, col, 2]


TILE = 8
PIECE_TILES = 32  # the fewest tiles a piece of a brick's cast (``cast_brick``) holds


def tile_order(height: int, width: int, tile: int = TILE, threads: int | None = None):
    """The order the kernel takes its tiles in: thread ``t`` of ``T`` (each takes one
    contiguous chunk of it, ``raycast_numba``) gets tile rows ``t, t + T, t + 2T, ...``, each
    left to right.

    Interleaved rows balance the threads whatever the image holds. Within a chunk, each tile
    is next to the one before, so its rays find the cache lines of the volume that the last
    tile's rays loaded: 13-18% faster than shuffled tiles (benchmarks/LOG.md).
    """
    threads = pool_threads() if threads is None else int(threads)
    rows, cols = -(-height // tile), -(-width // tile)
    ids = np.arange(rows * cols, dtype=np.int64).reshape(rows, cols)
    return np.concatenate([ids[t::threads].ravel() for t in range(max(threads, 1))])


def refine_samples(raycast_params: RaycastParams) -> int:
    """The kernel's ``refine``: fine samples a voxel for the depth sample (0: none; point
    sampling only, ``RaycastParams.refine_depth``)."""
    on = raycast_params.refine_depth and not raycast_params.preintegrate
    return REFINE_PER_VOXEL if on else 0


def id_search_steps(raycast_params: RaycastParams) -> int:
    """How many further samples may be looked at for a label (RaycastParams.id_search)."""
    return int(math.ceil(raycast_params.id_search / raycast_params.sample_distance - 1e-9))


@dataclass(eq=False)
class RayState:
    """What the rays of one frame carry from brick to brick (:func:`cast_brick`): the
    premultiplied RGB and accumulated alpha (float64, as a single pass keeps them), whether
    the opacity threshold was reached, the depth and structure id taken there, and the
    normal sums (:class:`RayBuffers.normal` before :func:`finish`)."""

    acc: np.ndarray  # (H, W, 4) float64
    hit: np.ndarray  # (H, W) uint8
    depth: np.ndarray  # (H, W) float32, 1.0 until the threshold is reached
    ids: np.ndarray  # (H, W) int32
    normal: np.ndarray | None  # (H, W, 3) float32 sums, or None
    # Pre-integration: the last sample taken (its table position and integrals, its number;
    # -2: none yet); 0-size when sampling point by point.
    prev: np.ndarray = field(default_factory=lambda: _NO_PREV)
    prev_index: np.ndarray = field(default_factory=lambda: _NO_PREV_INDEX)
    # Depth refinement: the depth sample's number and the opacity before it, for the pass
    # after each brick (-1: none to refine); 0-size until a frame refines (``cast_brick``).
    crossing: np.ndarray = field(default_factory=lambda: _NO_CROSSING)

    @classmethod
    def empty(cls, height: int, width: int, normals: bool, segments: bool = False) -> RayState:
        prev, prev_index = _NO_PREV, _NO_PREV_INDEX
        if segments:
            prev = np.zeros((height, width, PREV_FIELDS))
            prev[..., 5] = -1.0  # no Phong terms taken
            prev_index = np.full((height, width), -2, np.int64)
        return cls(
            acc=np.zeros((height, width, 4)), hit=np.zeros((height, width), np.uint8),
            depth=np.ones((height, width), np.float32), ids=np.zeros((height, width), np.int32),
            normal=np.zeros((height, width, 3), np.float32) if normals else None,
            prev=prev, prev_index=prev_index,
        )  # fmt: skip


def _ray_steps(rays: RaySetup) -> np.ndarray:
    """The kernels' ``ray_step``: each ray's step (whole segments), or 0-size."""
    return _NO_STEPS if rays.ray_step is None else fixed(rays.ray_step, np.float64)


def fixed_lines(
    rays: RaySetup, shape: tuple[int, int, int], t_first: np.ndarray | None = None
) -> np.ndarray:
    """(H, W, 8) int64: each ray's samples in fixed point for a volume of ``shape`` (z, y, x)
    and the first that may be occupied (``_lines_kernel``; ``t_first``:
    ``hull.first_distances``, None: every ray from its first sample); the same for every
    brick of the frame."""
    nz, ny, nx = shape
    lims = np.array([((n - 1) << FIXED_BITS) - 1 for n in (nx, ny, nz)], dtype=np.int64)
    height, width = rays.t_enter.shape
    lines = np.empty((height, width, 8), dtype=np.int64)
    f64 = np.float64
    first = _NO_FIRST if t_first is None else fixed(t_first, f64)
    args = (fixed(rays.origin, f64), fixed(rays.direction, f64), fixed(rays.t_enter, f64),
            fixed(rays.t_exit, f64), float(rays.step_mm), _ray_steps(rays), lims, first,
            HULL_SHIFT, lines)  # fmt: skip
    split(height, lambda r0, r1: _lines_kernel(*args, r0, r1))
    return lines


def lighting_terms(lighting: LightingParams):
    """The kernel's lighting argument: None (flat) or its Phong terms."""
    if not lighting.enabled:
        return None
    return (
        float(lighting.ambient), float(lighting.diffuse), float(lighting.specular),
        float(lighting.shininess), int(whole_exponent(lighting.shininess)),
    )  # fmt: skip


def skip_grids(occupancy, cells=None, bricks=None, full=None, block=BLOCK) -> tuple[int, tuple]:
    """The kernel's ``skip`` flag and its four grids (0-size stand-ins where absent):
    ``occupancy`` (a block grid, ``skipping.classify_blocks``), ``cells`` with it, ``bricks``
    and ``full`` (None: made from ``cells``: ``skipping.brick_occupancy``,
    ``skipping.full_blocks`` by ``block``). With cells, the kernel's block grid holds 2 for
    an occupied block whose every cell is occupied: its samples take no cell test."""
    skip = 0 if occupancy is None else (1 if cells is None else 2)
    grids = (_NO_GRID, _NO_GRID, _NO_GRID, _NO_GRID)
    if skip:
        occupancy = (np.asarray(occupancy) != 0).astype(np.uint8)
        if cells is not None:
            full = full_blocks(cells, block) if full is None else full
            occupancy += occupancy & (np.asarray(full) != 0)
            bricks = fixed(brick_occupancy(cells) if bricks is None else bricks, np.uint8)
            cells = fixed(cells, np.uint8)
        occupancy = fixed(occupancy, np.uint8)
        grids = (occupancy, fixed(coarse_occupancy(occupancy), np.uint8),
                 _NO_GRID if cells is None else cells,
                 _NO_GRID if cells is None else bricks)  # fmt: skip
    return skip, grids


@dataclass(frozen=True, eq=False)
class FrameRays:
    """The frame-wide inputs of every brick's pass: the rays as the kernel reads them."""

    rays: RaySetup
    lines: np.ndarray
    lut: np.ndarray
    lut_lo: float
    lut_inv: float
    raycast_params: RaycastParams
    lighting: tuple | None
    order: np.ndarray  # every tile, in the threads' order (``tile_order``)
    # Pre-integration's integrals (LookupTable.segments); None when sampling point by point.
    segments: np.ndarray | None = None
    segment_length: float = 1.0
    # Phong at the voxels: every normal code's terms this frame (``normals.phong_table``);
    # None when lighting at the samples (or flat).
    terms: np.ndarray | None = None

    @classmethod
    def make(cls, rays, lut, table, shape, raycast_params, lighting, t_first=None) -> FrameRays:
        """``table``: ``(lut_lo, lut_inv)`` over the kernel values (``KernelVoxels.table``);
        ``t_first``: ``hull.first_distances`` of the frame's block grid, or None."""
        height, width = rays.t_enter.shape
        f64 = np.float64
        rays = RaySetup(
            origin=fixed(rays.origin, f64), direction=fixed(rays.direction, f64),
            view_dir=fixed(rays.view_dir, f64), t_enter=fixed(rays.t_enter, f64),
            t_exit=fixed(rays.t_exit, f64), z0=fixed(rays.z0, f64), dz=fixed(rays.dz, f64),
            step_mm=float(rays.step_mm), gradient_to_world=fixed(rays.gradient_to_world, f64),
            light=fixed(rays.light, f64),
            ray_step=None if rays.ray_step is None else fixed(rays.ray_step, f64),
        )  # fmt: skip
        segments = None if lut.segments is None else fixed(lut.segments, np.float64)
        terms = None
        if lighting.at_voxels:
            half = frame_half(rays.light, rays.view_dir)
            phong = phong_table(rays.light, half, lighting.ambient, lighting.diffuse,
                                lighting.specular, lighting.shininess)  # fmt: skip
            terms = fixed(phong, np.float64)
        return cls(
            rays, fixed_lines(rays, shape, t_first), fixed(lut.table, np.float32), float(table[0]),
            float(table[1]), raycast_params, lighting_terms(lighting),
            fixed(tile_order(height, width), np.int64), segments, float(lut.segment_length),
            terms,
        )  # fmt: skip


def _codes_for(frame: FrameRays, voxels: KernelVoxels, codes: np.ndarray | None):
    """The kernel's normal codes: ``codes`` (the window's, ``normals.encode_normals``), made
    from ``voxels`` when None, where the frame lights at the voxels; else None."""
    if frame.terms is None:
        return None
    if codes is None:
        codes = voxel_codes(voxels, frame.rays.gradient_to_world)
    return fixed(codes, np.uint16)


def cast_brick(
    voxels: KernelVoxels,
    labels: KernelLabels,
    window: tuple[int, int, int],
    owned: tuple[int, int, int, int, int, int],
    shape: tuple[int, int, int],
    frame: FrameRays,
    state: RayState,
    grids: tuple[int, tuple] | None = None,
    tiles: np.ndarray | None = None,
    block: int = 8,
    codes: np.ndarray | None = None,
) -> None:
    """Carry the rays of ``tiles`` (a subset of ``frame.order``, in its order; None: every
    tile) through one brick: ``voxels`` and ``labels`` hold the window starting at global
    voxel ``window`` = ``(i, j, k)`` of a volume of ``shape`` (z, y, x), the brick owns the
    cells ``owned`` = ``(i0, j0, k0, i1, j1, k1)``; ``grids`` are its own skipping grids
    (:func:`skip_grids`, indexed from its first owned cell; None: no skipping); ``codes`` the
    window's normal codes where the frame lights at the voxels (None: made from ``voxels``
    and kept with them, ``normals.voxel_codes``). The threads of
    ``vomkit.pool`` share the tiles, in pieces each takes as it is done with one
    (``pool.run_pieces``); under ``pool.interruptible`` they ask the check between them."""
    order = frame.order if tiles is None else tiles
    n = order.shape[0]
    if n == 0:
        return
    skip, grid_arrays = grids if grids is not None else (0, (_NO_GRID,) * 4)
    rays = frame.rays
    rp = frame.raycast_params
    normals = state.normal is not None
    normal = state.normal
    if frame.lighting is not None and normal is None:
        normal = _NO_NORMALS  # lit: one kernel with or without the normal buffer
    per_voxel = refine_samples(rp)
    if per_voxel and state.crossing.shape[0] == 0:
        state.crossing = np.full(state.hit.shape + (2,), -1.0)
    refine = None
    if per_voxel:
        refine = (
            voxels.data, np.asarray(window, np.int64), np.asarray(shape, np.int64),
            *labels.arrays, frame.lut, frame.lut_lo, frame.lut_inv, rays.origin,
            rays.direction, rays.t_enter, rays.z0, rays.dz, frame.lines, float(rays.step_mm),
            float(rp.opacity_threshold), int(id_search_steps(rp)), per_voxel, TILE, order,
        )  # fmt: skip
    args = (
        voxels.data, np.asarray(window, np.int64), np.asarray(owned, np.int64),
        np.asarray(shape, np.int64), *labels.arrays,
        frame.lut, frame.lut_lo, frame.lut_inv, frame.segments, frame.segment_length,
        rays.origin, rays.direction, rays.view_dir, rays.t_enter, rays.z0, rays.dz, frame.lines,
        float(rays.step_mm), _ray_steps(rays),
        float(rp.opacity_threshold), float(rp.termination), int(id_search_steps(rp)),
        state.crossing, frame.lighting,
        rays.gradient_to_world, rays.light, _codes_for(frame, voxels, codes), frame.terms, skip,
        *grid_arrays, int(block),
        TILE, order,
    )  # fmt: skip
    nthreads = pool_threads()
    parts = nthreads if n >= nthreads else 1
    # The tile order in up to ROUNDS pieces a thread (of PIECE_TILES tiles at least: a call
    # costs about 10 us), taken by the threads as each is done with one (pool.run_pieces);
    # under pool.interruptible each asks the check between its pieces (the same image: each
    # tile is cast alone, whichever thread casts it).
    pieces = max(parts, min(ROUNDS * parts, n // PIECE_TILES))

    def piece(i: int) -> None:  # piece i of the tile order
        k0, k1 = i * n // pieces, (i + 1) * n // pieces
        _brick_kernel(*args, k0, k1, state.acc, state.hit, state.depth, state.ids,
                      state.prev, state.prev_index, normals, normal)  # fmt: skip
        if refine is not None:  # the depth samples taken in this brick, found again
            _refine_kernel(*refine, k0, k1, state.crossing, state.depth, state.ids)

    run_pieces(piece, pieces, parts, interrupt_check())


def finish(state: RayState, rays: RaySetup) -> RayBuffers:
    """The frame's :class:`RayBuffers` from the rays' state once every brick is cast."""
    height, width = state.hit.shape
    color = np.empty((height, width, 4), dtype=np.float32)
    normal = state.normal
    wanted = normal is not None
    args = (state.acc, state.hit, fixed(rays.view_dir, np.float64), color, wanted,
            normal if wanted else _NO_NORMALS)  # fmt: skip
    split(height, lambda r0, r1: _finish_kernel(*args, r0, r1))
    mark_busy()
    return RayBuffers(color=color, depth=state.depth, ids=state.ids, normal=normal)


def compile_frame_kernels() -> None:
    """Compile (or load from numba's cache) the two small per-frame kernels, the rays' lines
    and the buffers' finish: one set of argument types whatever the scan, so a second process
    compiles them while the first compiles the brick kernel (``vomkit.precompile``)."""
    from ..camera import Camera
    from ..volume import volume_from_array
    from .setup import setup_rays

    volume = volume_from_array(np.zeros((3, 3, 3), np.int16))
    rays = setup_rays(
        volume, Camera(), 2, 2, RaycastParams(), LightingParams(enabled=False), fast=False
    )  # fmt: skip  (numpy: the first process compiles that one)
    fixed_lines(rays, volume.shape)
    for normals in (False, True):
        finish(RayState.empty(2, 2, normals), rays)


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
    t_first: np.ndarray | None = None,
    full: np.ndarray | None = None,
) -> RayBuffers:
    """A volume in memory as one brick: :func:`cast_brick` over the whole grid, then
    :func:`finish`. ``data`` (z, y, x) of any real dtype, or already as the kernel reads it
    (``voxels.kernel_voxels``, built once per volume; an array is converted per call),
    ``labels`` likewise.

    ``normals`` also writes ``RayBuffers.normal`` (the gradient is then computed for the
    visible samples up to the depth sample even without lighting).

    ``occupancy`` (a block grid from ``skipping.classify_blocks``) turns on empty-space
    skipping, ``cells`` (``skipping.cell_occupancy``, with it) its per-cell level, and
    ``bricks`` (``skipping.brick_occupancy`` of ``cells``; None: made from them) the level
    between them, ``full`` (``skipping.full_blocks`` of ``cells``; None: made from them) the
    blocks whose samples need no cell test; None samples every step. ``t_first``
    (``hull.first_distances`` of ``occupancy``, with it; None: none) starts each ray at the
    first of its samples that may be occupied.
    """
    voxels = data if isinstance(data, KernelVoxels) else to_kernel_voxels(data)
    if not isinstance(labels, KernelLabels):
        labels = to_kernel_labels(labels)
    height, width = rays.t_enter.shape
    shape = voxels.data.shape
    frame = FrameRays.make(rays, lut, voxels.table(lut), shape, raycast_params, lighting,
                           t_first if occupancy is not None else None)  # fmt: skip
    state = RayState.empty(height, width, normals, lut.segments is not None)
    nz, ny, nx = shape
    owned = (0, 0, 0, nx - 1, ny - 1, nz - 1)
    cast_brick(voxels, labels, (0, 0, 0), owned, shape, frame, state,
               skip_grids(occupancy, cells, bricks, full, block), block=block)  # fmt: skip
    return finish(state, rays)
