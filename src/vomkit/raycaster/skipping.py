"""Empty-space skipping: a block grid of value ranges, classified by the transfer function.

The volume is cut into blocks of ``BLOCK`` voxels per axis. Each block stores the minimum and
maximum of the voxels its trilinear samples can touch (its own and the first voxel of the
next block), computed once per volume. A transfer function then marks a block *empty* when
its lookup table has zero opacity over the block's whole value range, which costs one
prefix-count lookup per block (milliseconds for a 512^3 grid), so a changed transfer function
re-classifies at once. Below the blocks, each cell between voxel centres is marked by the
value range of its 8 corners, and bricks of 4^3 cells by their cells, in one pass per
transfer function (``cell_levels``). The ray caster steps over empty blocks,
bricks and cells on its regular sample grid: the samples it skips would all have had zero
opacity, so the image is bit-identical.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..pool import split
from ..transfer import LookupTable
from .voxels import KernelVoxels, to_kernel_voxels

BLOCK = 8  # a power of two: the kernel finds a sample's block with shifts
BRICK_SHIFT = 2  # a brick of the cell level is 2**BRICK_SHIFT = 4 cells a side


@njit(cache=True, nogil=True)
def _block_ranges_kernel(data, block, lo, hi, b0, b1):
    nz, ny, nx = data.shape
    bz, by, bx = lo.shape
    for b in range(b0, b1):  # blocks b0..b1-1 of the grid, in C order
        k0 = (b // (by * bx)) * block
        j0 = ((b // bx) % by) * block
        i0 = (b % bx) * block
        vmin = np.inf
        vmax = -np.inf
        for k in range(k0, min(k0 + block + 1, nz)):
            for j in range(j0, min(j0 + block + 1, ny)):
                for i in range(i0, min(i0 + block + 1, nx)):
                    v = data[k, j, i]
                    if v < vmin:
                        vmin = v
                    if v > vmax:
                        vmax = v
        lo.ravel()[b] = vmin
        hi.ravel()[b] = vmax


def block_grid_shape(shape: tuple[int, int, int], block: int = BLOCK) -> tuple[int, int, int]:
    """Blocks per axis (z, y, x) covering the cells between voxel centres."""
    return tuple(max(1, -(-(n - 1) // block)) for n in shape)  # type: ignore[return-value]


def block_ranges(
    data: np.ndarray | KernelVoxels, block: int = BLOCK
) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) float64 arrays of shape ``block_grid_shape``, in the data's values
    (callers cache them); ``data`` as an array or as the kernels read it."""
    voxels = data if isinstance(data, KernelVoxels) else to_kernel_voxels(data)
    data = voxels.data
    grid = block_grid_shape(data.shape, block)
    lo = np.empty(grid)
    hi = np.empty(grid)
    split(lo.size, lambda b0, b1: _block_ranges_kernel(data, int(block), lo, hi, b0, b1))
    return voxels.values(lo), voxels.values(hi)


def classify_blocks(lo: np.ndarray, hi: np.ndarray, lut: LookupTable) -> np.ndarray:
    """uint8 grid: 1 where some sample in the block may have non-zero opacity."""
    alpha = lut.table[:, 3]
    n = alpha.shape[0]
    # count[i] = number of entries with alpha > 0 among table[0..i-1]
    count = np.concatenate([[0], np.cumsum(alpha > 0)])
    u_lo = np.clip((lo - lut.lo) * lut.inv_step, 0, n - 1)
    u_hi = np.clip((hi - lut.lo) * lut.inv_step, 0, n - 1)
    first = np.minimum(u_lo.astype(np.int64), n - 2)
    last = np.minimum(u_hi.astype(np.int64), n - 2) + 1  # interpolation reaches entry + 1
    return (count[last + 1] - count[first] > 0).astype(np.uint8)


