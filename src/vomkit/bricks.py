"""Per-brick value ranges of a level read by windows, for a ray caster that skips empty bricks.

A level of ``n`` voxels along an axis has ``n - 1`` cells between voxel centres; a *brick* of
``brick`` cells covers voxels ``[b * brick, (b + 1) * brick]`` **inclusive** (the first plane
of the next brick too: what the trilinear samples of the brick's cells touch), so an axis has
``max(1, ceil((n - 1) / brick))`` bricks, as :func:`vomkit.raycaster.skipping.block_grid_shape`
counts its blocks. :func:`brick_ranges` gives the min and max of each brick (float64), whether
a float level holds only whole numbers, the count of its NaN and infinite voxels and its
finite min and max, in one streaming pass over tiles of the level (never the whole grid).

NaN and ``-inf`` voxels count as the level's lowest finite value, ``+inf`` as its highest:
what :func:`vomkit.io._common.replace_non_finite` makes of them when a level is read into
memory, so a brick holding one is never skipped for a value range it would not render.

Results are kept per volume (its ``_memo``) and, under the volume's content ``key``, in
vomkit's disk cache (:mod:`vomkit.cache`; ``key=""``: memory only). A brick size that is a
multiple of one already computed is derived from it without reading the data again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .cache import cached_arrays, source_digest
from .errors import VomkitError

# The brick size computed when only the level's range is asked (LazyVolume.value_range):
# 16 cells keeps the grid of a 2048^3 level at 128^3 bricks (32 MB for lo and hi).
DEFAULT_BRICK = 16
# Bytes of voxels one tile of the pass reads at a time (chunk rows of a few y chunks).
TILE_BYTES = 64 * 2**20
# Part of the disk cache's key: a change of what is computed makes new entries.
_FORMAT = "brick-ranges-1"


@dataclass(frozen=True, eq=False)
class BrickRanges:
    """What :func:`brick_ranges` computes for one level and brick size.

    Unpacks as ``lo, hi = brick_ranges(...)``.

    Attributes:
        lo, hi: float64 arrays of shape :func:`brick_grid_shape` ``(z, y, x)``: the min and
            max over each brick's voxels (inclusive of the next brick's first plane).
        brick: cells per brick along each axis.
        whole_numbers: True when every finite voxel is a whole number (always for integer
            levels): a float level that a transfer function may treat as integers.
        non_finite: the count of NaN and infinite voxels.
        value_range: the level's finite (min, max).
    """

    lo: np.ndarray
    hi: np.ndarray
    brick: int
    whole_numbers: bool
    non_finite: int
    value_range: tuple[float, float]

    def __iter__(self):
        return iter((self.lo, self.hi))


def brick_grid_shape(shape: tuple[int, int, int], brick: int) -> tuple[int, int, int]:
    """Bricks per axis (z, y, x) covering the cells between voxel centres of ``shape``."""
    return tuple(max(1, -(-(int(n) - 1) // int(brick))) for n in shape)  # type: ignore[return-value]


def _check_brick(brick: object) -> int:
    if isinstance(brick, bool) or not isinstance(brick, int | np.integer) or brick < 1:
        raise VomkitError(f"brick must be a whole number of cells >= 1, got {brick!r}")
    return int(brick)


def _reduce_axis(a: np.ndarray, axis: int, offset: int, n: int, brick: int, fn) -> tuple:
    """Reduce ``a`` (global positions ``offset ..`` along ``axis`` of an axis of ``n``) into
    the bricks its positions belong to: ``(first brick id, float64 array of the ids)``.

    A position ``p`` belongs to brick ``min(p // brick, last)`` and, when ``p`` is a multiple
    of ``brick`` past 0, to brick ``p // brick - 1`` as well (the shared plane). Bricks no
    position of ``a`` reaches hold NaN, which ``fmin``/``fmax`` pass over.
    """
    length = a.shape[axis]
    last = max(1, -(-(n - 1) // brick)) - 1
    pos = offset + np.arange(length)
    main = np.minimum(pos // brick, last)
    starts = np.flatnonzero(np.r_[True, main[1:] != main[:-1]])
    shared = np.flatnonzero((pos % brick == 0) & (pos > 0))
    shared_ids = pos[shared] // brick - 1
    first = min(int(main[0]), int(shared_ids[0])) if shared.size else int(main[0])
    count = int(main[-1]) - first + 1
    shape = list(a.shape)
    shape[axis] = count
    out = np.full(shape, np.nan)
    index: list[Any] = [slice(None)] * a.ndim
    index[axis] = main[starts] - first
    out[tuple(index)] = fn.reduceat(a, starts, axis=axis)
    if shared.size:
        index[axis] = shared_ids - first
        out[tuple(index)] = fn(out[tuple(index)], np.take(a, shared, axis=axis))
    return first, out


def _to_bricks(tile: np.ndarray, origin: tuple[int, int, int], shape, brick: int, fn) -> tuple:
    """The tile reduced along x, y, z: ``(first brick (z, y), float64 brick block)``."""
    fast = {np.fmin: np.minimum, np.fmax: np.maximum}[fn] if tile.dtype.kind != "f" else fn
    _, red = _reduce_axis(tile, 2, 0, shape[2], brick, fast)
    y0, red = _reduce_axis(red, 1, origin[1], shape[1], brick, fn)
    z0, red = _reduce_axis(red, 0, origin[0], shape[0], brick, fn)
    return (z0, y0), red


class RangeAccumulator:
    """Brick ranges of one level, from its voxels in tiles (any order, any sizes; full rows
    along x), e.g. the slabs a writer produces as it goes.

    ``add(z0, y0, tile)`` takes the voxels ``[z0 : z0 + tz, y0 : y0 + ty, :]``;
    ``result()`` gives the :class:`BrickRanges` once every voxel has been added.
    """

    def __init__(self, shape: tuple[int, int, int], brick: int = DEFAULT_BRICK) -> None:
        self.shape = tuple(int(n) for n in shape)
        self.brick = _check_brick(brick)
        grid = brick_grid_shape(self.shape, self.brick)  # type: ignore[arg-type]
        self.lo = np.full(grid, np.nan)
        self.hi = np.full(grid, np.nan)
        self._low = np.zeros(grid, dtype=bool)  # holds NaN or -inf
        self._high = np.zeros(grid, dtype=bool)  # holds +inf
        self.whole_numbers = True
        self.non_finite = 0
        self.voxels = 0

    def add(self, z0: int, y0: int, tile: np.ndarray) -> None:
        tile = np.asarray(tile)
        if tile.ndim != 3 or tile.shape[2] != self.shape[2]:
            raise VomkitError(f"a tile of shape {tile.shape} does not span x of {self.shape}")
        if tile.size == 0:
            return
        self.voxels += tile.size
        origin = (int(z0), int(y0), 0)
        if tile.dtype.kind == "f":
            finite = np.isfinite(tile)
            if not finite.all():
                self.non_finite += tile.size - int(np.count_nonzero(finite))
                self._mark(self._low, origin, ~finite & ~(tile == np.inf))
                self._mark(self._high, origin, tile == np.inf)
                tile = np.where(finite, tile, np.nan)
            if self.whole_numbers:
                self.whole_numbers = bool(np.array_equal(np.floor(tile), tile, equal_nan=True))
        for fn, grid in ((np.fmin, self.lo), (np.fmax, self.hi)):
            (bz, by), red = _to_bricks(tile, origin, self.shape, self.brick, fn)
            view = grid[bz : bz + red.shape[0], by : by + red.shape[1]]
            fn(view, red, out=view)

    def _mark(self, grid: np.ndarray, origin, where: np.ndarray) -> None:
        if where.any():
            (bz, by), red = _to_bricks(
                where.view(np.uint8), origin, self.shape, self.brick, np.fmax
            )
            view = grid[bz : bz + red.shape[0], by : by + red.shape[1]]
            view |= red > 0

    def result(self, source: str = "<array>") -> BrickRanges:
        if self.voxels != math.prod(self.shape):
            raise VomkitError(
                f"{source}: {self.voxels:,} voxels added of {math.prod(self.shape):,}"
            )
        lo_all = np.fmin.reduce(self.lo, axis=None, initial=np.inf)
        hi_all = np.fmax.reduce(self.hi, axis=None, initial=-np.inf)
        if not np.isfinite(lo_all):
            raise VomkitError(f"{source}: every voxel is NaN or infinite: nothing to render")
        lo, hi = self.lo.copy(), self.hi.copy()
        for flags, value in ((self._low, lo_all), (self._high, hi_all)):
            lo[flags] = np.fmin(lo[flags], value)
            hi[flags] = np.fmax(hi[flags], value)
        return BrickRanges(
            lo, hi, self.brick, self.whole_numbers, self.non_finite, (float(lo_all), float(hi_all))
        )


def _tile_rows(store, budget: int | None = None) -> tuple[int, int]:
    """(z planes, y rows) of the tiles the pass reads: chunk rows, as many y chunks as fit
    ``budget`` bytes (default :data:`TILE_BYTES`, or a 16th of the memory budget when that is
    less)."""
    if budget is None:
        from .memory import memory_budget

        known = memory_budget()
        budget = TILE_BYTES if known is None else min(TILE_BYTES, known // 16)
    nz, ny, nx = store.shape
    cz, cy, _ = (max(1, int(c)) for c in store.chunks)
    if not getattr(store, "random_access", True):
        return min(nz, cz), ny  # a stream: whole planes, front to back
    row = cz * nx * np.dtype(store.dtype).itemsize
    return min(nz, cz), min(ny, cy * max(1, budget // max(1, row * cy)))


def scan_ranges(store, brick: int = DEFAULT_BRICK, source: str = "<array>") -> BrickRanges:
    """The :class:`BrickRanges` of a :class:`~vomkit.lazy.Store`, read tile by tile."""
    acc = RangeAccumulator(store.shape, brick)
    nz, ny, nx = store.shape
    tz, ty = _tile_rows(store)
    for z0 in range(0, nz, tz):
        for y0 in range(0, ny, ty):
            box = (slice(z0, min(nz, z0 + tz)), slice(y0, min(ny, y0 + ty)), slice(0, nx))
            acc.add(z0, y0, store.read(box))
    return acc.result(source)


def coarsen(ranges: BrickRanges, shape: tuple[int, int, int], brick: int) -> BrickRanges:
    """``ranges`` at a brick size that is a multiple of theirs (no data read): brick ``B =
    m * b`` is the union of ``m`` bricks ``b`` per axis, their shared planes included."""
    factor, rest = divmod(brick, ranges.brick)
    if rest or factor < 1:
        raise VomkitError(f"brick {brick} is not a multiple of {ranges.brick}")
    lo, hi = ranges.lo, ranges.hi
    for axis in range(3):
        starts = np.arange(0, lo.shape[axis], factor)
        lo = np.minimum.reduceat(lo, starts, axis=axis)
        hi = np.maximum.reduceat(hi, starts, axis=axis)
    assert lo.shape == brick_grid_shape(shape, brick)
    return BrickRanges(lo, hi, brick, ranges.whole_numbers, ranges.non_finite, ranges.value_range)


def _to_arrays(r: BrickRanges) -> dict[str, np.ndarray]:
    return {
        "lo": r.lo,
        "hi": r.hi,
        "brick": np.array(r.brick),
        "whole_numbers": np.array(r.whole_numbers),
        "non_finite": np.array(r.non_finite, dtype=np.int64),
        "value_range": np.array(r.value_range, dtype=np.float64),
    }


def _from_arrays(a: dict[str, np.ndarray]) -> BrickRanges:
    lo, hi = a["value_range"]
    return BrickRanges(
        a["lo"], a["hi"], int(a["brick"]), bool(a["whole_numbers"]), int(a["non_finite"]),
        (float(lo), float(hi)),
    )  # fmt: skip


def _cache_entry(key: str, level: int, brick: int, store) -> tuple[str, str]:
    name = f"bricks-{source_digest(key)}-{level}-{brick}"
    return name, source_digest(_FORMAT, str(tuple(store.shape)), str(np.dtype(store.dtype)))


def _valid(shape, brick):
    grid = brick_grid_shape(shape, brick)

    def check(a: dict[str, np.ndarray]) -> bool:
        need = {"lo", "hi", "brick", "whole_numbers", "non_finite", "value_range"}
        return need <= set(a) and a["lo"].shape == grid and a["hi"].shape == grid

    return check


def remember(volume, level: int, ranges: BrickRanges) -> None:
    """Keep ``ranges`` (computed elsewhere, e.g. while a pyramid is written) as the brick
    ranges of ``volume``'s ``level``, in its memo and under its key in the disk cache."""
    store = volume.levels[level].data
    volume._memo[("bricks", level, ranges.brick)] = ranges
    if volume.key:
        name, digest = _cache_entry(volume.key, level, ranges.brick, store)
        cached_arrays(name, digest, lambda: _to_arrays(ranges), _valid(store.shape, ranges.brick))


def remember_ranges(volume, level: int, ranges: BrickRanges) -> None:
    """Keep ``ranges`` (computed elsewhere: on a worker) in ``volume``'s memo only."""
    volume._memo[("bricks", level, ranges.brick)] = ranges


def _known(memo: dict) -> list[tuple[int, int]]:
    """(level, brick) of the brick ranges in a volume's memo."""
    return [(k[1], k[2]) for k in list(memo) if isinstance(k, tuple) and k[:1] == ("bricks",)]


def brick_ranges(volume, level: int = 0, brick: int = DEFAULT_BRICK) -> BrickRanges:
    """The per-brick value ranges of ``volume.levels[level]`` (a
    :class:`~vomkit.lazy.LazyVolume`), computed once per (content key, level, brick).

    Looked up in this order: the volume's memo; a finer brick size there that divides
    ``brick`` (coarsened); vomkit's disk cache under ``volume.key`` (skipped for ``""``);
    else one streaming pass over the level (tiles of about :data:`TILE_BYTES`).

    Raises:
        VomkitError: a bad level or brick size, or a level without any finite voxel.
    """
    brick = _check_brick(brick)
    if isinstance(level, bool) or not 0 <= int(level) < len(volume.levels):
        raise VomkitError(
            f"{volume.source}: level {level!r} does not exist (levels 0 .. "
            f"{len(volume.levels) - 1})"
        )
    level = int(level)
    memo = volume._memo
    found = memo.get(("bricks", level, brick))
    if found is not None:
        return found
    store = volume.levels[level].data
    finer = sorted(b for lv, b in _known(memo) if lv == level and brick % b == 0)
    if finer:
        ranges = coarsen(memo[("bricks", level, finer[-1])], store.shape, brick)
    elif volume.key:
        name, digest = _cache_entry(volume.key, level, brick, store)
        computed = cached_arrays(
            name,
            digest,
            lambda: _to_arrays(scan_ranges(store, brick, volume.source)),
            _valid(store.shape, brick),
        )
        ranges = _from_arrays(computed)
    else:
        ranges = scan_ranges(store, brick, volume.source)
    memo[("bricks", level, brick)] = ranges
    return ranges


def level_value_range(volume, level: int = 0) -> tuple[float, float]:
    """The finite (min, max) of a level: from any brick ranges already known for it, else
    from :func:`brick_ranges` at :data:`DEFAULT_BRICK` (which the ray caster then reuses)."""
    for lv, b in _known(volume._memo):
        if lv == level:
            return volume._memo[("bricks", lv, b)].value_range
    return brick_ranges(volume, level, DEFAULT_BRICK).value_range


__all__ = [
    "DEFAULT_BRICK",
    "BrickRanges",
    "RangeAccumulator",
    "brick_grid_shape",
    "brick_ranges",
    "coarsen",
    "level_value_range",
    "remember",
    "remember_ranges",
    "scan_ranges",
]
