"""``hbao-smooth``: horizon-based occlusion with smoothed normals, no per-sample sqrt.

The same estimator as ``hbao`` (per direction the highest horizon above the tangent plane
within ``R``, the cosine-weighted slice occlusion ``sin^2 h``, the mean over directions;
interleaved 3x3 sampling pattern and a 3x3 blur over receivers), with three changes that
measured better on the benchmark scans (256x256, 8 directions x 8 steps, mean Pearson r at
R = 8 / 20 mm; plain ``hbao`` there 0.47 / 0.65):

- **Smoothed normals.** The depth buffer's one-pixel normals are far from the volume's
  (median 12 to 40 degrees from the ground truth's normal on the scans); the mean of the
  unit normals over the foreground of a 5x5 window, renormalized, is closer (9 to 24
  degrees) and gave 0.54 / 0.68. Smoothing the depth instead measured worse (0.47 / 0.63);
  a 7x7 window no better than 5x5 (0.54 / 0.68).
- **The receiver moved off the surface** by ``OFFSET_MM`` along its normal, as the ground
  truth moves its start point out of the material: the surface's own roughness does not
  read as a horizon. 0.5 mm gave 0.51 / 0.65 without the smoothed normals; 1 mm 0.52 / 0.65,
  2 mm 0.52 / 0.64, 3 mm 0.50 / 0.62.
- **Cheaper samples.** Positions are computed once into a float32 (H, W, 3) buffer instead of
  per sample, and the horizon is kept as ``sin^2 h = (v . n)^2 / |v|^2`` (only for ``v . n >
  0``), so no sample takes a square root.

As shipped (4 directions x 4 steps): 0.54 / 0.66 against ``hbao``'s 0.46 / 0.63, at about
1.45x its time (21 vs 15 ms at 512x512, one thread). The cost stays independent of the
radius: ``HBAO_DIRECTIONS x HBAO_STEPS`` samples per pixel whatever ``R``, plus fixed-size
normal and output blurs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..camera import ViewGeometry
from ..pool import split
from .inputs import OperatorInput
from .screen_space import HBAO_DIRECTIONS, HBAO_STEPS, blur_kernel

OFFSET_MM = 0.5
NORMAL_BLUR = 2  # half-size of the normal-smoothing window, pixels (5x5)


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _positions_kernel(depth, xs, ys, z_off, extent, focal, persp, pos, r0, r1):
    """View-space mm position of every pixel's depth sample (background too: unused)."""
    h, w = depth.shape
    for r in range(r0, r1):  # image rows r0..r1-1
        for c in range(w):
            z = z_off + depth[r, c] * extent
            s = z / focal if persp else 1.0
            pos[r, c, 0] = xs[c] * s
            pos[r, c, 1] = ys[r] * s
            pos[r, c, 2] = z


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _normals_kernel(depth, pos, persp, normal, r0, r1):
    """One-pixel normals as ``screen_space._normal`` (the neighbour with the smaller depth
    jump on each axis, facing the eye); 0 on background."""
    h, w = depth.shape
    for r in range(r0, r1):  # image rows r0..r1-1
        for c in range(w):
            normal[r, c, 0] = 0.0
            normal[r, c, 1] = 0.0
            normal[r, c, 2] = 0.0
            if depth[r, c] >= 1.0:
                continue
            ax = ay = az = 0.0
            best = np.inf
            for dc in (-1, 1):
                cc = c + dc
                if 0 <= cc < w and depth[r, cc] < 1.0:
                    jump = abs(depth[r, cc] - depth[r, c])
                    if jump < best:
                        best = jump
                        ax = (pos[r, cc, 0] - pos[r, c, 0]) * dc
                        ay = (pos[r, cc, 1] - pos[r, c, 1]) * dc
                        az = (pos[r, cc, 2] - pos[r, c, 2]) * dc
            bx = by = bz = 0.0
            best = np.inf
            for dr in (-1, 1):
                rr = r + dr
                if 0 <= rr < h and depth[rr, c] < 1.0:
                    jump = abs(depth[rr, c] - depth[r, c])
                    if jump < best:
                        best = jump
                        bx = (pos[rr, c, 0] - pos[r, c, 0]) * dr
                        by = (pos[rr, c, 1] - pos[r, c, 1]) * dr
                        bz = (pos[rr, c, 2] - pos[r, c, 2]) * dr
            nx = ay * bz - az * by
            ny = az * bx - ax * bz
            nz = ax * by - ay * bx
            nl = math.sqrt(nx * nx + ny * ny + nz * nz)
            if persp:
                vx, vy, vz = pos[r, c, 0], pos[r, c, 1], pos[r, c, 2]
            else:
                vx, vy, vz = 0.0, 0.0, 1.0
            if nl < 1e-12:
                nx, ny, nz = -vx, -vy, -vz
                nl = math.sqrt(nx * nx + ny * ny + nz * nz)
            elif nx * vx + ny * vy + nz * vz > 0.0:
                nl = -nl
            normal[r, c, 0] = nx / nl
            normal[r, c, 1] = ny / nl
            normal[r, c, 2] = nz / nl


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _normal_rows_kernel(normal, size, tmp, a, b):
    """Rows a..b-1 of the normal blur's first pass: each row's running window sums into
    ``tmp`` (``_normal_columns_kernel`` sums them down the columns)."""
    h, w = normal.shape[:2]
    for r in range(a, b):
        for k in range(3):
            acc = 0.0
            for c in range(min(size, w)):
                acc += normal[r, c, k]
            for c in range(w):
                if c + size < w:
                    acc += normal[r, c + size, k]
                tmp[r, c, k] = acc
                if c - size >= 0:
                    acc -= normal[r, c - size, k]


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _normal_columns_kernel(normal, size, tmp, out, a, b):
    """Rows a..b-1 of the normal blur's second pass: the (2 size + 1)^2 window sums of the
    unit normals (background holds 0), renormalized into ``out``."""
    h, w = normal.shape[:2]
    for r in range(a, b):
        r0 = max(r - size, 0)
        r1 = min(r + size + 1, h)
        for c in range(w):
            sx = sy = sz = 0.0
            for rr in range(r0, r1):
                sx += tmp[rr, c, 0]
                sy += tmp[rr, c, 1]
                sz += tmp[rr, c, 2]
            nl = math.sqrt(sx * sx + sy * sy + sz * sz)
            if (
                nl > 1e-12
                and normal[r, c, 0] ** 2 + normal[r, c, 1] ** 2 + normal[r, c, 2] ** 2 > 0
            ):
                out[r, c, 0] = sx / nl
                out[r, c, 1] = sy / nl
                out[r, c, 2] = sz / nl
            else:
                out[r, c, 0] = normal[r, c, 0]
                out[r, c, 1] = normal[r, c, 1]
                out[r, c, 2] = normal[r, c, 2]


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _horizon_kernel(
    depth, mask, pos, normal, focal, persp, pixel_mm, radius, offset, directions, jitter,
    n_steps, out, r0, r1,
):  # fmt: skip
    """Mean over directions of the cosine-weighted slice occlusion ``sin^2 h``."""
    h, w = depth.shape
    r2 = radius * radius
    pat = jitter.shape[0]
    n_dirs = directions.shape[2]
    for r in range(r0, r1):  # image rows r0..r1-1
        for c in range(w):
            out[r, c] = 0.0
            if not mask[r, c]:
                continue
            nx = normal[r, c, 0]
            ny = normal[r, c, 1]
            nz = normal[r, c, 2]
            px = pos[r, c, 0] + offset * nx
            py = pos[r, c, 1] + offset * ny
            pz = pos[r, c, 2] + offset * nz
            rpx = radius / (pixel_mm * (pos[r, c, 2] / focal if persp else 1.0))
            if rpx < 1.0:
                continue
            a = r % pat
            b = c % pat
            jit = jitter[a, b]
            total = 0.0
            for k in range(n_dirs):
                ox = directions[a, b, k, 0]
                oy = directions[a, b, k, 1]
                top = 0.0
                for j in range(n_steps):
                    t = max(rpx * (j + jit) / n_steps, 1.0)
                    qc = int(math.floor(c + ox * t + 0.5))
                    qr = int(math.floor(r + oy * t + 0.5))
                    if qc < 0 or qc >= w or qr < 0 or qr >= h:
                        break
                    if depth[qr, qc] >= 1.0:
                        continue
                    # Reading the kept positions measured 17.5 ms at 512x512 (1 thread, R =
                    # 20 mm); recomputing them from the depth here 20.2 ms.
                    vx = pos[qr, qc, 0] - px
                    vy = pos[qr, qc, 1] - py
                    vz = pos[qr, qc, 2] - pz
                    d2 = vx * vx + vy * vy + vz * vz
                    dot = vx * nx + vy * ny + vz * nz
                    if d2 > r2 or dot <= 0.0:
                        continue
                    s2 = dot * dot / d2
                    if s2 > top:
                        top = s2
                total += top
            out[r, c] = total / n_dirs


