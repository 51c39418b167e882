"""The ray caster on volumes read by windows: bricks cast front to back give the buffers of one
pass through the level in memory, exactly; empty, cropped and unseen bricks are never read."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from _helpers import BLOB_TF, STEP_TF

import vomkit
import vomkit.camera
import vomkit.memory
from vomkit import lazy
from vomkit.bricks import brick_ranges
from vomkit.camera import Camera, view_frame
from vomkit.errors import ParameterError
from vomkit.occlusion import operator_names
from vomkit.params import HaloParams, LightingParams, RaycastParams, VicinityParams
from vomkit.raycaster import cast_cpu
from vomkit.raycaster.bricked import (
    ALIGN,
    BrickGrid,
    brick_size,
    footprints,
    visibility_order,
)
from vomkit.raycaster.streamed import CastReport, cast_level, choose_level
from vomkit.volume import Volume

#: A budget small enough that a 72^3 volume splits into 27 bricks of 32 cells.
TINY = 5_000_000


class CountingStore:
    """A store over an array that records every window read (not an in-memory ArrayStore:
    the renderer treats it as any store)."""

    def __init__(self, array: np.ndarray, chunks=(32, 32, 32)):
        self.array, self.chunks = array, chunks
        self.boxes: list = []
        self._lock = threading.Lock()

    @property
    def shape(self):
        return self.array.shape

    @property
    def dtype(self):
        return self.array.dtype

    def read(self, box):
        with self._lock:
            self.boxes.append(box)
        return np.ascontiguousarray(self.array[box])


def windowed(volume: Volume, levels=()) -> lazy.LazyVolume:
    """``volume`` as a volume read by windows, through :class:`CountingStore`, with extra
    ``levels`` (``(data, affine)``) after level 0."""
    labels = None if volume.labels is None else CountingStore(volume.labels)
    first = lazy.Level(CountingStore(volume.data), volume.affine, labels)
    rest = tuple(lazy.Level(CountingStore(d), a) for d, a in levels)
    return lazy.LazyVolume((first, *rest), structures=volume.structures, source="test")


@pytest.fixture(scope="module")
def phantom() -> Volume:
    return vomkit.sample(72)


def oblique_blobs() -> Volume:
    """Float voxels (their kernel values are 16-bit levels), a rotated anisotropic grid, int32
    labels: every conversion a window must share with the whole volume."""
    rng = np.random.default_rng(7)
    shape = (66, 70, 75)
    k, j, i = np.mgrid[: shape[0], : shape[1], : shape[2]].astype(np.float64)
    data = np.zeros(shape)
    for _ in range(9):
        c = rng.uniform(10, 60, 3)
        r = rng.uniform(6, 14)
        data += 100 * np.exp(-((i - c[0]) ** 2 + (j - c[1]) ** 2 + (k - c[2]) ** 2) / r**2)
    labels = (data > 40).astype(np.int32) * 70000 + (data > 80)
    theta = np.radians(25)
    rot = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0],
                    [0, 0, 1]])  # fmt: skip
    affine = np.eye(4)
    affine[:3, :3] = rot @ np.diag([0.9, 1.1, 1.6])
    affine[:3, 3] = (-30, 12, 5)
    return Volume(data=data.astype(np.float32), affine=affine, labels=labels)


CAMERAS = [
    Camera(azimuth=30, elevation=15),
    Camera(azimuth=0, elevation=0, projection="orthographic"),  # rays along the grid planes
    Camera(azimuth=90, elevation=0, projection="orthographic", zoom=1.3),
    Camera(azimuth=215, elevation=-35, roll=20, zoom=2.5),
    Camera(elevation=90, projection="orthographic"),
    Camera(azimuth=140, elevation=30, zoom=6.0, view_angle=60),  # the eye among the bricks
]


def assert_same(want, got):
    for name in ("color", "depth", "ids", "normal"):
        a, b = getattr(want, name), getattr(got, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert np.array_equal(a, b), f"{name}: max diff {np.abs(a - b).max()}"


LIGHTINGS = {
    "voxels": LightingParams(),  # Phong at the voxels: each brick's normal codes
    "samples": LightingParams(shade_at="samples"),
    "flat": LightingParams(enabled=False),
}


@pytest.mark.parametrize("camera", CAMERAS, ids=range(len(CAMERAS)))
@pytest.mark.parametrize("lit", list(LIGHTINGS))
def test_bricks_give_the_buffers_of_one_pass(phantom, camera, lit):
    tf = vomkit.preset("ct-bone")
    kw = dict(raycast_params=RaycastParams(), lighting=LIGHTINGS[lit], normals=True)
    want = cast_cpu(phantom, tf, camera, (72, 60), **kw)
    report = CastReport()
    got = cast_level(windowed(phantom), tf, camera, (72, 60), budget=TINY, report=report, **kw)
    assert report.brick == 32 and report.bricks == 27
    assert_same(want, got)
    assert want.foreground.mean() > 0.05  # there is something to compare


@pytest.mark.parametrize("camera", CAMERAS, ids=range(len(CAMERAS)))
@pytest.mark.parametrize(("step", "id_search"), [(0.5, 2.0), (1.5, 2.0), (4.0, 0.0)])
def test_a_refined_depth_across_the_bricks_is_that_of_one_pass(phantom, camera, step, id_search):
    """The depth refinement's fine samples reach a step and a half before and after the
    sample, into the bricks beside it through the window's apron (wider than the id search
    needs at a step of 4 voxels): the same fine samples as one pass."""
    tf = vomkit.preset("ct-bone")
    rp = RaycastParams(sample_distance=step, refine_depth=True, id_search=id_search)
    kw = dict(raycast_params=rp, lighting=LightingParams(enabled=False), normals=True)
    want = cast_cpu(phantom, tf, camera, (72, 60), **kw)
    report = CastReport()
    got = cast_level(windowed(phantom), tf, camera, (72, 60), budget=TINY, report=report, **kw)
    assert report.bricks == 27
    assert_same(want, got)
    plain = cast_cpu(phantom, tf, camera, (72, 60), **{**kw, "raycast_params": RaycastParams(
        sample_distance=step, id_search=id_search)})  # fmt: skip
    assert (plain.depth != want.depth).mean() > 0.02  # the refinement moved the depth


@pytest.mark.parametrize("camera", CAMERAS, ids=range(len(CAMERAS)))
@pytest.mark.parametrize("lighting", list(LIGHTINGS))
def test_preintegrated_bricks_give_the_buffers_of_one_pass(phantom, camera, lighting):
    """Segments across brick faces: the sample before carried in the rays' state (with its
    Phong terms), or taken again from the window's apron where it was skipped; a segment
    ending in a transparent brick beside an occupied one is cast (the bricks' grid
    dilated)."""
    tf = vomkit.preset("ct-bone")
    rp = RaycastParams(sample_distance=2.0, preintegrate=True)
    kw = dict(raycast_params=rp, lighting=LIGHTINGS[lighting], normals=True)
    want = cast_cpu(phantom, tf, camera, (72, 60), **kw)
    report = CastReport()
    got = cast_level(windowed(phantom), tf, camera, (72, 60), budget=TINY, report=report, **kw)
    assert report.brick == 32 and report.bricks == 27
    assert_same(want, got)
    assert want.foreground.mean() > 0.05


@pytest.mark.parametrize("camera", CAMERAS[:4], ids=range(4))
def test_float_voxels_an_oblique_grid_and_wide_labels(camera):
    vol = oblique_blobs()
    kw = dict(raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
              lighting=LightingParams(light_azimuth=20), normals=True)  # fmt: skip
    want = cast_cpu(vol, BLOB_TF, camera, (64, 56), **kw)
    report = CastReport()
    got = cast_level(windowed(vol), BLOB_TF, camera, (64, 56), budget=8_000_000,
                     report=report, **kw)  # fmt: skip
    assert 8 <= report.bricks <= 64
    assert_same(want, got)
    assert {0, 70000} <= set(np.unique(want.ids).tolist())


def _face_volume(surface: float, label_from: int) -> Volume:
    """Opaque where x >= ``surface`` (a linear ramp crossing 0 there), labels from voxel
    ``label_from`` on: a surface and a label boundary placed against the brick face x = 32."""
    shape = (40, 40, 72)
    i = np.arange(shape[2], dtype=np.float32)
    data = np.broadcast_to(i - surface, shape).astype(np.float32)
    labels = np.broadcast_to((i >= label_from).astype(np.uint8) * 5, shape).copy()
    return Volume(data=np.ascontiguousarray(data), labels=labels)


@pytest.mark.parametrize(
    ("surface", "label_from"), [(32.0, 32), (31.5, 32), (31.2, 33), (32.25, 32)]
)
@pytest.mark.parametrize("segments", [None, 0.5, 2.0], ids=["point", "pre-0.5", "pre-2"])
def test_thresholds_and_labels_across_a_brick_face(surface, label_from, segments):
    """The opacity threshold crossed exactly at the face x = 32, half a step before it, before
    it with the label found past the face (the id search reads the next brick's voxels
    through the window's apron), and just past it; sampled point by point, and in
    pre-integrated segments (the crossing inside a segment that spans the face)."""
    vol = _face_volume(surface, label_from)
    camera = Camera(azimuth=-90, projection="orthographic", zoom=2.5)  # looking along +x
    rp = RaycastParams(jitter=False, id_search=2.0)
    if segments is not None:
        rp = RaycastParams(jitter=False, id_search=2.0, preintegrate=True,
                           sample_distance=segments)  # fmt: skip
    kw = dict(raycast_params=rp, lighting=LightingParams(), normals=True)
    want = cast_cpu(vol, STEP_TF, camera, (40, 40), **kw)
    report = CastReport()
    got = cast_level(windowed(vol), STEP_TF, camera, (40, 40), budget=1_000_000, report=report,
                     **kw)  # fmt: skip
    assert report.brick == 32 and report.bricks == 12
    assert_same(want, got)
    hit = want.foreground
    assert hit.mean() > 0.9 and (want.ids[hit] == 5).all()  # labels across the face


@pytest.mark.parametrize(
    "crop",
    [(-60.0, 5.0, -60.0, 60.0, -60.0, 60.0), (-10.0, 33.0, -30.0, 4.0, -7.0, 40.0)],
)
def test_a_crop_box_through_the_bricks(phantom, crop):
    tf = vomkit.preset("ct-skin-bone")
    for camera in CAMERAS[:3]:
        want = cast_cpu(phantom, tf, camera, (60, 48), crop=crop)
        got = cast_level(windowed(phantom), tf, camera, (60, 48), budget=TINY, crop=crop,
                         raycast_params=RaycastParams(), lighting=LightingParams())  # fmt: skip
        assert_same(want, got)


@pytest.mark.parametrize("operator", operator_names())
def test_every_operator_and_the_halos_on_a_volume_read_by_windows(phantom, operator):
    scene = vomkit.Scene(
        size=(48, 40), camera=Camera(azimuth=40, elevation=10),
        vicinity=VicinityParams(operator=operator, size_mm=8.0),
        halo=HaloParams(structures=(2,), structure_colors={2: (0.9, 0.1, 0.1)}),
    )  # fmt: skip
    want = vomkit.render(phantom, scene)
    volume = windowed(phantom)
    with vomkit.memory.limit_memory(TINY):
        got = vomkit.render(volume, scene)
    assert np.array_equal(want.image, got.image)
    assert_same(want.buffers, got.buffers)
    halo = HaloParams(size_px=20, color=(0.1, 0.5, 0.9))
    assert np.array_equal(vomkit.reapply_effects(want, halo=halo),
                          vomkit.reapply_effects(got, halo=halo))  # fmt: skip


def test_transparent_bricks_are_never_read():
    """Material in one corner only: the bricks whose value range the transfer function makes
    transparent are not read, and the picture is the one of the whole volume."""
    data = np.full((70, 70, 70), -1000, np.int16)
    data[5:25, 40:64, 8:30] = 1200
    vol = Volume(data=data)
    tf = vomkit.preset("ct-bone")
    volume = windowed(vol)
    brick_ranges(volume, 0, 16)  # the value ranges (one pass), before counting the reads
    store = volume.levels[0].data
    store.boxes.clear()
    report = CastReport()
    camera = Camera(azimuth=20, elevation=10)
    got = cast_level(volume, tf, camera, (50, 50), budget=2_000_000, report=report,
                     raycast_params=RaycastParams(), lighting=LightingParams())  # fmt: skip
    assert_same(cast_cpu(vol, tf, camera, (50, 50)), got)
    assert report.bricks == 27 and report.occupied < 27
    assert report.read == report.visible <= report.occupied
    assert len(store.boxes) == report.read  # one window a brick read, nothing else


def test_a_zoomed_view_reads_only_the_bricks_it_sees(phantom):
    tf = vomkit.preset("ct-skin-bone")
    whole, zoomed = CastReport(), CastReport()
    kw = dict(budget=TINY, raycast_params=RaycastParams(), lighting=LightingParams())
    cast_level(windowed(phantom), tf, Camera(azimuth=10), (40, 40), report=whole, **kw)
    camera = Camera(azimuth=10, zoom=5.0, pan=(14.0, -9.0))
    got = cast_level(windowed(phantom), tf, camera, (40, 40), report=zoomed, **kw)
    assert zoomed.visible < whole.visible
    assert_same(cast_cpu(phantom, tf, camera, (40, 40)), got)


def test_the_cache_keeps_bricks_for_the_next_frame(phantom):
    tf = vomkit.preset("ct-bone")
    volume = windowed(phantom)
    first, second = CastReport(), CastReport()
    kw = dict(budget=60_000_000, raycast_params=RaycastParams(), lighting=LightingParams())
    cast_level(volume, tf, Camera(azimuth=30), (40, 40), report=first, **kw)
    cast_level(volume, tf, Camera(azimuth=35), (40, 40), report=second, **kw)
    assert first.read > 0 and second.read == 0


@pytest.mark.parametrize("seed", range(6))
def test_the_visibility_order_is_every_rays_order(seed):
    """Every ray passes the bricks in the order of :func:`visibility_order`: walk rays of
    random views through a grid of uneven bricks and check the order of those it meets."""
    rng = np.random.default_rng(seed)
    grid = BrickGrid((70, 90, 100), 32)  # last bricks shorter than the others
    affine = np.diag([1.0, 0.8, 1.5, 1.0])
    corners = np.array([[i, j, k] for i in (0, 99) for j in (0, 89) for k in (0, 69)], float)
    corners = corners * np.diag(affine)[:3]
    camera = Camera(azimuth=rng.uniform(-180, 180), elevation=rng.uniform(-80, 80),
                    zoom=rng.uniform(0.8, 8.0), view_angle=rng.uniform(10, 90),
                    projection=("perspective", "orthographic")[seed % 2])  # fmt: skip
    frame = view_frame(camera, corners)
    inv = np.linalg.inv(affine)
    order = visibility_order(grid, np.arange(len(grid)), frame, inv)
    position = np.empty(len(grid), int)
    position[order] = np.arange(len(grid))
    from vomkit.camera import generate_rays

    origins, dirs = generate_rays(frame, 9, 7)
    for o, d in zip(origins.reshape(-1, 3), dirs.reshape(-1, 3), strict=True):
        t = np.linspace(0, 6 * frame.distance, 20000)
        p = (o[None] + t[:, None] * d[None]) @ inv[:3, :3].T + inv[:3, 3]
        inside = ((p >= 0) & (p < np.array([99, 89, 69]))).all(axis=1)
        if not inside.any():
            continue
        cells = np.floor(p[inside]).astype(int)
        b = np.minimum(cells // 32, np.array(grid.counts[::-1]) - 1)
        flat = np.ravel_multi_index((b[:, 2], b[:, 1], b[:, 0]), grid.counts)
        seen = flat[np.r_[True, flat[1:] != flat[:-1]]]
        assert len(set(seen)) == len(seen)  # a ray leaves a brick for good
        assert (np.diff(position[seen]) > 0).all()


def test_footprints_hold_every_pixel_whose_ray_meets_the_brick():
    grid = BrickGrid((40, 50, 60), 32)
    lo, hi = grid.boxes()
    affine = np.diag([1.0, 1.0, 2.0, 1.0])
    corners = np.array([[i, j, k] for i in (0, 59) for j in (0, 49) for k in (0, 78)], float)
    for camera in (Camera(azimuth=33, elevation=20, zoom=1.7), Camera(projection="orthographic")):
        frame = view_frame(camera, corners)
        rects = footprints(lo, hi, affine, frame, (30, 20))
        from vomkit.camera import generate_rays

        origins, dirs = generate_rays(frame, 30, 20)
        inv = np.linalg.inv(affine)
        for row in range(20):
            for col in range(30):
                o = inv[:3, :3] @ origins[row, col] + inv[:3, 3]
                d = inv[:3, :3] @ dirs[row, col]
                with np.errstate(divide="ignore", invalid="ignore"):
                    ta, tb = (lo - o) / d, (hi - o) / d
                t0 = np.nanmax(np.minimum(ta, tb), axis=1)
                t1 = np.nanmin(np.maximum(ta, tb), axis=1)
                for b in np.flatnonzero(t1 >= np.maximum(t0, 0)):
                    r0, r1, c0, c1 = rects[b]
                    assert r0 <= row < r1 and c0 <= col < c1


def test_the_budget_picks_the_brick_size():
    shape = (600, 600, 600)
    assert brick_size(shape, 6, None) == 608  # no budget: one brick
    assert brick_size(shape, 6, 10 << 30) == 608  # the whole level fits
    sizes = [brick_size(shape, 6, b) for b in (4 << 20, 64 << 20, 512 << 20, 3 << 30)]
    assert sizes == sorted(sizes) and sizes[0] == ALIGN and sizes[-1] == 256
    assert all(s % ALIGN == 0 for s in sizes)


def _pyramid(vol: Volume, n: int) -> lazy.LazyVolume:
    """``vol`` with ``n - 1`` coarser levels: 2x2x2 means, centred as NGFF places them."""
    levels, data, affine = [], vol.data.astype(np.float32), vol.affine
    for _ in range(1, n):
        z, y, x = (s // 2 * 2 for s in data.shape)
        data = data[:z, :y, :x].reshape(z // 2, 2, y // 2, 2, x // 2, 2).mean(axis=(1, 3, 5))
        scale = np.diag([2.0, 2.0, 2.0, 1.0])
        shift = np.eye(4)
        shift[:3, 3] = 0.5
        affine = affine @ shift @ scale
        levels.append((data.astype(np.float32), affine.copy()))
    first = Volume(data=vol.data.astype(np.float32), affine=vol.affine)
    return windowed(first, levels)


def test_auto_picks_the_coarsest_level_whose_voxel_fits_a_pixel(phantom):
    volume = _pyramid(phantom, 3)  # 72, 36, 18 voxels a side
    cam = Camera()
    half = view_frame(cam, volume.bounds_world()).half_height
    voxel = max(volume.levels[0].spacing)

    def height(voxels_a_pixel):  # the image height at which a pixel spans that many voxels
        return int(round(2 * half / (voxels_a_pixel * voxel)))

    assert choose_level(volume, cam, (512, height(0.7)), "auto") == 0
    assert choose_level(volume, cam, (512, height(1.5)), "auto") == 0
    assert choose_level(volume, cam, (512, height(2.5)), "auto") == 1
    assert choose_level(volume, cam, (512, height(6.0)), "auto") == 2
    assert choose_level(volume, Camera(zoom=8.0), (40, height(6.0)), "auto") == 0
    assert choose_level(volume, cam, (512, 512), 2) == 2
    with pytest.raises(ParameterError, match="level 3 does not exist.*0 .. 2"):
        choose_level(volume, cam, (40, 40), 3)


def test_a_coarser_level_is_the_same_picture_in_coarser_voxels(phantom):
    """Framed by level 0's box and as opaque per mm: the coarse level's picture lies where the
    fine one's does, its alpha and depth close to it."""
    volume = _pyramid(phantom, 2)
    tf = vomkit.preset("ct-skin-bone")
    kw = dict(budget=TINY, lighting=LightingParams(enabled=False))
    fine = cast_level(volume, tf, Camera(azimuth=30), (64, 64),
                      raycast_params=RaycastParams(level=0), **kw)  # fmt: skip
    coarse = cast_level(volume, tf, Camera(azimuth=30), (64, 64),
                        raycast_params=RaycastParams(level=1), **kw)  # fmt: skip
    both = fine.foreground & coarse.foreground
    assert (fine.foreground != coarse.foreground).mean() < 0.05
    # within about a coarse voxel (the mean filter moves a thin skin's surface that much)
    extent = vomkit.camera.view_geometry(volume, Camera(azimuth=30), (64, 64)).extent_mm
    coarse_voxel = max(volume.levels[1].spacing) / extent
    assert np.abs(fine.depth[both] - coarse.depth[both]).mean() < 1.5 * coarse_voxel
    assert np.abs(fine.color[..., 3] - coarse.color[..., 3]).mean() < 0.05


def test_render_takes_a_level_from_the_scene(phantom):
    volume = _pyramid(phantom, 2)
    scene = vomkit.Scene(size=(40, 40), raycast_params=RaycastParams(level=1))
    frame = vomkit.render(volume, scene)
    assert frame.image.shape == (40, 40, 3)
    assert not np.array_equal(frame.depth, vomkit.render(volume, scene.replace(
        raycast_params=RaycastParams(level=0))).depth)  # fmt: skip
    with pytest.raises(ParameterError, match="level must be auto or a level number"):
        RaycastParams(level=-1)
    with pytest.raises(ParameterError, match="level must be auto"):
        RaycastParams(level="finest")


_PEAK = """
import os, sys, numpy as np
import vomkit
from vomkit.lazy import LazyVolume
vomkit.render(vomkit.sample(24), size=(16, 16))  # the kernels compiled: not counted
def rss(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
open("/proc/self/clear_refs", "w").write("5")  # the peak from here on
base = rss("VmRSS:")
volume = vomkit.open(sys.argv[1])
assert isinstance(volume, LazyVolume)
scene = vomkit.Scene(size=(192, 192), transfer_function="ct-bone",
                     camera=vomkit.Camera(azimuth=30, elevation=20))
frame = vomkit.render(volume, scene)
print(rss("VmHWM:") - base, frame.buffers.foreground.mean())
"""


@pytest.mark.slow
def test_peak_memory_stays_under_the_budget(tmp_path):
    """A 320 MB scan under a 96 MB budget: read by windows, its peak resident growth (the
    value-range pass and the cast, after the kernels are compiled) stays under the budget."""
    import subprocess
    import sys

    path = tmp_path / "big.npy"
    shape = (640, 512, 512)
    data = np.lib.format.open_memmap(path, mode="w+", dtype=np.int16, shape=shape)
    j, i = np.mgrid[:512, :512]
    for k in range(0, shape[0], 64):
        r = np.sqrt((i - 256.0) ** 2 + (j - 256.0) ** 2)
        data[k : k + 64] = np.where(r < 200, 1200, -1000).astype(np.int16)[None]
    data.flush()
    del data
    budget = 96_000_000
    env = {**__import__("os").environ, "VOMKIT_MEMORY_LIMIT": str(budget)}
    done = subprocess.run([sys.executable, "-c", _PEAK, str(path)], capture_output=True,
                          text=True, env=env, timeout=900)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    grown, covered = (float(v) for v in done.stdout.split())
    assert covered > 0.3  # the cylinder is there
    assert grown < budget, f"peak grew by {grown / 1e6:.0f} MB over a {budget / 1e6:.0f} MB budget"


def test_a_scan_larger_than_the_budget_opens_with_a_pyramid(tmp_path, monkeypatch):
    """``io.open_volume``: one level over the budget is read by windows, and gets a pyramid
    in the cache folder the first time; a scan that fits is read into memory."""
    from vomkit import io

    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path / "cache"))
    data = np.zeros((300, 40, 36), np.int16)
    data[100:200, 10:30, 8:28] = 1500
    np.save(tmp_path / "long.npy", data)
    small = io.open_volume(tmp_path / "long.npy")
    assert isinstance(small, Volume)  # fits: in memory, as io.load gives it
    big = io.open_volume(tmp_path / "long.npy", memory_limit=200_000)
    assert isinstance(big, lazy.LazyVolume) and len(big.levels) >= 3
    assert [lvl.shape[0] for lvl in big.levels][:3] == [300, 150, 75]
    assert list((tmp_path / "cache" / "pyramids").iterdir())  # built in the cache
    again = io.open_volume(tmp_path / "long.npy", memory_limit=200_000)
    assert len(again.levels) == len(big.levels)  # found there the second time
    scene = vomkit.Scene(size=(40, 40), transfer_function="ct-bone",
                         raycast_params=RaycastParams(level=0))  # fmt: skip
    with vomkit.memory.limit_memory(200_000):
        got = vomkit.render(big, scene)
    assert np.array_equal(got.image, vomkit.render(small, scene).image)
