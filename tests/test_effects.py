"""Summed-area tables, window statistics and the two effects, against brute force."""

import numpy as np
import pytest

from vomkit.effects import (
    build_vom,
    halos,
    selection_mask,
    summed_area_table,
    vicinity_darkening,
    vicinity_shading,
    window_stats,
    window_sum,
)
from vomkit.effects.reference import brute_halo, brute_vicinity, brute_window_stats
from vomkit.params import HaloParams, VicinityParams

RNG = np.random.default_rng(7)


def random_depth(h=23, w=31, fg=0.6):
    depth = RNG.uniform(0.05, 0.95, (h, w)).astype(np.float32)
    depth[RNG.random((h, w)) > fg] = 1.0
    return depth


def test_sat_is_inclusive_prefix_sum():
    a = RNG.random((9, 13))
    sat = summed_area_table(a)
    for y, x in [(0, 0), (3, 7), (8, 12), (0, 12), (8, 0)]:
        assert sat[y, x] == pytest.approx(a[: y + 1, : x + 1].sum(), abs=1e-12)
    assert sat.dtype == np.float64


@pytest.mark.parametrize("size", [0, 1, 2, 5, 12, 40])
def test_window_stats_match_brute_force_including_borders(size):
    depth = random_depth()
    mask = selection_mask(depth)
    d = np.where(mask, 1.0 - depth.astype(np.float64), 0.0)
    vom = build_vom(depth, mask)
    sum_d, count, res = brute_window_stats(d, mask.astype(float), size)
    if size == 0:
        np.testing.assert_allclose(window_sum(vom.sat_d, 0), d, atol=1e-12)
        return
    st = window_stats(vom, size)
    np.testing.assert_allclose(st.sum_d, sum_d, atol=1e-9)
    np.testing.assert_array_equal(st.count, count)
    np.testing.assert_array_equal(st.resolution, res)
    # A corner pixel's window is clipped to (s+1)^2 pixels (or the whole image).
    assert st.resolution[0, 0] == min(size + 1, 23) * min(size + 1, 31)


def test_sat_precision_on_a_large_image():
    depth = np.full((2048, 2048), 0.3, dtype=np.float32)
    vom = build_vom(depth, depth < 1)
    st = window_stats(vom, 3)
    # Far from the origin the 4-lookup difference of big sums must stay exact.
    want = 49 * (1.0 - np.float64(np.float32(0.3)))
    np.testing.assert_allclose(st.sum_d[-14:-4, -14:-4], want, rtol=1e-12)


@pytest.mark.parametrize("power", [1.0, 2.0])
def test_vicinity_matches_brute_force(power):
    depth = random_depth()
    mask = selection_mask(depth)
    rc = RNG.random(depth.shape + (3,))
    p = VicinityParams(size_px=3, factor=2.5, power=power, color=(1.0, 0.5, 0.2))
    got = vicinity_shading(rc, depth, mask, build_vom(depth, mask), p)
    want = brute_vicinity(rc, depth.astype(np.float64), mask, 3, 2.5, power, p.color)
    np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("mode", ["additive", "blend"])
def test_halo_matches_brute_force(mode):
    depth = random_depth(fg=0.3)
    mask = selection_mask(depth)
    rc = RNG.random(depth.shape + (3,))
    p = HaloParams(size_px=4, weight=1.7, color=(0.2, 0.9, 0.1), mode=mode)
    got = halos(rc, mask, build_vom(depth, mask), p)
    want = brute_halo(rc, depth.astype(np.float64), mask, 4, 1.7, p.color, mode)
    np.testing.assert_allclose(got, want, atol=1e-9)


def square_scene(plane_z=0.8, square_z=0.2, n=64, half=10):
    """A near square (z = square_z) over a far plane (plane_z; 1.0 = no plane)."""
    depth = np.full((n, n), plane_z, dtype=np.float32)
    c = n // 2
    depth[c - half : c + half, c - half : c + half] = square_z
    return depth


