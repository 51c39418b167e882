"""Slow, obvious numpy versions of every operator: the test oracle for the numba kernels.

Window sums are taken by slicing, the plane by ``numpy.linalg.lstsq`` over the window's
foreground pixels, the screen-space samples by plain Python loops. Only for tiny buffers.
"""

from __future__ import annotations

import numpy as np

from ..camera import ViewGeometry
from ..crop import crop_mask
from .hbao_smooth import NORMAL_BLUR, OFFSET_MM, direction_table
from .inputs import OperatorInput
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


def _trilinear_reference(grid, q):
    """``grid`` (z, y, x) at the point q = (x, y, z); 0 beyond its outer cell centres."""
    base = np.floor(q).astype(int)
    if (base < 0).any() or (base + 1 >= np.array(grid.shape[::-1])).any():
        return 0.0
    f = q - base
    total = 0.0
    for corner in np.ndindex(2, 2, 2):  # (dx, dy, dz)
        i, j, k = base + corner
        total += np.prod(np.where(corner, f, 1.0 - f)) * grid[k, j, i]
    return total


def _distance_reference(outside: np.ndarray, cell_mm) -> np.ndarray:
    """(z, y, x): each cell centre's distance (mm; cells ``cell_mm`` x y z apart) to the
    nearest ``outside`` one, by brute force over the outside cells with a cell of the material
    beside them (the nearest outside cell always has one: its neighbour towards the point
    would be nearer otherwise)."""
    inside = ~outside
    beside = np.zeros_like(outside)
    for axis in range(3):
        for shift in (1, -1):
            beside |= np.roll(inside, shift, axis=axis)  # the grid's rim is outside (padding)
    sites = np.argwhere(outside & beside) * np.asarray(cell_mm, dtype=np.float64)[::-1]
    dist = np.zeros(outside.shape)
    cells = np.argwhere(inside)
    for part in np.array_split(cells, max(1, len(cells) // 256)):
        d2 = ((part[:, None, :] * np.asarray(cell_mm)[::-1] - sites[None]) ** 2).sum(-1)
        dist[tuple(part.T)] = np.sqrt(d2.min(axis=1)) if len(sites) else np.inf
    return dist


def vom_volume_reference(depth, mask, normal, geometry: ViewGeometry, source, radius_mm):
    """``vom-volume`` from its definition: the transfer function evaluated at every voxel,
    block means by reshaping, each box as explicit per-axis weights, the distance to the
    outside by brute force, the way out of the material and the boxes' trilinear lookups in
    plain Python."""
    from . import volume_field as vf

    volume, tf = source.volume, source.tf
    spacing = np.asarray(volume.spacing)
    alpha = tf.evaluate(volume.data.astype(np.float64).ravel())[:, 3].reshape(volume.shape)
    sigma = -np.log1p(-np.clip(alpha, 0.0, vf.MAX_ALPHA)) / spacing.min()
    if source.crop is not None:  # outside the crop box: empty
        sigma = np.where(crop_mask(volume, source.crop), sigma, 0.0)
    inv = np.linalg.inv(volume.affine)

    def blocks(block):  # (means, padded means, world -> padded block coordinates)
        bx, by, bz = block
        s = np.pad(sigma, [(0, -n % b) for n, b in zip(sigma.shape, (bz, by, bx), strict=True)])
        nz, ny, nx = (n // b for n, b in zip(s.shape, (bz, by, bx), strict=True))
        means = s.reshape(nz, bz, ny, by, nx, bx).mean(axis=(1, 3, 5))
        b = np.array(block, dtype=np.float64)
        offset = inv[:3, 3] - (b - 1) / 2
        return means, np.pad(means, 1), lambda w: (inv[:3, :3] @ w + offset) / b + 1

    box_block = vf.field_block(volume, radius_mm)
    means, _, box_coords = blocks(box_block)
    _, march, march_coords = blocks(vf.field_block(volume, 0.0))
    block_mm = spacing * np.array(box_block)
    grids = []
    for box in vf.NESTED:
        half = box * radius_mm / block_mm
        nz, ny, nx = means.shape
        wx, wy, wz = (box_weights(n, h) for n, h in zip((nx, ny, nz), half, strict=True))
        # optimize: one axis at a time (a 4-operand einsum would loop over all six indices)
        grids.append(np.pad(np.einsum("zk,yj,xi,kji->zyx", wz, wy, wx, means, optimize=True), 1))
    sigma_out = -np.log1p(-vf.OUT_OF_MATERIAL) / spacing.min()
    dist = _distance_reference(march < sigma_out, spacing * np.array(vf.field_block(volume, 0.0)))
    dist = np.minimum(np.rint(dist / vf.DIST_UNIT_MM), 255) * vf.DIST_UNIT_MM  # as stored

    def leave(p, n):  # sphere tracing on the distance field
        t = 0.0
        for _ in range(vf.TRACE_STEPS):
            d = _trilinear_reference(dist, march_coords(p + t * n))
            t += d
            if t > vf.MAX_PUSH_MM:
                return None
            if d <= vf.TRACE_TOLERANCE_MM:
                return t
        return None

    to_world = geometry.to_world
    points = geometry.world_positions(depth)
    out = np.zeros(depth.shape)
    for r, c in zip(*np.nonzero(mask), strict=True):
        p = points[r, c]
        n = normal[r, c].astype(np.float64)
        t = leave(p, n)
        if t is None:  # towards the viewer, back along the ray
            ray = p - to_world[:, 3] if geometry.perspective else to_world[:, 2]
            n = -ray / np.linalg.norm(ray)
            t = leave(p, n)
            t = vf.MAX_PUSH_MM if t is None else t
        q = p + t * n
        # |n|_1 over the grid's axes and vf.REACH of the block the trilinear lookup reaches: the
        # grown box touches the plane through q.
        axes = np.abs(inv[:3, :3] @ n * spacing)
        reach = vf.REACH * (axes * block_mm).sum()
        total = sum(
            w * _trilinear_reference(g, box_coords(q + (box * radius_mm * axes.sum() + reach) * n))
            for box, w, g in zip(vf.NESTED, vf.WEIGHTS, grids, strict=True)
        )
        out[r, c] = 1.0 - np.exp(-radius_mm * total)
    return out


def vom(i: OperatorInput) -> np.ndarray:
    return sat_term_reference(i.depth, i.mask, i.window_px, plane=False)


def vom_clamped(i: OperatorInput) -> np.ndarray:
    return sat_term_reference(i.depth, i.mask, i.window_px, plane=False, clamp=i.radius_depth)


def vom_plane(i: OperatorInput) -> np.ndarray:
    return sat_term_reference(i.depth, i.mask, i.window_px, plane=True, clamp=i.radius_depth)


def ssao(i: OperatorInput) -> np.ndarray:
    return screen_space_reference(i.depth, i.mask, i.geometry, i.radius_mm, hbao=False)


def hbao(i: OperatorInput) -> np.ndarray:
    return screen_space_reference(i.depth, i.mask, i.geometry, i.radius_mm, hbao=True)


def hbao_smooth(i: OperatorInput) -> np.ndarray:
    return hbao_smooth_reference(i.depth, i.mask, i.geometry, i.radius_mm)


def vom_volume(i: OperatorInput) -> np.ndarray:
    return vom_volume_reference(i.depth, i.mask, i.normal, i.geometry, i.source, i.radius_mm)
