"""Per-voxel normals in 16 bits, and the Phong terms of every code for one frame.

Lighting evaluates Phong's terms at the 8 voxels around a sample and interpolates them
trilinearly (``LightingParams.shade_at = "voxels"``): the terms are then a smooth,
bounded function of the sample's position, and the lit picture converges with the step as
the flat one does. Evaluated at each sample from the interpolated gradient
(``"samples"``), the direction of a faint tissue's noisy gradient changes from sample
position to sample position, and so does its shading.

So that the terms cost two table reads a voxel, each voxel's normal is encoded once per
volume (:func:`encode_normals`): its central differences (the kernels', edges clamped),
carried to world axes by the volume's gradient matrix, as an *octahedral* code (the unit
vector's point on the octahedron ``|x| + |y| + |z| = 1``, the lower half folded over the
upper, on a grid of ``GRID`` x ``GRID`` points: 0.3 degrees from the direction on average,
at most 0.65;
``NONE`` where the differences are all zero; of the 4 grid points around a direction, the
nearest). Each frame tabulates the terms of every code
(:func:`phong_table`) for its light and the half vector of its view direction.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
from numba import njit

from ..pool import split

GRID = 255  # points per axis of the octahedral grid (GRID**2 < 65535)
NONE = 65535  # the code of a voxel whose differences are all zero
CODES = 65536


@njit(cache=True, nogil=True, inline="always")
def _grid_point(qu, qv):
    """The unit vector of grid point (qu, qv) (``decode_normals``)."""
    x = qu / (GRID - 1) * 2.0 - 1.0
    y = qv / (GRID - 1) * 2.0 - 1.0
    z = 1.0 - abs(x) - abs(y)
    if z < 0.0:
        fx = (1.0 - abs(y)) * (1.0 if x >= 0.0 else -1.0)
        y = (1.0 - abs(x)) * (1.0 if y >= 0.0 else -1.0)
        x = fx
    n = math.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


@njit(cache=True, nogil=True)  # no fastmath: the codes are exact, as numpy has them
def _encode_kernel(data, gmat, out, k0, k1):
    nz, ny, nx = data.shape
    top = GRID - 1
    for k in range(k0, k1):
        km = max(k - 1, 0)
        kp = min(k + 1, nz - 1)
        for j in range(ny):
            jm = max(j - 1, 0)
            jp = min(j + 1, ny - 1)
            for i in range(nx):
                im = max(i - 1, 0)
                ip = min(i + 1, nx - 1)
                gx = float(data[k, j, ip]) - float(data[k, j, im])
                gy = float(data[k, jp, i]) - float(data[k, jm, i])
                gz = float(data[kp, j, i]) - float(data[km, j, i])
                wx = gmat[0, 0] * gx + gmat[0, 1] * gy + gmat[0, 2] * gz
                wy = gmat[1, 0] * gx + gmat[1, 1] * gy + gmat[1, 2] * gz
                wz = gmat[2, 0] * gx + gmat[2, 1] * gy + gmat[2, 2] * gz
                l1 = abs(wx) + abs(wy) + abs(wz)
                if not l1 > 0.0:
                    out[k, j, i] = NONE
                    continue
                x = wx / l1
                y = wy / l1
                if wz < 0.0:  # the lower half folded over the upper
                    fx = (1.0 - abs(y)) * (1.0 if x >= 0.0 else -1.0)
                    y = (1.0 - abs(x)) * (1.0 if y >= 0.0 else -1.0)
                    x = fx
                # Of the 4 grid points around the folded point, the nearest in direction.
                u0 = min(int((x * 0.5 + 0.5) * top), top - 1)
                v0 = min(int((y * 0.5 + 0.5) * top), top - 1)
                best = -2.0
                code = 0
                for du in range(2):
                    for dv in range(2):
                        cx, cy, cz = _grid_point(u0 + du, v0 + dv)
                        dot = cx * wx + cy * wy + cz * wz
                        if dot > best:
                            best = dot
                            code = (u0 + du) * GRID + v0 + dv
                out[k, j, i] = code


def encode_normals(data: np.ndarray, gradient_to_world: np.ndarray) -> np.ndarray:
    """uint16 (z, y, x): each voxel's normal code. ``data``: the voxels as the kernels read
    them (or any real array); ``gradient_to_world``: the 3x3 that carries a gradient in
    voxel index units to world axes (``RaySetup.gradient_to_world``)."""
    data = np.ascontiguousarray(data)
    out = np.empty(data.shape, dtype=np.uint16)
    gmat = np.ascontiguousarray(gradient_to_world, dtype=np.float64)
    split(data.shape[0], lambda k0, k1: _encode_kernel(data, gmat, out, k0, k1))
    return out


def decode_normals(codes: np.ndarray) -> np.ndarray:
    """(..., 3) unit vectors of ``codes`` (zeros for :data:`NONE` and unused codes)."""
    codes = np.asarray(codes, dtype=np.int64)
    valid = codes < GRID * GRID
    q = np.where(valid, codes, 0)
    x = (q // GRID) / (GRID - 1) * 2.0 - 1.0
    y = (q % GRID) / (GRID - 1) * 2.0 - 1.0
    z = 1.0 - np.abs(x) - np.abs(y)
    lower = z < 0.0
    fx = np.where(lower, (1.0 - np.abs(y)) * np.where(x >= 0.0, 1.0, -1.0), x)
    fy = np.where(lower, (1.0 - np.abs(x)) * np.where(y >= 0.0, 1.0, -1.0), y)
    n = np.stack([fx, fy, z], axis=-1)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
    return np.where(valid[..., None], n, 0.0)


_UNITS = decode_normals(np.arange(CODES))  # every code's unit vector (zeros: none)


def frame_half(light: np.ndarray, view_dir: np.ndarray) -> np.ndarray:
    """The half vector between the light and the frame's view (the mean of its rays'
    directions: a perspective frame's centre), as every code's specular term uses it."""
    rays = np.asarray(view_dir, dtype=np.float64).reshape(-1, 3)
    # per component (a strided sum each): ``mean(axis=0)`` over the rows took 4.8 ms at
    # 512x512, a lit frame's largest cost outside its kernels; this 0.5 ms
    v = np.array([rays[:, a].sum() for a in range(3)]) / max(rays.shape[0], 1)
    v /= max(float(np.linalg.norm(v)), 1e-300)
    h = np.asarray(light, dtype=np.float64) - v
    n = float(np.linalg.norm(h))
    return h / n if n > 0.0 else h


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


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def phong_terms(wx, wy, wz, light, hx, hy, hz, ka, kd, ks, shininess, shininess_int):
    """Phong's diffuse factor and specular term of the direction (wx, wy, wz) (a sample's
    gradient, or a code's unit vector), two-sided: ``ka + kd`` and 0 where it vanishes."""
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
    return diff, spec


