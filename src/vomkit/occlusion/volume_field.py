"""``vom-volume``: the VOM idea (a box mean from summed-area tables) moved into the volume.

The paper's VOM averages *depth* over a screen-space window; the ground truth it stands in for
is the obscurance of the volume around the surface point. This operator reads the volume
instead, after Schlegel, Makhinya and Pajarola (2011, extinction-based shading from a 3-D
summed-area table), at a fixed number of lookups a pixel:

1. **Extinction field** (once per volume and transfer function): the transfer function's
   opacity per voxel ``alpha`` becomes extinction per mm, ``sigma = -ln(1 - alpha) / s``
   (``s`` the finest voxel spacing, the opacities' unit), averaged over blocks of
   ``bx * by * bz`` voxels: per axis the largest power of two that leaves the smallest box
   (below) at least two blocks in half-size, so blocks stay near cubic in mm on anisotropic
   grids (``BLOCKS_PER_HALF``); the finest axis doubled while the grid has more than
   ``MAX_BLOCKS`` blocks.
2. **Distance to the outside** (once per volume and transfer function, with the field): on
   the finest field within ``MAX_BLOCKS`` (the one the way out reads), the Euclidean
   distance in mm from every block centre to the nearest block whose extinction is below
   that of ``OUT_OF_MATERIAL`` opacity per voxel (the padding, outside the volume, counts as
   outside): three separable passes (one kernel) of the exact 1-D squared distance
   transform (Felzenszwalb and Huttenlocher). Kept as uint8 in ``DIST_UNIT_MM``.
3. **Box filters** (once per radius ``R``): the mean of ``sigma`` over cubes of half-size
   ``h_i = NESTED[i] * R`` around every block centre (separable running sums with fractional
   ends: a 3-D summed-area table read at fractional corners). Their cost does not depend on
   ``R``. The per-frame tables (these and the distance) are stored in bricks of ``BRICK``
   cubed cells, so a trilinear lookup reads one or two cache lines a plane.
4. **Per pixel** (every re-shade): the depth sample's world point ``p`` (from the depth and
   the view geometry) and normal ``n`` (the ray caster's normal buffer).

   a. **Leave the material.** With a semi-transparent transfer function the depth sample lies
      millimetres inside the material. The start point ``q`` moves from ``p`` along ``n`` to
      where the material ends, as the ground truth lifts its start point: sphere tracing on
      the distance (each step as long as the distance to the outside there, which cannot
      pass the material's end), at most ``TRACE_STEPS`` lookups, until the distance is
      within ``TRACE_TOLERANCE_MM`` (that last step taken too). Where that fails within
      ``TRACE_STEPS`` lookups or ``MAX_PUSH_MM``, ``n`` becomes the viewer-facing direction
      and ``q`` moves back along the ray the same way (the ground truth's fallback), or
      ``MAX_PUSH_MM`` along it.
   b. **Nested boxes in front of it.** Box ``i``'s centre is ``q + n (h_i |n|_1 + REACH
      sum_a |n_a| b_a)`` (``n_a`` over the grid's axes, ``b_a`` the block's sides in mm): the
      axis-aligned cube then touches the plane through ``q`` normal to ``n`` with one corner
      or face and lies wholly in front of it, whatever the normal's direction against the
      grid. The trilinear lookup of its filtered field reaches one block further; the way
      out ends at the centre of the first outside block, half a block beyond the material's
      last block, so ``REACH`` adds the other half.
   c. ``term = 1 - exp(-R * sum_i w_i mean_i)``: the transmittance of a path of length ``R``
      through a distance-weighted mean extinction; three boxes an octave apart count alike,
      so the smaller ones, nearer the surface, weigh more per unit of volume (near occluders
      cover more of the hemisphere: its share goes with the angle an occluder fills). In uniform fog
      every mean is ``sigma`` and the term is Beer-Lambert's ``1 - exp(-R sigma)``.

   The way out costs at most ``2 TRACE_STEPS`` trilinear lookups (two on an opaque surface),
   the boxes ``len(NESTED)``: a fixed bound, whatever ``R``.

Compiling (once per machine): the field's kernel takes the scan's types; the term kernel
takes one set of types whatever the scan, so the command line compiles it in a second
process while it loads, casts and compiles the tables' kernels (``compile_now``,
``vomkit.jit.compile_ahead`` with ``AHEAD``), and ``volume_term`` waits for that before the
term.

The constants come from the study in ``benchmarks/LOG.md`` (mean Pearson r against the
ground truth over the benchmark scans): three nested boxes of half-sizes
``0.9 * (R / 2) / 1.3``, half and a quarter of that, weighted equally; the threshold and the
push limit are the ground truth's; the trace's lookups and tolerance from the same study.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .. import jit
from ..camera import ViewGeometry
from ..crop import crop_arrays
from ..pool import split
from ..transfer import TransferFunction
from ..volume import Volume
from .inputs import OperatorInput

BOX = 0.9 * 0.5 / 1.3  # the outer box's half-size / R
# Three boxes an octave apart, weighted equally: an occluder's share of the hemisphere
# depends on the angle it fills, not on its distance, so each octave of distance counts alike.
NESTED = (BOX, 0.5 * BOX, 0.25 * BOX)  # the boxes' half-sizes / R, outer first
WEIGHTS = (1 / 3, 1 / 3, 1 / 3)  # their weights in the mean extinction (sum 1: Beer-Lambert)
OUT_OF_MATERIAL = 0.05  # opacity per voxel below which a point counts as outside
MAX_PUSH_MM = 10.0  # how far the start point may move off the depth sample
TRACE_STEPS = 12  # lookups of the distance field along each direction out of the material
TRACE_TOLERANCE_MM = 0.5  # within this of the outside, the start point counts as outside
REACH = 0.5  # the boxes' clearance from the start point, in blocks along each axis
MAX_ALPHA = 0.999  # opacity clamp before -ln(1 - alpha): an opaque voxel has finite extinction
BLOCKS_PER_HALF = 2  # blocks (at least) in the smallest box's half-size
DIST_UNIT_MM = 0.05  # the distance field's unit: uint8, up to 12.75 mm (beyond MAX_PUSH_MM)
BRICK = 4  # cells per brick side of the per-frame tables (``bricked``; the shifts assume 4)
MAX_BLOCKS = 1 << 24  # blocks of a field (float32: 64 MB); larger volumes use larger blocks


@dataclass(frozen=True, eq=False)
class ExtinctionField:
    """Mean extinction per mm over blocks of the volume, and how to find a world point in it.

    Attributes:
        sigma: (bz + 2, by + 2, bx + 2) float32, mean extinction (1/mm) over each block of
            voxels, padded with one empty block on every side; voxels outside the volume (or
            the crop box) count as empty.
        block: (3,) voxels per block along x, y, z.
        world_to_block: (3, 4) float64, world mm -> padded block coordinates (x, y, z),
            block centres at integers (the first block of the volume at 1).
        block_mm: (3,) float64, a block's size in mm along x, y, z.
    """

    sigma: np.ndarray
    block: tuple[int, int, int]
    world_to_block: np.ndarray
    block_mm: np.ndarray
    _filtered: dict = field(default_factory=dict, repr=False)
    _distance: dict = field(default_factory=dict, repr=False)

    @property
    def blocks(self) -> np.ndarray:
        """The block means without the padding: (bz, by, bx)."""
        return self.sigma[1:-1, 1:-1, 1:-1]

    def half_blocks(self, radius_mm: float, box: float = BOX) -> np.ndarray:
        """Half-size ``box * radius_mm`` of a box, in blocks along x, y, z."""
        return box * float(radius_mm) / self.block_mm

    def filtered(self, radius_mm: float) -> np.ndarray:
        """(len(NESTED), ...) float32, ``bricked``: the field's mean over each nested box for
        radius ``radius_mm`` at every block centre, padded like ``sigma`` (kept for the last
        two radii)."""
        key = round(float(radius_mm), 6)
        grids = self._filtered.get(key)
        if grids is None:
            inner = np.ascontiguousarray(self.blocks)
            plain = np.zeros((len(NESTED), *self.sigma.shape), np.float32)
            for i, box in enumerate(NESTED):
                plain[i, 1:-1, 1:-1, 1:-1] = box_mean(inner, self.half_blocks(radius_mm, box))
            grids = bricked(plain)
            if len(self._filtered) >= 2:  # a slider drag makes many radii: keep two
                self._filtered.pop(next(iter(self._filtered)))
            self._filtered[key] = grids
        return grids

    def distance(self, sigma_out: float) -> np.ndarray:
        """(1, ...) uint8, ``bricked``: each block centre's distance to the nearest one whose
        extinction is below ``sigma_out`` (the padding, outside the volume, counts as below),
        in ``DIST_UNIT_MM`` (255: that far or farther, beyond ``MAX_PUSH_MM``); built once
        and kept."""
        key = float(sigma_out)
        found = self._distance.get(key)
        if found is None:
            mm = distance_to_outside(self.sigma, key, self.block_mm)
            units = np.minimum(np.rint(mm / np.float32(DIST_UNIT_MM)), 255).astype(np.uint8)
            self._distance.clear()
            found = self._distance[key] = bricked(units[None])
        return found


@njit(cache=True, nogil=True)
def _block_means(data, table, lo, inv_step, bx_, by_, bz_, out, r0, r1, box, affine):
    """Mean of ``table[value]`` (linear between entries) over each block (outside = 0).

    ``box``: None, or the crop box ``[[x0, y0, z0], [x1, y1, z1]]`` in world mm; a voxel
    whose centre (``affine``, (3, 4) voxel -> world) lies outside it counts as empty."""
    nz, ny, nx = data.shape
    bz, by, bx = out.shape
    n = table.shape[0]
    norm = 1.0 / (bx_ * by_ * bz_)
    for kb in range(r0, r1):  # block slices r0..r1-1
        for jb in range(by):
            for ib in range(bx):
                total = 0.0
                for k in range(kb * bz_, min((kb + 1) * bz_, nz)):
                    for j in range(jb * by_, min((jb + 1) * by_, ny)):
                        for i in range(ib * bx_, min((ib + 1) * bx_, nx)):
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


@njit(cache=True, nogil=True)
def _distance_line(f, w2, v, z, out):
    """``out[q] = min_p w2 (q - p)^2 + f[p]``: the 1-D squared distance transform of ``f``
    (Felzenszwalb and Huttenlocher's lower envelope of parabolas; ``inf`` entries hold no
    site)."""
    n = f.shape[0]
    k = -1
    for q in range(n):
        fq = f[q]
        if not fq < np.inf:
            continue
        s = -np.inf
        while k >= 0:
            p = v[k]
            s = ((fq + w2 * q * q) - (f[p] + w2 * p * p)) / (2.0 * w2 * (q - p))
            if s <= z[k]:
                k -= 1
                s = -np.inf
            else:
                break
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        for q in range(n):
            out[q] = np.inf
        return
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        d = q - v[j]
        out[q] = w2 * d * d + f[v[j]]


@njit(cache=True, nogil=True)
def _distance_axis(g, axis, w2, r0, r1, buf, out, v, z):
    """``g`` (squared distances, z y x) transformed along ``axis`` (2: x, 1: y, 0: z) in
    place, for the planes whose outer index (z for x and y, y for z) is in r0..r1-1: rows of
    x one at a time, planes for y and z copied transposed into ``buf`` ((x, n) float64, n =
    g.shape[axis]; (1, n) for x), which stays in cache, so every read of ``g`` runs along x.
    ``out``, ``v``, ``z``: (n,) float64, (n,) int64, (n + 1,) float64 scratch (given: an
    allocation in the kernel costs compile time)."""
    nz, ny, nx = g.shape
    n = g.shape[axis]
    for o in range(r0, r1):
        if axis == 2:
            for j in range(ny):
                for t in range(n):
                    buf[0, t] = g[o, j, t]
                _distance_line(buf[0], w2, v, z, out)
                for t in range(n):
                    g[o, j, t] = out[t]
            continue
        for t in range(n):
            for m in range(nx):
                buf[m, t] = g[o, t, m] if axis == 1 else g[t, o, m]
        for m in range(nx):
            _distance_line(buf[m], w2, v, z, out)
            for t in range(n):  # a loop: a slice copy compiles a shape check (2.4 s)
                buf[m, t] = out[t]
        for t in range(n):
            for m in range(nx):
                if axis == 1:
                    g[o, t, m] = buf[m, t]
                else:
                    g[t, o, m] = buf[m, t]


def distance_to_outside(sigma: np.ndarray, sigma_out: float, block_mm) -> np.ndarray:
    """(z, y, x) float32: the Euclidean distance (mm; cells ``block_mm`` x y z apart) from
    every cell centre of ``sigma`` to the nearest one whose extinction is below
    ``sigma_out`` (0 there; ``inf`` where there is none): the exact 1-D transform of the
    squared distances along x, y and z in turn (one kernel for the three)."""
    g = np.where(np.asarray(sigma) < sigma_out, 0.0, np.inf).astype(np.float32)
    for axis, mm in ((2, block_mm[0]), (1, block_mm[1]), (0, block_mm[2])):
        rows = g.shape[1] if axis == 0 else g.shape[0]

        def along(r0: int, r1: int, axis=axis, w2=float(mm) ** 2) -> None:
            n = g.shape[axis]
            scratch = (np.empty((1 if axis == 2 else g.shape[2], n)), np.empty(n),
                       np.empty(n, np.int64), np.empty(n + 1))  # fmt: skip
            _distance_axis(g, axis, w2, r0, r1, *scratch)

        split(rows, along)
    return np.sqrt(g, out=g)


@njit(cache=True, nogil=True)
def _brick(src, dst, r0, r1):
    """``dst`` (c, z / 4, y / 4, x / 4, 64) = ``src`` (c, z, y, x) in bricks, z cells r0..r1-1."""
    nc, gz, gy, gx = src.shape
    for c in range(nc):
        for k in range(r0, r1):
            for j in range(gy):
                for i in range(gx):
                    cell = ((k & 3) << 4) | ((j & 3) << 2) | (i & 3)
                    dst[c, k >> 2, j >> 2, i >> 2, cell] = src[c, k, j, i]


def _as_block(block) -> tuple[int, int, int]:
    b = (int(block),) * 3 if np.ndim(block) == 0 else tuple(int(v) for v in block)
    if len(b) != 3 or min(b) < 1:
        raise ValueError(f"block must be a positive voxel count or three of them, got {block!r}")
    return b  # type: ignore[return-value]


def field_block(volume: Volume, radius_mm: float) -> tuple[int, int, int]:
    """Voxels per block along x, y, z of the field for radius ``radius_mm`` (module doc)."""
    limit = min(NESTED) * float(radius_mm) / BLOCKS_PER_HALF
    block = []
    for s in volume.spacing:  # x, y, z
        b = 1
        while 2 * b * s <= limit:
            b *= 2
        block.append(b)
    nz, ny, nx = volume.shape
    while math.prod(-(-n // b) for n, b in zip((nx, ny, nz), block, strict=True)) > MAX_BLOCKS:
        finest = min(range(3), key=lambda a: block[a] * volume.spacing[a])
        block[finest] *= 2
    return tuple(block)  # type: ignore[return-value]


def extinction_field(
    volume: Volume, tf: TransferFunction, block=(2, 2, 2), *, cache: bool = True, crop=None
) -> ExtinctionField:
    """The extinction field of ``volume`` under ``tf`` in blocks of ``block`` voxels (x, y,
    z; one number: cubes), cached per block for the last transfer function and crop of each
    volume (``cache=False`` builds a new one and keeps nothing). ``crop``: None, or the crop
    box in world mm (``vomkit.crop``): the voxels whose centres lie outside it count as
    empty."""
    bx, by, bz = block = _as_block(block)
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
    nz, ny, nx = volume.shape
    grid = np.zeros((-(-nz // bz) + 2, -(-ny // by) + 2, -(-nx // bx) + 2), dtype=np.float32)
    inner = grid[1:-1, 1:-1, 1:-1]
    data = np.ascontiguousarray(volume.data)
    box = None if crop is None else np.stack(crop_arrays(crop))
    affine = np.ascontiguousarray(volume.affine[:3])

    def means(r0: int, r1: int) -> None:
        args = (data, sigma_table, lut.lo, lut.inv_step, bx, by, bz, inner, r0, r1)
        _block_means(*args, box, affine)

    split(inner.shape[0], means)
    # world -> voxel index -> padded block coordinates (block i's centre is voxel
    # i*b + (b-1)/2, at padded coordinate i + 1).
    inv = np.linalg.inv(volume.affine)[:3]
    b = np.array(block, dtype=np.float64)[:, None]
    world_to_block = (inv - np.concatenate([np.zeros((3, 3)), (b - 1) / 2.0], axis=1)) / b
    world_to_block[:, 3] += 1.0
    fields[block] = ExtinctionField(grid, block, world_to_block, spacing * b[:, 0])
    return fields[block]


_FIELDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class VolumeSource:
    """What the object-space operators read beside the buffers: the volume and the transfer
    function of the frame (``Frame.source``), and its crop box (None, or world mm: outside
    it the volume counts as empty). It keeps the fields it was given, so a re-shade does not
    tabulate the transfer function again to find them in the cache.

    ``volume`` may be given as a ``loader`` instead (a volume read by windows: its finest
    level that fits the memory budget, read on first use, by the first frame that needs it);
    ``identity`` is then the object it stands for, for the term's memo.
    """

    def __init__(
        self,
        volume: Volume | None,
        tf: TransferFunction,
        crop: tuple[float, ...] | None = None,
        *,
        loader: Callable[[], Volume] | None = None,
        identity: object = None,
    ) -> None:
        if volume is None and loader is None:
            raise ValueError("a volume source needs a volume or a loader")
        self._volume, self._loader = volume, loader
        self.tf, self.crop = tf, crop
        self.identity = identity if identity is not None else volume
        self._fields: dict = {}
        self._lock = threading.Lock()

    @property
    def volume(self) -> Volume:
        if self._volume is None:
            with self._lock:
                if self._volume is None:
                    self._volume = self._loader()  # type: ignore[misc]
        return self._volume

    def field(self, radius_mm: float) -> ExtinctionField:
        """The field whose box filters serve radius ``radius_mm``."""
        return self._field(field_block(self.volume, radius_mm))

    def march_field(self) -> ExtinctionField:
        """The finest field within ``MAX_BLOCKS``: the way out of the material reads its distance
        to the outside."""
        return self._field(field_block(self.volume, 0.0))

    def _field(self, block: tuple[int, int, int]) -> ExtinctionField:
        found = self._fields.get(block)
        if found is None:
            found = extinction_field(self.volume, self.tf, block, crop=self.crop)
            self._fields[block] = found
        return found


def _ends(n: int, half: float) -> tuple[np.ndarray, ...]:
    """For every cell centre t of n, the box [t - half, t + half] as running-sum positions
    (cell i spans [i - 0.5, i + 0.5], so its left edge is position i), clamped to [0, n]:
    each end's cell (int64) and fraction (float64), computed here rather than in the kernel
    (each inlined call there costs compile time)."""
    t = np.arange(n, dtype=np.float64)
    ends = []
    for pos in (t - half + 0.5, t + half + 0.5):
        pos = np.minimum(np.maximum(pos, 0.0), float(n))
        cell = np.minimum(pos.astype(np.int64), n - 1)
        ends += [cell, pos - cell]
    return tuple(ends)


@njit(cache=True, nogil=True)
def _box_axis(src, dst, axis, width, cum, a, fa, b, fb):
    """``dst``: the mean of ``src`` over a box of ``width`` cells along ``axis`` around every
    cell centre, outside counting as 0: running sums (float64, in ``cum``: (n + 1, nx) along
    z or y, (1, nx + 1) along x; given, as an allocation in the kernel costs compile time)
    read at fractional positions, the box's ends at cell ``a[t]`` + ``fa[t]`` and ``b[t]`` +
    ``fb[t]`` (``_ends``). The loops run over whole rows of x, so every inner loop is
    contiguous."""
    nz, ny, nx = src.shape
    if axis == 0 or axis == 1:
        outer = ny if axis == 0 else nz
        n = nz if axis == 0 else ny
        for o in range(outer):
            for i in range(nx):
                cum[0, i] = 0.0
            for t in range(n):
                for i in range(nx):
                    v = src[t, o, i] if axis == 0 else src[o, t, i]
                    cum[t + 1, i] = cum[t, i] + v
            for t in range(n):
                lo, flo, hi, fhi = a[t], fa[t], b[t], fb[t]
                for i in range(nx):
                    s_lo = cum[lo, i] + (cum[lo + 1, i] - cum[lo, i]) * flo
                    s_hi = cum[hi, i] + (cum[hi + 1, i] - cum[hi, i]) * fhi
                    if axis == 0:
                        dst[t, o, i] = (s_hi - s_lo) / width
                    else:
                        dst[o, t, i] = (s_hi - s_lo) / width
    else:
        row = cum[0]
        row[0] = 0.0
        for k in range(nz):
            for j in range(ny):
                for i in range(nx):
                    row[i + 1] = row[i] + src[k, j, i]
                for t in range(nx):
                    s_lo = row[a[t]] + (row[a[t] + 1] - row[a[t]]) * fa[t]
                    s_hi = row[b[t]] + (row[b[t] + 1] - row[b[t]]) * fb[t]
                    dst[k, j, t] = (s_hi - s_lo) / width


def box_mean(sigma: np.ndarray, half_xyz: np.ndarray) -> np.ndarray:
    """(z, y, x) grid: the mean of ``sigma`` over the box of half-sizes ``half_xyz`` (blocks,
    x y z order) around each block centre, outside the grid counting as 0 (separable: a 3-D
    summed-area table read at fractional corners). float32."""
    a = np.ascontiguousarray(sigma, dtype=np.float32)
    b = np.empty_like(a)
    nz, ny, nx = a.shape
    for axis, half in zip((2, 1, 0), half_xyz, strict=True):
        n = a.shape[axis]
        cum = np.empty((1, nx + 1) if axis == 2 else (n + 1, nx))
        width = max(2.0 * float(half), 1e-9)
        _box_axis(a, b, axis, width, cum, *_ends(n, float(half)))
        a, b = (b, a) if a is not sigma else (b, np.empty_like(a))
    return a


def bricked(grids: np.ndarray) -> np.ndarray:
    """(c, z, y, x) -> (c, z / 4, y / 4, x / 4, 64): the grids in bricks of 4 x 4 x 4 cells,
    each brick contiguous ((z, y, x) order within it), zeros beyond the grids' ends. A
    trilinear lookup then reads one or two bricks' planes of 4 x 4 cells (one cache line each
    in uint8 or float32 per plane) instead of four rows of x."""
    c, gz, gy, gx = grids.shape
    b = BRICK
    out = np.zeros((c, -(-gz // b), -(-gy // b), -(-gx // b), b**3), grids.dtype)
    src = np.ascontiguousarray(grids)
    split(gz, lambda r0, r1: _brick(src, out, r0, r1))
    return out


def unbricked(grids: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """The inverse of :func:`bricked`: (c, z / 4, y / 4, x / 4, 64) -> (c, z, y, x) for the
    grids' ``shape`` (z, y, x) cells (the bricks' zeros beyond it dropped)."""
    c, kz, ky, kx, _ = grids.shape
    b = BRICK
    cells = grids.reshape(c, kz, ky, kx, b, b, b).transpose(0, 1, 4, 2, 5, 3, 6)
    gz, gy, gx = shape
    return np.ascontiguousarray(cells.reshape(c, kz * b, ky * b, kx * b)[:, :gz, :gy, :gx])


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _trilinear(grids, c, gz, gy, gx, bx, by, bz):
    """Grid ``c`` of ``bricked`` grids (``gz, gy, gx`` cells before the bricks) at the point
    (bx, by, bz); 0 beyond its outer cell centres (the padding is empty, so the field falls
    to 0 across it)."""
    if not (0.0 <= bx < gx - 1.0 and 0.0 <= by < gy - 1.0 and 0.0 <= bz < gz - 1.0):
        return 0.0
    i = max(int(bx), 0)  # >= 0: lets LLVM drop the negative-index wraparound
    j = max(int(by), 0)
    k = max(int(bz), 0)
    fx = bx - i
    fy = by - j
    fz = bz - k
    i0, i1 = i >> 2, (i + 1) >> 2  # bricks and offsets within them (4 cells a side)
    j0, j1 = j >> 2, (j + 1) >> 2
    k0, k1 = k >> 2, (k + 1) >> 2
    a0, a1 = i & 3, (i + 1) & 3
    b0, b1 = (j & 3) << 2, ((j + 1) & 3) << 2
    d0, d1 = (k & 3) << 4, ((k + 1) & 3) << 4
    c00 = grids[c, k0, j0, i0, d0 + b0 + a0] * (1.0 - fx) + grids[c, k0, j0, i1, d0 + b0 + a1] * fx
    c01 = grids[c, k0, j1, i0, d0 + b1 + a0] * (1.0 - fx) + grids[c, k0, j1, i1, d0 + b1 + a1] * fx
    c10 = grids[c, k1, j0, i0, d1 + b0 + a0] * (1.0 - fx) + grids[c, k1, j0, i1, d1 + b0 + a1] * fx
    c11 = grids[c, k1, j1, i0, d1 + b1 + a0] * (1.0 - fx) + grids[c, k1, j1, i1, d1 + b1 + a1] * fx
    return (c00 * (1.0 - fy) + c01 * fy) * (1.0 - fz) + (c10 * (1.0 - fy) + c11 * fy) * fz


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _leave(dist, dz, dy, dx, unit, px, py, pz, ex, ey, ez, steps, tolerance, max_push):
    """The distance (mm) from p along e (block coordinates per mm) to the material's end:
    sphere tracing on ``dist`` (``unit`` mm to the nearest outside block centre; bricked, ``dz,
    dy, dx`` cells), each step as long
    as the distance there. It ends where that distance is within ``tolerance`` (the step
    then taken as well); -1 when it does not within ``steps`` lookups or ``max_push`` mm."""
    t = 0.0
    for _ in range(steps):
        d = unit * _trilinear(dist, 0, dz, dy, dx, px + t * ex, py + t * ey, pz + t * ez)
        t += d
        if t > max_push:
            return -1.0
        if d <= tolerance:
            return t
    return -1.0


@njit(cache=True, nogil=True, fastmath=True, error_model="numpy")
def _term_kernel(
    depth, mask, normal, xs, ys, z_offset, extent, focal, perspective, view_to_world,
    march_view, march_dir, dist, dz, dy, dx, unit, box_view, box_dir, block_mm, grids, gz, gy,
    gx, halves, weights,
    steps, tolerance, max_push, reach_blocks, radius, out, r0, r1,
):  # fmt: skip
    height, width = depth.shape
    n_boxes = grids.shape[0]
    # Short names, bound once (an array assigned inside the loop costs a reference count).
    mv, md, vw, bv, bd = march_view, march_dir, view_to_world, box_view, box_dir
    for row in range(r0, r1):  # rows r0..r1-1 of the image
        for col in range(width):
            if not mask[row, col]:
                out[row, col] = 0.0
                continue
            z = z_offset + depth[row, col] * extent
            scale = z / focal if perspective else 1.0
            vx = xs[col] * scale
            vy = ys[row] * scale
            nx_ = normal[row, col, 0]
            ny_ = normal[row, col, 1]
            nz_ = normal[row, col, 2]
            # a. leave the material along the normal, else towards the viewer (distance field).
            # The 3x4 maps written out, and one loop for both directions (the trace inlined
            # once): each inlined call costs numba's typing and lowering again (compile time).
            px = mv[0, 0] * vx + mv[0, 1] * vy + mv[0, 2] * z + mv[0, 3]
            py = mv[1, 0] * vx + mv[1, 1] * vy + mv[1, 2] * z + mv[1, 3]
            pz = mv[2, 0] * vx + mv[2, 1] * vy + mv[2, 2] * z + mv[2, 3]
            t = -1.0
            for attempt in range(2):
                ex = md[0, 0] * nx_ + md[0, 1] * ny_ + md[0, 2] * nz_
                ey = md[1, 0] * nx_ + md[1, 1] * ny_ + md[1, 2] * nz_
                ez = md[2, 0] * nx_ + md[2, 1] * ny_ + md[2, 2] * nz_
                t = _leave(
                    dist, dz, dy, dx, unit, px, py, pz, ex, ey, ez, steps, tolerance, max_push
                )
                if t >= 0.0 or attempt == 1:
                    break
                if perspective:  # the ray's direction: from the eye (view origin) to p
                    wx = vw[0, 0] * vx + vw[0, 1] * vy + vw[0, 2] * z
                    wy = vw[1, 0] * vx + vw[1, 1] * vy + vw[1, 2] * z
                    wz = vw[2, 0] * vx + vw[2, 1] * vy + vw[2, 2] * z
                else:
                    wx, wy, wz = vw[0, 2], vw[1, 2], vw[2, 2]
                wl = math.sqrt(wx * wx + wy * wy + wz * wz)
                nx_, ny_, nz_ = -wx / wl, -wy / wl, -wz / wl
            if t < 0.0:
                t = max_push
            # b. the nested boxes (box field), each touching the plane through q from in front.
            qx = bv[0, 0] * vx + bv[0, 1] * vy + bv[0, 2] * z + bv[0, 3]
            qy = bv[1, 0] * vx + bv[1, 1] * vy + bv[1, 2] * z + bv[1, 3]
            qz = bv[2, 0] * vx + bv[2, 1] * vy + bv[2, 2] * z + bv[2, 3]
            ex = bd[0, 0] * nx_ + bd[0, 1] * ny_ + bd[0, 2] * nz_
            ey = bd[1, 0] * nx_ + bd[1, 1] * ny_ + bd[1, 2] * nz_
            ez = bd[2, 0] * nx_ + bd[2, 1] * ny_ + bd[2, 2] * nz_
            qx += t * ex
            qy += t * ey
            qz += t * ez
            # |n|_1 over the grid's axes, and the reach of the trilinear lookup's box centres
            ax = abs(ex) * block_mm[0]
            ay = abs(ey) * block_mm[1]
            az = abs(ez) * block_mm[2]
            l1 = ax + ay + az
            reach = reach_blocks * (ax * block_mm[0] + ay * block_mm[1] + az * block_mm[2])
            total = 0.0
            for b in range(n_boxes):
                c = halves[b] * l1 + reach
                total += weights[b] * _trilinear(
                    grids, b, gz, gy, gx, qx + c * ex, qy + c * ey, qz + c * ez
                )
            out[row, col] = 1.0 - math.exp(-radius * total)  # c.


def march_settings(volume: Volume) -> tuple[int, float, float, float]:
    """(lookups, tolerance mm, push limit mm, extinction threshold per mm) of the way out of
    the material."""
    sigma_out = -math.log1p(-OUT_OF_MATERIAL) / float(min(volume.spacing))
    return TRACE_STEPS, TRACE_TOLERANCE_MM, MAX_PUSH_MM, sigma_out


@dataclass(frozen=True, eq=False)
class TermInputs:
    """What the per-pixel term (step 4) reads for one frame and radius, whichever device runs
    it: the two fields' maps from the frame's view space, their bricked tables and the
    constants of the way out and the boxes.

    Attributes:
        march_view, box_view: (3, 4) float64, view mm -> padded block coordinates (x, y, z)
            of the march field and of the box field.
        march_dir, box_dir: (3, 3) float64, world directions -> the same block coordinates.
        dist: (1, ...) uint8 ``bricked``, the march field's distance to the outside in
            ``DIST_UNIT_MM``; ``dist_shape`` its (z, y, x) cells before the bricks.
        grids: (len(NESTED), ...) float32 ``bricked``, the box field's nested means;
            ``grid_shape`` their (z, y, x) cells before the bricks.
        block_mm: (3,) float64, the box field's block sides in mm (x, y, z).
        halves: (len(NESTED),) float64, the boxes' half-sizes in mm.
        weights, steps, tolerance, max_push, reach, radius: ``WEIGHTS``, the trace's lookups,
            tolerance and push limit (mm), ``REACH`` and the radius (mm).
    """

    march_view: np.ndarray
    march_dir: np.ndarray
    dist: np.ndarray
    dist_shape: tuple[int, int, int]
    box_view: np.ndarray
    box_dir: np.ndarray
    block_mm: np.ndarray
    grids: np.ndarray
    grid_shape: tuple[int, int, int]
    halves: np.ndarray
    weights: np.ndarray
    steps: int
    tolerance: float
    max_push: float
    reach: float
    radius: float


def term_inputs(geometry: ViewGeometry, source: VolumeSource, radius_mm: float) -> TermInputs:
    """The fields, tables and maps of ``vom-volume``'s term for this frame (steps 1-3 run
    here where the source has not kept them)."""
    if geometry.to_world is None:
        raise ValueError("vom-volume needs the view geometry of the volume and camera")
    radius = float(radius_mm)
    boxes = source.field(radius)
    march = source.march_field()

    def view_to(f: ExtinctionField) -> tuple[np.ndarray, np.ndarray]:
        """view mm -> world mm -> padded block coordinates; world directions -> blocks."""
        w2b = f.world_to_block
        m = w2b[:, :3] @ geometry.to_world
        m[:, 3] += w2b[:, 3]
        return np.ascontiguousarray(m), np.ascontiguousarray(w2b[:, :3])

    steps, tolerance, max_push, sigma_out = march_settings(source.volume)
    march_view, march_dir = view_to(march)
    box_view, box_dir = view_to(boxes)
    return TermInputs(
        march_view, march_dir, march.distance(sigma_out), march.sigma.shape,
        box_view, box_dir, boxes.block_mm, boxes.filtered(radius), boxes.sigma.shape,
        np.asarray(NESTED) * radius, np.asarray(WEIGHTS), steps, tolerance, max_push, REACH,
        radius,
    )  # fmt: skip


def volume_term(
    depth: np.ndarray,
    mask: np.ndarray,
    normal: np.ndarray,
    geometry: ViewGeometry,
    source: VolumeSource,
    radius_mm: float,
) -> np.ndarray:
    """``vom-volume``'s term: the estimated occlusion in [0, 1] of each masked pixel."""
    t = term_inputs(geometry, source, radius_mm)
    out = np.empty(depth.shape, dtype=np.float64)
    jit.wait_ahead(AHEAD)  # a second process may be compiling the term kernel
    args = (
        np.ascontiguousarray(depth, dtype=np.float32), np.ascontiguousarray(mask),
        np.ascontiguousarray(normal, dtype=np.float32), geometry.xs, geometry.ys,
        geometry.z_offset_mm, geometry.extent_mm, geometry.focal_mm, geometry.perspective,
        np.ascontiguousarray(geometry.to_world[:, :3]), t.march_view, t.march_dir,
        t.dist, *t.dist_shape, DIST_UNIT_MM,
        t.box_view, t.box_dir, t.block_mm, t.grids, *t.grid_shape,
        t.halves, t.weights, t.steps, t.tolerance, t.max_push, t.reach, t.radius, out,
    )  # fmt: skip
    split(depth.shape[0], lambda r0, r1: _term_kernel(*args, r0, r1))
    jit.mark_compiled(AHEAD)
    return out


