"""``vom-volume``: the VOM idea (a box mean from summed-area tables) moved into the volume.

The paper's VOM averages *depth* over a screen-space window; the ground truth it stands in for
is the obscurance of the volume around the surface point. This operator reads the volume
instead, after Schlegel, Makhinya and Pajarola (2011, extinction-based shading from a 3-D
summed-area table), reduced to one lookup a pixel:

1. **Extinction field** (once per volume and transfer function): the transfer function's
   opacity per voxel ``alpha`` becomes extinction per mm, ``sigma = -ln(1 - alpha) / s``
   (``s`` the finest voxel spacing, the opacities' unit), averaged over blocks of
   ``block``³ voxels: the largest power of two that leaves the box (below) at least two
   blocks in half-size, doubled while the grid has more than ``MAX_BLOCKS`` blocks.
2. **Box filter** (once per radius ``R``): the mean of ``sigma`` over a cube of half-size
   ``BOX * R`` around every block centre, separable running sums with fractional ends: a 3-D
   summed-area table read at fractional corners. Its cost does not depend on ``R``.
3. **Per pixel** (every re-shade): the depth sample's world point ``p`` (from the depth and
   the view geometry) and normal ``n`` (the ray caster's normal buffer); the box centre
   ``c = p + n (R / 2 + offset)`` lies in front of the surface, where the hemisphere the
   ground truth samples is; ``term = 1 - exp(-R * mean_sigma(c))``: the transmittance of a
   path of length ``R`` through the box's mean extinction, one trilinear lookup.

The constants come from the study in ``benchmarks/README.md`` (mean Pearson r against the
ground truth over the benchmark scans): a box of half-size ``0.9 * (R / 2) / 1.3`` (it fits
in the half space in front of a surface of any orientation but the most diagonal), the box
moved ``offset = min(3 mm, R / 2)`` off the depth sample (which lies inside the material, as
the ray caster's threshold crossing does), one box rather than several along the normal.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..camera import ViewGeometry
from ..crop import crop_arrays
from ..pool import split
from ..transfer import TransferFunction
from ..volume import Volume

BOX = 0.9 * 0.5 / 1.3  # box half-size / R
OFFSET_MM = 3.0
MAX_ALPHA = 0.999  # opacity clamp before -ln(1 - alpha): an opaque voxel has finite extinction
MAX_BLOCKS = 1 << 24  # blocks of a field (float32: 64 MB); larger volumes use larger blocks


@dataclass(frozen=True, eq=False)
class ExtinctionField:
    """Mean extinction per mm over blocks of the volume, and how to find a world point in it.

    Attributes:
        sigma: (bz, by, bx) float32, mean extinction (1/mm) over each block of ``block``³
            voxels; voxels outside the volume (or the crop box) count as empty.
        block: voxels per block side.
        world_to_block: (3, 4) float64, world mm -> block coordinates (x, y, z), block
            centres at integers.
        block_mm: (3,) float64, a block's size in mm along x, y, z (for the box's half-size).
    """

    sigma: np.ndarray
    block: int
    world_to_block: np.ndarray
    block_mm: np.ndarray
    _filtered: dict = field(default_factory=dict, repr=False)

    def half_blocks(self, radius_mm: float) -> np.ndarray:
        """The box's half-size for radius ``radius_mm``, in blocks along x, y, z."""
        return BOX * float(radius_mm) / self.block_mm

    def filtered(self, radius_mm: float) -> np.ndarray:
        """The box-filtered field for radius ``radius_mm`` (kept for the last two radii),
        padded with one empty block on every side."""
        key = round(float(radius_mm), 6)
        grid = self._filtered.get(key)
        if grid is None:
            grid = np.pad(box_mean(self.sigma, self.half_blocks(radius_mm)), 1)
            if len(self._filtered) >= 2:  # a slider drag makes many radii: keep two
                self._filtered.pop(next(iter(self._filtered)))
            self._filtered[key] = grid
        return grid


