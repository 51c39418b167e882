"""Screen-space ambient occlusion on the depth buffer: ``ssao`` and ``hbao``.

Both reconstruct each pixel's view-space position in mm from the normalized depth (``ViewGeometry``)
and its normal **from the depth buffer** (the cross product of the position's differences to
the horizontal and vertical neighbours, each taken on the side with the smaller depth jump,
turned to face the eye); no second pass over the volume is needed, so they run on kept
buffers like every VOM effect. Receivers are the selected foreground (``mask``); occluders are
all foreground pixels. Each takes a fixed number of samples whatever its radius (the samples
spread out as the radius grows), so its cost is independent of the radius.

- ``ssao`` (normal-oriented hemisphere, Alchemy-style): ``SSAO_SAMPLES`` points of a Vogel
  spiral in the disk of radius ``R`` (projected to pixels at the pixel's own depth), turned by
  a fixed per-pixel angle; each neighbour position ``q`` within ``R`` of ``p`` occludes by
  ``max(0, n . (q - p) / |q - p| - bias)``; the term is their mean.
- ``hbao`` (horizon-based): ``HBAO_DIRECTIONS`` directions, ``HBAO_STEPS`` steps each up to
  ``R``; per direction the highest horizon above the tangent plane, ``sin h``, over the
  neighbours within ``R``; the cosine-weighted occlusion of that slice is ``sin^2 h``; the
  term is its mean over directions (GTAO's cosine weighting, matching the ground truth).

The sampling pattern is interleaved: the 9 pixels of each 3x3 block turn their samples by 9
different angles (and step offsets), and a second pass averages the estimate over the 3x3
window's receivers, so each pixel sees 9 times the samples for the cost of one extra pass.
Measured on the benchmark scans at R = 20 mm, 256x256: the blur raised hbao's mean r from
0.54 to 0.63; 8 directions x 8 steps (4x the cost) reach only 0.64.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit

from ..camera import ViewGeometry
from ..pool import split
from .inputs import OperatorInput

SSAO_SAMPLES = 8
HBAO_DIRECTIONS = 4
HBAO_STEPS = 4
BIAS = 0.0  # sin of the smallest counted elevation (0.1 and 0.2 measured lower r)
PATTERN = 3  # rotations tile the image in PATTERN x PATTERN blocks; the blur spans one block


@njit(cache=True, nogil=True, inline="always")
def _position(depth, r, c, xs, ys, z_off, extent, focal, persp):
    z = z_off + depth[r, c] * extent
    s = z / focal if persp else 1.0
    return xs[c] * s, ys[r] * s, z


@njit(cache=True, nogil=True, inline="always", fastmath=True, error_model="numpy")
def _tangent(depth, r, c, sr, sc, px, py, pz, xs, ys, z_off, extent, focal, persp):
    """View-space step from pixel (r, c) along (sr, sc) = (0, 1) or (1, 0), to whichever of
    the two neighbours has the smaller depth jump (zero where neither is foreground)."""
    h, w = depth.shape
    tx = ty = tz = 0.0
    best = np.inf
    for sign in (-1, 1):
        rr = r + sign * sr
        cc = c + sign * sc
        if 0 <= rr < h and 0 <= cc < w and depth[rr, cc] < 1.0:
            jump = abs(depth[rr, cc] - depth[r, c])
            if jump < best:
                best = jump
                qx, qy, qz = _position(depth, rr, cc, xs, ys, z_off, extent, focal, persp)
                tx, ty, tz = (qx - px) * sign, (qy - py) * sign, (qz - pz) * sign
    return tx, ty, tz


@njit(cache=True, nogil=True, inline="always", fastmath=True, error_model="numpy")
def _normal(depth, r, c, xs, ys, z_off, extent, focal, persp):
    """Unit view-space normal from the depth buffer, facing the eye."""
    px, py, pz = _position(depth, r, c, xs, ys, z_off, extent, focal, persp)
    # Tangents along the row and the column, each to the neighbour with the smaller jump.
    ax, ay, az = _tangent(depth, r, c, 0, 1, px, py, pz, xs, ys, z_off, extent, focal, persp)
    bx, by, bz = _tangent(depth, r, c, 1, 0, px, py, pz, xs, ys, z_off, extent, focal, persp)
    nx = ay * bz - az * by
    ny = az * bx - ax * bz
    nz = ax * by - ay * bx
    nl = math.sqrt(nx * nx + ny * ny + nz * nz)
    # Towards the eye: the view ray is p itself (perspective) or +Z (orthographic).
    vx, vy, vz = (px, py, pz) if persp else (0.0, 0.0, 1.0)
    if nl < 1e-12:
        vl = math.sqrt(vx * vx + vy * vy + vz * vz)
        return -vx / vl, -vy / vl, -vz / vl
    if nx * vx + ny * vy + nz * vz > 0.0:
        nl = -nl
    return nx / nl, ny / nl, nz / nl


# fastmath and numpy's error model (no zero-division checks) took hbao from 24 to 12 ms at
# 512x512 on one thread. Sampling only a checkerboard (the blur filling the rest) halved that
# again but cost 0.02 of mean r at R = 20 mm (0.628 -> 0.607): rejected for now.
@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _screen_space_kernel(
    depth, mask, xs, ys, z_off, extent, focal, persp, pixel_mm, radius, rotation, jitter,
    hbao, offsets, n_dirs, n_steps, bias, out, r0, r1,
):  # fmt: skip
    h, w = depth.shape
    r2 = radius * radius
    pat = rotation.shape[0]
    for r in range(r0, r1):  # image rows r0..r1-1
        for c in range(w):
            out[r, c] = 0.0
            if not mask[r, c]:
                continue
            px, py, pz = _position(depth, r, c, xs, ys, z_off, extent, focal, persp)
            nx, ny, nz = _normal(depth, r, c, xs, ys, z_off, extent, focal, persp)
            rpx = radius / (pixel_mm * (pz / focal if persp else 1.0))
            if rpx < 1.0:
                continue
            ca = rotation[r % pat, c % pat, 0]
            sa = rotation[r % pat, c % pat, 1]
            jit = jitter[r % pat, c % pat]
            total = 0.0
            if hbao:
                for k in range(n_dirs):
                    ox = ca * offsets[k, 0] - sa * offsets[k, 1]
                    oy = sa * offsets[k, 0] + ca * offsets[k, 1]
                    top = 0.0
                    for j in range(n_steps):
                        t = max(rpx * (j + jit) / n_steps, 1.0)
                        qc = int(math.floor(c + ox * t + 0.5))
                        qr = int(math.floor(r + oy * t + 0.5))
                        if qc < 0 or qc >= w or qr < 0 or qr >= h:
                            break
                        if depth[qr, qc] >= 1.0:
                            continue
                        qx, qy, qz = _position(depth, qr, qc, xs, ys, z_off, extent, focal, persp)
                        vx, vy, vz = qx - px, qy - py, qz - pz
                        d2 = vx * vx + vy * vy + vz * vz
                        if d2 > r2 or d2 <= 0.0:
                            continue
                        s = (vx * nx + vy * ny + vz * nz) / math.sqrt(d2)
                        top = max(top, s)
                    top = max(top - bias, 0.0) / (1.0 - bias)
                    total += top * top
                out[r, c] = total / n_dirs
            else:
                n = offsets.shape[0]
                for k in range(n):
                    ox = (ca * offsets[k, 0] - sa * offsets[k, 1]) * rpx
                    oy = (sa * offsets[k, 0] + ca * offsets[k, 1]) * rpx
                    qc = int(math.floor(c + ox + 0.5))
                    qr = int(math.floor(r + oy + 0.5))
                    if qc < 0 or qc >= w or qr < 0 or qr >= h or depth[qr, qc] >= 1.0:
                        continue
                    if qc == c and qr == r:
                        continue
                    qx, qy, qz = _position(depth, qr, qc, xs, ys, z_off, extent, focal, persp)
                    vx, vy, vz = qx - px, qy - py, qz - pz
                    d2 = vx * vx + vy * vy + vz * vz
                    if d2 > r2 or d2 <= 0.0:
                        continue
                    s = (vx * nx + vy * ny + vz * nz) / math.sqrt(d2)
                    total += max(s - bias, 0.0) / (1.0 - bias)
                out[r, c] = total / n


@njit(cache=True, nogil=True)
def blur_kernel(term, mask, out, r0, r1):
    """Mean of ``term`` over the receivers of each receiver's 3x3 window."""
    h, w = term.shape
    for r in range(r0, r1):  # image rows r0..r1-1
        for c in range(w):
            out[r, c] = 0.0
            if not mask[r, c]:
                continue
            acc = 0.0
            n = 0
            for rr in range(max(r - 1, 0), min(r + 2, h)):
                for cc in range(max(c - 1, 0), min(c + 2, w)):
                    if mask[rr, cc]:
                        acc += term[rr, cc]
                        n += 1
            out[r, c] = acc / n


