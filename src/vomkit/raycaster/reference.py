"""A slow, obvious numpy ray caster: the test oracle for every backend.

It follows the same recipe as the numba kernel step by step (same samples, same trilinear
interpolation, same lookup, gradient, Phong terms and compositing) but vectorised over rays
instead of looping, so that disagreement means a bug in one of them.
"""

from __future__ import annotations

import numpy as np

from ..params import LightingParams, RaycastParams
from ..transfer import LookupTable
from .buffers import RayBuffers
from .numba_backend import (
    REFINE_COARSE,
    REFINE_MAX,
    REFINE_PER_VOXEL,
    REFINE_SPLIT,
    SEGMENT_FLAT,
    id_search_steps,
)
from .setup import RaySetup


def trilinear(data: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Trilinear samples of (z, y, x) ``data`` at voxel points ``p`` (..., 3) in (x, y, z)."""
    nz, ny, nx = data.shape
    hi = np.array([nx - 1, ny - 1, nz - 1], dtype=np.float64)
    q = np.clip(p, 0.0, hi)
    base = np.minimum(np.floor(q).astype(np.int64), (hi - 1).astype(np.int64))
    f = q - base
    i, j, k = base[..., 0], base[..., 1], base[..., 2]
    fx, fy, fz = f[..., 0], f[..., 1], f[..., 2]
    d = data.astype(np.float64, copy=False)

    def at(dk, dj, di):
        return d[k + dk, j + dj, i + di]

    c00 = at(0, 0, 0) * (1 - fx) + at(0, 0, 1) * fx
    c01 = at(0, 1, 0) * (1 - fx) + at(0, 1, 1) * fx
    c10 = at(1, 0, 0) * (1 - fx) + at(1, 0, 1) * fx
    c11 = at(1, 1, 0) * (1 - fx) + at(1, 1, 1) * fx
    return (c00 * (1 - fy) + c01 * fy) * (1 - fz) + (c10 * (1 - fy) + c11 * fy) * fz


def central_differences(data: np.ndarray) -> list[np.ndarray]:
    """Per-voxel gradient along x, y, z (index units): (d[i+1] - d[i-1]) / 2, edges clamped."""
    d = data.astype(np.float64)
    out = []
    for axis in (2, 1, 0):  # x, y, z are the array's last, middle and first axes
        p = np.concatenate([d.take([0], axis), d, d.take([-1], axis)], axis=axis)
        n = d.shape[axis]
        out.append(0.5 * (p.take(range(2, n + 2), axis) - p.take(range(n), axis)))
    return out


def normal_codes(data: np.ndarray, gradient_to_world: np.ndarray) -> np.ndarray:
    """Each voxel's octahedral normal code (``normals.encode_normals``), written out."""
    from .normals import GRID, NONE

    # the kernel's differences are twice these: halving is exact, and leaves every direction
    # and every comparison of the encoding as it is
    g = central_differences(data)
    w = np.stack(g, axis=-1) @ np.asarray(gradient_to_world, dtype=np.float64).T
    l1 = np.abs(w).sum(axis=-1)
    ok = l1 > 0.0
    safe = np.where(ok, l1, 1.0)
    x, y = w[..., 0] / safe, w[..., 1] / safe
    lower = w[..., 2] < 0.0
    fx = np.where(lower, (1.0 - np.abs(y)) * np.where(x >= 0.0, 1.0, -1.0), x)
    fy = np.where(lower, (1.0 - np.abs(x)) * np.where(y >= 0.0, 1.0, -1.0), y)
    top = GRID - 1
    u0 = np.minimum(np.floor((fx * 0.5 + 0.5) * top).astype(np.int64), top - 1)
    v0 = np.minimum(np.floor((fy * 0.5 + 0.5) * top).astype(np.int64), top - 1)
    best = np.full(l1.shape, -2.0)
    code = np.zeros(l1.shape, dtype=np.int64)
    for du in range(2):  # of the 4 grid points around the folded point, the nearest
        for dv in range(2):
            qu, qv = u0 + du, v0 + dv
            cx, cy = qu / top * 2.0 - 1.0, qv / top * 2.0 - 1.0
            cz = 1.0 - np.abs(cx) - np.abs(cy)
            low = cz < 0.0
            cx, cy = (
                np.where(low, (1.0 - np.abs(cy)) * np.where(cx >= 0.0, 1.0, -1.0), cx),
                np.where(low, (1.0 - np.abs(cx)) * np.where(cy >= 0.0, 1.0, -1.0), cy),
            )
            n = np.sqrt(cx * cx + cy * cy + cz * cz)
            dot = (cx / n) * w[..., 0] + (cy / n) * w[..., 1] + (cz / n) * w[..., 2]
            better = dot > best
            best = np.where(better, dot, best)
            code = np.where(better, qu * GRID + qv, code)
    return np.where(ok, code, NONE).astype(np.uint16)


def voxel_terms(data, gradient_to_world, light, half, lighting: LightingParams):
    """(diffuse factor, specular term) at every voxel, from its normal code: Phong at the
    voxels, as ``normals.phong_table`` tabulates it."""
    from .normals import decode_normals

    n = decode_normals(normal_codes(data, gradient_to_world))  # zeros: no normal
    diff, spec = _phong(n.reshape(-1, 3), light, half, lighting)
    return diff.reshape(n.shape[:-1]), spec.reshape(n.shape[:-1])


def _phong(gw, light, half, lighting: LightingParams):
    """(diffuse factor, specular term) of the directions ``gw`` (N, 3) (world gradients, or
    the codes' unit vectors) with the half vectors ``half`` (one, or one each), two-sided
    (``ambient + diffuse`` and 0 where a direction vanishes)."""
    gl = np.linalg.norm(gw, axis=1)
    ok = gl > 1e-12
    safe = np.where(ok, gl, 1.0)
    ndl = np.abs(gw @ light) / safe
    ndh = np.abs((gw * half).sum(axis=1)) / safe
    diff = np.where(ok, lighting.ambient + lighting.diffuse * ndl,
                    lighting.ambient + lighting.diffuse)  # fmt: skip
    spec = np.where(ok, lighting.specular * ndh**lighting.shininess, 0.0)
    return diff, spec


def nearest(labels: np.ndarray, p: np.ndarray) -> np.ndarray:
    nz, ny, nx = labels.shape
    idx = np.floor(p + 0.5).astype(np.int64)
    i = np.clip(idx[..., 0], 0, nx - 1)
    j = np.clip(idx[..., 1], 0, ny - 1)
    k = np.clip(idx[..., 2], 0, nz - 1)
    return labels[k, j, i]


def _segments(seg, length, prev, act, u, li, f, s, acc_a, threshold):
    """Pre-integrated segments ending at sample ``s`` of rays ``act`` (table positions ``u``):
    their RGBA (color as the segment's extinction-weighted mean) and how far before the
    sample, in steps, the accumulated opacity ``acc_a`` crosses ``threshold`` in them; the
    rays' sample before (``prev``) moves on to this one."""
    f = f[:, 0]
    integ = seg[li] + f[:, None] * (seg[li + 1] - seg[li])  # (T, K_r, K_g, K_b)
    du = u - prev[act, 0]
    diff = integ - prev[act, 1:]
    flat = np.abs(du) < SEGMENT_FLAT
    diff[flat] = (seg[li + 1] - seg[li])[flat]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(flat, diff[:, 0], diff[:, 0] / np.where(flat, 1.0, du))
        if s == 0:
            slope[:] = 0.0  # no segment before the first sample
        slope = np.where(slope > 0, slope, 0.0)
        sigma = length * slope
        a = -np.expm1(-sigma)
        per = np.where(slope > 0, diff[:, 0], 1.0)[:, None]
        color = np.where(slope[:, None] > 0, diff[:, 1:] / per, 0.0)
        rest = 1.0 - threshold
        x = np.log((1.0 - acc_a) / rest) / np.where(sigma > 0, sigma, 1.0) if rest > 0 else 1.0
        back = 1.0 - np.minimum(x, 1.0)
    prev[act, 0] = u
    prev[act, 1:] = integ
    return np.concatenate([color, a[:, None]], axis=1), a, np.where(a > 0, back, 0.0)


def refined_crossing(data, lut: LookupTable, p, v, acc0, threshold, back) -> float:
    """The depth refinement of one ray (``numba_backend._refined_crossing`` and its rounds,
    written out): how far past its sample at voxel point ``p`` (step ``v`` voxels, ``acc0``
    accumulated before it) the fine samples find the crossing of ``threshold``, in steps."""
    rest = 1.0 - threshold
    if rest <= 0.0 or acc0 >= threshold:
        return 0.0
    table = lut.table.astype(np.float64)
    nlut = table.shape[0]

    def opacity(point):
        value = trilinear(data, np.asarray(point, np.float64)[None])[0]
        u = min(max((value - lut.lo) * lut.inv_step, 0.0), nlut - 1.0)
        li = min(int(u), nlut - 2)
        return table[li, 3] * (1.0 - (u - li)) + table[li + 1, 3] * (u - li)

    n = min(max(int(np.ceil(np.linalg.norm(v) * REFINE_COARSE - 1e-3)), 1), REFINE_MAX)
    finest = n * max(REFINE_PER_VOXEL // REFINE_COARSE, 1)
    need = np.log((1.0 - acc0) / rest)
    if back:
        a = opacity(p - v)
        if 0.0 < a < 1.0:
            need -= np.log1p(-a)

    def one_round(ext, base, per, count):
        target = np.exp(-(need - ext) * per)
        product = last = 1.0
        ahead = last_start = base
        for m in range(count):
            start = base + m / per
            ahead = start + 0.5 / per
            clear = 1.0 - min(max(opacity(p + ahead * v), 0.0), 1.0)
            if product * clear <= target:
                return (m, start, ext - np.log(product) / per, ahead, last_start,
                        ext - np.log(last) / per)  # fmt: skip
            last, last_start = product, start
            product *= clear
        return -1, base, ext, ahead, last_start, ext

    m, start, ext, ahead, last_start, last_ext = one_round(0.0, -0.5 - back, n, n * (2 + back))
    if m < 0:
        return 0.0
    per = n
    while per < finest:
        before = m > 0
        per *= REFINE_SPLIT
        found = one_round(ext, start, per, REFINE_SPLIT)
        if found[0] == 0 and before:
            found = one_round(last_ext, last_start, per, 2 * REFINE_SPLIT)
        if found[0] < 0:
            return found[3]
        m, start, ext, ahead, last_start, last_ext = found
    return ahead


def raycast_reference(
    data: np.ndarray,
    labels: np.ndarray | None,
    lut: LookupTable,
    rays: RaySetup,
    raycast_params: RaycastParams,
    lighting: LightingParams,
    *,
    normals: bool = False,
) -> RayBuffers:
    height, width = rays.t_enter.shape
    n = height * width
    o = rays.origin.reshape(n, 3)
    d = rays.direction.reshape(n, 3)
    v = -rays.view_dir.reshape(n, 3)
    t0 = rays.t_enter.ravel()
    t1 = rays.t_exit.ravel()
    z0 = rays.z0.ravel()
    dz = rays.dz.ravel()
    light = rays.light
    half = light + v
    norm = np.linalg.norm(half, axis=1, keepdims=True)
    half = np.where(norm > 0, half / np.where(norm > 0, norm, 1.0), half)

    acc = np.zeros((n, 4))
    hit = np.zeros(n, dtype=bool)
    hit_z = np.ones(n)
    hit_id = np.zeros(n, dtype=np.int64)
    alive = t1 >= t0
    n_steps = rays.sample_counts().ravel()
    step = rays.steps().ravel()  # each ray's (pre-integration: whole segments)
    table = lut.table.astype(np.float64)
    nlut = table.shape[0]
    at_voxels = lighting.at_voxels
    grad = central_differences(data) if (lighting.enabled and not at_voxels) or normals else None
    if at_voxels:
        from .normals import frame_half

        terms = voxel_terms(data, rays.gradient_to_world, light,
                            frame_half(light, rays.view_dir), lighting)  # fmt: skip
    nsum = np.zeros((n, 3))
    seg = lut.segments
    refine = raycast_params.refine_depth and seg is None
    prev = np.zeros((n, 5))  # pre-integration: the sample before (u, T, K)
    for s in range(int(n_steps.max(initial=0))):
        act = np.flatnonzero(alive & (s < n_steps))
        if act.size == 0:
            break
        t = t0[act] + s * step[act]
        p = o[act] + t[:, None] * d[act]
        val = trilinear(data, p)
        u = np.clip((val - lut.lo) * lut.inv_step, 0.0, nlut - 1.0)
        li = np.minimum(u.astype(np.int64), nlut - 2)
        f = (u - li)[:, None]
        if seg is None:
            rgba = table[li] * (1 - f) + table[li + 1] * f
            a = rgba[:, 3]
            back = np.zeros_like(a)
        else:
            length = lut.segment_length * (step[act] / rays.step_mm)
            rgba, a, back = _segments(seg, length, prev, act, u, li, f, s, acc[act, 3],
                                      raycast_params.opacity_threshold)  # fmt: skip
        keep = a > 0
        act, t, p, rgba, a, back = act[keep], t[keep], p[keep], rgba[keep], a[keep], back[keep]
        h = step[act]
        c = rgba[:, :3]
        w = (1.0 - acc[act, 3]) * a
        if grad is not None and act.size:
            # Trilinear interpolation of per-voxel central differences (edges clamped).
            g = np.stack([trilinear(c, p) for c in grad], axis=1)
            gw = g @ rays.gradient_to_world.T
        if normals and act.size:
            # Facing the viewer (against the view direction), weighted, until the hit.
            facing = np.where((np.einsum("ij,ij->i", gw, v[act]) < 0)[:, None], -gw, gw)
            before = ~hit[act]
            nsum[act[before]] += w[before, None] * facing[before]
        if at_voxels and act.size:
            # Phong at the 8 voxels around the sample, interpolated.
            diff, spec = trilinear(terms[0], p), trilinear(terms[1], p)
            if seg is not None:  # a segment: the mean of its two ends' terms
                front = p - h[:, None] * d[act]
                diff = 0.5 * (diff + trilinear(terms[0], front))
                spec = 0.5 * (spec + trilinear(terms[1], front))
            c = c * diff[:, None] + spec[:, None]
        elif lighting.enabled and act.size:
            diff, spec = _phong(gw, light, half[act], lighting)
            if seg is not None:  # a segment: the mean of its two ends' terms
                front = p - h[:, None] * d[act]
                gf = np.stack([trilinear(axis, front) for axis in grad], axis=1)
                fdiff, fspec = _phong(gf @ rays.gradient_to_world.T, light, half[act], lighting)
                diff, spec = 0.5 * (diff + fdiff), 0.5 * (spec + fspec)
            c = c * diff[:, None] + spec[:, None]
        acc[act, :3] += w[:, None] * c
        acc[act, 3] += w
        new_hit = ~hit[act] & (acc[act, 3] >= raycast_params.opacity_threshold)
        idx = act[new_hit]
        hit[idx] = True
        if refine:  # finer samples through the crossing sample's step (back < 0: after it)
            acc0 = acc[idx, 3] - w[new_hit]
            back[new_hit] = [
                -refined_crossing(data, lut, p[new_hit][r], d[i] * rays.step_mm, acc0[r],
                                  raycast_params.opacity_threshold, 1 if s > 0 else 0)
                for r, i in enumerate(idx)
            ]  # fmt: skip
        # Pre-integration: the crossing inside the segment, ``back`` of a step before.
        h_hit = h[new_hit]
        th = t[new_hit] - back[new_hit] * h_hit
        hit_z[idx] = np.clip(z0[idx] + th * dz[idx], 0.0, 1.0)
        if labels is not None:
            found = nearest(labels, o[idx] + th[:, None] * d[idx])
            for m in range(1, id_search_steps(raycast_params) + 1):
                miss = found == 0
                if not miss.any():
                    break
                tm = th[miss] + m * h_hit[miss]
                found[miss] = nearest(labels, o[idx[miss]] + tm[:, None] * d[idx[miss]])
            hit_id[idx] = found
        alive[act[acc[act, 3] >= raycast_params.termination]] = False

    color = np.minimum(acc, 1.0).reshape(height, width, 4).astype(np.float32)
    normal = None
    if normals:
        length = np.linalg.norm(nsum, axis=1, keepdims=True)
        unit = np.where(length > 1e-12, nsum / np.where(length > 1e-12, length, 1.0), v)
        normal = np.where(hit[:, None], unit, 0.0).reshape(height, width, 3).astype(np.float32)
    return RayBuffers(
        color=color,
        depth=hit_z.reshape(height, width).astype(np.float32),
        ids=hit_id.reshape(height, width).astype(np.int32),
        normal=normal,
    )
