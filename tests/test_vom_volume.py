"""vom-volume: the normal buffer, the extinction field, the operator and its fidelity."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import vomkit
from vomkit import Camera, HaloParams, LightingParams, VicinityParams, raycast
from vomkit.camera import view_geometry
from vomkit.errors import ParameterError
from vomkit.occlusion import lookups_per_pixel, occlusion_term, occlusion_term_reference
from vomkit.occlusion.reference import box_weights
from vomkit.occlusion.volume_field import (
    BOX,
    DIST_UNIT_MM,
    MAX_BLOCKS,
    NESTED,
    TRACE_STEPS,
    WEIGHTS,
    VolumeSource,
    box_mean,
    bricked,
    distance_to_outside,
    extinction_field,
    field_block,
    unbricked,
)
from vomkit.render import reapply_effects, render
from vomkit.study import ground_truth_occlusion
from vomkit.study.compare import compare_operators, pearson
from vomkit.transfer import TransferFunction
from vomkit.volume import volume_from_array

# Integer data, an exact lookup table: opaque above 700, clear below 300.
TF = TransferFunction(
    color_points=[(0, 1, 1, 1), (1000, 1, 1, 1)],
    opacity_points=[(0, 0), (300, 0), (700, 1), (1000, 1)],
)


def _grid(shape):
    k, j, i = np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")
    return i, j, k


def _scene(signed_distance, spacing=(1.0, 1.0, 1.0)):
    """Material where the signed distance (voxels, > 0 outside) is negative, 1-voxel ramp."""
    data = np.rint(np.clip(0.5 - signed_distance, 0.0, 1.0) * 1000).astype(np.int16)
    return volume_from_array(data, spacing=spacing)


def _sphere(n=40, r=12.0):
    i, j, k = _grid((n, n, n))
    c = (n - 1) / 2.0
    return _scene(np.sqrt((i - c) ** 2 + (j - c) ** 2 + (k - c) ** 2) - r), c


# -- the normal buffer -------------------------------------------------------------------


@pytest.mark.parametrize("shaded", [False, True], ids=["flat", "shaded"])
def test_normals_match_the_reference_and_leave_the_rest_unchanged(shaded):
    vol = vomkit.sample(48)
    tf = vomkit.Scene().resolve_tf(vol.data)
    cam = Camera(azimuth=35.0, elevation=15.0)
    shading = LightingParams(enabled=shaded)
    with_n = raycast(vol, tf, cam, (40, 36), lighting=shading, normals=True)
    without = raycast(vol, tf, cam, (40, 36), lighting=shading)
    ref = raycast(vol, tf, cam, (40, 36), lighting=shading, normals=True, backend="reference")
    assert without.normal is None
    for a, b in ((with_n.color, without.color), (with_n.depth, without.depth)):
        np.testing.assert_array_equal(a, b)
    fg = with_n.depth < 1.0
    assert fg.sum() > 300
    np.testing.assert_allclose(with_n.normal, ref.normal, atol=2e-5)
    np.testing.assert_allclose(np.linalg.norm(with_n.normal[fg], axis=-1), 1.0, atol=1e-5)
    assert (with_n.normal[~fg] == 0).all()


def test_normals_of_a_sphere_point_outwards():
    vol, c = _sphere()
    for cam in (Camera(azimuth=20.0, elevation=30.0), Camera(projection="orthographic")):
        b = raycast(vol, TF, cam, (32, 32), normals=True)
        fg = b.depth < 1.0
        g = view_geometry(vol, cam, (32, 32))
        p = g.world_positions(b.depth)[fg]
        radial = p - vol.affine[:3, :3] @ np.full(3, c) - vol.affine[:3, 3]
        radial /= np.linalg.norm(radial, axis=-1, keepdims=True)
        cos = (b.normal[fg] * radial).sum(-1)
        assert fg.sum() > 200 and np.median(cos) > 0.99
        # Every pixel off the silhouette within 18 degrees (a voxel sphere). On the silhouette
        # the gradient is at right angles to the view, where turning it to face the viewer
        # takes its sign from a product near 0, at any step.
        inner = fg.copy()
        inner[1:] &= fg[:-1]
        inner[:-1] &= fg[1:]
        inner[:, 1:] &= fg[:, :-1]
        inner[:, :-1] &= fg[:, 1:]
        assert inner.sum() > 150 and cos[inner[fg]].min() > 0.95


# -- the extinction field and its box filter ------------------------------------------------


def test_block_means_are_the_extinction_of_the_transfer_function():
    rng = np.random.default_rng(1)
    data = rng.integers(0, 1000, (7, 9, 10)).astype(np.int16)
    vol = volume_from_array(data, spacing=(0.5, 0.5, 2.0))  # finest axis 0.5 mm
    field = extinction_field(vol, TF, 2, cache=False)
    alpha = np.clip(TF.evaluate(data.astype(float).ravel())[:, 3], 0, 0.999).reshape(data.shape)
    sigma = np.pad(-np.log1p(-alpha) / 0.5, [(0, 1), (0, 1), (0, 0)])  # outside counts as 0
    want = sigma.reshape(4, 2, 5, 2, 5, 2).mean(axis=(1, 3, 5))
    np.testing.assert_allclose(field.blocks, want, rtol=1e-5, atol=1e-6)
    assert field.sigma.shape == (6, 7, 7) and field.sigma[0].max() == field.sigma[-1].max() == 0
    # Block centres: voxel i*b + (b-1)/2 is block coordinate i, i + 1 in the padded grid.
    world = vol.affine @ np.array([2 * 3 + 0.5, 2 * 1 + 0.5, 2 * 2 + 0.5, 1.0])
    np.testing.assert_allclose(field.world_to_block @ world, [4, 2, 3], atol=1e-12)
    np.testing.assert_allclose(field.block_mm, [1.0, 1.0, 4.0])
    # Blocks per axis: 2 x 1 x 3 voxels.
    flat = extinction_field(vol, TF, (2, 1, 3), cache=False)
    sig = np.pad(-np.log1p(-alpha) / 0.5, [(0, 2), (0, 0), (0, 0)])
    np.testing.assert_allclose(flat.blocks, sig.reshape(3, 3, 9, 1, 5, 2).mean(axis=(1, 3, 5)),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    np.testing.assert_allclose(flat.block_mm, [1.0, 0.5, 6.0])
    # Cached per transfer function; a new one rebuilds.
    assert extinction_field(vol, TF, 2) is extinction_field(vol, TF, 2)
    other = replace(TF, opacity_points=((0, 0), (100, 0), (700, 1), (1000, 1)))
    assert extinction_field(vol, other, 2) is not extinction_field(vol, TF, 2)


def test_box_mean_is_the_exact_box_integral():
    rng = np.random.default_rng(2)
    a = rng.random((5, 6, 7)).astype(np.float32)
    half = np.array([1.3, 0.7, 2.2])

    w = box_weights  # the oracle's explicit per-axis weights
    want = np.einsum("zk,yj,xi,kji->zyx", w(5, 2.2), w(6, 0.7), w(7, 1.3), a)
    np.testing.assert_allclose(box_mean(a, half), want, atol=1e-6)
    ones = np.ones((9, 9, 9), np.float32)
    assert box_mean(ones, np.array([2.0, 2.0, 2.0]))[4, 4, 4] == pytest.approx(1.0)


def test_distance_to_outside_is_the_exact_euclidean_distance():
    from vomkit.occlusion.reference import _distance_reference

    # A solid with a cavity and random holes, on anisotropic cells: distances up to ~8 mm.
    rng = np.random.default_rng(3)
    i, j, k = _grid((14, 18, 22))
    solid = (np.hypot(i - 7.0, j - 10.0) > 2.5) & (rng.random(i.shape) > 0.01)
    sigma = np.pad(solid.astype(np.float32), 1)  # the padding is outside
    cell_mm = (1.2, 0.7, 2.0)
    got = distance_to_outside(sigma, 0.5, cell_mm)
    want = _distance_reference(sigma < 0.5, cell_mm)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    assert want.max() > 5.0 and (got[sigma < 0.5] == 0).all()
    # The field kept per transfer function: uint8 units of DIST_UNIT_MM, in bricks.
    vol = _scene(np.hypot(i - 7.0, j - 10.0) - 4.0)
    field = extinction_field(vol, TF, 1, cache=False)
    bricks = field.distance(0.05)
    assert bricks.dtype == np.uint8 and bricks is field.distance(0.05)
    plain = distance_to_outside(field.sigma, 0.05, field.block_mm)
    units = np.minimum(np.rint(plain / DIST_UNIT_MM), 255)
    nz, ny, nx = field.sigma.shape
    np.testing.assert_array_equal(bricked(units[None].astype(np.uint8)), bricks)
    b = bricks[0].reshape(*bricks.shape[1:4], 4, 4, 4).transpose(0, 3, 1, 4, 2, 5)
    np.testing.assert_array_equal(b.reshape(b.shape[0] * 4, b.shape[2] * 4, -1)[:nz, :ny, :nx],
                                  units)  # fmt: skip
    # unbricked (the GPU's textures) undoes bricked, on a shape that is not a multiple of 4
    np.testing.assert_array_equal(unbricked(bricks, (nz, ny, nx))[0], units)
    grids = rng.random((3, 5, 6, 9)).astype(np.float32)
    np.testing.assert_array_equal(unbricked(bricked(grids), grids.shape[1:]), grids)


def test_time_field_times_each_table_apart():
    from vomkit.study.compare import time_field

    vol, _ = _sphere(24, 8.0)
    ms = time_field(vol, TF, 10.0, repeats=1)
    assert set(ms) == {"field", "distance", "filter"} and min(ms.values()) > 0


def test_block_size_follows_the_radius_and_the_memory_cap():
    vol = volume_from_array(np.zeros((16, 16, 16), np.int16))  # 1 mm voxels
    # The smallest box's half-size 0.0865 R: at least two blocks in it.
    assert field_block(vol, 8.0) == (1, 1, 1)  # 0.7 mm: blocks of 1 mm
    assert field_block(vol, 20.0) == (1, 1, 1)  # 1.7 mm
    assert field_block(vol, 60.0) == (2, 2, 2)  # 5.2 mm: 2 mm
    assert field_block(vol, 120.0) == (4, 4, 4)  # 10.4 mm: 4 mm
    # Anisotropic voxels (0.4 x 0.4 x 1.5 mm): blocks near cubic in mm.
    mr = volume_from_array(np.zeros((16, 16, 16), np.int16), spacing=(0.4, 0.4, 1.5))
    assert field_block(mr, 40.0) == (4, 4, 1)
    big = np.lib.stride_tricks.as_strided(np.zeros(1, np.int16), (600, 512, 512), (0, 0, 0))
    huge = volume_from_array(big)
    b = field_block(huge, 8.0)

    def count(block):
        return np.prod([-(-n // m) for n, m in zip(big.shape, block[::-1], strict=True)])

    assert count(b) <= MAX_BLOCKS  # 64 MB
    assert all(count(tuple(v // 2 if a == i else v for a, v in enumerate(b))) > MAX_BLOCKS
               for i in range(3) if b[i] > 1)  # fmt: skip


# -- the operator ----------------------------------------------------------------------------


def _term(vol, tf, cam, size, radius):
    b = raycast(vol, tf, cam, size, normals=True)
    g = view_geometry(vol, cam, size)
    src = VolumeSource(vol, tf)
    mask = b.depth < 1.0
    term = occlusion_term("vom-volume", b.depth, mask, g, size_mm=radius, normal=b.normal,
                          source=src)  # fmt: skip
    return term, b, g, src, mask


@pytest.mark.parametrize("radius", [5.0, 40.0])  # 40: box blocks of 2, march blocks of 1
@pytest.mark.parametrize("perspective", [False, True], ids=["ortho", "persp"])
def test_operator_matches_its_numpy_reference(radius, perspective):
    i, j, k = _grid((24, 22, 20))
    vol = _scene(np.minimum(j - 8.5, np.hypot(i - 11, k - 9) - 3.0), spacing=(1.2, 1.0, 1.5))
    cam = Camera(azimuth=25.0, elevation=35.0,
                 projection="perspective" if perspective else "orthographic")  # fmt: skip
    term, b, g, src, mask = _term(vol, TF, cam, (20, 18), radius)
    want = occlusion_term_reference("vom-volume", b.depth, mask, g, size_mm=radius,
                                    normal=b.normal, source=src)  # fmt: skip
    assert mask.sum() > 100 and term.max() > 0.05
    np.testing.assert_allclose(term, want, atol=2e-5)
    assert (term[~mask] == 0).all() and (term >= 0).all() and (term <= 1).all()


def test_a_plane_is_not_occluded_and_a_corner_is():
    i, j, k = _grid((48, 40, 40))
    cam = Camera(projection="orthographic")  # looks along -y at the floor's face
    term, b, *_ = _term(_scene(j - 10.5), TF, cam, (24, 24), 10.0)
    assert (b.depth[4:-4, 4:-4] < 1).all()
    np.testing.assert_allclose(term[4:-4, 4:-4], 0.0, atol=1e-6)
    # A wall at x <= 8.5 beside the floor: occlusion grows towards the inside corner.
    corner = _scene(np.minimum(j - 10.5, i - 8.5))
    term, b, g, *_ = _term(corner, TF, Camera(projection="orthographic", azimuth=-30), (40, 40),
                           10.0)  # fmt: skip
    p = g.world_positions(b.depth)
    floor = (b.depth < 1) & (np.abs(p[..., 1] - 10.5) < 1.0) & (np.abs(p[..., 2] - 20) < 6)
    x = p[..., 0][floor] - 8.5
    t = term[floor]
    near, far = t[(x > 0.5) & (x < 3)], t[x > 14]
    assert near.size and far.size
    assert near.min() > 0.3 and far.max() < 1e-3


# Semi-transparent: 0.35 opacity per voxel, so the depth sample lies several voxels inside.
SOFT = TransferFunction(
    color_points=[(0, 1, 1, 1), (1000, 1, 1, 1)],
    opacity_points=[(0, 0), (300, 0), (700, 0.35), (1000, 0.35)],
)
ANGLES = [(0.0, 0.0), (20.0, 0.0), (45.0, 0.0), (20.0, 20.0), (45.0, 35.26)]  # to (1, 1, 1)
OPEN_BOUND = 0.03  # the ground truth's own level on these surfaces (64 rays)


def _soft(signed_distance, width):
    """Material where the signed distance (voxels) is negative, a ramp ``width`` voxels wide."""
    data = np.rint(np.clip(0.5 - signed_distance / width, 0.0, 1.0) * 1000).astype(np.int16)
    return volume_from_array(data)


@pytest.mark.parametrize("tf,width", [(TF, 1.0), (SOFT, 3.0)], ids=["opaque", "soft"])
def test_an_open_slab_is_not_occluded_at_any_angle_to_the_grid(tf, width):
    # A slab 18 voxels thick facing the camera, turned from the grid's axes to its diagonal.
    n = 48
    i, j, k = _grid((n, n, n))
    c = (n - 1) / 2.0
    worst = []
    for azimuth, elevation in ANGLES:
        cam = Camera(projection="orthographic", azimuth=azimuth, elevation=elevation)
        forward = view_geometry(_soft(i, 1.0), cam, (8, 8)).to_world[:, 2]
        distance = (i - c) * forward[0] + (j - c) * forward[1] + (k - c) * forward[2]
        vol = _soft(np.abs(distance) - 9.0, width)
        term, b, *_ = _term(vol, tf, cam, (24, 24), 10.0)
        centre = (slice(8, 16), slice(8, 16))
        assert (b.depth[centre] < 1).all()
        assert ((b.normal[centre] * -forward).sum(-1) > 0.95).all()  # the slab's face
        worst.append(term[centre].max())
    assert max(worst) < OPEN_BOUND, worst


def test_a_soft_sphere_is_not_occluded_from_any_side():
    # Every normal direction against the grid, semi-transparent, a 3-voxel soft edge.
    i, j, k = _grid((44, 44, 44))
    c = 21.5
    vol = _soft(np.sqrt((i - c) ** 2 + (j - c) ** 2 + (k - c) ** 2) - 13.0, 3.0)
    for azimuth, elevation in ANGLES:
        cam = Camera(projection="orthographic", azimuth=azimuth, elevation=elevation)
        term, b, g, *_ = _term(vol, SOFT, cam, (32, 32), 10.0)
        fg = b.depth < 1
        assert fg.sum() > 150
        assert term[fg].max() < OPEN_BOUND, (azimuth, elevation, term[fg].max())


def test_the_open_bound_is_the_ground_truths_level():
    # The bound above is what the reference itself gives there: the surfaces are open.
    i, j, k = _grid((44, 44, 44))
    vol = _soft(np.sqrt((i - 21.5) ** 2 + (j - 21.5) ** 2 + (k - 21.5) ** 2) - 13.0, 3.0)
    cam = Camera(projection="orthographic", azimuth=20.0, elevation=20.0)
    gt = ground_truth_occlusion(vol, SOFT, cam, (16, 16), radius_mm=10.0, rays=64)
    assert gt.foreground.sum() > 40 and np.nanmax(gt.occlusion) < OPEN_BOUND


def test_uniform_fog_gives_beer_lambert():
    # Semi-transparent material everywhere in front of an opaque floor: the box holds fog only.
    sigma_voxel = 0.02
    fog = int(round(300 + 400 * (1 - np.exp(-sigma_voxel))))  # alpha = 1 - e^-sigma there
    i, j, k = _grid((64, 48, 64))
    data = np.where(j <= 10, 1000, fog).astype(np.int16)
    vol = volume_from_array(data)
    alpha = TF.evaluate(np.array([float(fog)]))[0, 3]
    sigma = -np.log1p(-alpha)  # per mm: 1 mm voxels
    cam = Camera(projection="orthographic")  # looks along -y
    g = view_geometry(vol, cam, (24, 24))
    mask = np.zeros((24, 24), bool)
    mask[8:-8, 8:-8] = True
    radius = 12.0
    n = np.zeros((24, 24, 3), np.float32)
    n[..., 1] = 1.0  # given, facing up: the fog would blur the ray caster's normal
    # Receivers on the plane y = 25 mm, inside the fog (below the opacity that counts as
    # material: the start point stays there): the boxes (and their trilinear blur) lie between
    # y = 24 and 40, all fog, below the volume's top at 47.
    y_plane = 25.0
    top = g.world_positions(np.zeros((24, 24), np.float32))  # depth 0: the box's near side
    depth = np.clip((top[..., 1] - y_plane) / g.extent_mm, 0, 1).astype(np.float32)
    term = occlusion_term("vom-volume", depth, mask, g, size_mm=radius, normal=n,
                          source=VolumeSource(vol, TF))  # fmt: skip
    np.testing.assert_allclose(term[mask], 1.0 - np.exp(-radius * sigma), rtol=2e-3)


def test_frames_without_normals_say_what_is_missing():
    vol = vomkit.sample(40)
    frame = render(vol, size=(24, 24))
    with pytest.raises(ParameterError, match="vom-volume.*normal buffer"):
        reapply_effects(frame, vicinity=VicinityParams(operator="vom-volume", size_mm=10.0))
    depth = np.full((8, 8), 0.5, np.float32)
    with pytest.raises(ParameterError, match="vom-volume"):
        occlusion_term("vom-volume", depth, depth < 1, view_geometry(vol, Camera(), (8, 8)))


def test_render_and_reshade_with_vom_volume():
    vol = vomkit.sample(48)
    vic = VicinityParams(operator="vom-volume", size_mm=15.0)
    frame = render(vol, size=(48, 48), vicinity=vic, halo=HaloParams(enabled=False),
                   lighting=LightingParams(enabled=False))  # fmt: skip
    assert frame.normal is not None and frame.source is not None
    flat = render(
        vol,
        size=(48, 48),
        vicinity=replace(vic, enabled=False),
        halo=HaloParams(enabled=False),
        lighting=LightingParams(enabled=False),
    )
    fg = frame.depth < 1
    assert flat.normal is None  # cast without normals when no operator reads them
    darker = flat.image[fg].mean() - frame.image[fg].mean()
    assert darker > 0.01 and (frame.image <= flat.image + 1e-6).all()
    # A new radius re-shades the kept buffers (no ray is cast) and changes the picture.
    wider = reapply_effects(frame, vicinity=replace(vic, size_mm=30.0))
    assert np.abs(wider - frame.image).max() > 0.01
    again = reapply_effects(frame)
    np.testing.assert_array_equal(again, frame.image)


def test_constant_cost_and_constants():
    # depth, normal, the way out (at most TRACE_STEPS trilinear lookups along the normal and
    # as many along the fallback), the boxes
    assert lookups_per_pixel("vom-volume") == 4 + 8 * (2 * TRACE_STEPS + len(NESTED))
    assert 0 < BOX < 0.5 and NESTED[0] == BOX and sum(WEIGHTS) == pytest.approx(1.0)


def test_follows_ground_truth_better_than_the_screen_space_operators():
    # The phantom at a small size: the operator's fidelity, measured as the benchmark does.
    vol = vomkit.sample(64)
    tf = vomkit.Scene().resolve_tf(vol.data)
    comp = compare_operators(
        vol,
        tf,
        Camera(),
        (64, 64),
        radius_mm=20.0,
        rays=64,
        operators=("vom", "hbao-smooth", "vom-volume"),
        timing_size=None,
    )
    r = {s.operator: s.pearson for s in comp.scores}
    assert r["vom-volume"] > 0.75
    assert r["vom-volume"] > r["hbao-smooth"] + 0.05 > r["vom"] + 0.05
    valid = comp.valid
    assert pearson(comp.terms["vom-volume"][valid], comp.truth.occlusion[valid]) == pytest.approx(
        r["vom-volume"]
    )


def test_composes_with_halos_like_the_other_operators():
    vol = vomkit.sample(40)
    halo = HaloParams(size_px=3)
    zero = VicinityParams(operator="vom-volume", size_mm=10.0, factor=0.0)
    frame = render(vol, size=(32, 32), vicinity=zero, halo=halo)
    halo_only = reapply_effects(frame, vicinity=replace(zero, enabled=False))
    np.testing.assert_allclose(frame.image, halo_only, atol=2e-6)  # no darkening: halos only
    dark = reapply_effects(frame, vicinity=replace(zero, factor=4.0))
    bg = frame.depth == 1.0
    np.testing.assert_allclose(dark[bg], frame.image[bg], atol=2e-6)  # halos unchanged
    assert (dark[~bg] <= frame.image[~bg] + 1e-6).all() and (dark < frame.image - 1e-3).any()


def test_cli_render_and_figure_with_vom_volume(tmp_path, one_phantom):
    import json

    from PIL import Image

    from vomkit.cli import main

    def png(path):
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB")).astype(int)

    scene = tmp_path / "s.json"
    render = ["render", "--sample", "phantom", "--size", "40x40", "--no-lighting", "-q"]
    assert main([*render, "--occlusion", "vom-volume", "--occlusion-size-mm", "12",
                 "-o", str(tmp_path / "r.png"), "--save-scene", str(scene)]) == 0  # fmt: skip
    saved = json.loads(scene.read_text())["vicinity"]
    assert saved["operator"] == "vom-volume" and saved["size_mm"] == 12.0
    assert main([*render, "-o", str(tmp_path / "vom.png")]) == 0
    assert np.abs(png(tmp_path / "r.png") - png(tmp_path / "vom.png")).max() > 20
    figure = ["figure", "--sample", "phantom", "--size", "32x32", "-q", "-o"]
    assert main([*figure, str(tmp_path / "f.png"), "--occlusion", "vom-volume"]) == 0
    assert main([*figure, str(tmp_path / "plain.png")]) == 0
    fig, plain = png(tmp_path / "f.png"), png(tmp_path / "plain.png")
    assert fig.shape == plain.shape and np.abs(fig - plain).max() > 20


def test_the_ahead_compile_makes_the_term_kernel_of_every_frame():
    # compile_now (run by a second process on a cold cache) must compile the one signature a
    # real frame uses, or the first frame would compile the kernel again.
    from vomkit.occlusion import volume_field

    volume_field.compile_now()
    vol, _ = _sphere(24, 8.0)
    for projection in ("orthographic", "perspective"):
        term, *_ = _term(vol, TF, Camera(projection=projection), (12, 12), 10.0)
        assert term.max() > 0
    assert len(volume_field._term_kernel.signatures) == 1


@pytest.mark.slow  # a cold compile in a second process
def test_the_ahead_compile_compiles_the_term_kernel_alone(tmp_path):
    # The second process must not compile the tables' kernels: this process compiles those
    # meanwhile, and two processes adding to one kernel's cache index overwrite each other.
    import os
    import subprocess
    import sys

    code = (
        "from vomkit.occlusion import volume_field as v; v.compile_now(); "
        "print(sorted(n for n, f in vars(v).items() if getattr(f, 'signatures', None)))"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "['_term_kernel']"