@njit(cache=True, nogil=True)
def _block_means(data, table, lo, inv_step, block, out, r0, r1, box, affine):
    """Mean of ``table[value]`` (linear between entries) over each block (outside = 0).

    ``box``: None, or the crop box ``[[x0, y0, z0], [x1, y1, z1]]`` in world mm; a voxel
    whose centre (``affine``, (3, 4) voxel -> world) lies outside it counts as empty."""
    nz, ny, nx = data.shape
    bz, by, bx = out.shape
    n = table.shape[0]
    norm = 1.0 / (block * block * block)
    for kb in range(r0, r1):  # block slices r0..r1-1
        for jb in range(by):
            for ib in range(bx):
                total = 0.0
                for k in range(kb * block, min((kb + 1) * block, nz)):
                    for j in range(jb * block, min((jb + 1) * block, ny)):
                        for i in range(ib * block, min((ib + 1) * block, nx)):
                            if box is not None:
                                outside = False
                                for a in range(3):
                                    w = affine[a, 0] * i + affine[a, 1] * j
                                    w += affine[a, 2] * k + affine[a, 3]
                                    if w < box[0, a] or w > box[1, a]:
                                        outside = True
                                if outside:
                                    continue
                            u = min(max((data[k, j, i] - lo) * inv_step, 0.0), n - 1.0)
                            li = min(int(u), n - 2)
                            f = u - li
                            total += table[li] * (1.0 - f) + table[li + 1] * f
                out[kb, jb, ib] = total * norm