@njit(cache=True, nogil=True)
def _table_kernel(units, light, half, ka, kd, ks, shininess, shininess_int, out, c0, c1):
    for c in range(c0, c1):  # a code without a normal (zeros) is lit as facing the light
        out[c, 0], out[c, 1] = phong_terms(units[c, 0], units[c, 1], units[c, 2], light,
                                           half[0], half[1], half[2], ka, kd, ks, shininess,
                                           shininess_int)  # fmt: skip


_LAST_TABLE: list = [None, None]  # the last table made, and its key


def phong_table(light: np.ndarray, half: np.ndarray, ambient: float, diffuse: float,
                specular: float, shininess: float) -> np.ndarray:  # fmt: skip
    """float64 (CODES, 2), read-only: the diffuse factor ``ambient + diffuse |n.l|`` and the
    specular term ``specular |n.h| ** shininess`` of every code (two-sided, as the kernels
    light); ``ambient + diffuse`` and 0 where there is no normal. The last one made is kept
    (a frame that does not move the light makes none)."""
    light = np.ascontiguousarray(light, dtype=np.float64)
    half = np.ascontiguousarray(half, dtype=np.float64)
    key = (light.tobytes(), half.tobytes(), float(ambient), float(diffuse), float(specular),
           float(shininess))  # fmt: skip
    if _LAST_TABLE[1] == key:
        return _LAST_TABLE[0]
    whole = whole_exponent(shininess)
    table = np.empty((CODES, 2))
    terms = (light, half, float(ambient), float(diffuse), float(specular), float(shininess),
             whole, table)  # fmt: skip
    split(CODES, lambda c0, c1: _table_kernel(_UNITS, *terms, c0, c1))
    table.flags.writeable = False
    _LAST_TABLE[:] = [table, key]
    return table


_CODES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def voxel_codes(voxels, gradient_to_world: np.ndarray) -> np.ndarray:
    """:func:`encode_normals` of ``voxels`` (``voxels.KernelVoxels``), made once per set of
    voxels and gradient matrix (a volume's affine) and kept while the voxels live."""
    key = np.asarray(gradient_to_world, dtype=np.float64).tobytes()
    cached = _CODES.get(voxels)
    if cached is None or cached[0] != key:
        cached = _CODES[voxels] = (key, encode_normals(voxels.data, gradient_to_world))
    return cached[1]


def compile_now() -> None:
    """Compile (or load from numba's cache) the encoding and table kernels: every scan
    reaches the first as int16 (``voxels``), so a tiny array compiles what any volume
    needs."""
    encode_normals(np.zeros((3, 3, 3), np.int16), np.eye(3))
    phong_table(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]), 0.1, 0.9, 0.2, 10.0)
