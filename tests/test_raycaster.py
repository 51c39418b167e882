"""The ray caster: numba against the numpy reference, and analytic geometry."""

import numpy as np
import pytest
from _helpers import BLOB_TF, STEP_TF, as_read, blob_volume, sphere_volume

from vomkit import raycast
from vomkit.camera import Camera, generate_rays, view_frame
from vomkit.params import LightingParams, RaycastParams
from vomkit.transfer import TransferFunction
from vomkit.volume import Volume, volume_from_array


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("shaded", [True, False])
def test_numba_matches_reference(projection, shaded):
    vol = blob_volume()
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3, projection=projection)
    kw = dict(
        raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
        lighting=LightingParams(enabled=shaded, light_azimuth=15),
    )
    got = raycast(vol, BLOB_TF, cam, (40, 32), **kw)
    # float voxels reach the kernel in 16-bit levels (raycast.voxels): the reference reads
    # those values (the quantisation's own bound: test_float_levels_...)
    want = raycast(as_read(vol), BLOB_TF, cam, (40, 32), backend="reference", **kw)
    assert got.color.shape == (32, 40, 4) and got.depth.dtype == np.float32
    assert got.ids.dtype == np.int32
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    np.testing.assert_allclose(got.depth, want.depth, atol=2e-5)
    assert np.mean(got.ids != want.ids) < 0.005
    fg = got.depth < 1
    assert 0.05 < fg.mean() < 0.95  # the scene has both foreground and background
    assert set(np.unique(got.ids)) <= {0, 1, 2} and np.mean(got.ids[fg] > 0) > 0.8


def analytic_sphere_depth(vol, center, radius, cam, w, h):
    frame = view_frame(cam, vol.bounds_world())
    o, d = generate_rays(frame, w, h)
    oc = o - center
    b = np.einsum("ijk,ijk->ij", oc, d)
    disc = b**2 - (np.einsum("ijk,ijk->ij", oc, oc) - radius**2)
    t = -b - np.sqrt(np.maximum(disc, 0))
    proj = vol.bounds_world() @ frame.forward
    z = ((o + t[..., None] * d) @ frame.forward - proj.min()) / (proj.max() - proj.min())
    return np.where(disc > 0, z, 1.0), disc, proj.max() - proj.min()


@pytest.mark.parametrize("spacing", [(1.0, 1.0, 1.0), (1.0, 1.0, 2.0), (0.8, 1.6, 1.2)])
def test_orthographic_sphere_depth_is_the_cap(spacing):
    vol, center, radius = sphere_volume(spacing=spacing)
    cam = Camera(projection="orthographic", azimuth=25, elevation=-15)
    w = h = 64
    buf = raycast(vol, STEP_TF, cam, (w, h), lighting=LightingParams(enabled=False))
    want, disc, extent = analytic_sphere_depth(vol, center, radius, cam, w, h)
    # Well inside the silhouette the depth is the cap within one voxel (of the largest axis).
    inner = disc > (0.2 * radius) ** 2 * 4
    tol = max(spacing) / extent
    assert np.abs(buf.depth[inner] - want[inner]).max() < tol
    assert np.all(buf.depth[disc < -4.0] == 1.0)  # clear background is exactly 1
    # ids: the label under the surface (id_search looks just behind the depth sample) ...
    solid = np.mean(buf.ids[inner] == 3)
    assert solid > 0.97 and np.all(buf.ids[buf.depth == 1] == 0)
    # ... while the strict definition of docs/method.md (id_search = 0) misses often at a mask's
    # own edge.
    exact = raycast(vol, STEP_TF, cam, (w, h), raycast_params=RaycastParams(id_search=0.0),
                    lighting=LightingParams(enabled=False))  # fmt: skip
    np.testing.assert_array_equal(exact.depth, buf.depth)
    assert np.mean(exact.ids[inner] == 3) < solid - 0.1


def test_anisotropic_sphere_stays_round():
    vol, center, radius = sphere_volume(spacing=(1.0, 1.0, 2.0))
    assert vol.shape == (17, 32, 32)  # half as many slices as rows
    buf = raycast(
        vol, STEP_TF, Camera(projection="orthographic"), (96, 96),
        lighting=LightingParams(enabled=False),
    )  # fmt: skip
    fg = buf.depth < 1
    rows = np.flatnonzero(fg.any(axis=1))
    cols = np.flatnonzero(fg.any(axis=0))
    height, width = np.ptp(rows) + 1, np.ptp(cols) + 1
    assert abs(height - width) <= 1
    frame = view_frame(Camera(projection="orthographic"), vol.bounds_world())
    expected = 2 * radius / (2 * frame.half_height) * 96
    assert abs(width - expected) <= 2


