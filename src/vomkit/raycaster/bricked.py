"""Ray casting a level read by windows: bricks cast front to back, each ray carried across.

A level of ``n`` voxels along an axis has ``n - 1`` cells between voxel centres; a brick owns
``size`` cells a side (the last brick of an axis what is left), so every sample of every ray
lies in exactly one brick (:class:`BrickGrid`). A brick is read as a *window*: its cells' own
voxels and their far corners, plus an apron the gradient (one voxel before, two after) and the
label search along the ray (``RaycastParams.id_search``) read. The window is converted to the
kernel's int16 values with the level's one :class:`~vomkit.raycaster.voxels.Conversion`, and
its skipping grids are made from its own voxels.

The bricks are cast one after another in a *visibility order*: for any ray, the bricks it
passes are cast in the order it passes them (:func:`visibility_order`). Each brick's pass
takes, for every ray whose samples it owns, the run of those samples, starting from the
state the bricks before left (``numba_backend.cast_brick``): the same samples, in the same
order and with the same arithmetic as one pass through the level in memory, so the buffers
are the same, the depth at the opacity threshold, the id there and the normal included.

A brick whose voxels the transfer function makes transparent (its value range, from
:func:`vomkit.bricks.brick_ranges`, computed once per volume and kept in the cache) is never
read; nor is a brick outside the crop box or whose projection misses the image. The bricks
that are read stay in a :class:`BrickCache` under the memory budget for the next frames.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..camera import ViewFrame
from ..lazy import Level
from .normals import encode_normals
from .numba_backend import skip_grids
from .rays import box_footprints, project_boxes, screen_map
from .skipping import BLOCK, BRICK_SHIFT, block_ranges, cell_levels, classify_blocks, dilate, pool
from .voxels import VOXEL_DTYPE, Conversion, KernelLabels, KernelVoxels, fixed, to_kernel_labels

#: Brick sides are whole numbers of this many cells, so that a brick's blocks (8 voxels),
#: coarse boxes (32) and 4-cell bricks of the skipping grids line up with the level's.
ALIGN = 4 * BLOCK
#: The largest brick side (cells): beyond it a brick costs more to read than skipping saves.
MAX_SIZE = 256
#: The share of the memory budget the brick cache may hold (the rest: the frame's buffers
#: and rays, the window being read, the store's own cache).
CACHE_SHARE = 0.4
#: Bricks the cache holds at least: a frame's front of bricks, read again by the next frame.
MIN_CACHED = 8


@dataclass(frozen=True)
class BrickGrid:
    """The bricks of a level of ``shape`` (z, y, x) voxels: ``size`` cells a side.

    ``apron``: voxels of the window before the brick's cells and beyond their far corners
    (at least 1 before and 2 after the cells: the gradient's central differences); clipped at
    the level's faces, where the kernel clamps as the volume does.
    """

    shape: tuple[int, int, int]
    size: int
    apron: int = 2

    @property
    def counts(self) -> tuple[int, int, int]:
        """Bricks per axis (z, y, x)."""
        return tuple(max(1, -(-(n - 1) // self.size)) for n in self.shape)  # type: ignore[return-value]

    def __len__(self) -> int:
        return int(np.prod(self.counts))

    def index(self, flat: int) -> tuple[int, int, int]:
        """Brick ``flat`` (C order) as (bz, by, bx)."""
        return tuple(int(v) for v in np.unravel_index(flat, self.counts))  # type: ignore[return-value]

    def owned(self, bz: int, by: int, bx: int) -> tuple[int, int, int, int, int, int]:
        """The cells the brick owns, ``(i0, j0, k0, i1, j1, k1)``, ends exclusive."""
        nz, ny, nx = self.shape
        s = self.size
        return (bx * s, by * s, bz * s, min((bx + 1) * s, nx - 1), min((by + 1) * s, ny - 1),
                min((bz + 1) * s, nz - 1))  # fmt: skip

    def window(self, bz: int, by: int, bx: int) -> tuple[slice, slice, slice]:
        """The voxels a brick reads: its cells' corners and the apron, inside the level."""
        i0, j0, k0, i1, j1, k1 = self.owned(bz, by, bx)
        a = self.apron
        nz, ny, nx = self.shape
        return (slice(max(k0 - a, 0), min(k1 + 1 + a, nz)),
                slice(max(j0 - a, 0), min(j1 + 1 + a, ny)),
                slice(max(i0 - a, 0), min(i1 + 1 + a, nx)))  # fmt: skip

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """Every brick's cell box in voxel coordinates (x, y, z): (lo, hi) of shape (N, 3),
        C order of the bricks."""
        bz, by, bx = np.unravel_index(np.arange(len(self)), self.counts)
        idx = np.stack([bx, by, bz], axis=1).astype(np.float64)
        n = np.array(self.shape[::-1], dtype=np.float64) - 1.0  # cells per axis (x, y, z)
        lo = np.minimum(idx * self.size, n)
        hi = np.minimum((idx + 1) * self.size, n)
        return lo, hi


def apron_for(id_search: float, sample_distance: float, reach: int = 0) -> int:
    """Voxels the window needs past a brick's cells: 2 for the gradient's differences, as far
    along the ray as the label search goes (``id_search`` voxels plus a step), and the cells
    within ``reach`` of its own (pre-integration: a segment's front sample, and the skipping
    grids of segments; depth refinement: its fine samples) with their far corners."""
    return max(2, int(math.ceil(id_search + sample_distance)) + 1, reach + 1)


def brick_size(shape: tuple[int, int, int], bytes_per_voxel: float, budget: int | None) -> int:
    """Cells a side for bricks of a level of ``shape``: the whole level as one brick when its
    window fits the cache's share of ``budget`` bytes (or ``budget`` is None), else the
    largest multiple of :data:`ALIGN` (at most :data:`MAX_SIZE`) of which :data:`MIN_CACHED`
    windows fit it."""
    longest = max(int(n) - 1 for n in shape)
    whole = max(ALIGN, -(-longest // ALIGN) * ALIGN)
    if budget is None:
        return whole
    share = CACHE_SHARE * budget
    if np.prod([n + 4 for n in shape]) * bytes_per_voxel <= share:
        return whole
    size = ALIGN
    for s in range(ALIGN, MAX_SIZE + 1, ALIGN):
        if (s + 8) ** 3 * bytes_per_voxel <= share / MIN_CACHED:
            size = s
    return min(size, whole)


def visibility_order(
    grid: BrickGrid, bricks: np.ndarray, frame: ViewFrame, world_to_voxel: np.ndarray
) -> np.ndarray:
    """``bricks`` (flat indices) ordered so that every ray passes them in that order.

    Along a ray a voxel coordinate changes monotonically, so the ray's brick index along each
    axis moves one way: away from the eye's brick (perspective; the eye's index on the
    level's uniform brick lattice, inside the grid or not) or along the sign of the direction
    (orthographic). The sum over the axes of how far a brick's index has moved then grows
    strictly from each brick a ray passes to the next: sorting by it orders every ray's
    bricks. A stable sort keeps ties in C order.
    """
    bz, by, bx = np.unravel_index(bricks, grid.counts)
    idx = np.stack([bx, by, bz], axis=1).astype(np.float64)
    m = world_to_voxel
    if frame.perspective:
        eye = frame.center - frame.distance * frame.forward
        e = m[:3, :3] @ eye + m[:3, 3]
        eb = np.floor(e / grid.size)
        key = np.abs(idx - eb).sum(axis=1)
    else:
        d = m[:3, :3] @ frame.forward
        key = (idx * np.sign(d)).sum(axis=1)
    return bricks[np.argsort(key, kind="stable")]


def footprints(
    lo: np.ndarray,
    hi: np.ndarray,
    affine: np.ndarray,
    frame: ViewFrame,
    size: tuple[int, int],
) -> np.ndarray:
    """(N, 4) int: each box's image footprint ``(row0, row1, col0, col1)`` (ends exclusive),
    the pixels whose rays may meet it (``rays.box_footprints``): the bounding rectangle of
    its 8 projected corners, one pixel wider; the whole image for a box reaching behind the
    eye. ``lo``, ``hi``: (N, 3) voxel coordinates (x, y, z)."""
    width, height = size
    projected = project_boxes(lo, hi, screen_map(frame, affine, width, height))
    near = 1e-6 * frame.distance if frame.perspective else 0.0
    return box_footprints(projected, size, near)


def tiles_in(order: np.ndarray, rect: np.ndarray, size: tuple[int, int], tile: int) -> np.ndarray:
    """The tiles of ``order`` (the frame's tile order) that meet the pixel rectangle ``rect``
    = ``(row0, row1, col0, col1)``, in the same order."""
    width, _ = size
    tiles_x = -(-width // tile)
    r0, r1, c0, c1 = (int(v) for v in rect)
    if r1 <= r0 or c1 <= c0:
        return order[:0]
    ty, tx = order // tiles_x, order % tiles_x
    keep = (ty >= r0 // tile) & (ty <= (r1 - 1) // tile) & (tx >= c0 // tile)
    keep &= tx <= (c1 - 1) // tile
    return fixed(order[keep], np.int64)  # the type ``order`` has: one compiled kernel


def crop_hits(lo, hi, affine, crop) -> np.ndarray:
    """(N,) bool: whether each box (voxel coordinates) may meet the crop box (world mm)."""
    if crop is None:
        return np.ones(lo.shape[0], dtype=bool)
    corners = np.stack(
        [np.stack([(hi if c & 1 else lo)[:, 0], (hi if c & 2 else lo)[:, 1],
                   (hi if c & 4 else lo)[:, 2]], axis=1) for c in range(8)],
        axis=1,
    )  # fmt: skip
    world = corners @ affine[:3, :3].T + affine[:3, 3]
    wlo, whi = world.min(axis=1), world.max(axis=1)
    c = np.asarray(crop, dtype=np.float64)
    clo, chi = c[0::2], c[1::2]
    return ((whi >= clo) & (wlo <= chi)).all(axis=1)


@dataclass(eq=False)
class Brick:
    """A brick as the kernel reads it: its window's voxels and labels, and its skipping
    grids per transfer function (the set of transparent lookup entries)."""

    voxels: KernelVoxels
    labels: KernelLabels
    origin: tuple[int, int, int]  # global voxel (i, j, k) of the window's first voxel
    owned: tuple[int, int, int, int, int, int]
    grids: dict = field(default_factory=dict)
    codes: dict = field(default_factory=dict)  # gradient matrix -> the window's normal codes

    @property
    def nbytes(self) -> int:
        n = self.voxels.data.nbytes + sum(a.nbytes for a in self.labels.arrays[:3])
        n += sum(a.nbytes for a in self.codes.values())
        return n + sum(a.nbytes for _, arrays in self.grids.values() for a in arrays)

    def normal_codes(self, gradient_to_world: np.ndarray) -> np.ndarray:
        """The window's normal codes (``normals.encode_normals``), made once per gradient
        matrix. The apron holds the voxels each owned cell's corners take their differences
        from, so the codes a brick reads are those of the whole volume."""
        key = np.asarray(gradient_to_world, dtype=np.float64).tobytes()
        found = self.codes.get(key)
        if found is None:
            found = self.codes[key] = encode_normals(self.voxels.data, gradient_to_world)
        return found

    def kernel_grids(self, lut, key, reach: int = 0) -> tuple:
        """The kernel's skipping grids of this brick's owned cells under ``lut``
        (``numba_backend.skip_grids``: indexed from its first owned cell), made once per
        ``key`` (the transfer function's transparent entries); with a ``reach``, those of
        pre-integrated segments (``skipping.segment_grids``), from the cells of the whole
        window (the apron holds the cells within ``reach`` of the owned ones)."""
        found = self.grids.get(key)
        if found is None:
            i0, j0, k0 = (self.owned[a] - self.origin[a] for a in range(3))
            if reach:
                cells = cell_levels(self.voxels, lut)[0]
                wide = dilate(cells, reach)[k0:, j0:, i0:]
                found = skip_grids(pool(wide, BLOCK), wide, pool(wide, 1 << BRICK_SHIFT))
                self.grids[key] = found
                return found
            own = fixed(self.voxels.data[k0:, j0:, i0:], VOXEL_DTYPE)  # from the first cell
            part = KernelVoxels(own, self.voxels.base, self.voxels.step, self.voxels.exact)
            occupancy = classify_blocks(*block_ranges(part), lut)
            cells, bricks4 = cell_levels(part, lut)
            found = self.grids[key] = skip_grids(occupancy, cells, bricks4)
        return found


class BrickCache:
    """The bricks read for a volume, kept for later frames: least recently used first out,
    at most ``budget`` bytes (their voxels, labels and grids)."""

    def __init__(self, budget: int) -> None:
        self.budget = int(budget)
        self._items: OrderedDict = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.reads = 0  # bricks read from the store (not found here)

    def get(self, key, load: Callable[[], Brick]) -> Brick:
        with self._lock:
            brick = self._items.get(key)
            if brick is not None:
                self._items.move_to_end(key)
                return brick
        brick = load()
        with self._lock:
            self.reads += 1
            if key not in self._items:
                self._items[key] = brick
                self._bytes += brick.nbytes
                self._shrink()
        return brick

    def grew(self, brick: Brick, before: int) -> None:
        """Account for grids added to a cached ``brick`` (its bytes were ``before``)."""
        with self._lock:
            if any(b is brick for b in self._items.values()):
                self._bytes += brick.nbytes - before
                self._shrink()

    def _shrink(self) -> None:
        while self._bytes > self.budget and len(self._items) > 1:
            _, old = self._items.popitem(last=False)
            self._bytes -= old.nbytes

    @property
    def nbytes(self) -> int:
        return self._bytes

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._bytes = 0


_CACHES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def brick_cache(volume, budget: int) -> BrickCache:
    """``volume``'s :class:`BrickCache` (made on first use; its budget follows ``budget``)."""
    cache = _CACHES.get(volume)
    if cache is None:
        cache = _CACHES[volume] = BrickCache(budget)
    cache.budget = int(budget)
    return cache


def read_brick(level: Level, grid: BrickGrid, flat: int, conversion: Conversion) -> Brick:
    """Brick ``flat`` of ``level``: its window read from the level's stores and converted."""
    bz, by, bx = grid.index(flat)
    box = grid.window(bz, by, bx)
    voxels = conversion.kernel_voxels(level.data.read(box))
    labels = to_kernel_labels(None if level.labels is None else level.labels.read(box))
    origin = (box[2].start, box[1].start, box[0].start)
    return Brick(voxels, labels, origin, grid.owned(bz, by, bx))


__all__ = [
    "ALIGN",
    "Brick",
    "BrickCache",
    "BrickGrid",
    "apron_for",
    "brick_cache",
    "brick_size",
    "crop_hits",
    "footprints",
    "read_brick",
    "tiles_in",
    "visibility_order",
]
