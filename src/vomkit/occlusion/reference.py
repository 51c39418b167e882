"""Slow, obvious numpy versions of every operator: the test oracle for the numba kernels.

Window sums are taken by slicing, the plane by ``numpy.linalg.lstsq`` over the window's
foreground pixels, the screen-space samples by plain Python loops. Only for tiny buffers.
"""

from __future__ import annotations

import numpy as np

from ..camera import ViewGeometry
from ..crop import crop_mask
from .hbao_smooth import NORMAL_BLUR, OFFSET_MM, direction_table
from .screen_space import BIAS, HBAO_STEPS, hbao_offsets, sampling_pattern, ssao_offsets


def _window(h: int, w: int, y: int, x: int, s: int):
    return slice(max(y - s, 0), min(y + s, h - 1) + 1), slice(max(x - s, 0), min(x + s, w - 1) + 1)


def _masked_blur3(raw, mask):
    """The operators' output blur: the mean of ``raw`` over the masked 3x3 window."""
    h, w = raw.shape
    out = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                ys, xs = _window(h, w, r, c, 1)
                out[r, c] = raw[ys, xs][mask[ys, xs]].mean()
    return out


def sat_term_reference(depth, mask, size, *, plane, clamp=np.inf):
    h, w = depth.shape
    d = np.where(mask, 1.0 - depth.astype(np.float64), 0.0)
    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            if not mask[y, x]:
                continue
            ys, xs = _window(h, w, y, x, size)
            m = mask[ys, xs]
            if not m.any():
                continue
            ref = d[ys, xs][m].mean()
            if plane and m.sum() >= 3:
                yy, xx = np.nonzero(m)
                A = np.stack([np.ones(len(yy)), xx + xs.start - x, yy + ys.start - y], axis=-1)
                if np.linalg.matrix_rank(A) == 3:
                    ref = np.linalg.lstsq(A, d[ys, xs][m], rcond=None)[0][0]
            out[y, x] = min(max(ref - d[y, x], 0.0), clamp)
    return out


def normals_reference(depth: np.ndarray, geometry: ViewGeometry) -> np.ndarray:
    """View-space normals from the depth buffer (smaller-jump neighbour per axis)."""
    h, w = depth.shape
    pos = geometry.positions(depth)
    fg = depth < 1.0
    out = np.zeros((h, w, 3))
    for r in range(h):
        for c in range(w):
            diffs = []
            for axis in (1, 0):
                best, vec = np.inf, np.zeros(3)
                for step in (-1, 1):
                    rr, cc = (r, c + step) if axis == 1 else (r + step, c)
                    if 0 <= rr < h and 0 <= cc < w and fg[rr, cc]:
                        jump = abs(float(depth[rr, cc]) - float(depth[r, c]))
                        if jump < best:
                            best, vec = jump, (pos[rr, cc] - pos[r, c]) * step
                diffs.append(vec)
            n = np.cross(diffs[0], diffs[1])
            view = pos[r, c] if geometry.perspective else np.array([0.0, 0.0, 1.0])
            if np.linalg.norm(n) < 1e-12:
                out[r, c] = -view / np.linalg.norm(view)
                continue
            n /= np.linalg.norm(n)
            out[r, c] = -n if n @ view > 0 else n
    return out


def screen_space_reference(depth, mask, geometry: ViewGeometry, radius_mm, *, hbao):
    h, w = depth.shape
    pos = geometry.positions(depth)
    normals = normals_reference(depth, geometry)
    offsets = hbao_offsets() if hbao else ssao_offsets()
    rotation, jitter = sampling_pattern(2.0 * np.pi / (len(offsets) if hbao else 1.0))
    pat = rotation.shape[0]
    fg = depth < 1.0
    raw = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if not mask[r, c]:
                continue
            p, n = pos[r, c], normals[r, c]
            scale = p[2] / geometry.focal_mm if geometry.perspective else 1.0
            rpx = radius_mm / (geometry.pixel_mm * scale)
            if rpx < 1.0:
                continue
            ca, sa = rotation[r % pat, c % pat]
            turn = np.array([[ca, -sa], [sa, ca]])

            def occluder(qr, qc, p=p):
                if not (0 <= qr < h and 0 <= qc < w) or not fg[qr, qc]:
                    return None
                v = pos[qr, qc] - p
                d = np.linalg.norm(v)
                return None if d > radius_mm or d == 0 else v / d

            if hbao:
                total = 0.0
                for o in offsets:
                    ox, oy = turn @ o
                    top = 0.0
                    for j in range(HBAO_STEPS):
                        t = max(rpx * (j + jitter[r % pat, c % pat]) / HBAO_STEPS, 1.0)
                        qc, qr = int(np.floor(c + ox * t + 0.5)), int(np.floor(r + oy * t + 0.5))
                        if not (0 <= qr < h and 0 <= qc < w):
                            break
                        u = occluder(qr, qc)
                        if u is not None:
                            top = max(top, float(u @ n))
                    top = max(top - BIAS, 0.0) / (1.0 - BIAS)
                    total += top * top
                raw[r, c] = total / len(offsets)
            else:
                total = 0.0
                for o in offsets:
                    ox, oy = (turn @ o) * rpx
                    qc, qr = int(np.floor(c + ox + 0.5)), int(np.floor(r + oy + 0.5))
                    if (qr, qc) == (r, c):
                        continue
                    u = occluder(qr, qc)
                    if u is not None:
                        total += max(float(u @ n) - BIAS, 0.0) / (1.0 - BIAS)
                raw[r, c] = total / len(offsets)
    return _masked_blur3(raw, mask)