def direction_table(n_dirs: int = HBAO_DIRECTIONS) -> tuple[np.ndarray, np.ndarray]:
    """(PATTERN, PATTERN, n_dirs, 2) unit directions of each block pixel (x right, y down),
    turned by ``screen_space.sampling_pattern``'s angles, and its (PATTERN, PATTERN) step
    offsets."""
    from .screen_space import hbao_offsets, sampling_pattern

    rotation, jitter = sampling_pattern(2.0 * np.pi / n_dirs)
    base = hbao_offsets(n_dirs)
    ca = rotation[..., 0][..., None]
    sa = rotation[..., 1][..., None]
    dirs = np.stack([ca * base[:, 0] - sa * base[:, 1], sa * base[:, 0] + ca * base[:, 1]], -1)
    return np.ascontiguousarray(dirs), np.ascontiguousarray(jitter)


def hbao_smooth_term(
    depth: np.ndarray,
    mask: np.ndarray,
    geometry: ViewGeometry,
    radius_mm: float,
    *,
    n_dirs: int = HBAO_DIRECTIONS,
    n_steps: int = HBAO_STEPS,
    offset_mm: float = OFFSET_MM,
    normal_blur: int = NORMAL_BLUR,
) -> np.ndarray:
    """The ``hbao-smooth`` occlusion estimate in [0, 1], (H, W) float64, 0 off ``mask``.

    ``depth``: the normalized depth z (0 near, 1 far side of the box; background 1.0); every
    foreground pixel occludes, ``mask`` selects the receivers.
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    h, w = depth.shape
    g = geometry
    pos = np.empty((h, w, 3), dtype=np.float32)
    split(
        h,
        lambda r0, r1: _positions_kernel(
            depth, g.xs, g.ys, g.z_offset_mm, g.extent_mm, g.focal_mm, g.perspective, pos, r0, r1
        ),
    )
    normal = np.empty((h, w, 3), dtype=np.float32)
    split(h, lambda r0, r1: _normals_kernel(depth, pos, g.perspective, normal, r0, r1))
    if normal_blur > 0:
        tmp = np.empty_like(normal)
        smooth = np.empty_like(normal)
        size = int(normal_blur)
        split(h, lambda a, b: _normal_rows_kernel(normal, size, tmp, a, b))
        split(h, lambda a, b: _normal_columns_kernel(normal, size, tmp, smooth, a, b))
        normal = smooth
    dirs, jitter = direction_table(n_dirs)
    raw = np.empty((h, w))
    args = (depth, mask, pos, normal, g.focal_mm, g.perspective, g.pixel_mm, float(radius_mm),
            float(offset_mm), dirs, jitter, int(n_steps), raw)  # fmt: skip
    split(h, lambda r0, r1: _horizon_kernel(*args, r0, r1))
    out = np.empty((h, w))
    split(h, lambda r0, r1: blur_kernel(raw, mask, out, r0, r1))
    return out


def hbao_smooth(i: OperatorInput) -> np.ndarray:
    """``hbao-smooth``: ``hbao`` with smoothed normals and the receiver moved off the surface."""
    return hbao_smooth_term(i.depth, i.mask, i.geometry, i.radius_mm)
