"""The occupied blocks' projection (``raycaster.hull``): the screen map against the rays, the
distances as a bound under every occupied sample, and casts with and without it bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import half_crop

import vomkit
from vomkit.camera import Camera
from vomkit.params import LightingParams, RaycastParams
from vomkit.raycaster import block_occupancy, cast_cpu, hull, lookup_table
from vomkit.raycaster.hull import HULL_SHIFT, candidates, first_distances
from vomkit.raycaster.setup import setup_rays
from vomkit.volume import Volume

OBLIQUE = np.array([[0.7, 0.15, 0.0, 5.0], [0.0, 1.3, 0.2, -3.0], [0.1, 0.0, 2.0, 1.0],
                    [0.0, 0.0, 0.0, 1.0]])  # fmt: skip
CAMERAS = [
    Camera(azimuth=33.0, elevation=20.0, roll=10.0, zoom=1.3, pan=(3.0, -2.0)),
    Camera(azimuth=-70.0, elevation=-35.0, zoom=2.5, projection="orthographic"),
    Camera(azimuth=0.0, elevation=0.0, projection="orthographic"),
    Camera(azimuth=140.0, elevation=60.0, zoom=0.7, view_angle=70.0),
]


def _rays(volume, camera, size=(40, 30), crop=None, **params):
    rp = RaycastParams(**params)
    return setup_rays(volume, camera, *size, rp, LightingParams(enabled=False), crop=crop)


@pytest.mark.parametrize("camera", CAMERAS)
def test_screen_map_puts_every_point_of_a_ray_on_its_pixel(camera):
    volume = Volume(data=np.zeros((20, 30, 40), np.int16), affine=OBLIQUE)
    rays = _rays(volume, camera, jitter=False)
    rows, cols = np.mgrid[0:30, 0:40]
    for t in (5.0, 17.0, 60.0):
        point = rays.origin + t * rays.direction
        v = np.concatenate([point, np.ones(point.shape[:2] + (1,))], axis=-1) @ rays.screen.T
        np.testing.assert_allclose(v[..., 0] / v[..., 3], cols + 0.5, atol=1e-9)
        np.testing.assert_allclose(v[..., 1] / v[..., 3], rows + 0.5, atol=1e-9)
        if camera.projection == "orthographic":
            np.testing.assert_allclose(v[..., 2], t, atol=1e-9)  # the distance itself
        else:  # the depth in front of the eye: at most the distance, equal on the axis
            assert np.all(v[..., 2] <= t + 1e-9)
            assert np.max(v[..., 2] / t) > 0.99


def _sparse_blocks(shape, block, seed):
    from vomkit.raycaster.skipping import block_grid_shape

    rng = np.random.default_rng(seed)
    grid = np.zeros(block_grid_shape(shape, block), np.uint8)
    grid[tuple(rng.integers(0, n, 6) for n in grid.shape)] = 1
    grid[1:5, 1:5, 1:5] = 1  # a solid lump, so that some blocks are interior
    return grid


def _occupied_samples(rays, grid, block):
    """Each ray's samples (numpy, from the entry a step apart) and whether their cell's block
    is occupied: (t of the samples (H, W, n) with NaN past the exit, occupied (H, W, n))."""
    n = int(np.nanmax(np.where(rays.t_exit >= rays.t_enter,
                               (rays.t_exit - rays.t_enter) / rays.step_mm, 0))) + 1  # fmt: skip
    t = rays.t_enter[..., None] + rays.step_mm * np.arange(n)
    t = np.where(t <= rays.t_exit[..., None], t, np.nan)
    p = rays.origin[..., None, :] + np.nan_to_num(t)[..., None] * rays.direction[..., None, :]
    cell = np.floor(p).astype(np.int64) // block  # x, y, z
    inside = np.all((cell >= 0) & (cell < np.array(grid.shape[::-1])), axis=-1) & ~np.isnan(t)
    cell = np.where(inside[..., None], cell, 0)
    occupied = inside & (grid[cell[..., 2], cell[..., 1], cell[..., 0]] != 0)
    return t, occupied


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("most", [None, 1])  # None: blocks as they are; 1: pooled to one
@pytest.mark.parametrize("cut", [False, True])  # a crop box through the solid lump: rays
# start inside its interior blocks, which are not projected
def test_no_occupied_sample_lies_before_its_tiles_distance(camera, seed, most, cut, monkeypatch):
    if most is not None:
        monkeypatch.setattr(hull, "MOST_UPDATES", most)
    shape, block = (37, 45, 52), 8
    volume = Volume(data=np.zeros(shape, np.int16), affine=OBLIQUE)
    grid = _sparse_blocks(shape, block, seed)
    crop = None
    if cut:  # rays start at the crop's faces, inside the lump's interior blocks
        middle = OBLIQUE @ np.array([24.0, 24.0, 24.0, 1.0])
        crop = (-1e3, middle[0], -1e3, middle[1], -1e3, middle[2])
    rays = _rays(volume, camera, size=(48, 36), crop=crop, sample_distance=0.5)
    t_first = first_distances(grid, block, shape, rays.screen, (48, 36))
    side = 1 << HULL_SHIFT
    assert t_first is not None and t_first.shape == (-(-36 // side), -(-48 // side))
    tile = t_first[np.arange(36)[:, None] >> HULL_SHIFT, np.arange(48)[None, :] >> HULL_SHIFT]
    t, occupied = _occupied_samples(rays, grid, block)
    assert occupied.any()
    first = np.where(occupied, t, np.inf).min(axis=-1)  # each ray's first occupied sample
    # at or past the distance, up to its rounding (a ray that enters at an occupied face)
    slack = np.where(np.isfinite(tile), 1e-9 * np.abs(tile), 0.0)
    assert np.all(first >= tile - slack), np.min(np.where(np.isfinite(first), first - tile, 0))


def test_one_block_seen_face_on_bounds_the_tiles_it_covers_by_its_face():
    """An orthographic camera on the volume's axis: the tiles the one occupied block projects
    into get the distance to its near face, every other tile none."""
    volume = Volume(data=np.zeros((33, 33, 33), np.int16), affine=np.diag([2.0, 2.0, 2.0, 1.0]))
    camera = Camera(azimuth=0.0, elevation=0.0, projection="orthographic")
    rays = _rays(volume, camera, size=(128, 128), jitter=False)
    grid = np.zeros((4, 4, 4), np.uint8)
    grid[1, 2, 1] = 1  # z, y, x: the block of voxels x 8..16, y 16..24, z 8..16
    t_first = first_distances(grid, 8, volume.shape, rays.screen, (128, 128))
    near = np.isfinite(t_first)
    assert 0 < near.sum() < 0.25 * near.size
    # the block's own rays meet it at its near face: their samples from the entry on
    t, occupied = _occupied_samples(rays, grid, 8)
    first = np.where(occupied, t, np.inf).min(axis=-1)
    tile = t_first[np.arange(128)[:, None] >> HULL_SHIFT, np.arange(128)[None, :] >> HULL_SHIFT]
    hit = np.isfinite(first)
    assert hit.sum() > 100 and np.all(near[np.nonzero(hit)[0] >> HULL_SHIFT,
                                           np.nonzero(hit)[1] >> HULL_SHIFT])  # fmt: skip
    np.testing.assert_allclose(tile[hit], first[hit].min(), atol=rays.step_mm)
    assert np.all(tile[hit] > rays.t_enter[hit] + 10 * rays.step_mm)  # past the entry


def test_candidates_leave_out_only_blocks_behind_occupied_neighbours():
    grid = np.zeros((6, 6, 6), np.uint8)
    grid[1:5, 1:5, 1:5] = 1
    grid[0, 0, 0] = 1
    shell = candidates(grid)
    inner = np.zeros_like(shell)
    inner[2:4, 2:4, 2:4] = True
    np.testing.assert_array_equal(shell, (grid != 0) & ~inner)
    full = np.ones((3, 3, 3), np.uint8)  # every block on the grid's edge but the centre
    expected = np.ones((3, 3, 3), bool)
    expected[1, 1, 1] = False
    np.testing.assert_array_equal(candidates(full), expected)


def test_no_bound_where_the_volume_reaches_behind_the_camera():
    volume = Volume(data=np.zeros((30, 30, 30), np.int16), affine=np.eye(4))
    wide = Camera(azimuth=45.0, elevation=35.26, view_angle=120.0)  # the eye inside the box
    rays = _rays(volume, wide)
    grid = np.ones((4, 4, 4), np.uint8)
    assert first_distances(grid, 8, volume.shape, rays.screen, (40, 30)) is None
    assert first_distances(grid, 8, volume.shape, None, (40, 30)) is None


def _spy(monkeypatch):
    seen = []
    real = hull.first_distances

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        seen.append(out)
        return out

    monkeypatch.setattr(hull, "first_distances", spy)
    return seen


@pytest.mark.parametrize("preintegrate", [False, True])
@pytest.mark.parametrize("lit", [False, True])
def test_casts_with_and_without_the_bound_are_bit_identical(preintegrate, lit, monkeypatch):
    volume = vomkit.sample(48)
    tf = vomkit.preset("ct-bone")
    lighting = LightingParams(enabled=lit)
    rp = RaycastParams(preintegrate=preintegrate, sample_distance=0.6 if preintegrate else 0.4)
    crop, _ = half_crop(volume)
    bounds = []
    for camera, box in [(c, None) for c in CAMERAS] + [(CAMERAS[3], crop)]:
        seen = _spy(monkeypatch)
        bound = cast_cpu(volume, tf, camera, (64, 48), raycast_params=rp, lighting=lighting,
                         normals=True, crop=box)  # fmt: skip
        assert len(seen) == 1 and seen[0] is not None
        bounds.append(seen[0])
        monkeypatch.setattr(hull, "first_distances", lambda *a, **k: None)
        free = cast_cpu(volume, tf, camera, (64, 48), raycast_params=rp, lighting=lighting,
                        normals=True, crop=box)  # fmt: skip
        for name in ("color", "depth", "ids", "normal"):
            np.testing.assert_array_equal(getattr(bound, name), getattr(free, name), name)
        assert (bound.depth < 1).any()
        monkeypatch.undo()
    # the bounds left rays out: whole tiles without an occupied block, and rays started late
    assert any(np.isinf(b).any() for b in bounds)
    assert all(np.isfinite(b).any() for b in bounds)


def test_the_bound_follows_the_transfer_functions_blocks():
    """A transfer function that shows nothing leaves every tile without a distance; one that
    shows the volume gives finite distances inside its outline."""
    volume = vomkit.sample(48)
    camera = CAMERAS[2]
    rays = _rays(volume, camera, size=(32, 32))
    rp = RaycastParams()
    bone = block_occupancy(volume, lookup_table(volume, vomkit.preset("ct-bone"), rp))
    clear = np.zeros_like(bone)
    assert np.isinf(first_distances(clear, 8, volume.shape, rays.screen, (32, 32))).all()
    t_first = first_distances(bone, 8, volume.shape, rays.screen, (32, 32))
    assert np.isfinite(t_first).any()
    assert np.all(t_first[np.isfinite(t_first)] > 0)