def hbao_smooth_reference(depth, mask, geometry: ViewGeometry, radius_mm):
    """``hbao_smooth.hbao_smooth_term``: 5x5-mean normals, receiver moved off by 0.5 mm."""
    h, w = depth.shape
    pos = geometry.positions(depth)
    fg = depth < 1.0
    raw_normals = normals_reference(depth, geometry) * fg[..., None]
    normals = raw_normals.copy()
    for r in range(h):
        for c in range(w):
            ys, xs = _window(h, w, r, c, NORMAL_BLUR)
            s = raw_normals[ys, xs].reshape(-1, 3).sum(axis=0)
            if fg[r, c] and np.linalg.norm(s) > 1e-12:
                normals[r, c] = s / np.linalg.norm(s)
    dirs, jitter = direction_table()
    pat = jitter.shape[0]
    raw = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if not mask[r, c]:
                continue
            n = normals[r, c]
            p = pos[r, c] + OFFSET_MM * n
            scale = pos[r, c, 2] / geometry.focal_mm if geometry.perspective else 1.0
            rpx = radius_mm / (geometry.pixel_mm * scale)
            if rpx < 1.0:
                continue
            total = 0.0
            for ox, oy in dirs[r % pat, c % pat]:
                top = 0.0
                for j in range(HBAO_STEPS):
                    t = max(rpx * (j + jitter[r % pat, c % pat]) / HBAO_STEPS, 1.0)
                    qc, qr = int(np.floor(c + ox * t + 0.5)), int(np.floor(r + oy * t + 0.5))
                    if not (0 <= qr < h and 0 <= qc < w):
                        break
                    if not fg[qr, qc]:
                        continue
                    v = pos[qr, qc] - p
                    d = np.linalg.norm(v)
                    if d <= radius_mm and v @ n > 0:
                        top = max(top, float(v @ n / d) ** 2)
                total += top
            raw[r, c] = total / len(dirs[0, 0])
    return _masked_blur3(raw, mask)


def box_weights(n: int, half: float) -> np.ndarray:
    """(n, n): the share of cell i (spanning [i - 0.5, i + 0.5]) in the box [u - h, u + h]."""
    w = np.zeros((n, n))
    for u in range(n):
        for i in range(n):
            w[u, i] = max(min(u + half, i + 0.5) - max(u - half, i - 0.5), 0.0) / (2.0 * half)
    return w


def vom_volume_reference(depth, mask, normal, geometry: ViewGeometry, source, radius_mm):
    """``vom-volume`` from its definition: the transfer function evaluated at every voxel,
    block means by reshaping, the box as explicit per-axis weights, a plain trilinear."""
    from .volume_field import BOX, MAX_ALPHA, OFFSET_MM, field_block

    volume, tf = source.volume, source.tf
    block = field_block(volume, radius_mm)
    spacing = np.asarray(volume.spacing)
    alpha = tf.evaluate(volume.data.astype(np.float64).ravel())[:, 3].reshape(volume.shape)
    sigma = -np.log1p(-np.clip(alpha, 0.0, MAX_ALPHA)) / spacing.min()
    if source.crop is not None:  # outside the crop box: empty
        sigma = np.where(crop_mask(volume, source.crop), sigma, 0.0)
    pad = [(0, -n % block) for n in sigma.shape]
    sigma = np.pad(sigma, pad)
    bz, by, bx = (n // block for n in sigma.shape)
    means = sigma.reshape(bz, block, by, block, bx, block).mean(axis=(1, 3, 5))
    half = BOX * radius_mm / (spacing * block)
    wx, wy, wz = (box_weights(n, h) for n, h in zip((bx, by, bz), half, strict=True))
    grid = np.einsum("zk,yj,xi,kji->zyx", wz, wy, wx, means)
    inv = np.linalg.inv(volume.affine)
    push = 0.5 * radius_mm + min(OFFSET_MM, 0.5 * radius_mm)
    centres = geometry.world_positions(depth) + push * normal.astype(np.float64)
    out = np.zeros(depth.shape)
    for r, c in zip(*np.nonzero(mask), strict=True):
        q = (inv[:3, :3] @ centres[r, c] + inv[:3, 3] - (block - 1) / 2.0) / block
        base = np.floor(q).astype(int)
        f = q - base
        total = 0.0
        for corner in np.ndindex(2, 2, 2):  # (dx, dy, dz); outside the grid counts as 0
            i, j, k = base + corner
            if 0 <= i < bx and 0 <= j < by and 0 <= k < bz:
                w = np.prod(np.where(corner, f, 1.0 - f))
                total += w * grid[k, j, i]
        out[r, c] = 1.0 - np.exp(-radius_mm * total)
    return out
