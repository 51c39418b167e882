"""The pyramid: 2x2x2 means and modes, built in one streaming pass, and the pyramid cache
(``ensure_pyramid``) that gives a one-level volume its coarser levels once per content key."""

from __future__ import annotations

import itertools
import os
import uuid

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

pytest.importorskip("zarr")

from vomkit.bricks import brick_ranges  # noqa: E402
from vomkit.cache import cache_dir  # noqa: E402
from vomkit.errors import ParameterError  # noqa: E402
from vomkit.io.downsample import (  # noqa: E402
    PyramidBuilder,
    mean_2x2x2,
    mode_2x2x2,
    pyramid_shapes,
)
from vomkit.io.pyramid import ensure_pyramid  # noqa: E402
from vomkit.lazy import ArrayStore, LazyVolume, Level  # noqa: E402
from vomkit.volume import Structure  # noqa: E402


def blocks(shape):
    return itertools.product(*(range(-(-n // 2)) for n in shape))


def window(a, k, j, i):
    return a[2 * k : 2 * k + 2, 2 * j : 2 * j + 2, 2 * i : 2 * i + 2]


@pytest.mark.parametrize("shape", [(1, 1, 1), (3, 5, 7), (20, 9, 4), (17, 2, 3)])
def test_means_of_2x2x2_blocks_partial_ones_included(shape):
    rng = np.random.default_rng(sum(shape))
    a = rng.integers(0, 60000, shape).astype(np.uint16)
    got = mean_2x2x2(a)
    assert got.dtype == np.uint16
    for k, j, i in blocks(shape):
        assert got[k, j, i] == np.rint(window(a, k, j, i).astype(float).mean())
    f = rng.normal(size=shape).astype(np.float32)
    f.flat[0] = np.nan
    got = mean_2x2x2(f)
    for k, j, i in blocks(shape):
        w = window(f, k, j, i)
        if np.isnan(w).all():
            assert np.isnan(got[k, j, i])
        else:
            assert_allclose(got[k, j, i], np.nanmean(w), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("shape", [(2, 2, 2), (3, 5, 7), (9, 4, 1)])
def test_modes_of_2x2x2_blocks_tie_to_the_larger_id(shape):
    labels = np.random.default_rng(sum(shape)).integers(0, 4, shape).astype(np.uint8)
    got = mode_2x2x2(labels)
    for k, j, i in blocks(shape):
        ids, counts = np.unique(window(labels, k, j, i), return_counts=True)
        assert got[k, j, i] == ids[counts == counts.max()].max()
    tie = np.array([[[1, 1], [1, 1]], [[3, 3], [3, 3]]], dtype=np.int32)
    assert mode_2x2x2(tie)[0, 0, 0] == 3


def test_pyramid_shapes_stop_at_64_voxels_or_at_the_levels_asked():
    assert pyramid_shapes((300, 100, 90)) == [(300, 100, 90), (150, 50, 45), (75, 25, 23),
                                               (38, 13, 12)]  # fmt: skip
    assert pyramid_shapes((64, 64, 64)) == [(64, 64, 64)]
    assert pyramid_shapes((10, 10, 10), 3) == [(10, 10, 10), (5, 5, 5), (3, 3, 3)]
    assert pyramid_shapes((4, 512, 512)) == [(4, 512, 512), (2, 256, 256)], "never < 2 voxels"
    with pytest.raises(ParameterError, match="thinner than 2 voxels"):
        pyramid_shapes((4, 512, 512), 3)


@pytest.mark.parametrize("thickness", [1, 3, 8, 37])
def test_the_streaming_builder_matches_the_whole_array(thickness):
    rng = np.random.default_rng(thickness)
    data = rng.integers(0, 1000, (37, 12, 13)).astype(np.int16)
    labels = rng.integers(0, 3, data.shape).astype(np.uint8)
    shapes = pyramid_shapes(data.shape, 4)
    got: dict = {n: ([], []) for n in range(4)}
    z_next = [0] * 4

    def emit(level, z0, d, lab):
        assert z0 == z_next[level], "each level's planes in order"
        z_next[level] += d.shape[0]
        got[level][0].append(d)
        got[level][1].append(lab)

    builder = PyramidBuilder(shapes, emit)
    for z0 in range(0, 37, thickness):
        builder.push(data[z0 : z0 + thickness], labels[z0 : z0 + thickness])
    builder.finish()
    d, lab = data, labels
    for n in range(1, 4):
        d, lab = mean_2x2x2(d), mode_2x2x2(lab)
        assert_array_equal(np.concatenate(got[n][0]), d)
        assert_array_equal(np.concatenate(got[n][1]), lab)


# --- the pyramid cache ---------------------------------------------------------------------


class CountingStore(ArrayStore):
    def __init__(self, array, chunks=(32, 32, 32), random_access=True):
        super().__init__(array, chunks)
        object.__setattr__(self, "voxels_read", 0)
        object.__setattr__(self, "random_access", random_access)

    def read(self, box):
        out = super().read(box)
        object.__setattr__(self, "voxels_read", self.voxels_read + out.size)
        return out


def volume(key: str, random_access=True, shape=(300, 40, 36)) -> LazyVolume:
    z = np.arange(shape[0])[:, None, None]
    data = ((z + np.arange(shape[1])[:, None] + np.arange(shape[2])) % 700).astype(np.int16)
    labels = (data > 400).astype(np.uint8)
    affine = np.diag([0.5, 0.6, 0.7, 1.0])
    affine[:3, 3] = [1.0, 2.0, 3.0]
    level = Level(CountingStore(data, random_access=random_access), affine,
                  CountingStore(labels, random_access=random_access))  # fmt: skip
    return LazyVolume((level,), structures=(Structure(1, "high"),), key=key, source="s.nii")


def test_ensure_pyramid_builds_once_per_key_and_keeps_level_0(tmp_path):
    key = f"test-{uuid.uuid4()}"
    v = volume(key)
    p = ensure_pyramid(v, progress=False)
    assert [lv.shape for lv in p.levels] == [(300, 40, 36), (150, 20, 18), (75, 10, 9),
                                              (38, 5, 5)]  # fmt: skip
    assert p.levels[0] is v.levels[0], "level 0 reads windows cheaply: not copied"
    assert p.key == key and p.structures == v.structures and p.source == "s.nii"
    data = v.levels[0].data.array
    level1 = p.levels[1].data.read((slice(0, 150), slice(0, 20), slice(0, 18)))
    assert_array_equal(level1, mean_2x2x2(data))
    assert_array_equal(
        p.levels[1].labels.read((slice(0, 150), slice(0, 20), slice(0, 18))),
        mode_2x2x2(v.levels[0].labels.array),
    )
    for n, lv in enumerate(p.levels):
        assert_allclose(np.diag(lv.affine)[:3], np.array([0.5, 0.6, 0.7]) * 2**n)
        assert_allclose(lv.affine[:3, 3], [1, 2, 3] + np.array([0.5, 0.6, 0.7]) * (2**n - 1) / 2)
    assert v.levels[0].data.voxels_read == data.size, "one pass over level 0"
    # the brick ranges of every level came with that pass
    for n, lv in enumerate(p.levels):
        r = brick_ranges(p, n, 16)
        whole = data if n == 0 else lv.data.read(tuple(slice(0, s) for s in lv.shape))
        assert r.value_range == (whole.min(), whole.max())
    assert v.levels[0].data.voxels_read == data.size
    # a second volume of the same content: the cache, no pass, the ranges from disk too
    again = volume(key)
    q = ensure_pyramid(again, progress=False)
    assert len(q.levels) == 4 and again.levels[0].data.voxels_read == 0
    brick_ranges(q, 0, 16)
    brick_ranges(q, 3, 32)  # a multiple of 16: derived or read from the cache, not level 0
    assert again.levels[0].data.voxels_read == 0
    folders = list((cache_dir() / "pyramids").iterdir())
    assert any((f / "pyramid.ome.zarr").is_dir() for f in folders)
    assert not any(p.name.startswith(".") for f in folders for p in f.iterdir()), "no partials"


def test_a_stream_is_copied_as_level_0():
    v = volume(f"test-{uuid.uuid4()}", random_access=False)
    p = ensure_pyramid(v, progress=False)
    assert p.levels[0] is not v.levels[0] and len(p.levels) == 4
    assert_array_equal(p.levels[0].data.read((slice(0, 300), slice(0, 40), slice(0, 36))),
                       v.levels[0].data.array)  # fmt: skip
    assert p.levels[0].data.random_access


def test_small_or_pyramidal_volumes_are_returned_as_they_are():
    small = volume("", shape=(256, 20, 20))
    assert ensure_pyramid(small) is small


def complete_pyramids() -> set:
    root = cache_dir() / "pyramids"
    return (
        {f for f in root.iterdir() if (f / "pyramid.ome.zarr").is_dir()} if root.is_dir() else set()
    )


def partial_builds() -> list:
    root = cache_dir() / "pyramids"
    return [p for f in root.iterdir() for p in f.iterdir() if p.name.startswith(".")]


def test_an_interrupted_build_is_never_used():
    key = f"test-{uuid.uuid4()}"
    v = volume(key)

    class Interrupted(CountingStore):
        def read(self, box):
            if box[0].start >= 128:
                raise KeyboardInterrupt
            return super().read(box)

    data = v.levels[0].data.array
    broken = LazyVolume((Level(Interrupted(data), v.affine),), key=key, source="s.nii")
    before = complete_pyramids()
    with pytest.raises(KeyboardInterrupt):
        ensure_pyramid(broken, progress=False)
    assert complete_pyramids() == before and partial_builds() == []
    p = ensure_pyramid(v, progress=False)  # built again, whole
    assert v.levels[0].data.voxels_read == data.size and len(p.levels) == 4
    assert len(complete_pyramids() - before) == 1


def test_without_a_key_the_pyramid_lives_in_a_temporary_folder():
    before = complete_pyramids()
    p = ensure_pyramid(volume(""), progress=False)
    root = p.levels[1].data.array.store.root
    assert "vomkit-pyramid-" in str(root) and os.path.isdir(root)
    assert complete_pyramids() == before