def test_opacity_threshold_moves_depth_back():
    vol = blob_volume()
    cam = Camera(zoom=1.2)
    lo = raycast(vol, BLOB_TF, cam, (32, 32), raycast_params=RaycastParams(opacity_threshold=0.3))
    hi = raycast(vol, BLOB_TF, cam, (32, 32), raycast_params=RaycastParams(opacity_threshold=0.8))
    both = (lo.depth < 1) & (hi.depth < 1)
    assert both.any()
    assert np.all(hi.depth[both] >= lo.depth[both])
    assert (hi.depth < 1).sum() < (lo.depth < 1).sum()


def test_transparent_transfer_function_gives_background():
    vol = blob_volume()
    clear = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.0)])
    buf = raycast(vol, clear, Camera(), (16, 16))
    assert np.all(buf.depth == 1.0) and np.all(buf.ids == 0) and np.all(buf.color == 0)


def test_integer_volume_renders_like_its_float_copy():
    vol = blob_volume()
    as_int = Volume(data=np.rint(vol.data).astype(np.int16), affine=vol.affine)
    as_float = Volume(data=np.rint(vol.data).astype(np.float32), affine=vol.affine)
    a = raycast(as_int, BLOB_TF, Camera(), (24, 24))
    b = raycast(as_float, BLOB_TF, Camera(), (24, 24))
    # Float data get more table entries per unit (opacity correction is non-linear between
    # them), so colors agree to 1e-4 rather than exactly.
    np.testing.assert_allclose(a.color, b.color, atol=1e-4)
    np.testing.assert_allclose(a.depth, b.depth, atol=1e-6)


def test_sample_distance_corrects_opacity():
    # A uniform semi-transparent slab looks the same at any sampling rate.
    data = np.full((20, 20, 20), 10.0, dtype=np.float32)
    vol = volume_from_array(data)
    tf = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.05)])
    cam = Camera(projection="orthographic", zoom=3)
    a = raycast(vol, tf, cam, (8, 8), raycast_params=RaycastParams(sample_distance=1 / 3))
    b = raycast(vol, tf, cam, (8, 8), raycast_params=RaycastParams(sample_distance=1.0))
    np.testing.assert_allclose(a.color[..., 3], b.color[..., 3], atol=0.02)
    assert 0.5 < a.color[4, 4, 3] < 0.7  # 1 - 0.95^19 = 0.62


@pytest.mark.parametrize("shaded", [True, False])
def test_empty_space_skipping_gives_the_same_image(shaded):
    import vomkit

    vol = vomkit.sample(64)
    tf = vomkit.preset("ct-bone")
    cam = Camera(azimuth=40, elevation=25)
    sh = LightingParams(enabled=shaded)
    skip = raycast(
        vol, tf, cam, (48, 48), raycast_params=RaycastParams(skip_empty=True), lighting=sh
    )
    full = raycast(
        vol, tf, cam, (48, 48), raycast_params=RaycastParams(skip_empty=False), lighting=sh
    )
    np.testing.assert_allclose(skip.color, full.color, atol=1e-6)
    np.testing.assert_allclose(skip.depth, full.depth, atol=1e-6)
    assert np.mean(skip.ids != full.ids) < 0.002


def test_block_classification_follows_the_transfer_function():
    from vomkit.raycaster.skipping import BLOCK, block_ranges, classify_blocks

    data = np.zeros((2 * BLOCK + 1, 2 * BLOCK + 1, 2 * BLOCK + 1), dtype=np.int16)
    data[BLOCK + 3, 2, 2] = 500  # one bright voxel in block (1, 0, 0)
    lo, hi = block_ranges(data)
    assert lo.shape == (2, 2, 2) and hi[1, 0, 0] == 500 and hi[0, 1, 1] == 0
    tf = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(100, 0.0), (400, 1.0)])
    occ = classify_blocks(lo, hi, tf.lookup_table(0, 500, 0.5))
    assert occ[1, 0, 0] == 1 and occ.sum() == 1
    clear = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.0)])
    assert classify_blocks(lo, hi, clear.lookup_table(0, 500, 0.5)).sum() == 0
    everything = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.2)])
    assert classify_blocks(lo, hi, everything.lookup_table(0, 500, 0.5)).all()