def ssao_offsets(n: int | None = None) -> np.ndarray:
    """(n, 2) unit-disk offsets (x right, y down in pixels): a Vogel spiral."""
    n = SSAO_SAMPLES if n is None else n
    i = np.arange(n, dtype=np.float64)
    rad = np.sqrt((i + 0.5) / n)
    a = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.ascontiguousarray(np.stack([rad * np.cos(a), rad * np.sin(a)], axis=-1))


def hbao_offsets(n: int | None = None) -> np.ndarray:
    """(n, 2) unit directions evenly spaced in angle."""
    n = HBAO_DIRECTIONS if n is None else n
    a = 2.0 * np.pi * np.arange(n) / n
    return np.ascontiguousarray(np.stack([np.cos(a), np.sin(a)], axis=-1))


@lru_cache(maxsize=4)
def sampling_pattern(span: float) -> tuple[np.ndarray, np.ndarray]:
    """The interleaved pattern: (PATTERN, PATTERN, 2) (cos, sin) of each block pixel's turn,
    spread over ``span`` radians (one direction's share), and (PATTERN, PATTERN) step offsets
    in (0, 1], in a scrambled order so that neighbours differ in both."""
    k = PATTERN * PATTERN
    idx = np.arange(k)
    angle = (idx + 0.5) / k * span
    offset = ((idx * 4) % k + 0.5) / k  # 4 is prime to 9: another order of the same fractions
    rotation = np.stack([np.cos(angle), np.sin(angle)], axis=-1).reshape(PATTERN, PATTERN, 2)
    jitter = offset.reshape(PATTERN, PATTERN)
    rotation.setflags(write=False)
    jitter.setflags(write=False)
    return rotation, jitter


