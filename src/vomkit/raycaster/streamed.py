"""Step 1 for a volume read by windows (:class:`~vomkit.lazy.LazyVolume`): the level the view
needs, cast brick by brick under the memory budget (:mod:`.bricked`).

A level is chosen per frame (:func:`choose_level`): ``RaycastParams.level``, or with
``"auto"`` the coarsest level whose voxel still projects to at most about one pixel at the
focal plane. Every level is framed by level 0's box and its depth normalized by it, so the
picture stays where it is from one level to another; the ray step is ``sample_distance``
voxels of the level's own finest axis, and the opacities are corrected for that step in units
of level 0's voxels, so that a coarser level is as opaque as the finer ones.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

import numpy as np

from ..bricks import brick_ranges
from ..camera import Camera, ViewFrame, view_frame
from ..crop import Crop
from ..errors import ParameterError
from ..lazy import LazyVolume
from ..memory import memory_budget
from ..params import LightingParams, RaycastParams
from ..pool import Interrupted, interrupt_check
from ..transfer import LookupTable, TransferFunction
from .bricked import (
    CACHE_SHARE,
    BrickGrid,
    apron_for,
    brick_cache,
    brick_size,
    crop_hits,
    footprints,
    read_brick,
    tiles_in,
    visibility_order,
)
from .buffers import RayBuffers
from .numba_backend import TILE, FrameRays, RayState, cast_brick, finish
from .setup import setup_rays
from .skipping import classify_blocks, dilate, segment_reach
from .voxels import Conversion, conversion_for

#: "About one pixel": a level is fine enough while its voxel is at most this many pixels.
PIXELS_PER_VOXEL = 1.0
#: The budget where the system states none (bytes).
DEFAULT_BUDGET = 2 << 30
#: The brick size of the value ranges asked first (the pyramid builder's): coarser sizes
#: are derived from it without reading the level again.
RANGE_BRICK = 16


_PROGRESS: ContextVar[Callable[[int, int], None] | None] = ContextVar(
    "vomkit_cast_progress", default=None
)


@contextmanager
def reporting(progress: Callable[[int, int], None] | None) -> Iterator[None]:
    """Within the block, :func:`cast_level` calls ``progress(done, total)`` after each brick
    when it is given none of its own (the viewer shows a volume's loading this way)."""
    token = _PROGRESS.set(progress)
    try:
        yield
    finally:
        _PROGRESS.reset(token)


def choose_level(volume: LazyVolume, camera: Camera, size: tuple[int, int], level) -> int:
    """The level to cast for a ``size = (width, height)`` frame: ``level`` when it is a
    number (checked), else (``"auto"``) the coarsest whose largest voxel side is at most
    :data:`PIXELS_PER_VOXEL` pixels at the focal plane (level 0 when none is)."""
    n = len(volume.levels)
    if level != "auto":
        if not 0 <= int(level) < n:
            raise ParameterError(
                f"level {level} does not exist: {volume.source} has levels 0 .. {n - 1}"
            )
        return int(level)
    frame = view_frame(camera, volume.bounds_world())
    pixel_mm = 2.0 * frame.half_height / max(int(size[1]), 1)
    chosen = 0
    for i, lvl in enumerate(volume.levels):
        if max(lvl.spacing) <= PIXELS_PER_VOXEL * pixel_mm * (1 + 1e-9):
            chosen = i
    return chosen


def value_range(volume: LazyVolume, level: int) -> tuple[float, float, bool]:
    """The level's finite (min, max) and whether it holds whole numbers only (from its brick
    ranges: one pass, kept in the cache)."""
    r = brick_ranges(volume, level, RANGE_BRICK)
    lo, hi = r.value_range
    return float(lo), float(hi), bool(r.whole_numbers)


def level_table(
    volume: LazyVolume,
    level: int,
    tf: TransferFunction,
    raycast_params: RaycastParams,
    known: tuple[float, float, bool] | None = None,
) -> tuple[LookupTable, Conversion]:
    """The transfer function tabulated over the level's values (``known``: its
    :func:`value_range`, else read), its opacities corrected for the level's step in level 0's
    voxels, and the level's conversion to kernel values."""
    lvl = volume.levels[level]
    lo, hi, whole = value_range(volume, level) if known is None else known
    dtype = np.dtype(lvl.data.dtype)
    step0 = raycast_params.sample_distance * min(lvl.spacing) / min(volume.levels[0].spacing)
    lut = tf.lookup_table(lo, hi, step0, integers=dtype.kind in "iu",
                          segments=raycast_params.preintegrate)  # fmt: skip
    return lut, conversion_for(dtype, lo, hi, whole)


def bytes_per_voxel(
    volume: LazyVolume, level: int, lighting: LightingParams | None = None
) -> float:
    """Bytes a voxel of ``level`` takes while its bricks are cast and cached (under
    ``lighting``: Phong at the voxels adds the normal codes)."""
    lvl = volume.levels[level]
    labels = 0 if lvl.labels is None else np.dtype(lvl.labels.dtype).itemsize
    codes = 2 if lighting is not None and lighting.at_voxels else 0
    # int16 voxels, labels, the cell grid (1 byte), the normal codes and the raw window while
    # it converts
    return 2 + labels + 1 + codes + np.dtype(lvl.data.dtype).itemsize


@dataclass
class CastReport:
    """What one frame's cast did: for progress lines and the tests."""

    level: int = 0
    brick: int = 0
    bricks: int = 0  # in the level's grid
    occupied: int = 0  # not transparent under the transfer function
    visible: int = 0  # of those, in the crop box and the image
    read: int = 0  # read from the store (not in the cache)


@dataclass(frozen=True, eq=False)
class LevelFrame:
    """One frame's set-up on a level: what every brick's pass of it reads (cheap to make: no
    voxel is read), the same wherever it is made from the same inputs."""

    volume: LazyVolume
    level: int
    lut: LookupTable
    conversion: Conversion
    grid: BrickGrid
    rays: FrameRays
    view: ViewFrame
    size: tuple[int, int]
    raycast_params: RaycastParams
    budget: int

    @property
    def reach(self) -> int:
        """Pre-integration: the cells a segment may span (``skipping.segment_reach``); 0 when
        sampling point by point."""
        if not self.raycast_params.preintegrate:
            return 0
        lvl = self.volume.levels[self.level]
        return segment_reach(lvl.affine, lvl.spacing, self.raycast_params.sample_distance)

    @property
    def tf_key(self) -> tuple:
        """The transfer function as the skipping grids depend on it (and the reach)."""
        return (self.lut.lo, self.lut.inv_step, (self.lut.table[:, 3] > 0).tobytes(),
                self.reach)  # fmt: skip

    def footprints(self, bricks: np.ndarray) -> np.ndarray:
        """(N, 4) the image rectangles ``bricks`` may cover (``bricked.footprints``)."""
        lo, hi = self.grid.boxes()
        lvl = self.volume.levels[self.level]
        return footprints(lo[bricks], hi[bricks], lvl.affine, self.view, self.size)


def level_frame(
    volume: LazyVolume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int],
    raycast_params: RaycastParams,
    lighting: LightingParams,
    crop: Crop | None,
    budget: int | None,
    *,
    level: int | None = None,
    side: int | None = None,
    value_range: tuple[float, float, bool] | None = None,
) -> LevelFrame:
    """The frame's level (:func:`choose_level`, or ``level``), its lookup table and
    conversion (from the level's value range: ``value_range`` when known, else its brick
    ranges), its bricks (``side`` cells a side, else sized by ``budget``) and rays."""
    width, height = (int(v) for v in size)
    if level is None:
        level = choose_level(volume, camera, size, raycast_params.level)
    lvl = volume.levels[level]
    if budget is None:
        budget = memory_budget(volume.memory_limit) or DEFAULT_BUDGET
    lut, conversion = level_table(volume, level, tf, raycast_params, value_range)
    if side is None:
        side = brick_size(lvl.shape, bytes_per_voxel(volume, level, lighting), budget)
    reach = 0
    if raycast_params.preintegrate:
        reach = segment_reach(lvl.affine, lvl.spacing, raycast_params.sample_distance)
    elif raycast_params.refine_depth:  # its fine samples: up to 1.5 steps from a sample
        reach = segment_reach(lvl.affine, lvl.spacing, 1.5 * raycast_params.sample_distance)
    apron = apron_for(raycast_params.id_search, raycast_params.sample_distance, reach)
    grid = BrickGrid(lvl.shape, side, apron)
    rays = setup_rays(lvl, camera, width, height, raycast_params, lighting, crop=crop,
                      frame_corners=volume.bounds_world())  # fmt: skip
    frame = FrameRays.make(rays, lut, conversion.table(lut), lvl.shape, raycast_params, lighting)
    view = view_frame(camera, volume.bounds_world())
    return LevelFrame(volume, level, lut, conversion, grid, frame, view, (width, height),
                      raycast_params, int(budget))  # fmt: skip


