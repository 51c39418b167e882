"""Per-brick value ranges of a level: numpy's min and max over the same (inclusive) windows,
NaN and infinities as the in-memory reader replaces them, and computed once per key."""

from __future__ import annotations

import itertools
import uuid

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from vomkit.bricks import (
    RangeAccumulator,
    brick_grid_shape,
    brick_ranges,
    coarsen,
    scan_ranges,
)
from vomkit.errors import VomkitError
from vomkit.lazy import ArrayStore, LazyVolume, Level


class CountingStore(ArrayStore):
    """An ArrayStore that counts the voxels it is asked for."""

    def __init__(self, array, chunks=(8, 8, 8)):
        super().__init__(array, chunks)
        object.__setattr__(self, "voxels_read", 0)

    def read(self, box):
        out = super().read(box)
        object.__setattr__(self, "voxels_read", self.voxels_read + out.size)
        return out


def lazy(array, key="", chunks=(8, 8, 8)) -> LazyVolume:
    return LazyVolume((Level(CountingStore(array, chunks), np.eye(4)),), key=key)


def numpy_ranges(a: np.ndarray, brick: int) -> tuple[np.ndarray, np.ndarray]:
    """min and max over voxels [b * brick, (b + 1) * brick] inclusive, brick by brick."""
    grid = brick_grid_shape(a.shape, brick)
    lo, hi = np.empty(grid), np.empty(grid)
    for k, j, i in itertools.product(*map(range, grid)):
        w = a[tuple(slice(b * brick, (b + 1) * brick + 1) for b in (k, j, i))]
        lo[k, j, i], hi[k, j, i] = w.min(), w.max()
    return lo, hi


@pytest.mark.parametrize("shape", [(17, 9, 33), (2, 2, 2), (16, 17, 5), (33, 8, 9)])
@pytest.mark.parametrize("brick", [1, 4, 8])
def test_brick_ranges_equal_numpy_over_the_same_windows(shape, brick):
    a = np.random.default_rng(sum(shape) + brick).integers(-900, 900, shape).astype(np.int16)
    got = brick_ranges(lazy(a, chunks=(3, 4, 8)), 0, brick)
    lo, hi = numpy_ranges(a, brick)
    assert got.lo.dtype == np.float64 and got.lo.shape == lo.shape
    assert_array_equal(got.lo, lo)
    assert_array_equal(got.hi, hi)
    assert got.whole_numbers and got.non_finite == 0
    assert got.value_range == (a.min(), a.max())
    lo2, hi2 = got  # unpacks as (lo, hi)
    assert lo2 is got.lo and hi2 is got.hi


def test_tiles_in_any_order_and_size_give_the_same_ranges():
    a = np.random.default_rng(3).normal(size=(23, 19, 11)).astype(np.float32)
    whole = RangeAccumulator(a.shape, 4)
    whole.add(0, 0, a)
    expected = whole.result()
    tiles = [(z, y) for z in range(0, 23, 5) for y in range(0, 19, 3)]
    np.random.default_rng(4).shuffle(tiles)
    acc = RangeAccumulator(a.shape, 4)
    for z, y in tiles:
        acc.add(z, y, a[z : z + 5, y : y + 3])
    got = acc.result()
    assert_array_equal(got.lo, expected.lo)
    assert_array_equal(got.hi, expected.hi)
    assert not got.whole_numbers


def test_non_finite_voxels_count_as_the_lowest_and_highest_finite_values():
    a = np.random.default_rng(5).uniform(-10, 10, (12, 12, 12))
    a[0, 0, 0], a[11, 11, 11], a[5, 5, 5], a[6, 0, 0] = np.nan, np.inf, -np.inf, np.nan
    got = brick_ranges(lazy(a), 0, 4)
    finite = a[np.isfinite(a)]
    replaced = np.nan_to_num(a, nan=finite.min(), posinf=finite.max(), neginf=finite.min())
    lo, hi = numpy_ranges(replaced, 4)
    assert_array_equal(got.lo, lo)
    assert_array_equal(got.hi, hi)
    assert got.non_finite == 4
    assert got.value_range == (finite.min(), finite.max())


def test_whole_numbers_in_a_float_level():
    a = np.random.default_rng(6).integers(0, 100, (9, 9, 9)).astype(np.float32)
    assert brick_ranges(lazy(a), 0, 4).whole_numbers
    a[4, 4, 4] = 0.5
    assert not brick_ranges(lazy(a), 0, 4).whole_numbers


def test_a_level_without_a_finite_voxel_is_an_error():
    with pytest.raises(VomkitError, match="every voxel is NaN or infinite"):
        brick_ranges(lazy(np.full((4, 4, 4), np.nan)), 0, 2)


def test_the_disk_cache_is_used_the_second_time():
    a = np.random.default_rng(7).integers(0, 4000, (20, 20, 20)).astype(np.uint16)
    key = f"test-{uuid.uuid4()}"
    first = lazy(a, key)
    r1 = brick_ranges(first, 0, 8)
    assert first.levels[0].data.voxels_read == a.size, "one pass, every voxel once"
    assert first.value_range == (a.min(), a.max())
    assert first.levels[0].data.voxels_read == a.size, "the range came from the same pass"
    second = lazy(a, key)  # another process's volume of the same content
    r2 = brick_ranges(second, 0, 8)
    assert second.levels[0].data.voxels_read == 0
    assert_array_equal(r2.lo, r1.lo)
    assert_array_equal(r2.hi, r1.hi)
    assert second.value_range == (a.min(), a.max())
    unkeyed = lazy(a)
    brick_ranges(unkeyed, 0, 8)
    brick_ranges(unkeyed, 0, 8)
    assert unkeyed.levels[0].data.voxels_read == a.size, "no key: kept in memory only"


def test_value_range_then_brick_ranges_read_once():
    a = np.arange(10 * 11 * 12, dtype=np.int32).reshape(10, 11, 12)
    volume = lazy(a)
    assert volume.value_range == (0, a.size - 1)
    brick_ranges(volume, 0, 16)
    assert volume.levels[0].data.voxels_read == a.size


def test_a_multiple_of_a_known_brick_is_derived_without_reading():
    a = np.random.default_rng(8).integers(-50, 50, (30, 17, 26)).astype(np.int16)
    volume = lazy(a)
    brick_ranges(volume, 0, 4)
    read = volume.levels[0].data.voxels_read
    got = brick_ranges(volume, 0, 12)
    assert volume.levels[0].data.voxels_read == read
    lo, hi = numpy_ranges(a, 12)
    assert_array_equal(got.lo, lo)
    assert_array_equal(got.hi, hi)
    assert_array_equal(coarsen(brick_ranges(volume, 0, 4), a.shape, 8).lo, numpy_ranges(a, 8)[0])


def test_a_stream_is_read_in_whole_planes_front_to_back():
    class Stream(CountingStore):
        random_access = False
        boxes: list = []

        def read(self, box):
            type(self).boxes.append(box)
            return super().read(box)

    a = np.zeros((20, 64, 8), dtype=np.uint8)
    scan_ranges(Stream(a, (4, 8, 8)), 4)
    assert all(b[1] == slice(0, 64) for b in Stream.boxes)
    assert [b[0].start for b in Stream.boxes] == [0, 4, 8, 12, 16]


def test_bad_level_or_brick():
    volume = lazy(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(VomkitError, match="level 1 does not exist"):
        brick_ranges(volume, 1, 4)
    with pytest.raises(VomkitError, match="brick must be a whole number"):
        brick_ranges(volume, 0, 0)