def test_vicinity_darkens_only_the_far_side_next_to_the_edge():
    depth = square_scene()
    mask = selection_mask(depth)
    s = 5
    dark = vicinity_darkening(depth, mask, build_vom(depth, mask), VicinityParams(size_px=s))
    square = depth < 0.5
    assert dark[square].max() == 0.0  # the near square is never darkened
    # far-plane pixels right next to the edge are darkened ...
    assert dark[32, 32 + 10] > 0 and dark[32, 32 - 11] > 0
    # ... decreasing with distance, and not at all beyond the window.
    row = dark[32, 42:60]
    assert np.all(np.diff(row[: s + 1]) <= 1e-12) and row[0] > row[s - 1] > 0
    assert np.all(row[s:] == 0)
    assert dark[5, 5] == 0.0


def test_halo_only_outside_decays_and_vanishes_beyond_window():
    depth = square_scene(plane_z=1.0)  # square on empty background
    mask = selection_mask(depth)
    s = 6
    rc = np.ones(depth.shape + (3,))
    img = halos(rc, mask, build_vom(depth, mask), HaloParams(size_px=s, weight=1.0))
    darkness = 1.0 - img[..., 0]
    assert np.all(darkness[mask] == 0)  # nothing inside the object
    row = darkness[32, 42:]  # moving right from the square's edge
    assert row[0] > 0 and np.all(np.diff(row[: s + 1]) < 0)  # decays with distance
    assert np.all(row[s:] == 0)  # vanishes beyond the window
    assert darkness[0, 0] == 0.0  # empty window: no effect


def test_additive_black_halo_is_invisible_but_blend_shows():
    depth = square_scene(plane_z=1.0)
    mask = selection_mask(depth)
    vom = build_vom(depth, mask)
    rc = np.full(depth.shape + (3,), 0.5)
    add = halos(rc, mask, vom, HaloParams(mode="additive", color=(0, 0, 0)))
    blend = halos(rc, mask, vom, HaloParams(mode="blend", color=(0, 0, 0)))
    assert np.array_equal(add, rc)
    assert blend.min() < 0.5


def two_squares():
    depth = np.ones((40, 80), dtype=np.float32)
    ids = np.zeros((40, 80), dtype=np.int32)
    depth[15:25, 10:20], ids[15:25, 10:20] = 0.3, 1
    depth[15:25, 60:70], ids[15:25, 60:70] = 0.3, 2
    return depth, ids


def test_structure_selection_limits_effects():
    depth, ids = two_squares()
    mask = selection_mask(depth, ids, (1,))
    assert mask[20, 15] and not mask[20, 65]
    rc = np.ones(depth.shape + (3,))
    img = halos(rc, mask, build_vom(depth, mask), HaloParams(size_px=5))
    assert img[20, 22, 0] < 1.0  # halo next to structure 1
    assert img[20, 72, 0] == 1.0  # none next to structure 2
    dark = vicinity_darkening(depth, mask, build_vom(depth, mask), VicinityParams(structures=(1,)))
    assert dark[:, 40:].max() == 0.0


def test_per_structure_halo_colors():
    from vomkit.effects import halo_colors as _halo_colors

    depth, ids = two_squares()
    mask = selection_mask(depth, ids)
    p = HaloParams(size_px=5, weight=3.0, structure_colors={1: (1, 0, 0), 2: (0, 0, 1)})
    vom = build_vom(depth, mask, _halo_colors(ids, p))
    img = halos(np.ones(depth.shape + (3,)), mask, vom, p)
    left, right = img[20, 22], img[20, 72]
    assert left[0] == pytest.approx(1.0) and left[2] < 0.9  # reddish
    assert right[2] == pytest.approx(1.0) and right[0] < 0.9  # bluish


