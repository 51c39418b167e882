"""The numba CPU ray caster.

One ray per pixel, rows in parallel. The per-ray loop marches ``t`` from the box entry to its
exit in fixed steps; empty-space skipping (issue: performance) slots in by advancing ``t``
past blocks the transfer function makes transparent, without changing the compositing.
Integer volumes are sampled as they are (numba specialises the kernel per dtype), so no
float copy of the volume is ever made.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..params import RaycastParams, ShadingParams
from ..transfer import LookupTable
from .buffers import RayBuffers
from .setup import RaySetup


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _trilinear(data, x, y, z):
    nz, ny, nx = data.shape
    x = min(max(x, 0.0), nx - 1.0)
    y = min(max(y, 0.0), ny - 1.0)
    z = min(max(z, 0.0), nz - 1.0)
    i = min(int(x), nx - 2)
    j = min(int(y), ny - 2)
    k = min(int(z), nz - 2)
    fx = x - i
    fy = y - j
    fz = z - k
    c00 = data[k, j, i] * (1.0 - fx) + data[k, j, i + 1] * fx
    c01 = data[k, j + 1, i] * (1.0 - fx) + data[k, j + 1, i + 1] * fx
    c10 = data[k + 1, j, i] * (1.0 - fx) + data[k + 1, j, i + 1] * fx
    c11 = data[k + 1, j + 1, i] * (1.0 - fx) + data[k + 1, j + 1, i + 1] * fx
    c0 = c00 * (1.0 - fy) + c01 * fy
    c1 = c10 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz


@njit(cache=True, nogil=True, inline="always")
def _nearest(labels, x, y, z):
    nz, ny, nx = labels.shape
    i = min(max(int(math.floor(x + 0.5)), 0), nx - 1)
    j = min(max(int(math.floor(y + 0.5)), 0), ny - 1)
    k = min(max(int(math.floor(z + 0.5)), 0), nz - 1)
    return labels[k, j, i]


@njit(cache=True, nogil=True, parallel=True, fastmath=True)
def _raycast_kernel(
    data, labels, has_labels, lut, lut_lo, lut_inv, origin, direction, view_dir,
    t_enter, t_exit, z0, dz, step, threshold, termination, id_steps,
    shade, ka, kd, ks, shininess, gmat, light,
    occupancy, block, tile, tile_order, color, depth, ids,
):  # fmt: skip
    height, width = t_enter.shape
    nz, ny, nx = data.shape
    nlut = lut.shape[0]
    skip = occupancy.shape[0] > 0
    tiles_x = (width + tile - 1) // tile
    # Tiles in a shuffled order: prange hands each thread one contiguous chunk of the
    # iteration space, and a shuffled chunk is spread over the whole image (balanced work).
    for k in prange(tile_order.shape[0]):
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
                hx = light[0] - view_dir[row, col, 0]
                hy = light[1] - view_dir[row, col, 1]
                hz = light[2] - view_dir[row, col, 2]
                hn = math.sqrt(hx * hx + hy * hy + hz * hz)
                if hn > 0.0:
                    hx /= hn
                    hy /= hn
                    hz /= hn
                n_steps = int(math.floor((t1 - t0) / step)) + 1 if t1 >= t0 else 0
                s = 0
                while s < n_steps:
                    t = t0 + s * step
                    x = ox + t * dx
                    y = oy + t * dy
                    z = oz + t * dzv
                    if skip:
                        # The cell the trilinear sample reads, hence its block.
                        ci = min(int(min(max(x, 0.0), nx - 1.0)), nx - 2)
                        cj = min(int(min(max(y, 0.0), ny - 1.0)), ny - 2)
                        ck = min(int(min(max(z, 0.0), nz - 1.0)), nz - 2)
                        bi = ci // block
                        bj = cj // block
                        bk = ck // block
                        if occupancy[bk, bj, bi] == 0:
                            # Jump to the first regular sample past this block's box.
                            t_out = np.inf
                            if dx > 0.0:
                                t_out = min(t_out, ((bi + 1) * block - ox) / dx)
                            elif dx < 0.0:
                                t_out = min(t_out, (bi * block - ox) / dx)
                            if dy > 0.0:
                                t_out = min(t_out, ((bj + 1) * block - oy) / dy)
                            elif dy < 0.0:
                                t_out = min(t_out, (bj * block - oy) / dy)
                            if dzv > 0.0:
                                t_out = min(t_out, ((bk + 1) * block - oz) / dzv)
                            elif dzv < 0.0:
                                t_out = min(t_out, (bk * block - oz) / dzv)
                            if t_out == np.inf:
                                break
                            s_next = int(math.ceil((t_out - t0) / step))
                            s = s_next if s_next > s else s + 1
                            continue
                    v = _trilinear(data, x, y, z)
                    u = (v - lut_lo) * lut_inv
                    u = min(max(u, 0.0), nlut - 1.0)
                    li = min(int(u), nlut - 2)
                    f = u - li
                    a = lut[li, 3] * (1.0 - f) + lut[li + 1, 3] * f
                    if a <= 0.0:
                        s += 1
                        continue
                    cr = lut[li, 0] * (1.0 - f) + lut[li + 1, 0] * f
                    cg = lut[li, 1] * (1.0 - f) + lut[li + 1, 1] * f
                    cb = lut[li, 2] * (1.0 - f) + lut[li + 1, 2] * f
                    if shade:
                        gx = 0.5 * (
                            _trilinear(data, x + 1.0, y, z) - _trilinear(data, x - 1.0, y, z)
                        )
                        gy = 0.5 * (
                            _trilinear(data, x, y + 1.0, z) - _trilinear(data, x, y - 1.0, z)
                        )
                        gz = 0.5 * (
                            _trilinear(data, x, y, z + 1.0) - _trilinear(data, x, y, z - 1.0)
                        )
                        wx = gmat[0, 0] * gx + gmat[0, 1] * gy + gmat[0, 2] * gz
                        wy = gmat[1, 0] * gx + gmat[1, 1] * gy + gmat[1, 2] * gz
                        wz = gmat[2, 0] * gx + gmat[2, 1] * gy + gmat[2, 2] * gz
                        gl = math.sqrt(wx * wx + wy * wy + wz * wz)
                        if gl > 1e-12:
                            ndl = abs(wx * light[0] + wy * light[1] + wz * light[2]) / gl
                            ndh = abs(wx * hx + wy * hy + wz * hz) / gl
                            diff = ka + kd * ndl
                            spec = ks * ndh**shininess
                        else:
                            diff = ka + kd
                            spec = 0.0
                        cr = cr * diff + spec
                        cg = cg * diff + spec
                        cb = cb * diff + spec
                    w = (1.0 - acc_a) * a
                    acc_r += w * cr
                    acc_g += w * cg
                    acc_b += w * cb
                    acc_a += w
                    if not hit and acc_a >= threshold:
                        hit = True
                        hit_z = min(max(z0[row, col] + t * dz[row, col], 0.0), 1.0)
                        if has_labels:
                            hit_id = _nearest(labels, x, y, z)
                            m = 1
                            while hit_id == 0 and m <= id_steps:
                                tm = t + m * step
                                hit_id = _nearest(labels, ox + tm * dx, oy + tm * dy, oz + tm * dzv)
                                m += 1
                    if acc_a >= termination:
                        break
                    s += 1
                color[row, col, 0] = min(acc_r, 1.0)
                color[row, col, 1] = min(acc_g, 1.0)
                color[row, col, 2] = min(acc_b, 1.0)
                color[row, col, 3] = min(acc_a, 1.0)
                depth[row, col] = hit_z
                ids[row, col] = hit_id


TILE = 8


def tile_order(height: int, width: int, tile: int = TILE) -> np.ndarray:
    """A fixed shuffle of the image's tiles (see the kernel's comment)."""
    n = (-(-height // tile)) * (-(-width // tile))
    return np.random.default_rng(0).permutation(n).astype(np.int64)


def id_search_steps(params: RaycastParams) -> int:
    """How many further samples may be looked at for a label (RaycastParams.id_search)."""
    return int(math.ceil(params.id_search / params.sample_distance - 1e-9))


_NO_LABELS = np.zeros((1, 1, 1), dtype=np.int32)
_NO_BLOCKS = np.zeros((0, 0, 0), dtype=np.uint8)


def raycast_numba(
    data: np.ndarray,
    labels: np.ndarray | None,
    lut: LookupTable,
    rays: RaySetup,
    params: RaycastParams,
    shading: ShadingParams,
    occupancy: np.ndarray | None = None,
    block: int = 8,
) -> RayBuffers:
    """Run the kernel; ``data`` (z, y, x) C-contiguous, any real dtype.

    ``occupancy`` (a block grid from ``skipping.classify_blocks``) turns on empty-space
    skipping; None samples every step.
    """
    height, width = rays.t_enter.shape
    color = np.zeros((height, width, 4), dtype=np.float32)
    depth = np.ones((height, width), dtype=np.float32)
    ids = np.zeros((height, width), dtype=np.int32)
    lab = _NO_LABELS if labels is None else np.ascontiguousarray(labels)
    _raycast_kernel(
        np.ascontiguousarray(data), lab, labels is not None, lut.table, lut.lo, lut.inv_step,
        rays.origin, rays.direction, rays.view_dir, rays.t_enter, rays.t_exit, rays.z0,
        rays.dz, rays.step_mm, params.opacity_threshold, params.termination,
        id_search_steps(params),
        shading.enabled, shading.ambient, shading.diffuse, shading.specular,
        shading.shininess, rays.gradient_to_world, rays.light,
        _NO_BLOCKS if occupancy is None else occupancy, block, TILE,
        tile_order(height, width), color, depth, ids,
    )  # fmt: skip
    return RayBuffers(color=color, depth=depth, ids=ids)