@pytest.mark.parametrize("shape", [(17, 9, 20), (8, 8, 8), (1, 30, 5), (24, 16, 9)])
def test_full_blocks_are_the_blocks_with_no_empty_cell(shape):
    from vomkit.raycaster.numba_backend import skip_grids
    from vomkit.raycaster.skipping import BLOCK, full_blocks

    rng = np.random.default_rng(sum(shape))
    cells = (rng.random(shape) < 0.995).astype(np.uint8)  # an 8^3 block is full 8% of the time
    cells[:BLOCK, :BLOCK, :BLOCK] = 1  # and the first always
    got = full_blocks(cells)
    want = np.zeros(tuple(-(-n // BLOCK) for n in shape), np.uint8)
    for b in np.ndindex(want.shape):  # cells past the grid's last ones count as occupied
        want[b] = cells[tuple(slice(i * BLOCK, (i + 1) * BLOCK) for i in b)].all()
    assert got.dtype == np.uint8 and np.array_equal(got, want)
    assert want[0, 0, 0] == 1 and (want.size < 10 or want.min() == 0)  # both kinds
    # the kernel's block grid: 2 where an occupied block is full, 1 where it is not
    occupancy = (rng.random(want.shape) < 0.7).astype(np.uint8)
    occupancy[0, 0, 0] = 1
    skip, (blocks, _, _, _) = skip_grids(occupancy, cells)
    assert skip == 2 and set(np.unique(blocks)) <= {0, 1, 2} and blocks[0, 0, 0] == 2
    assert np.array_equal(blocks == 2, (occupancy == 1) & (want == 1))
    assert np.array_equal(blocks == 0, occupancy == 0)
    # a volume one voxel thick has no cells along that axis, and one block (block_grid_shape)
    assert full_blocks(np.zeros((0, 9, 17), np.uint8)).shape == (1, 2, 3)


def test_skipping_meets_both_full_and_partly_empty_blocks():
    """The scene of the skipping test above holds occupied blocks of both kinds, so both of
    the kernel's paths through an occupied block (with and without the cell test) are
    compared with the cast that samples every step."""
    import vomkit
    from vomkit.raycaster import _cells, block_occupancy, lookup_table

    vol = vomkit.sample(64)
    lut = lookup_table(vol, vomkit.preset("ct-bone"), RaycastParams())
    occupied = block_occupancy(vol, lut) != 0
    full = _cells(vol, lut)[2] != 0
    assert (occupied & full).any() and (occupied & ~full).any()


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_numba_ray_setup_matches_numpy(projection):
    from vomkit.raycaster.setup import setup_rays

    vol = blob_volume()
    cam = Camera(azimuth=90 if projection == "orthographic" else 33, elevation=20,
                 projection=projection)  # fmt: skip
    p, sh = RaycastParams(), LightingParams()
    a = setup_rays(vol, cam, 40, 30, p, sh, fast=False)
    b = setup_rays(vol, cam, 40, 30, p, sh, fast=True)
    hit_a, hit_b = a.t_enter <= a.t_exit, b.t_enter <= b.t_exit
    assert hit_a.any() and not hit_a.all()
    np.testing.assert_array_equal(hit_a, hit_b)
    for name in ("origin", "direction", "view_dir", "z0", "dz"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-9)
    np.testing.assert_allclose(a.t_enter[hit_a], b.t_enter[hit_a], atol=1e-9)
    np.testing.assert_allclose(a.t_exit[hit_a], b.t_exit[hit_a], atol=1e-9)


def test_float_volume_with_a_whole_number_range_keeps_its_transfer_function():
    # A [0, 1] float volume once got a 2-entry table, flattening any transfer function.
    tf = TransferFunction(
        color_points=[(0, 1, 0, 0), (0.5, 0, 1, 0), (1, 0, 0, 1)],
        opacity_points=[(0, 0), (0.6, 0), (0.7, 1), (1, 1)],
    )
    lut = tf.lookup_table(0.0, 1.0, 0.5)
    assert lut.table.shape[0] == 4096
    u = int(0.5 * lut.inv_step)
    np.testing.assert_allclose(lut.table[u, :3], (0, 1, 0), atol=1e-3)  # green in the middle
    assert lut.table[u, 3] == 0 and lut.table[-1, 3] == 1
    exact = tf.lookup_table(0, 255, 0.5, integers=True)
    assert exact.table.shape[0] == 256


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_tile_order_covers_every_tile_once_in_interleaved_rows(threads):
    from vomkit.raycaster.numba_backend import tile_order

    order = tile_order(45, 70, 8, threads)  # 6 x 9 tiles, partial ones at the edges
    assert sorted(order.tolist()) == list(range(54))
    rows = order // 9
    chunks = np.array_split(rows, threads) if threads > 1 else [rows]
    first = [c[0] for c in chunks if c.size]
    assert first == list(range(threads))[: len(first)]  # thread t starts on tile row t
    assert (np.diff(order[rows == rows[0]]) == 1).all()  # a row goes left to right


def test_image_does_not_depend_on_the_tile_order_or_thread_count():
    import numba

    from vomkit.raycaster import numba_backend

    vol = volume_from_array(np.pad(np.full((10, 12, 14), 800, np.int16), 4))
    tf = TransferFunction(color_points=[(0, 1, 1, 1), (1000, 1, 0.5, 0.2)],
                          opacity_points=[(0, 0), (300, 0), (700, 0.6), (1000, 0.9)])  # fmt: skip
    cam = Camera(azimuth=30, elevation=20)
    base = raycast(vol, tf, cam, (37, 29))
    n = numba.get_num_threads()
    try:
        for threads in {1, n}:
            numba.set_num_threads(threads)
            again = raycast(vol, tf, cam, (37, 29))
            np.testing.assert_array_equal(again.color, base.color)
            np.testing.assert_array_equal(again.depth, base.depth)
    finally:
        numba.set_num_threads(n)
    assert numba_backend.tile_order(37, 29, 8, 1).tolist() == list(range(20))


def test_fixed_point_samples_stay_in_the_volume_and_on_the_float_line():
    from vomkit.raycaster.numba_backend import FIXED_BITS, _fixed_line

    rng = np.random.default_rng(5)
    n = 40  # voxels along the axis: positions must lie in [0, n - 1)
    lim = ((n - 1) << FIXED_BITS) - 1
    one = float(1 << FIXED_BITS)
    for _ in range(2000):
        steps = int(rng.integers(1, 300))
        p0, p1 = rng.uniform(0, n - 1, 2)
        # end points as a slab test leaves them: on a face, or past it by a rounding error
        p0 = rng.choice([p0, 0.0, n - 1.0, -1e-12, n - 1 + 1e-12])
        p1 = rng.choice([p1, 0.0, n - 1.0, -1e-12, n - 1 + 1e-12])
        dp = (p1 - p0) / max(steps - 1, 1)
        start, step = _fixed_line(p0, dp, steps, lim)
        s = np.arange(steps)
        fixed = start + s * step
        assert fixed.min() >= 0 and fixed.max() <= lim
        want = np.clip(p0 + s * dp, 0, n - 1)
        assert np.abs(fixed / one - want).max() < 1e-6


@pytest.mark.parametrize("azimuth", [0, 90, 180])
def test_rays_along_the_faces_of_the_volume_match_the_reference(azimuth):
    # An axis-aligned orthographic view: the outer rays run along the faces of the box,
    # where the fixed-point positions must stay inside without a per-sample clamp.
    data = np.zeros((9, 11, 13), np.float32)
    data[:, :, -1] = 100  # the far x face
    data[:, 0, :] = 60  # the y = 0 face
    data[-1] = 80  # the last z slice
    vol = volume_from_array(data)
    cam = Camera(azimuth=azimuth, elevation=0, projection="orthographic")
    kw = dict(raycast_params=RaycastParams(sample_distance=0.5))
    got = raycast(vol, BLOB_TF, cam, (31, 27), **kw)
    want = raycast(vol, BLOB_TF, cam, (31, 27), backend="reference", **kw)
    assert got.color[..., 3].max() > 0.5  # the faces are seen
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    np.testing.assert_allclose(got.depth, want.depth, atol=2e-5)


def _typed_scan(dtype):
    """The blob scan as ``dtype``: int16 as HU with negative values (air at -1000), float32
    as an MR-like float range, uint8 and uint16 as unsigned integers; its transfer function
    follows the values."""
    blob = blob_volume()
    v = blob.data.astype(np.float64)  # 0 .. ~200
    if dtype == "int16":
        data, scale, shift = np.rint(v * 8 - 1000), 8.0, -1000.0
    elif dtype == "uint16":
        data, scale, shift = np.rint(v * 100 + 1000), 100.0, 1000.0
    elif dtype == "uint8":
        data, scale, shift = np.rint(v), 1.0, 0.0
    elif dtype == "int8":
        data, scale, shift = np.rint(v * 0.6 - 60), 0.6, -60.0
    elif dtype == "int32":  # wider than 16 bits: read as float32
        data, scale, shift = np.rint(v * 1000 - 50000), 1000.0, -50000.0
    else:  # float32, float64
        data, scale, shift = v * 3.7 + 0.25, 3.7, 0.25
    tf = TransferFunction(
        color_points=[(p * scale + shift, *c) for p, *c in BLOB_TF.color_points],
        opacity_points=[(p * scale + shift, a) for p, a in BLOB_TF.opacity_points],
    )
    vol = Volume(data=data.astype(dtype), affine=blob.affine, labels=blob.labels)
    return vol, tf


VOXEL_TYPES = ("uint8", "int16", "uint16", "float32")


@pytest.mark.parametrize("dtype", [*VOXEL_TYPES, "int8", "int32", "float64"])
@pytest.mark.parametrize("shaded", [True, False], ids=["shaded", "flat"])
def test_every_voxel_type_matches_the_reference(dtype, shaded):
    # Each type reaches the kernel as int16 (raycast.voxels), with the table's ends moved
    # instead: integers exactly, so the picture is the numpy reference's on the raw data;
    # floats (and int32 beyond 16 bits) in 16-bit levels, the reference then reading those.
    vol, tf = _typed_scan(dtype)
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3)
    kw = dict(raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
              lighting=LightingParams(enabled=shaded), normals=True)  # fmt: skip
    got = raycast(vol, tf, cam, (40, 32), **kw)
    exact = np.issubdtype(vol.data.dtype, np.integer) and dtype != "int32"
    want = raycast(vol if exact else as_read(vol), tf, cam, (40, 32), backend="reference", **kw)
    fg = got.depth < 1
    assert 0.05 < fg.mean() < 0.95 and np.mean(got.ids[fg] > 0) > 0.8
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    np.testing.assert_allclose(got.depth, want.depth, atol=2e-5)
    np.testing.assert_allclose(got.normal, want.normal, atol=2e-5)
    assert np.mean(got.ids != want.ids) < 0.005


@pytest.mark.parametrize("dtype", ["float32", "float64", "int32"])
@pytest.mark.parametrize("shaded", ["voxels", "samples", False], ids=["voxels", "samples", "flat"])
def test_float_levels_stay_within_a_fraction_of_an_output_level(dtype, shaded):
    # The 16-bit levels of float voxels: every value within half a level, and the picture
    # within 1/8 of an 8-bit output level (1/255) of the reference on the raw values; with
    # Phong at the voxels within 1/4: where a level moves a voxel's gradient across the
    # boundary between two normal codes, its code is the neighbouring one (0.9 degrees on).
    from vomkit.raycaster.voxels import kernel_voxels

    vol, tf = _typed_scan(dtype)
    vox = kernel_voxels(vol)[0]
    assert not vox.exact and vox.data.dtype == np.int16
    lo, hi = vol.value_range
    assert vox.step == pytest.approx((hi - lo) / 65535)
    err = np.abs(vox.values(vox.data.astype(np.float64)) - vol.data)
    assert err.max() <= 0.5001 * vox.step
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3)
    kw = dict(raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
              lighting=LightingParams(enabled=bool(shaded), shade_at=shaded or "voxels"),
              normals=True)  # fmt: skip
    got = raycast(vol, tf, cam, (40, 32), **kw)
    raw = raycast(vol, tf, cam, (40, 32), backend="reference", **kw)
    assert np.abs(got.color - raw.color).max() < 1 / 255 / (4 if shaded == "voxels" else 8)
    assert np.abs(got.depth - raw.depth).max() < 1e-3


def test_scans_reach_the_kernels_as_views_or_once_converted():
    from vomkit.raycaster.voxels import kernel_voxels, to_kernel_voxels

    data = np.array([[[-1000, -1], [0, 3071]]] * 2, dtype=np.int16)
    vox = to_kernel_voxels(data)
    assert np.shares_memory(vox.data, data) and not vox.data.flags.writeable
    assert (vox.base, vox.step, vox.exact) == (0.0, 1.0, True)
    ct12 = np.array([[[0, 4095]]] * 2, dtype=np.uint16)  # 12-bit CT in uint16: the same bits
    vox = to_kernel_voxels(ct12)
    assert np.shares_memory(vox.data, ct12) and vox.data.dtype == np.int16
    full = np.array([[[0, 40000, 65535]]], dtype=np.uint16)
    for values, dtype in (([0, 40000, 65535], np.uint16), ([-128, 0, 127], np.int8),
                          ([0, 200, 255], np.uint8), ([70000, 70005, 135535], np.int64),
                          ([-3.0, 7.0, 600.0], np.float32)):  # fmt: skip
        arr = np.array([[values]], dtype=dtype)
        vox = to_kernel_voxels(arr)
        assert vox.data.dtype == np.int16 and vox.exact, dtype
        assert (vox.values(vox.data.astype(np.float64)) == arr).all(), dtype
    assert not np.shares_memory(to_kernel_voxels(full).data, full)
    beyond_16_bits = np.zeros((2, 2, 2), np.int32) + 2**20 * np.arange(2)
    vox = to_kernel_voxels(beyond_16_bits)
    assert not vox.exact and vox.values(vox.data.astype(np.float64)).max() == 2**20
    vol = blob_volume()
    assert kernel_voxels(vol) is kernel_voxels(vol)  # once per volume


def _signature_index(kernel, name):
    import inspect

    return list(inspect.signature(kernel.py_func).parameters).index(name)


def test_labels_normals_layout_and_skipping_share_one_compiled_kernel():
    # The ray caster compiles at most three variants in all (shaded, with or without
    # normals; flat; flat with normals), whatever the voxel type, the labels' type or
    # presence, the arrays' layout and writeable flag, and skipping on or off (Phong at the
    # samples, ``shade_at="samples"``, is a fourth, which other tests of this process may
    # have compiled). A further argument type would cost about 5 s on first use.
    from vomkit.raycaster import numba_backend, skipping

    cam = Camera(azimuth=20)
    for dtype in VOXEL_TYPES:
        vol, tf = _typed_scan(dtype)
        readonly = np.array(vol.data[:, ::-1, :])
        readonly.flags.writeable = False
        variants = (
            vol,
            Volume(data=vol.data, affine=vol.affine),
            Volume(data=readonly, affine=vol.affine, labels=vol.labels.astype(np.int64)),
            Volume(data=vol.data, affine=vol.affine, labels=vol.labels.astype(np.uint16)),
        )
        for v in variants:
            for shaded in (True, False):
                raycast(v, tf, cam, (9, 7), lighting=LightingParams(enabled=shaded))
            raycast(v, tf, cam, (9, 7), normals=True)
        raycast(vol, tf, cam, (9, 7), raycast_params=RaycastParams(skip_empty=False))
    kernel = numba_backend._brick_kernel
    data, lighting, seg, codes = (_signature_index(kernel, n)
                                  for n in ("data", "lighting", "seg", "codes"))  # fmt: skip
    assert {str(s[data].dtype) for s in kernel.signatures} == {"int16"}
    # pre-integrated casts (``seg`` an array) have variants of their own, which other tests
    # of this process may have compiled: the three above are those of point sampling
    point = [s for s in kernel.signatures if str(s[seg]) == "none"]
    lit = [s for s in point if str(s[lighting]) != "none"]
    assert sum(str(s[codes]) != "none" for s in lit) == 1  # Phong at the voxels
    assert len(lit) <= 2 and len(point) - len(lit) <= 2, point
    assert len(kernel.signatures) - len(point) <= 4
    for kernel in (skipping._block_ranges_kernel, skipping._cell_occupancy_kernel):
        assert [str(s[0].dtype) for s in kernel.signatures] == ["int16"]


@pytest.mark.parametrize("normals", [False, True])
def test_a_neutral_light_gives_the_flat_picture_exactly(normals):
    # While the flat variant compiles ahead, flat frames come from the shaded kernel under
    # a light that changes nothing (backends.NEUTRAL_LIGHT): bit for bit the same buffers.
    from vomkit.backends import NEUTRAL_LIGHT
    from vomkit.raycaster import cast_cpu  # the kernels themselves, whatever is compiled

    vol, tf = _typed_scan("int16")
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3)
    flat = cast_cpu(vol, tf, cam, (40, 32), lighting=LightingParams(enabled=False),
                    normals=normals)  # fmt: skip
    neutral = cast_cpu(vol, tf, cam, (40, 32), lighting=NEUTRAL_LIGHT, normals=normals)
    shaded = cast_cpu(vol, tf, cam, (40, 32), normals=normals)
    assert not np.array_equal(shaded.color, flat.color)  # the light does change a lit frame
    for name in ("color", "depth", "ids", *(("normal",) if normals else ())):
        np.testing.assert_array_equal(getattr(neutral, name), getattr(flat, name), name)