SHADE_CASES = {
    "defaults": (VicinityParams(), HaloParams()),
    "selected": (
        VicinityParams(structures=(1, 3), power=2.0, color=(1.0, 0.5, 0.0), size_px=3),
        HaloParams(structures=(2,), mode="additive", color=(0.0, 0.0, 1.0), size_px=7),
    ),
    "colors": (
        VicinityParams(enabled=False),
        HaloParams(structure_colors={1: (1.0, 0.0, 0.0), 3: (0.0, 1.0, 0.0)}, weight=5.0),
    ),
    "huge-window": (VicinityParams(size_px=200), HaloParams(enabled=False)),
    "both-off": (VicinityParams(enabled=False), HaloParams(enabled=False)),
}


@pytest.mark.parametrize("case", SHADE_CASES)
def test_numba_shading_matches_numpy_reference(case):
    from vomkit.raycaster import RayBuffers
    from vomkit.render import apply_effects

    h, w = 37, 53
    depth = random_depth(h, w, fg=0.5)
    ids = RNG.integers(0, 4, (h, w)).astype(np.int32)
    ids[depth == 1.0] = 0
    alpha = np.where(depth < 1, 1.0, RNG.uniform(0, 0.5, (h, w)))
    color = np.concatenate([RNG.random((h, w, 3)) * alpha[..., None], alpha[..., None]], -1)
    buffers = RayBuffers(color=color.astype(np.float32), depth=depth, ids=ids)
    vicinity, halo = SHADE_CASES[case]
    bg = (0.2, 0.3, 0.9)
    got = apply_effects(buffers, vicinity, halo, bg, backend="cpu")
    want = apply_effects(buffers, vicinity, halo, bg, backend="reference")
    assert got.dtype == np.float32 and got.shape == (h, w, 3)
    np.testing.assert_allclose(got, want, atol=1e-6)
    plain = np.clip(color[..., :3] + (1 - color[..., 3:]) * np.asarray(bg), 0, 1)
    changed = np.abs(got - plain).max()
    assert (changed < 1e-6) == (case == "both-off")  # float32 rounding only


def _buffers(h, w, fg=0.5, seed=3):
    from vomkit.raycaster import RayBuffers

    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.05, 0.95, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) > fg] = 1.0
    ids = rng.integers(0, 4, (h, w)).astype(np.int32)
    ids[depth == 1.0] = 0
    alpha = np.where(depth < 1, 1.0, rng.uniform(0, 0.5, (h, w)))
    color = np.concatenate([rng.random((h, w, 3)) * alpha[..., None], alpha[..., None]], -1)
    return RayBuffers(color=color.astype(np.float32), depth=depth, ids=ids)


def test_packed_table_stays_exact_where_its_totals_wrap(monkeypatch):
    """800^2 of foreground at the largest windows, in one band: the packed int64 table's totals
    pass 2^63, so only modular differences keep the window sums right."""
    from vomkit.effects import numba_backend
    from vomkit.render import apply_effects

    monkeypatch.setattr(numba_backend, "band_count", lambda h, s: 1)
    buffers = _buffers(800, 800, fg=0.97)
    assert int((buffers.depth < 1).sum()) << numba_backend.COUNT_SHIFT > 2**63
    vicinity, halo = VicinityParams(size_px=256), HaloParams(size_px=256, weight=8.0)
    got = apply_effects(buffers, vicinity, halo, (1, 1, 1), backend="cpu")
    want = apply_effects(buffers, vicinity, halo, (1, 1, 1), backend="reference")
    np.testing.assert_allclose(got, want, atol=1e-6)
    assert (
        np.abs(got - np.clip(buffers.color[..., :3] + 1 - buffers.color[..., 3:], 0, 1)).max()
        > 0.05
    )