def screen_space_term(
    depth: np.ndarray,
    mask: np.ndarray,
    geometry: ViewGeometry,
    radius_mm: float,
    *,
    hbao: bool,
) -> np.ndarray:
    """The ``ssao`` / ``hbao`` occlusion estimate in [0, 1], (H, W) float64, 0 off the mask.

    ``depth``: the normalized depth z (0 near, 1 far side of the box; background 1.0).
    """
    depth = np.ascontiguousarray(depth, dtype=np.float32)
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    h, w = depth.shape
    offsets = hbao_offsets() if hbao else ssao_offsets()
    span = 2.0 * np.pi / (len(offsets) if hbao else 1.0)
    rotation, jitter = sampling_pattern(span)
    raw = np.empty((h, w))
    g = geometry
    args = (
        depth, mask, g.xs, g.ys, g.z_offset_mm, g.extent_mm, g.focal_mm, g.perspective,
        g.pixel_mm, float(radius_mm), rotation, jitter, bool(hbao), offsets,
        len(offsets), HBAO_STEPS, BIAS, raw,
    )  # fmt: skip
    split(h, lambda r0, r1: _screen_space_kernel(*args, r0, r1))
    out = np.empty((h, w))
    split(h, lambda r0, r1: blur_kernel(raw, mask, out, r0, r1))
    return out


def ssao(i: OperatorInput) -> np.ndarray:
    """``ssao``: normal-oriented hemisphere sampling of the depth buffer."""
    return screen_space_term(i.depth, i.mask, i.geometry, i.radius_mm, hbao=False)


def hbao(i: OperatorInput) -> np.ndarray:
    """``hbao``: horizon-based, cosine-weighted sampling of the depth buffer."""
    return screen_space_term(i.depth, i.mask, i.geometry, i.radius_mm, hbao=True)
