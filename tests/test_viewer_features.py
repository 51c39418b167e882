"""The viewer's features without a browser: render's options on view, slider ranges, frames
that fit the window, level of detail, orientation letters, the opacity curve, snapshots."""

from __future__ import annotations

import io
import json
import math
import time

import numpy as np
import pytest
from _helpers import Collector

import vomkit
from vomkit.camera import Camera, view_geometry
from vomkit.errors import ParameterError
from vomkit.params import HaloParams, LightingParams, RaycastParams, VicinityParams
from vomkit.scene import Scene, load_scene, save_scene
from vomkit.transfer import TransferFunction, preset
from vomkit.viewer import display
from vomkit.viewer.area import check_area_size, encode_frame
from vomkit.viewer.curve import MAX_POINTS, check_points, edited, histogram
from vomkit.viewer.exports import MAX_SNAPSHOT_EDGE, snapshot_scene
from vomkit.viewer.orientation import AXIS_VIEWS, axis_view, direction_letters, edge_letters
from vomkit.viewer.state import (
    SLIDERS,
    StructureItem,
    resolved_transfer_functions,
    scene_from_ui,
    slider_ranges,
    ui_from_scene,
)
from vomkit.viewer.worker import INTERACTIVE_SAMPLING, RenderWorker, coarse_scene
from vomkit.volume import Volume

ITEMS = [StructureItem(i, n, "#ffffff") for i, n in ((1, "a"), (2, "b"))]


@pytest.fixture(scope="module")
def small():
    return vomkit.sample(32)


# -- vomkit view takes render's scene options ------------------------------------------------

#: Options of ``render`` that are about its outputs, not the scene.
# What render has that view does not: its outputs, and where its one frame is cast (Dask
# workers for the bricks of one frame; the viewer casts in its own process).
RENDER_OUTPUTS = {"-o", "--output", "--buffers", "--save-scene", "-q", "--quiet", "-h", "--help",
                  "--workers", "--scheduler"}  # fmt: skip


def _options(parser) -> set[str]:
    return {o for a in parser._actions for o in a.option_strings}


def _subparser(name: str):
    from vomkit.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[name]


def test_view_accepts_every_scene_option_of_render():
    render, view = _options(_subparser("render")), _options(_subparser("view"))
    scene_options = render - RENDER_OUTPUTS
    assert len(scene_options) > 40  # the whole set, not a few
    assert scene_options <= view, sorted(scene_options - view)
    # the same definitions: same destinations, types and choices
    r = {a.dest: a for a in _subparser("render")._actions}
    v = {a.dest: a for a in _subparser("view")._actions}

    def shape(a):
        return (getattr(a.type, "__qualname__", a.type), a.choices, a.nargs, a.const, a.default)

    for dest, action in r.items():
        if set(action.option_strings) & scene_options:
            assert shape(v[dest]) == shape(action), dest


#: One value for every scene option of render (phantom: labels 1..5).
SCENE_ARGS = [
    "--sample", "phantom", "--size", "96x64", "--preset", "ct-bone", "--shift", "40",
    "--azimuth", "150", "--elevation", "20", "--roll", "5", "--zoom", "1.3", "--pan", "2,-3",
    "--projection", "orthographic", "--view-angle", "25", "--sample-distance", "0.7",
    "--opacity-threshold", "0.9", "--no-jitter", "--preintegrate", "--refine-depth",
    "--ambient", "0.2",
    "--diffuse", "0.8",
    "--specular", "0.3", "--shininess", "20", "--shade-at", "samples",
    "--background", "0.1,0.2,0.3",
    "--vicinity-size", "6", "--vicinity-factor", "3", "--vicinity-power", "1.5",
    "--vicinity-color", "1,0.9,0.9", "--occlusion", "hbao", "--occlusion-size-mm", "12",
    "--halo-size", "9", "--halo-weight", "2", "--halo-color", "0.2,0,0", "--halo-mode",
    "additive", "--halo-structures", "2,3", "--vicinity-structures", "1,2,3",
    "--structure-color", "2:1,0,0", "--backend", "cpu", "--crop", "-900,900,-900,900,-900,900",
]  # fmt: skip