@pytest.mark.parametrize("shape", [(37, 53), (1, 40), (40, 2), (200, 7)])
@pytest.mark.parametrize("case", ["defaults", "selected", "colors"])
def test_bands_of_rows_give_the_image_of_one_band(monkeypatch, shape, case):
    """Each thread's band starts its own tables; the image must not depend on the bands."""
    from vomkit.effects import numba_backend
    from vomkit.render import apply_effects

    buffers = _buffers(*shape)
    vicinity, halo = SHADE_CASES[case]
    images = {}
    for n in (1, 2, 5):
        monkeypatch.setattr(numba_backend, "band_count", lambda h, s, n=n: max(1, min(n, h)))
        images[n] = apply_effects(buffers, vicinity, halo, (0.2, 0.3, 0.9), backend="cpu")
    want = apply_effects(buffers, vicinity, halo, (0.2, 0.3, 0.9), backend="reference")
    np.testing.assert_allclose(images[1], want, atol=1e-6)
    for n in (2, 5):  # integer tables, the colors' too: bit for bit
        np.testing.assert_array_equal(images[n], images[1])


WIDE_ID_CASES = {
    # Ids past 63 take the bitset's later words; negative ids are never selected, and
    # take the halo color.
    "selected-wide": (
        VicinityParams(structures=(3, 64, 200), size_px=4),
        HaloParams(structures=(63, 130), size_px=6, mode="additive"),
    ),
    "colors-wide": (
        VicinityParams(structures=(200,)),
        HaloParams(
            structure_colors={3: (1.0, 0.0, 0.0), 64: (0.0, 1.0, 0.0), 200: (0.0, 0.0, 1.0)},
            structures=(3, 64, 130, 200),
            weight=5.0,
        ),
    ),
    "colors-all": (
        VicinityParams(enabled=False),
        HaloParams(structure_colors={i: (i / 300, 1 - i / 300, 0.5) for i in (1, 3, 63, 64, 130)}),
    ),
}


@pytest.mark.parametrize("case", WIDE_ID_CASES)
def test_numba_matches_numpy_with_large_and_negative_ids(case):
    """The numba path reads selections as bitsets and colors by structure; label ids of any
    size, and bad negative ones, must select and color as the numpy reference does."""
    from vomkit.render import apply_effects

    buffers = _buffers(41, 57, fg=0.7, seed=11)
    rng = np.random.default_rng(5)
    ids = rng.choice(np.array([-7, 1, 3, 63, 64, 130, 200, 5000], dtype=np.int32), (41, 57))
    buffers = type(buffers)(color=buffers.color, depth=buffers.depth, ids=ids)
    vicinity, halo = WIDE_ID_CASES[case]
    got = apply_effects(buffers, vicinity, halo, (0.2, 0.3, 0.9), backend="cpu")
    want = apply_effects(buffers, vicinity, halo, (0.2, 0.3, 0.9), backend="reference")
    np.testing.assert_allclose(got, want, atol=1e-6)
    plain = apply_effects(
        buffers, VicinityParams(enabled=False), HaloParams(enabled=False), (0.2, 0.3, 0.9)
    )
    assert np.abs(got - plain).max() > 0.05  # the effects did reach the image


def test_the_vom_runs_on_the_calling_thread_after_the_workers_idle(monkeypatch):
    """Waking numba's idle workers costs more than they save on an isolated frame: one band
    then, and the threads' bands once a kernel has just run (a ray cast, a previous VOM)."""
    import numba

    from vomkit import pool
    from vomkit.effects import numba_backend

    monkeypatch.setattr(pool, "_last_busy", float("-inf"))
    assert not pool.recently_busy()
    assert numba_backend.band_count(512, 12) == 1
    monkeypatch.setattr(pool, "IDLE_S", 5.0)  # "just now", even on a loaded machine
    pool.mark_busy()
    assert pool.recently_busy() and not pool.recently_busy(idle_s=0.0)
    assert numba_backend.band_count(512, 12) == max(1, min(numba.get_num_threads(), 512 // 25))


def test_a_ray_cast_marks_the_workers_busy(monkeypatch):
    import vomkit
    from vomkit import pool

    vol = vomkit.sample(24)
    monkeypatch.setattr(pool, "_last_busy", float("-inf"))
    vomkit.raycast(vol, vomkit.preset("ct-bone"), vomkit.Camera(), (8, 8))
    assert pool.recently_busy(idle_s=5.0)