def visible_bricks(lf: LevelFrame, crop: Crop | None) -> tuple[np.ndarray, np.ndarray, int]:
    """The bricks of ``lf`` that may be visible, in visibility order, their image
    rectangles (N, 4), and how many are occupied under the transfer function: those not
    transparent (from the level's brick ranges, read once and kept in the cache), in the crop
    box, and projecting into the image."""
    grid, lvl = lf.grid, lf.volume.levels[lf.level]
    lo, hi = grid.boxes()
    candidates = np.ones(len(grid), dtype=bool)
    if lf.raycast_params.skip_empty and len(grid) > 1:
        r = brick_ranges(lf.volume, lf.level, grid.size)
        occupied = classify_blocks(r.lo, r.hi, lf.lut)
        if lf.reach:  # a segment may end in a transparent brick beside an occupied one
            occupied = dilate(occupied, 1)
        candidates = occupied.ravel() != 0
    occupied = int(candidates.sum())
    candidates &= crop_hits(lo, hi, lvl.affine, crop)
    rects = footprints(lo, hi, lvl.affine, lf.view, lf.size)
    candidates &= (rects[:, 1] > rects[:, 0]) & (rects[:, 3] > rects[:, 2])
    order = visibility_order(grid, np.flatnonzero(candidates), lf.view,
                             np.linalg.inv(lvl.affine))  # fmt: skip
    return order, rects[order], occupied