@njit(cache=True, nogil=True)
def _cell_occupancy_kernel(data, count, lut_lo, lut_inv, nlut, out, bricks, shift, k0, k1):
    """out[k, j, i] = 1 when the cell between voxels (i..i+1, j..j+1, k..k+1) can sample a
    non-zero opacity: some lookup entry its value range reaches has alpha > 0; for the cell
    slices k0..k1-1 (``lut_lo``, ``lut_inv`` over the kernel values, ``KernelVoxels.table``).
    The brick of 2**shift cells a side holding an occupied cell gets 1 in ``bricks`` (zeroed;
    k0 a multiple of 2**shift, so no brick is written by two threads)."""
    nz, ny, nx = data.shape
    for k in range(k0, k1):
        for j in range(ny - 1):
            for i in range(nx - 1):
                lo = data[k, j, i]
                hi = lo
                for dk in range(2):
                    for dj in range(2):
                        for di in range(2):
                            v = data[k + dk, j + dj, i + di]
                            if v < lo:
                                lo = v
                            elif v > hi:
                                hi = v
                u0 = min(max((lo - lut_lo) * lut_inv, 0.0), nlut - 1.0)
                u1 = min(max((hi - lut_lo) * lut_inv, 0.0), nlut - 1.0)
                first = min(int(u0), nlut - 2)
                last = min(int(u1), nlut - 2) + 1
                if count[last + 1] - count[first] > 0:
                    out[k, j, i] = 1
                    bricks[k >> shift, j >> shift, i >> shift] = 1
                else:
                    out[k, j, i] = 0


