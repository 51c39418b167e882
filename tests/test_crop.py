"""The crop box: its parsing and helpers, the scene JSON, the command line, and cropped space
being empty for the ray caster (numba against the numpy reference) and for the effects."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _helpers import BLOB_TF, CROP_CAMERAS, as_read, beyond_only, blob_volume, half_crop
from PIL import Image

import vomkit
from vomkit import Camera, VicinityParams, raycast
from vomkit.camera import view_geometry
from vomkit.cli import main
from vomkit.crop import (
    crop_bounds,
    crop_mask,
    crop_overlaps,
    crop_voxels,
    parse_crop,
)
from vomkit.errors import ParameterError, VomkitError
from vomkit.occlusion import occlusion_term, occlusion_term_reference
from vomkit.occlusion.volume_field import VolumeSource
from vomkit.params import LightingParams, RaycastParams
from vomkit.raycaster import setup_rays
from vomkit.render import render
from vomkit.scene import Scene, load_scene, save_scene
from vomkit.transfer import TransferFunction
from vomkit.volume import Volume, volume_from_array

pytestmark = pytest.mark.usefixtures("one_phantom")  # one phantom Volume: conftest.py


@pytest.fixture(scope="module")
def phantom() -> Volume:
    return vomkit.sample(48)


# -- parsing, the helpers ------------------------------------------------------------------


def test_parse_crop_reads_text_and_numbers():
    assert parse_crop(None) is None
    assert parse_crop(" -1, 2,0,3.5, -10,1e1") == (-1.0, 2.0, 0.0, 3.5, -10.0, 10.0)
    assert parse_crop([0, 1, 2, 3, 4, 5]) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)


@pytest.mark.parametrize(
    ("value", "words"),
    [
        ("1,2,3", ["six numbers", "1,2,3"]),
        ("a,b,c,d,e,f", ["six numbers", "a,b,c,d,e,f"]),
        ("0,1,0,1,0", ["six numbers"]),
        ("nan,1,0,1,0,1", ["finite"]),
        ("0,1,0,inf,0,1", ["finite"]),
        ("5,1,0,1,0,1", ["x0 must be below x1", "x0=5", "x1=1"]),
        ("0,1,0,1,2,2", ["z0 must be below z1"]),
        ([0, 1, 0, 1, 0, "1"], ["six numbers"]),
        ([0, 1, 0, 1, 0, True], ["six numbers"]),
        ([0, 1, 0, 1, 0, 10**400], ["finite"]),
        (7, ["six numbers"]),
    ],
)
def test_parse_crop_refuses_bad_boxes_naming_the_value(value, words):
    with pytest.raises(ParameterError) as info:
        parse_crop(value, "--crop")
    message = str(info.value)
    assert message.startswith("--crop") and "\n" not in message
    for word in words:
        assert word in message, (word, message)


def test_bounds_are_the_world_box_of_the_voxel_centres(phantom):
    b = crop_bounds(phantom)
    corners = phantom.bounds_world()
    assert b == (
        corners[:, 0].min(), corners[:, 0].max(), corners[:, 1].min(),
        corners[:, 1].max(), corners[:, 2].min(), corners[:, 2].max(),
    )  # fmt: skip
    nz, ny, nx = phantom.shape
    assert crop_voxels(phantom, b) == (0, nx, 0, ny, 0, nz)
    assert crop_mask(phantom, b).all() and crop_overlaps(phantom, b)
    # An oblique grid: the bounds hold every corner, and the full box keeps every voxel.
    blob = blob_volume()
    bb = crop_bounds(blob)
    assert crop_mask(blob, bb).all()
    lo, hi = np.array(bb[0::2]), np.array(bb[1::2])
    assert (blob.bounds_world() >= lo - 1e-9).all() and (blob.bounds_world() <= hi + 1e-9).all()


def test_crop_voxels_and_mask_on_an_anisotropic_flipped_grid():
    # x flipped (negative spacing), 0.5 mm y, 2 mm z, an offset origin.
    affine = np.diag([-1.0, 0.5, 2.0, 1.0])
    affine[:3, 3] = (10.0, -4.0, 3.0)
    vol = Volume(data=np.zeros((6, 8, 10), np.float32), affine=affine)
    crop = (2.5, 7.0, -3.0, -1.2, 4.0, 8.0)
    # x = 10 - i in [2.5, 7] -> i 3..7; y = -4 + 0.5 j in [-3, -1.2] -> j 2..5;
    # z = 3 + 2 k in [4, 8] -> k 1..2.
    assert crop_voxels(vol, crop) == (3, 8, 2, 6, 1, 3)
    mask = crop_mask(vol, crop)
    want = np.zeros(vol.shape, bool)
    want[1:3, 2:6, 3:8] = True
    np.testing.assert_array_equal(mask, want)
    assert crop_mask(vol, None) is None and crop_voxels(vol, None) == (0, 10, 0, 8, 0, 6)
    outside = (100.0, 101.0, -3.0, -1.2, 4.0, 8.0)
    assert not crop_overlaps(vol, outside) and crop_voxels(vol, outside)[:2] == (0, 0)


# -- the scene ------------------------------------------------------------------------------


def test_scene_crop_round_trips_through_json(tmp_path):
    scene = Scene(crop=[-10, 20.5, -30, 0, 5, 6])
    assert scene.crop == (-10.0, 20.5, -30.0, 0.0, 5.0, 6.0)
    save_scene(scene, tmp_path / "s.json")
    d = json.loads((tmp_path / "s.json").read_text())
    assert d["crop"] == [-10.0, 20.5, -30.0, 0.0, 5.0, 6.0] and d["vomkit_scene"] == 2
    assert load_scene(tmp_path / "s.json") == scene
    assert Scene().to_dict()["crop"] is None
    assert Scene.from_dict({"crop": None}).crop is None
    # A version-2 file written without the key reads as no crop.
    old = Scene().to_dict()
    del old["crop"]
    assert Scene.from_dict(old).crop is None and Scene.from_dict(old) == Scene()
    assert Scene(crop="0,1,0,1,0,1").crop == (0.0, 1.0, 0.0, 1.0, 0.0, 1.0)


@pytest.mark.parametrize("value", ["0,1,0,1,0,1", [0, 1, 0, 1], [3, 1, 0, 1, 0, 1], {"x0": 1}])
def test_a_bad_crop_in_a_scene_file_is_one_line_naming_it(tmp_path, value):
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"vomkit_scene": 2, "crop": value}))
    with pytest.raises(VomkitError) as info:
        load_scene(path)
    message = str(info.value)
    assert message.startswith(f"{path}: crop") and "\n" not in message, message


def test_scene_refuses_a_bad_crop():
    with pytest.raises(ParameterError, match="crop: y0 must be below y1"):
        Scene(crop=(0, 1, 2, 2, 0, 1))


# -- the ray caster -------------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["cpu", "reference"])
def test_the_cut_away_half_holds_no_sample(phantom, backend):
    """Material only beyond the plane: cropped, nothing of it is seen from any side."""
    tf = Scene().resolve_tf(phantom.data)
    crop, middle = half_crop(phantom)
    beyond = beyond_only(phantom, middle)
    for cam in CROP_CAMERAS:
        whole = raycast(beyond, tf, cam, (32, 32), backend=backend)
        assert whole.foreground.mean() > 0.05  # it is there without the crop
        cut = raycast(beyond, tf, cam, (32, 32), backend=backend, crop=crop)
        assert (cut.color == 0).all() and (cut.depth == 1).all() and (cut.ids == 0).all()


def test_the_kept_half_renders_and_its_depth_samples_stay_inside(phantom):
    tf = Scene().resolve_tf(phantom.data)
    crop, middle = half_crop(phantom)
    for cam in CROP_CAMERAS:
        whole = raycast(phantom, tf, cam, (40, 40))
        cut = raycast(phantom, tf, cam, (40, 40), crop=crop)
        g = view_geometry(phantom, cam, (40, 40))
        x_whole = g.world_positions(whole.depth)[..., 0][whole.foreground]
        x_cut = g.world_positions(cut.depth)[..., 0][cut.foreground]
        assert cut.foreground.mean() > 0.05
        assert x_whole.max() > middle + 10  # without the crop, samples lie beyond the plane
        assert x_cut.max() <= middle + 1e-3  # float32 depth, read back to mm


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_cropped_numba_matches_the_reference(projection):
    """An oblique, anisotropic grid cut at an angle to its voxels, lit, with labels."""
    vol = blob_volume()
    b = crop_bounds(vol)
    crop = (
        0.5 * (b[0] + b[1]), b[1] + 5, b[2] - 5, b[3] + 5,
        b[4] + 0.3 * (b[5] - b[4]), b[5] - 0.2 * (b[5] - b[4]),
    )  # fmt: skip
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3, projection=projection)
    kw = dict(
        raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
        lighting=LightingParams(light_azimuth=15),
        normals=True,
    )
    whole = raycast(vol, BLOB_TF, cam, (40, 32), **kw)
    got = raycast(vol, BLOB_TF, cam, (40, 32), crop=crop, **kw)
    # the reference reads the kernel's 16-bit levels of the float blob (raycast.voxels)
    want = raycast(as_read(vol), BLOB_TF, cam, (40, 32), backend="reference", crop=crop, **kw)
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    np.testing.assert_allclose(got.depth, want.depth, atol=2e-5)
    np.testing.assert_allclose(got.normal, want.normal, atol=2e-5)
    assert np.mean(got.ids != want.ids) < 0.005
    assert 0.02 < got.foreground.mean() < whole.foreground.mean() - 0.05  # the crop cut


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_numba_ray_setup_clips_like_numpy(projection):
    vol = blob_volume()
    b = crop_bounds(vol)
    crop = (b[0] + 3, b[1] - 2, b[2] + 4, b[3], b[4], b[5] - 6)
    cam = Camera(azimuth=-60, elevation=25, projection=projection)
    args = (vol, cam, 40, 30, RaycastParams(), LightingParams())
    a = setup_rays(*args, fast=False, crop=crop)
    c = setup_rays(*args, fast=True, crop=crop)
    plain = setup_rays(*args, fast=True)
    hit = a.t_exit >= a.t_enter
    np.testing.assert_array_equal(hit, c.t_exit >= c.t_enter)
    np.testing.assert_allclose(a.t_enter[hit], c.t_enter[hit], atol=1e-9)
    np.testing.assert_allclose(a.t_exit[hit], c.t_exit[hit], atol=1e-9)
    assert 0.1 < hit.mean() < (plain.t_exit >= plain.t_enter).mean()
    # Every sample of a cropped ray lies in the box (world mm).
    for t in (c.t_enter[hit], c.t_exit[hit]):
        vox = c.origin[hit] + t[:, None] * c.direction[hit]
        world = vox @ vol.affine[:3, :3].T + vol.affine[:3, 3]
        assert (world >= np.array(crop[0::2]) - 1e-9).all()
        assert (world <= np.array(crop[1::2]) + 1e-9).all()


def test_no_crop_and_a_box_around_everything_give_identical_buffers(phantom):
    tf = Scene().resolve_tf(phantom.data)
    cam = Camera(azimuth=30, elevation=15)
    plain = raycast(phantom, tf, cam, (40, 36), normals=True)
    boxed = raycast(phantom, tf, cam, (40, 36), normals=True, crop=(-1e6, 1e6) * 3)
    for name in ("color", "depth", "ids", "normal"):
        np.testing.assert_array_equal(getattr(plain, name), getattr(boxed, name))


def test_a_crop_beside_the_volume_gives_an_empty_picture(phantom):
    b = crop_bounds(phantom)
    crop = (b[1] + 1, b[1] + 50, b[2], b[3], b[4], b[5])
    frame = render(phantom, size=(24, 24), crop=crop)
    assert (frame.color == 0).all() and (frame.depth == 1).all()
    np.testing.assert_array_equal(frame.image, np.ones((24, 24, 3), np.float32))
    assert not crop_overlaps(phantom, crop)


# -- the effects ----------------------------------------------------------------------------

# Integer data, an exact lookup table: opaque above 700, clear below 300.
TF = TransferFunction(
    color_points=[(0, 1, 1, 1), (1000, 1, 1, 1)],
    opacity_points=[(0, 0), (300, 0), (700, 1), (1000, 1)],
)


def _solid(signed_distance) -> Volume:
    """Material where the signed distance (voxels, > 0 outside) is negative, 1-voxel ramp."""
    data = np.rint(np.clip(0.5 - signed_distance, 0.0, 1.0) * 1000).astype(np.int16)
    return volume_from_array(data)


@pytest.mark.parametrize("operator", ["vom", "vom-volume", "hbao"])
def test_a_cropped_away_wall_casts_no_occlusion_and_no_halo(operator):
    """A floor with a wall beside it, the wall cropped away, renders as the floor alone."""
    k, j, i = np.meshgrid(*(np.arange(n, dtype=float) for n in (40, 40, 48)), indexing="ij")
    floor = _solid(j - 10.5)
    corner = _solid(np.minimum(j - 10.5, i - 8.5))  # a wall at x <= 8.5 mm
    crop = (12.5, 100.0, -100.0, 100.0, -100.0, 100.0)  # 4 voxels past the wall
    scene = Scene(
        transfer_function=TF, size=(40, 40),
        camera=Camera(projection="orthographic", azimuth=-30, elevation=20),
        vicinity=VicinityParams(operator=operator, size_mm=20.0 if operator != "vom" else None),
    )  # fmt: skip
    with_wall = render(corner, scene.replace(crop=crop))
    alone = render(floor, scene.replace(crop=crop))
    np.testing.assert_allclose(with_wall.image, alone.image, atol=1e-5)
    np.testing.assert_array_equal(with_wall.depth, alone.depth)
    # Without the crop the wall is there and darkens the picture: the test can fail.
    assert np.abs(render(corner, scene).image - render(floor, scene).image).max() > 0.1


def test_vom_volume_with_a_crop_matches_its_reference():
    k, j, i = np.meshgrid(*(np.arange(n, dtype=float) for n in (20, 22, 24)), indexing="ij")
    vol = _solid(np.minimum(j - 8.5, np.hypot(i - 11, k - 9) - 3.0))
    crop = (-1.0, 16.0, -1.0, 30.0, 4.5, 30.0)
    cam = Camera(azimuth=25.0, elevation=35.0)
    b = raycast(vol, TF, cam, (20, 18), normals=True, crop=crop)
    g = view_geometry(vol, cam, (20, 18))
    mask = b.foreground
    kw = dict(size_mm=8.0, normal=b.normal)
    cropped = VolumeSource(vol, TF, crop=crop)
    term = occlusion_term("vom-volume", b.depth, mask, g, source=cropped, **kw)
    want = occlusion_term_reference("vom-volume", b.depth, mask, g, source=cropped, **kw)
    whole = occlusion_term("vom-volume", b.depth, mask, g, source=VolumeSource(vol, TF), **kw)
    assert mask.sum() > 100 and term.max() > 0.05
    np.testing.assert_allclose(term, want, atol=2e-5)
    assert np.abs(term - whole).max() > 0.01  # the cropped-away material occluded before


# -- the command line -----------------------------------------------------------------------


def cli(*args) -> int:
    try:
        return main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1


def test_cli_crop_reaches_the_picture_and_the_saved_scene(tmp_path, capsys):
    base = ("render", "--sample", "phantom", "--size", "24x24", "-q", "--no-halo")
    assert cli(*base, "-o", tmp_path / "a.png") == 0
    crop = "-200,0,-200,200,-200,200"
    scn = tmp_path / "s.json"
    assert cli(*base, "--crop", crop, "-o", tmp_path / "b.png", "--save-scene", scn) == 0
    assert load_scene(scn).crop == (-200.0, 0.0, -200.0, 200.0, -200.0, 200.0)
    a, b = (np.asarray(Image.open(tmp_path / n)) for n in ("a.png", "b.png"))
    assert (a != b).any() and (b == 255).all(axis=-1).mean() > (a == 255).all(axis=-1).mean()
    # The scene re-renders it; --crop none clears the scene's.
    assert cli("render", "--scene", scn, "-q", "-o", tmp_path / "c.png") == 0
    assert cli("render", "--scene", scn, "--crop", "none", "-q", "-o", tmp_path / "d.png") == 0
    c, d = (np.asarray(Image.open(tmp_path / n)) for n in ("c.png", "d.png"))
    np.testing.assert_array_equal(c, b)
    np.testing.assert_array_equal(d, a)
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("1,2,3", ["six numbers", "'1,2,3'"]),
        ("left,1,0,1,0,1", ["six numbers"]),
        ("5,1,0,1,0,1", ["x0 must be below x1"]),
        ("0,1,nan,1,0,1", ["finite"]),
    ],
)
def test_cli_bad_crop_is_one_line_and_writes_nothing(tmp_path, capsys, text, words):
    out = tmp_path / "o.png"
    assert cli("render", "--sample", "phantom", "--size", "8x8", "--crop", text, "-o", out) != 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "error: --crop" in err[0], err
    assert all(w in err[0] for w in words), err
    assert list(tmp_path.iterdir()) == []


def test_cli_crop_beside_the_volume_warns_and_renders_empty(tmp_path, capsys):
    out = tmp_path / "o.png"
    rc = cli("render", "--sample", "phantom", "--size", "16x16", "-q",
             "--crop", "500,600,-10,10,-10,10", "-o", out)  # fmt: skip
    assert rc == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "warning" in err[0] and "500,600,-10,10,-10,10" in err[0], err
    assert "extent" in err[0] and "empty" in err[0]
    assert (np.asarray(Image.open(out)) == 255).all()


def test_cli_compare_refuses_a_crop(tmp_path, capsys):
    rc = cli("compare", "--sample", "phantom", "--crop", "0,1,0,1,0,1",
             "-o", tmp_path / "c.png")  # fmt: skip
    err = capsys.readouterr().err.splitlines()
    assert rc != 0 and len(err) == 1 and "--crop" in err[0] and "whole volume" in err[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["figure", "batch", "turntable"])
def test_every_scene_command_takes_crop(command, tmp_path):
    from vomkit.cli.batch import _scene
    from vomkit.cli.parser import build_parser
    from vomkit.cli.scene_args import scene_from_args

    extra = {"figure": [], "batch": ["-o", str(tmp_path)], "turntable": ["-o", "t.mp4"]}
    args = build_parser().parse_args([command, "x.nii", "--crop", "0,1,2,3,4,5",
                                      *extra[command]])  # fmt: skip
    scene = _scene(args, None) if command != "figure" else scene_from_args(args, None, None, None)
    assert scene.crop == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