def test_view_starts_from_the_scene_render_renders():
    from vomkit.cli import build_parser
    from vomkit.cli.commands import view_scene
    from vomkit.cli.scene_args import base_scene, load_volume, scene_from_args

    render_args = build_parser().parse_args(["render", *SCENE_ARGS])
    view_args = build_parser().parse_args(["view", *SCENE_ARGS])
    covered = {a for a in SCENE_ARGS if a.startswith("--")}
    scene_opts = _options(_subparser("render")) - RENDER_OUTPUTS
    # every scene option but the ones that conflict with one used here
    left = (
        scene_opts
        - covered
        - {
            "--tf",
            "--tf-name",
            "--scene",
            "--labels",
            "--structures",
            "--no-vicinity",
            "--no-halo",
            "--no-lighting",
        }
    )
    reader = ("--series", "--allow-gaps", "--spacing", "--shape", "--dtype", "--endian",
              "--offset", "--downsample", "--level", "--label-image", "--image", "--channel",
              "--time")  # fmt: skip
    assert {o for o in left if not o.startswith(reader)} == set()
    volume, path, labels = load_volume(render_args, base_scene(render_args))
    expected = scene_from_args(render_args, volume, path, labels)
    _, scene = view_scene(view_args)
    assert scene == expected
    assert scene.camera.azimuth == 150 and scene.halo.structures == (2, 3)
    assert scene.halo.structure_colors[2] == (1.0, 0.0, 0.0) and scene.size == (96, 64)
    flags = build_parser().parse_args(["view", "--no-halo", "--no-vicinity", "--no-lighting"])
    _, off = view_scene(flags)
    assert not off.halo.enabled and not off.vicinity.enabled and not off.lighting.enabled


def test_view_refuses_a_bad_scene_option_in_one_line(capsys):
    from vomkit.cli import main

    assert main(["view", "--no-browser", "--halo-size", "0"]) != 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--halo-size" in err


# -- sliders: ranges and typed values ---------------------------------------------------------


def test_slider_ranges_hold_the_starting_scene_and_refuse_values_outside():
    base = Scene(shift=2000.0, halo=HaloParams(size_px=100))
    ranges = slider_ranges(base)
    assert ranges["shift"][:2] == (-1500.0, 2000.0) and ranges["halo_size"][1] == 100
    assert slider_ranges(Scene()) == SLIDERS
    ui = ui_from_scene(base, ITEMS)
    assert scene_from_ui(ui, base, ITEMS) == base
    for key, value in (("halo_size", 101), ("shift", -1600.0), ("vicinity_size_mm", 150.0),
                       ("opacity_threshold", 0.01)):  # fmt: skip
        with pytest.raises(ParameterError, match=key):
            scene_from_ui({**ui, key: value}, base, ITEMS)
    typed = scene_from_ui({**ui, "halo_size": 15}, base, ITEMS)
    assert typed.halo.size_px == 15


# -- the picture area -------------------------------------------------------------------------


def test_area_size_reports_are_checked():
    assert check_area_size({"w": 640, "h": 480.5, "p": 2}) == (640.0, 480.5, 2.0)
    assert check_area_size({"w": 10, "h": 10}) == (10.0, 10.0, 1.0)
    for bad in (None, [], {"w": "1", "h": 2}, {"w": math.nan, "h": 2}, {"w": 1e9, "h": 2},
                {"w": 10, "h": 10, "p": 0}, {"w": 10, "h": 10, "p": True}, {"h": 10}):  # fmt: skip
        with pytest.raises(ParameterError):
            check_area_size(bad)


def test_full_quality_frames_are_lossless_png_and_reduced_ones_jpeg():
    from PIL import Image

    image = np.random.default_rng(1).integers(0, 256, (24, 40, 3), dtype=np.uint8)
    data, meta = encode_frame(image, False)
    assert meta["type"] == "image/png" and (meta["w"], meta["h"]) == (40, 24)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(data))), image)
    data, meta = encode_frame(image, True)
    assert meta["type"] == "image/jpeg" and Image.open(io.BytesIO(data)).format == "JPEG"