def field_block(volume: Volume, radius_mm: float) -> int:
    """Voxels per block side of the field for radius ``radius_mm`` (see the module doc)."""
    finest = min(volume.spacing)
    block = 1
    while 2 * block * finest <= BOX * float(radius_mm) / 2.0:
        block *= 2
    while math.prod(-(-n // block) for n in volume.shape) > MAX_BLOCKS:
        block *= 2
    return block


def extinction_field(
    volume: Volume, tf: TransferFunction, block: int = 2, *, cache: bool = True, crop=None
) -> ExtinctionField:
    """The extinction field of ``volume`` under ``tf`` in blocks of ``block``³ voxels (cached
    per block size for the last transfer function and crop of each volume; ``cache=False``
    builds a new one and keeps nothing). ``crop``: None, or the crop box in world mm
    (``vomkit.crop``): the voxels whose centres lie outside it count as empty."""
    lo, hi = volume.value_range
    integers = bool(np.issubdtype(volume.data.dtype, np.integer))
    lut = tf.lookup_table(lo, hi, 1.0, integers=integers)  # opacity per voxel of travel
    alpha = np.clip(lut.table[:, 3].astype(np.float64), 0.0, MAX_ALPHA)
    spacing = np.asarray(volume.spacing)  # mm per index step, x y z
    sigma_table = -np.log1p(-alpha) / float(spacing.min())
    key = (lut.lo, lut.inv_step, sigma_table.tobytes(), None if crop is None else tuple(crop))
    cached = _FIELDS.get(volume) if cache else None
    if cached is None or cached[0] != key:
        cached = (key, {})
        if cache:
            _FIELDS[volume] = cached
    fields = cached[1]
    if block in fields:
        return fields[block]
    grid = np.empty(tuple(-(-n // block) for n in volume.shape), dtype=np.float32)
    data = np.ascontiguousarray(volume.data)
    box = None if crop is None else np.stack(crop_arrays(crop))
    affine = np.ascontiguousarray(volume.affine[:3])
    args = (data, sigma_table, lut.lo, lut.inv_step, block, grid)
    split(grid.shape[0], lambda r0, r1: _block_means(*args, r0, r1, box, affine))
    # world -> voxel index -> block coordinates (block i's centre is voxel i*b + (b-1)/2).
    inv = np.linalg.inv(volume.affine)[:3]
    world_to_block = (inv - np.array([0.0, 0.0, 0.0, (block - 1) / 2.0])) / block
    fields[block] = ExtinctionField(grid, block, world_to_block, spacing * block)
    return fields[block]


_FIELDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True, eq=False)
class VolumeSource:
    """What the object-space operators read beside the buffers: the volume and the transfer
    function of the frame (``Frame.source``), and its crop box (None, or world mm: outside
    it the volume counts as empty). It keeps the fields it was given, so a re-shade does not
    tabulate the transfer function again to find them in the cache."""

    volume: Volume
    tf: TransferFunction
    crop: tuple[float, ...] | None = None
    _fields: dict = field(default_factory=dict, repr=False)

    def field(self, radius_mm: float) -> ExtinctionField:
        block = field_block(self.volume, radius_mm)
        found = self._fields.get(block)
        if found is None:
            found = extinction_field(self.volume, self.tf, block, crop=self.crop)
            self._fields[block] = found
        return found


@njit(cache=True, nogil=True, inline="always")
def _ends(t, half, n):
    """The box [t - half, t + half] around cell centre t, as running-sum positions (cell i
    spans [i - 0.5, i + 0.5], so its left edge is position i), clamped to [0, n]: each end's
    cell and fraction."""
    lo = min(max(t - half + 0.5, 0.0), float(n))
    hi = min(max(t + half + 0.5, 0.0), float(n))
    a = min(int(lo), n - 1)
    b = min(int(hi), n - 1)
    return a, lo - a, b, hi - b


@njit(cache=True, nogil=True)
def _box_axis(src, dst, axis, half):
    """``dst``: the mean of ``src`` over ``[u - half, u + half]`` along ``axis`` around every
    cell centre ``u``, outside counting as 0: running sums (float64) read at fractional
    positions. The loops run over whole rows of x, so every inner loop is contiguous."""
    nz, ny, nx = src.shape
    width = max(2.0 * half, 1e-9)
    if axis == 0 or axis == 1:
        outer = ny if axis == 0 else nz
        n = nz if axis == 0 else ny
        for o in range(outer):
            cum = np.zeros((n + 1, nx))
            for t in range(n):
                for i in range(nx):
                    v = src[t, o, i] if axis == 0 else src[o, t, i]
                    cum[t + 1, i] = cum[t, i] + v
            for t in range(n):
                a, fa, b, fb = _ends(t, half, n)
                for i in range(nx):
                    s_lo = cum[a, i] + (cum[a + 1, i] - cum[a, i]) * fa
                    s_hi = cum[b, i] + (cum[b + 1, i] - cum[b, i]) * fb
                    if axis == 0:
                        dst[t, o, i] = (s_hi - s_lo) / width
                    else:
                        dst[o, t, i] = (s_hi - s_lo) / width
    else:
        for k in range(nz):
            cum = np.zeros(nx + 1)
            for j in range(ny):
                for i in range(nx):
                    cum[i + 1] = cum[i] + src[k, j, i]
                for t in range(nx):
                    a, fa, b, fb = _ends(t, half, nx)
                    s_lo = cum[a] + (cum[a + 1] - cum[a]) * fa
                    s_hi = cum[b] + (cum[b + 1] - cum[b]) * fb
                    dst[k, j, t] = (s_hi - s_lo) / width


def box_mean(sigma: np.ndarray, half_xyz: np.ndarray) -> np.ndarray:
    """(z, y, x) grid: the mean of ``sigma`` over the box of half-sizes ``half_xyz`` (blocks,
    x y z order) around each block centre, outside the grid counting as 0 (separable: a 3-D
    summed-area table read at fractional corners). float32."""
    a = np.ascontiguousarray(sigma, dtype=np.float32)
    b = np.empty_like(a)
    for axis, half in zip((2, 1, 0), half_xyz, strict=True):
        _box_axis(a, b, axis, float(half))
        a, b = (b, a) if a is not sigma else (b, np.empty_like(a))
    return a


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _term_kernel(
    depth, mask, normal, xs, ys, z_offset, extent, focal, perspective, view_to_block,
    world_dir_to_block, grid, radius, offset, out, r0, r1,
):  # fmt: skip
    height, width = depth.shape
    gz, gy, gx = grid.shape
    push = 0.5 * radius + offset
    m = view_to_block
    d = world_dir_to_block
    for row in range(r0, r1):  # rows r0..r1-1 of the image
        for col in range(width):
            if not mask[row, col]:
                out[row, col] = 0.0
                continue
            z = z_offset + depth[row, col] * extent
            scale = z / focal if perspective else 1.0
            vx = xs[col] * scale
            vy = ys[row] * scale
            # The box centre in (padded) block coordinates: the point moved along the normal.
            nx_ = push * normal[row, col, 0]
            ny_ = push * normal[row, col, 1]
            nz_ = push * normal[row, col, 2]
            bx = m[0, 0] * vx + m[0, 1] * vy + m[0, 2] * z + m[0, 3]
            by = m[1, 0] * vx + m[1, 1] * vy + m[1, 2] * z + m[1, 3]
            bz = m[2, 0] * vx + m[2, 1] * vy + m[2, 2] * z + m[2, 3]
            bx += d[0, 0] * nx_ + d[0, 1] * ny_ + d[0, 2] * nz_
            by += d[1, 0] * nx_ + d[1, 1] * ny_ + d[1, 2] * nz_
            bz += d[2, 0] * nx_ + d[2, 1] * ny_ + d[2, 2] * nz_
            if not (0.0 <= bx < gx - 1.0 and 0.0 <= by < gy - 1.0 and 0.0 <= bz < gz - 1.0):
                out[row, col] = 0.0  # beyond the padding: nothing there
                continue
            i = int(bx)
            j = int(by)
            k = int(bz)
            fx = bx - i
            fy = by - j
            fz = bz - k
            c00 = grid[k, j, i] * (1.0 - fx) + grid[k, j, i + 1] * fx
            c01 = grid[k, j + 1, i] * (1.0 - fx) + grid[k, j + 1, i + 1] * fx
            c10 = grid[k + 1, j, i] * (1.0 - fx) + grid[k + 1, j, i + 1] * fx
            c11 = grid[k + 1, j + 1, i] * (1.0 - fx) + grid[k + 1, j + 1, i + 1] * fx
            mean = (c00 * (1.0 - fy) + c01 * fy) * (1.0 - fz) + (c10 * (1.0 - fy) + c11 * fy) * fz
            out[row, col] = 1.0 - math.exp(-radius * mean)


def volume_term(
    depth: np.ndarray,
    mask: np.ndarray,
    normal: np.ndarray,
    geometry: ViewGeometry,
    source: VolumeSource,
    radius_mm: float,
) -> np.ndarray:
    """``vom-volume``'s term: the estimated occlusion in [0, 1] of each masked pixel."""
    if geometry.to_world is None:
        raise ValueError("vom-volume needs the view geometry of the volume and camera")
    out = np.empty(depth.shape, dtype=np.float64)
    radius = float(radius_mm)
    extinction = source.field(radius)
    # view mm -> world mm -> block coordinates of the grid padded by one block (+1).
    w2b = extinction.world_to_block
    view_to_block = w2b[:, :3] @ geometry.to_world
    view_to_block[:, 3] += w2b[:, 3] + 1.0
    args = (
        np.ascontiguousarray(depth, dtype=np.float32), np.ascontiguousarray(mask),
        np.ascontiguousarray(normal, dtype=np.float32), geometry.xs, geometry.ys,
        geometry.z_offset_mm, geometry.extent_mm, geometry.focal_mm, geometry.perspective,
        np.ascontiguousarray(view_to_block), np.ascontiguousarray(w2b[:, :3]),
        extinction.filtered(radius), radius, min(OFFSET_MM, 0.5 * radius), out,
    )  # fmt: skip
    split(depth.shape[0], lambda r0, r1: _term_kernel(*args, r0, r1))
    return out