def _brick_shape(cells_shape: tuple[int, ...]) -> tuple[int, int, int]:
    f = 1 << BRICK_SHIFT
    return tuple(max(1, -(-n // f)) for n in cells_shape)  # type: ignore[return-value]


def cell_levels(data: np.ndarray | KernelVoxels, lut: LookupTable) -> tuple[np.ndarray, np.ndarray]:
    """uint8 (nz-1, ny-1, nx-1): cells whose samples may be visible under ``lut``, and the
    bricks of 2**BRICK_SHIFT = 4 cells a side that hold such a cell (``brick_occupancy``),
    made in the same pass.

    The finer levels under the block grid: a sample in an occupied block but an empty cell
    is skipped with one byte read instead of a trilinear fetch and a lookup, and a sample in
    an empty brick goes on to the first sample outside it at once. Rebuilt per transfer
    function (one pass over the volume); a byte per voxel and one per brick.
    """
    voxels = data if isinstance(data, KernelVoxels) else to_kernel_voxels(data)
    data = voxels.data
    alpha = lut.table[:, 3]
    count = np.concatenate([[0], np.cumsum(alpha > 0)]).astype(np.int64)
    nz, ny, nx = data.shape
    out = np.empty((nz - 1, ny - 1, nx - 1), dtype=np.uint8)
    bricks = np.zeros(_brick_shape(out.shape), dtype=np.uint8)
    lut_lo, lut_inv = voxels.table(lut)
    f = 1 << BRICK_SHIFT
    split(
        bricks.shape[0],
        lambda b0, b1: _cell_occupancy_kernel(
            data, count, lut_lo, lut_inv, int(alpha.shape[0]), out, bricks, BRICK_SHIFT,
            min(b0 * f, nz - 1), min(b1 * f, nz - 1),
        ),
    )  # fmt: skip
    return out, bricks


def cell_occupancy(data: np.ndarray | KernelVoxels, lut: LookupTable) -> np.ndarray:
    """The cells of :func:`cell_levels`: uint8 (nz-1, ny-1, nx-1), 1 where a sample in the
    cell may be visible under ``lut``."""
    return cell_levels(data, lut)[0]


def brick_occupancy(cells: np.ndarray) -> np.ndarray:
    """The bricks of :func:`cell_levels` from ``cells`` alone (a max-pool by 2**BRICK_SHIFT
    per axis): 1 where a cell of the brick is occupied."""
    return pool(cells, 1 << BRICK_SHIFT)


def full_blocks(cells: np.ndarray, block: int = BLOCK) -> np.ndarray:
    """uint8 over the block grid (``block_grid_shape`` of the volume ``cells`` come from): 1
    where every cell of the block may be visible (``cell_levels``), so that a sample there
    needs no cell test: the cells' min-pool by ``block``. Cells past the grid's last ones
    count as occupied (no sample lies there; a grid with no cells along an axis, from a
    volume one voxel thick, gives one full block)."""
    return (pool(cells, block, np.minimum, empty=1) != 0).astype(np.uint8)


def segment_reach(affine: np.ndarray, spacing, sample_distance: float) -> int:
    """Cells a pre-integrated segment may span along any axis: the most a step of
    ``sample_distance`` voxels of the finest axis moves a voxel index, rounded up (at least
    1). Two samples a step apart lie in cells at most that far apart per axis."""
    inv = np.linalg.inv(np.asarray(affine, dtype=np.float64))[:3, :3]
    step_mm = float(sample_distance) * float(min(spacing))
    most = float(np.max(np.linalg.norm(inv, axis=1))) * step_mm
    return max(1, int(math.ceil(most - 1e-9)))


def dilate(grid: np.ndarray, reach: int) -> np.ndarray:
    """uint8 ``grid`` dilated by ``reach`` cells per axis (a cell is 1 where one within
    ``reach`` along every axis is): a separable max filter."""
    out = np.ascontiguousarray(grid, dtype=np.uint8)
    for axis in range(out.ndim):
        n = out.shape[axis]
        acc = out.copy()
        for d in range(1, min(reach, n - 1) + 1):
            lo = [slice(None)] * out.ndim
            hi = [slice(None)] * out.ndim
            lo[axis], hi[axis] = slice(0, n - d), slice(d, n)
            np.maximum(acc[tuple(lo)], out[tuple(hi)], out=acc[tuple(lo)])
            np.maximum(acc[tuple(hi)], out[tuple(lo)], out=acc[tuple(hi)])
        out = acc
    return out


def pool(grid: np.ndarray, factor: int, reduce=np.maximum, empty: int = 0) -> np.ndarray:
    """uint8: ``grid`` pooled by ``factor`` per axis with ``reduce`` (a max-pool by default:
    1 where any cell of the box is 1). A box past the grid's end holds its cells only; an
    axis with no cells gives one box of ``empty``. Axis by axis, the last first, so that no
    copy of the grid's size is made."""
    out = np.asarray(grid)
    if out.dtype == np.bool_:
        out = out.view(np.uint8)
    if out.size == 0:
        return np.full(tuple(max(1, -(-n // factor)) for n in out.shape), empty, np.uint8)
    for axis in range(out.ndim - 1, -1, -1):
        out = reduce.reduceat(out, np.arange(0, out.shape[axis], factor), axis=axis)
    return out.astype(np.uint8, copy=False)


def segment_grids(cells: np.ndarray, reach: int, block: int = BLOCK) -> tuple:
    """The skipping grids of pre-integrated sampling, from the cells of one transfer function
    (``cell_levels``): ``(blocks, cells, bricks, full)`` where a cell is occupied when one
    within ``reach`` cells (``segment_reach``) is.

    A pre-integrated segment takes its opacity from the values at its two ends; the cells
    within ``reach`` of a sample's cell hold the sample before, and their value ranges make
    one interval (neighbouring cells share corners), so a sample in a cell that is empty here
    ends a transparent segment, whatever the cells between its ends. The blocks and bricks
    are the cells' max-pools, as the kernel reads them, and ``full`` their min-pool
    (``full_blocks``).
    """
    wide = dilate(cells, reach)
    return pool(wide, block), wide, pool(wide, 1 << BRICK_SHIFT), full_blocks(wide, block)


def compile_now() -> None:
    """Compile (or load from numba's cache) the two grid kernels: every scan reaches them
    as int16 (``voxels``), so tiny arrays compile what any volume needs."""
    from ..transfer import TransferFunction

    data = np.zeros((3, 3, 3), np.int16)
    block_ranges(data)
    tf = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.0), (1, 1.0)])
    cell_occupancy(data, tf.lookup_table(0.0, 1.0, 1.0))