def test_brick_steps_never_pass_a_sample_outside_the_brick():
    from vomkit.raycaster.numba_backend import FIXED_BITS, _brick_steps
    from vomkit.raycaster.skipping import BRICK_SHIFT

    rng = np.random.default_rng(11)
    shift = FIXED_BITS + BRICK_SHIFT
    one = 1 << FIXED_BITS
    for _ in range(3000):
        p = [int(v) for v in rng.integers(0, 60 * one, 3)]
        if rng.random() < 0.3:  # on a brick's face
            p[0] = (p[0] >> shift) << shift
        # steps as _fixed_line leaves them: any size, either sign, some axes still
        dp = [int(rng.choice([0, rng.integers(-one, one), rng.integers(-99, 99)])) for _ in p]
        if not any(dp):
            dp[2] = 1
        r = [1.0 / d if d else 0.0 for d in dp]
        m = _brick_steps.py_func(*p, *dp, *r)
        assert m >= 1
        # the first sample outside the brick, in exact integers
        first = min(
            -((v - (((v >> shift) + 1) << shift)) // d) if d > 0
            else (v - ((v >> shift) << shift)) // -d + 1 if d < 0
            else 1 << 60
            for v, d in zip(p, dp, strict=True)
        )  # fmt: skip
        brick = [v >> shift for v in p]

        def cell(k, p=p, dp=dp):
            return [(v + k * d) >> shift for v, d in zip(p, dp, strict=True)]

        assert cell(first - 1) == brick and cell(first) != brick
        assert first - 1 <= m <= first or first == 1  # never past it, at most one short
        assert cell(m - 1) == brick


def test_brick_occupancy_marks_bricks_with_an_occupied_cell():
    from vomkit.raycaster.skipping import BRICK_SHIFT, brick_occupancy

    rng = np.random.default_rng(2)
    cells = (rng.random((9, 14, 23)) < 0.01).astype(np.uint8)
    f = 1 << BRICK_SHIFT
    bricks = brick_occupancy(cells)
    assert bricks.shape == (3, 4, 6)
    for (k, j, i), b in np.ndenumerate(bricks):
        assert b == cells[k * f : (k + 1) * f, j * f : (j + 1) * f, i * f : (i + 1) * f].max()
    assert 0 < bricks.sum() < bricks.size


@pytest.mark.parametrize(
    "camera",
    [Camera(azimuth=40, elevation=25), Camera(azimuth=90), Camera(elevation=90),
     Camera(azimuth=-130, elevation=-35, projection="orthographic", zoom=1.5)],
)  # fmt: skip
def test_brick_level_leaves_every_buffer_bit_identical(camera):
    import vomkit
    from vomkit.raycaster import block_occupancy, lookup_table, setup_rays
    from vomkit.raycaster.numba_backend import raycast_numba
    from vomkit.raycaster.skipping import BLOCK, brick_occupancy, cell_levels
    from vomkit.raycaster.voxels import kernel_voxels

    vol = vomkit.sample(64)
    tf = vomkit.preset("ct-bone")
    p, sh = RaycastParams(), LightingParams()
    rays = setup_rays(vol, camera, 56, 48, p, sh)
    lut = lookup_table(vol, tf, p)
    voxels, labels = kernel_voxels(vol)
    occupancy = block_occupancy(vol, lut)
    cells, bricks = cell_levels(voxels, lut)  # the bricks made with the cells (two threads)
    np.testing.assert_array_equal(bricks, brick_occupancy(cells))
    # empty bricks inside occupied blocks: the jump is taken
    f = BLOCK >> 2
    blocks_of_bricks = np.repeat(np.repeat(np.repeat(occupancy, f, 0), f, 1), f, 2)
    assert (bricks == 0).any()
    assert ((bricks == 0) & (blocks_of_bricks[: bricks.shape[0], : bricks.shape[1],
                                               : bricks.shape[2]] == 1)).any()  # fmt: skip
    args = (voxels, labels, lut, rays, p, sh, occupancy, BLOCK, cells)
    jumped = raycast_numba(*args, normals=True, bricks=bricks)
    stepped = raycast_numba(*args, normals=True, bricks=np.ones_like(bricks))
    assert (jumped.color[..., 3] > 0).mean() > 0.1
    for name in ("color", "depth", "ids", "normal"):
        np.testing.assert_array_equal(getattr(jumped, name), getattr(stepped, name))


def test_a_sample_distance_far_below_a_voxel_is_refused_with_the_smallest_allowed():
    from vomkit.errors import ParameterError
    from vomkit.raycaster.setup import MAX_SAMPLES_PER_RAY, check_samples_per_ray

    vol = volume_from_array(np.zeros((40, 30, 20), np.float32), spacing=(0.5, 1.0, 2.0))
    diagonal_voxels = np.linalg.norm([19 * 0.5, 29 * 1.0, 39 * 2.0]) / 0.5  # finest axis: x
    smallest = diagonal_voxels / MAX_SAMPLES_PER_RAY
    check_samples_per_ray(vol, RaycastParams(sample_distance=smallest * 1.01))
    with pytest.raises(ParameterError, match=r"sample distance 1e-09 voxels puts .* at least"):
        check_samples_per_ray(vol, RaycastParams(sample_distance=1e-9))
    with pytest.raises(ParameterError, match=f"at least {smallest:.2g}"):
        raycast(vol, STEP_TF, Camera(), (4, 4),
                raycast_params=RaycastParams(sample_distance=smallest * 0.99))  # fmt: skip


def test_a_volume_longer_than_the_sample_bound_still_takes_a_quarter_voxel_step():
    """A ray through 40,000 voxels (a level 0 of a scan larger than memory) takes the default
    step, finer than 65,536 samples allow, down to a quarter of a voxel."""
    from vomkit.errors import ParameterError
    from vomkit.raycaster.setup import FINE_STEP, MAX_SAMPLES_PER_RAY, check_samples_per_ray

    data = np.full((3, 3, 3), -1.0, np.float32)
    data[0] = 1.0  # transparent but for the inferior slice (STEP_TF)
    vol = volume_from_array(data, spacing=(1.0, 1.0, 20000.0))  # z: 40,000 mm
    diagonal_voxels = np.linalg.norm([2.0, 2.0, 40000.0])
    assert diagonal_voxels * 3 > MAX_SAMPLES_PER_RAY
    check_samples_per_ray(vol, RaycastParams())  # 1/3: about 120,000 samples
    check_samples_per_ray(vol, RaycastParams(sample_distance=FINE_STEP))
    with pytest.raises(ParameterError, match=f"at least {FINE_STEP:.2g}"):
        check_samples_per_ray(vol, RaycastParams(sample_distance=FINE_STEP * 0.99))
    # looking down the 40,000 mm: the rays cross 30,000 of it to the surface above slice 0
    down = Camera(elevation=90.0, projection="orthographic", zoom=30000.0)
    out = raycast(vol, STEP_TF, down, (4, 4))
    hit = out.depth < 1.0
    assert hit.all() and np.abs(out.depth - 0.75).max() < 1e-3  # value 0 halfway to slice 1


def test_the_gl_rays_take_the_same_bound():
    from vomkit.errors import ParameterError
    from vomkit.gl.raycast import frame_uniforms  # pure numpy: no GL context needed

    vol = volume_from_array(np.zeros((8, 8, 8), np.float32))
    frame_uniforms(vol, Camera(), 4, 4, RaycastParams(), LightingParams())
    with pytest.raises(ParameterError, match="sample distance 1e-09"):
        frame_uniforms(vol, Camera(), 4, 4, RaycastParams(sample_distance=1e-9), LightingParams())


def test_the_recipe_render_with_sample_distance_1e_9_ends_in_one_line(tmp_path):
    """In a subprocess, bounded: the unbounded step never ended."""
    import subprocess
    import sys

    scan = tmp_path / "s.npy"
    np.save(scan, np.random.default_rng(0).normal(size=(10, 12, 14)).astype(np.float32))
    code = "import sys; from vomkit.cli import main; sys.exit(main(sys.argv[1:]))"
    argv = ["render", str(scan), "--sample-distance", "1e-9", "--size", "16x16", "-q",
            "-o", str(tmp_path / "o.png")]  # fmt: skip
    run = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert run.returncode == 1
    assert run.stderr.splitlines()[-1].startswith("vomkit render: error: sample distance 1e-09")
    assert not (tmp_path / "o.png").exists()