#: The kernel group whose per-frame kernel (``_term_kernel``) a second process compiles while
#: this one loads, casts and compiles the tables' kernels (``vomkit.jit.compile_ahead``).
AHEAD = "vomkit.occlusion.volume_field"


def compile_now() -> None:
    """Compile (or load from numba's cache) the term kernel, and only that: a tiny frame
    whose tables are made here without the kernels that build them (the first frame of a
    process compiles those itself meanwhile; two processes adding to one kernel's cache index
    would overwrite each other). Its argument types are those of every frame."""
    from ..camera import Camera, view_geometry
    from ..transfer import TransferFunction
    from ..volume import volume_from_array

    volume = volume_from_array(np.zeros((4, 4, 4), np.int16))
    tf = TransferFunction(color_points=[(0, 1, 1, 1), (1, 1, 1, 1)],
                          opacity_points=[(0, 0), (1, 1)])  # fmt: skip
    source = VolumeSource(volume, tf)
    radius = 10.0
    sigma = np.zeros((6, 6, 6), np.float32)
    w2b = np.concatenate([np.eye(3), np.ones((3, 1))], axis=1)
    field = ExtinctionField(sigma, (1, 1, 1), w2b, np.ones(3))
    field._distance[march_settings(volume)[3]] = np.zeros((1, 2, 2, 2, BRICK**3), np.uint8)
    field._filtered[round(radius, 6)] = np.zeros((len(NESTED), 2, 2, 2, BRICK**3), np.float32)
    for block in {field_block(volume, radius), field_block(volume, 0.0)}:
        source._fields[block] = field
    geometry = view_geometry(volume, Camera(), (4, 4))
    depth = np.full((4, 4), 0.5, np.float32)
    normal = np.zeros((4, 4, 3), np.float32)
    normal[..., 2] = -1.0
    volume_term(depth, depth < 1.0, normal, geometry, source, radius)


def vom_volume(i: OperatorInput) -> np.ndarray:
    """``vom-volume``: the occlusion of the volume's own extinction off the surface."""
    return volume_term(i.depth, i.mask, i.normal, i.geometry, i.source, i.radius_mm)