@pytest.mark.parametrize("shape", [(1, 1), (1, 300), (7, 5), (256, 256), (300, 129)])
def test_the_viewers_png_holds_exactly_the_frames_pixels(shape):
    from PIL import Image

    from vomkit.viewer.png import png_bytes

    rng = np.random.default_rng(sum(shape))
    image = rng.integers(0, 256, (*shape, 3), dtype=np.uint8)
    image[: shape[0] // 2] = image[: shape[0] // 2, :1]  # flat rows as well as noise
    for parts in (None, 1, 3):
        decoded = Image.open(io.BytesIO(png_bytes(image, parts=parts)))
        assert decoded.format == "PNG" and decoded.mode == "RGB"
        assert np.array_equal(np.asarray(decoded), image), parts
    with pytest.raises(ValueError, match="uint8"):
        png_bytes(image.astype(np.float32))


def test_view_refuses_a_bad_refine_delay_in_one_line(capsys):
    from vomkit.cli import main

    for bad in ("-1", "nan", "1e9"):
        assert main(["view", "--no-browser", "--refine-delay", bad]) != 0
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--refine-delay" in err, err


# -- level of detail --------------------------------------------------------------------------


def test_interactive_frames_are_coarser_and_the_still_frame_is_renders(small):
    out = Collector()
    worker = RenderWorker(small, out, refine_delay_s=0.05).start()
    try:
        worker.seconds_per_ray = 1.0  # pretend casting is slow: the smallest scale
        scene = Scene(size=(128, 96), halo=HaloParams(size_px=16))
        worker.submit(scene, interactive=True)
        fast, still = out.wait(2)
        assert fast.reduced and fast.scale == 1 / 3 and fast.image.shape == (32, 43, 3)
        assert not still.reduced and still.image.shape == (96, 128, 3)
        expected = vomkit.render(small, scene)
        assert np.array_equal(still.image, display.to_uint8(expected.image))
        # A re-shade-only change while a slider moves stays at full resolution.
        worker.submit(scene.replace(halo=HaloParams(size_px=5)), interactive=True)
        kept = out.wait(3)[2]
        assert not kept.reduced and not kept.recast and kept.image.shape == (96, 128, 3)
        time.sleep(0.2)
        assert len(out.results) == 3  # nothing to refine
    finally:
        worker.close()


def test_coarse_scene_doubles_the_ray_step_within_range():
    step = RaycastParams().sample_distance
    assert coarse_scene(Scene()).raycast_params.sample_distance == step * INTERACTIVE_SAMPLING
    wide = Scene(raycast_params=RaycastParams(sample_distance=3.0))
    assert coarse_scene(wide).raycast_params.sample_distance == 4.0


# -- orientation letters ----------------------------------------------------------------------

#: What a radiologist reads at the picture's edges (left, right, top, bottom) looking from
#: each side of the patient, with 3D Slicer's up vectors (superior up, except looking from
#: above or below, where the up vector is anterior).
AXIS_LETTERS = {
    "anterior": ("R", "L", "S", "I"),  # facing the patient: their right on our left
    "posterior": ("L", "R", "S", "I"),
    "left": ("A", "P", "S", "I"),  # their left side: the nose points to our left
    "right": ("P", "A", "S", "I"),
    "superior": ("L", "R", "A", "P"),  # from above: their right on our right
    "inferior": ("R", "L", "A", "P"),
}


def test_letters_of_the_six_axis_views(small):
    corners = small.bounds_world()
    for side, letters in AXIS_LETTERS.items():
        got = edge_letters(axis_view(Camera(zoom=2.0), side), corners)
        assert (got["left"], got["right"], got["top"], got["bottom"]) == letters, side
    assert set(AXIS_VIEWS) == set(AXIS_LETTERS)
    assert direction_letters((1, 0, 0)) == "R" and direction_letters((-1, 1, 0)) == "LA"
    assert direction_letters((0.1, -0.2, -1.0)) == "I"  # within 22.5 degrees: one letter
    assert direction_letters((0, 0, 0)) == ""


def _marker_volume(affine: np.ndarray) -> Volume:
    """A cube with bright blobs towards three faces of its voxel grid: +i, +j, +k."""
    n = 24
    data = np.zeros((n, n, n), np.float32)
    data[10:14, 10:14, 18:22] = 1.0  # +i (x index)
    data[10:14, 18:22, 10:14] = 1.0  # +j
    data[18:22, 10:14, 10:14] = 1.0  # +k
    return Volume(data=data, affine=affine)


def test_letters_follow_the_affine_in_rendered_pictures():
    # A flipped, rotated affine: +i points to the patient's Left, +j Superior, +k Anterior.
    affine = np.array([[-2, 0, 0, 10], [0, 0, 2, -5], [0, 2, 0, 3], [0, 0, 0, 1.0]])
    volume = _marker_volume(affine)
    tf = TransferFunction(color_points=((0, 1, 1, 1), (1, 1, 1, 1)),
                          opacity_points=((0.0, 0.0), (0.5, 0.0), (1.0, 1.0)))  # fmt: skip
    centres = {"L": (19.5, 11.5, 11.5), "S": (11.5, 19.5, 11.5), "A": (11.5, 11.5, 19.5)}
    blobs = {k: affine[:3, :3] @ np.array(v) + affine[:3, 3] for k, v in centres.items()}
    checked = 0
    for side in AXIS_VIEWS:
        camera = axis_view(Camera(projection="orthographic"), side)
        letters = edge_letters(camera, volume.bounds_world())
        scene = Scene(transfer_function=tf, size=(64, 64), camera=camera,
                      lighting=LightingParams(enabled=False))  # fmt: skip
        frame = vomkit.render(volume, scene)
        positions = view_geometry(volume, camera, (64, 64)).world_positions(frame.depth)
        for letter, world in blobs.items():
            edge = next((e for e, text in letters.items() if text == letter), None)
            if edge is None:
                continue  # seen end-on, along the view
            near = (np.linalg.norm(positions - world, axis=-1) < 7.0) & (frame.depth < 1.0)
            assert near.sum() > 5, (side, letter)
            r, c = np.argwhere(near).mean(axis=0)
            towards = {"left": c < 28, "right": c > 35, "top": r < 28, "bottom": r > 35}
            assert towards[edge], (side, letter, edge, r, c)
            checked += 1
    assert checked == 12  # two blobs across each of the six views


# -- the opacity curve ------------------------------------------------------------------------


def test_curve_points_are_checked():
    assert check_points([[0, 0], [100, 0.5], [100, 1]]) == ((0.0, 0.0), (100.0, 0.5), (100.0, 1.0))
    bad = [None, [], [[0, 0]] * (MAX_POINTS + 1), [[0, 2]], [[0, -0.1]], [[1, 0], [0, 1]],
           [[0, 0, 0]], [["0", 0]], [[math.inf, 0]], [[True, 0]], [[1e300, 0]],
           "[[0, 0]]"]  # fmt: skip
    for value in bad:
        with pytest.raises(ParameterError) as e:
            check_points(value)
        assert "\n" not in str(e.value) and len(str(e.value)) < 200


def test_histogram_counts_the_values(small):
    h = histogram(small, bins=16)
    assert (h["lo"], h["hi"]) == small.value_range and len(h["counts"]) == 16
    assert sum(h["counts"]) == small.data.size  # a small volume: every voxel
    assert h["counts"][0] > 0


def test_an_edited_curve_is_saved_in_the_scene_and_renders_the_same(small, tmp_path):
    base = Scene(size=(48, 48), transfer_function="ct-bone")
    tfs = resolved_transfer_functions(base, small.data)
    ui = ui_from_scene(base, [], transfer_functions=tfs)
    bone = preset("ct-bone")
    assert ui["opacity_points"] == [list(p) for p in bone.opacity_points]
    assert scene_from_ui(ui, base, [], transfer_functions=tfs).transfer_function == "ct-bone"
    points = [[-3024.0, 0.0], [100.0, 0.0], [400.0, 0.7], [3071.0, 0.9]]
    scene = scene_from_ui({**ui, "opacity_points": points}, base, [], transfer_functions=tfs)
    tf = scene.transfer_function
    assert isinstance(tf, TransferFunction) and tf.opacity_points == tuple(map(tuple, points))
    assert tf.color_points == bone.color_points and tf.name == "ct-bone (edited)"
    assert edited(tf, tf.opacity_points) is tf
    path = tmp_path / "edited.json"
    save_scene(scene, path)
    assert json.loads(path.read_text())["transfer_function"]["opacity_points"] == points
    assert load_scene(path) == scene
    # The saved file shows as "custom" with its own points when the viewer opens it again.
    again = ui_from_scene(load_scene(path), [], transfer_functions=resolved_transfer_functions(
        load_scene(path), small.data))  # fmt: skip
    assert again["preset"] == "custom" and again["opacity_points"] == points
    a = vomkit.render(small, scene).image
    b = vomkit.render(small, base).image
    assert np.abs(a - b).max() > 0.05  # the edit shows


def test_the_auto_curve_needs_the_volume_to_be_edited(small):
    ui = ui_from_scene(Scene(), [])
    assert ui["opacity_points"] == []
    with pytest.raises(ParameterError, match="auto"):
        scene_from_ui({**ui, "opacity_points": [[0, 0], [1, 1]]}, Scene(), [])
    tfs = resolved_transfer_functions(Scene(), small.data)
    edited_auto = scene_from_ui({**ui, "opacity_points": [[0, 0], [1, 1]]}, Scene(), [],
                                transfer_functions=tfs)  # fmt: skip
    assert edited_auto.transfer_function.opacity_points == ((0.0, 0.0), (1.0, 1.0))


# -- snapshots --------------------------------------------------------------------------------


def test_snapshot_scene_scales_the_view_to_the_chosen_side():
    view = Scene(size=(400, 300), halo=HaloParams(size_px=12),
                 vicinity=VicinityParams(size_px=10))  # fmt: skip
    big = snapshot_scene(view, 4096)
    assert big.size == (4096, 3072) and big.camera == view.camera
    assert big.halo.size_px == 123 and big.vicinity.size_px == 102
    assert snapshot_scene(view, 200).size == (200, 150)
    for bad in (MAX_SNAPSHOT_EDGE + 1, 8, 100.5, "512", True, None):
        with pytest.raises(ParameterError, match="snapshot_edge"):
            snapshot_scene(view, bad)