#: Bytes a pixel of a frame takes while it is cast: the rays (104), their fixed-point lines
#: (64, ``fixed_lines``), the state and the buffers (``numba_backend``).
FRAME_BYTES_PER_PIXEL = 248


def cache_budget(lf: LevelFrame) -> int:
    """The brick cache's bytes for a frame: :data:`~.bricked.CACHE_SHARE` of the budget less
    the frame's own buffers, an eighth of the budget at least."""
    width, height = lf.size
    frame = width * height * FRAME_BYTES_PER_PIXEL
    return int(max(CACHE_SHARE * lf.budget - frame, lf.budget / 8))


def _kept(cache, brick, make, *args):
    """``make(*args)``: what ``brick`` derives and keeps (its grids, its normal codes), the
    cache told of the bytes it grew by."""
    before = brick.nbytes
    found = make(*args)
    if brick.nbytes != before:
        cache.grew(brick, before)
    return found


def cast_bricks(
    volume: LazyVolume,
    lf: LevelFrame,
    bricks: np.ndarray,
    rects: np.ndarray,
    state: RayState,
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Carry ``state`` through ``bricks`` (in visibility order; ``rects`` their image
    rectangles), read from the level's stores or found in the volume's brick cache; the
    number of bricks read from the stores."""
    lvl = volume.levels[lf.level]
    cache = brick_cache(volume, cache_budget(lf))
    reads_before = cache.reads
    check = interrupt_check()
    width, height = lf.size
    for n, (flat, rect) in enumerate(zip(bricks, rects, strict=True)):
        if check is not None and check():
            raise Interrupted
        tiles = tiles_in(lf.rays.order, rect, (width, height), TILE)
        if tiles.shape[0] == 0:
            continue
        brick = cache.get((lf.level, lf.grid.size, int(flat)), lambda f=int(flat): read_brick(
            lvl, lf.grid, f, lf.conversion))  # fmt: skip
        grids = codes = None
        if lf.raycast_params.skip_empty:
            grids = _kept(cache, brick, brick.kernel_grids, lf.lut, lf.tf_key, lf.reach)
        if lf.rays.terms is not None:  # Phong at the voxels: the window's normal codes
            codes = _kept(cache, brick, brick.normal_codes, lf.rays.rays.gradient_to_world)
        cast_brick(brick.voxels, brick.labels, brick.origin, brick.owned, lvl.shape, lf.rays,
                   state, grids, tiles, codes=codes)  # fmt: skip
        if progress is not None:
            progress(n + 1, len(bricks))
    return cache.reads - reads_before


def cast_level(
    volume: LazyVolume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int],
    *,
    raycast_params: RaycastParams,
    lighting: LightingParams,
    normals: bool = False,
    crop: Crop | None = None,
    budget: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: CastReport | None = None,
) -> RayBuffers:
    """The ray-casting pass (``docs/method.md``, step 1) on a volume read by windows.

    The level comes from :func:`choose_level`; its bricks (:class:`~.bricked.BrickGrid`,
    sized by the memory ``budget``: ``memory_budget(volume.memory_limit)`` when None) that
    may be visible are cast front to back, read from the level's stores or found in the
    volume's :class:`~.bricked.BrickCache`. ``progress(done, total)`` is called after each
    brick. The buffers are those of casting the level in memory (``RayBuffers``: normalized
    depth 0 near / 1 far side of level 0's box, background exactly 1.0).
    """
    lf = level_frame(volume, tf, camera, size, raycast_params, lighting, crop, budget)
    order, rects, occupied = visible_bricks(lf, crop)
    progress = progress if progress is not None else _PROGRESS.get()
    width, height = lf.size
    state = RayState.empty(height, width, normals, lf.lut.segments is not None)
    reads = cast_bricks(volume, lf, order, rects, state, progress)
    if report is not None:
        report.level, report.brick, report.bricks = lf.level, lf.grid.size, len(lf.grid)
        report.occupied, report.visible, report.read = occupied, len(order), reads
    return finish(state, lf.rays.rays)


__all__ = [
    "CastReport",
    "LevelFrame",
    "PIXELS_PER_VOXEL",
    "bytes_per_voxel",
    "cast_bricks",
    "cast_level",
    "choose_level",
    "level_frame",
    "level_table",
    "reporting",
    "value_range",
    "visible_bricks",
]
