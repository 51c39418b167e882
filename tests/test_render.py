"""The Python API: ``render`` chains the stages, ``shade`` re-applies the VOM effects only.

Everything runs on the small built-in phantom (``vomkit.sample(64)``) at 64 x 64 pixels or less.
"""

from __future__ import annotations

import importlib
import json
from dataclasses import replace

import numpy as np
import pytest
from _helpers import changed, within

import vomkit
from vomkit import (
    Camera,
    Frame,
    HaloParams,
    LightingParams,
    ParameterError,
    RaycastParams,
    TransferFunction,
    VicinityParams,
    VomkitError,
)
from vomkit.phantom import BRAIN, SKIN, SKULL, VENTRICLES, VESSELS
from vomkit.scene import Scene, load_scene, save_scene
from vomkit.transfer import load_transfer_function, preset, save_transfer_function
from vomkit.vom import over_background

SIZE = (64, 64)
NO_VICINITY = VicinityParams(enabled=False)
NO_HALO = HaloParams(enabled=False)


@pytest.fixture(scope="module")
def phantom() -> vomkit.Volume:
    return vomkit.sample(64)


@pytest.fixture(scope="module")
def frame(phantom) -> Frame:
    return vomkit.render(phantom, size=SIZE)


# --- the frame ---------------------------------------------------------------------------------


def test_phantom_has_the_documented_structures(phantom):
    assert phantom.label_ids() == [SKIN, SKULL, BRAIN, VENTRICLES, VESSELS] == [1, 2, 3, 4, 5]
    names = {s.id: s.name for s in phantom.structures}
    assert names == {1: "skin", 2: "skull", 3: "brain", 4: "ventricles", 5: "vessels"}


def test_frame_buffers_have_documented_shapes_dtypes_and_ranges(frame):
    w, h = SIZE
    assert frame.color.shape == (h, w, 4) and frame.color.dtype == np.float32
    assert frame.depth.shape == (h, w) and frame.depth.dtype == np.float32
    assert frame.ids.shape == (h, w) and frame.ids.dtype == np.int32
    assert frame.image.shape == (h, w, 3) and frame.image.dtype == np.float32
    assert 0.0 <= frame.image.min() and frame.image.max() <= 1.0
    assert 0.0 <= frame.color.min() and frame.color.max() <= 1.0 + 1e-6

    fg = frame.depth < 1.0
    assert 0 < fg.sum() < fg.size, "the phantom should cover some, not all, of the frame"
    assert np.all(frame.depth[~fg] == 1.0), "background depth must be exactly 1.0"
    assert 0.0 <= frame.depth.min()
    assert np.all(frame.ids[~fg] == 0), "background pixels carry id 0"
    assert set(np.unique(frame.ids)) <= {0, 1, 2, 3, 4, 5}
    assert VESSELS in frame.ids, "some vessels should be visible from the front"
    assert set(frame.timings) >= {"raycast", "vom"}
    assert frame.vicinity == VicinityParams() and frame.halo == HaloParams()
    assert frame.background == (1.0, 1.0, 1.0)


def test_size_is_width_by_height(phantom):
    f = vomkit.render(phantom, size=(40, 24))
    assert f.depth.shape == (24, 40) and f.image.shape == (24, 40, 3)
    assert f.color.shape == (24, 40, 4) and f.ids.shape == (24, 40)


def test_unshaded_color_is_premultiplied(phantom):
    # Phong specular light may lift a lit channel above alpha; unshaded colors cannot
    f = vomkit.render(phantom, size=(32, 32), lighting=LightingParams(enabled=False))
    assert np.all(f.color[..., :3] <= f.color[..., 3:4] + 1e-6)
    assert np.all(f.color[f.depth == 1.0][:, 3] < RaycastParams().opacity_threshold)


def test_frame_buffers_property_returns_the_same_arrays(frame):
    b = frame.buffers
    assert b.color is frame.color and b.depth is frame.depth and b.ids is frame.ids


def test_transfer_function_given_as_name_object_or_auto_agree(phantom):
    by_name = vomkit.render(phantom, size=(32, 32), transfer_function="ct-bone")
    by_object = vomkit.render(phantom, size=(32, 32), transfer_function=preset("ct-bone"))
    auto = vomkit.render(phantom, size=(32, 32))  # the phantom is HU: auto picks ct-bone
    assert np.array_equal(by_name.image, by_object.image)
    assert np.array_equal(by_name.image, auto.image)
    other = vomkit.render(phantom, size=(32, 32), transfer_function="ct-skin-bone")
    assert not np.array_equal(by_name.color, other.color)


def test_render_rejects_unknown_preset_and_bad_size(phantom):
    with pytest.raises(VomkitError, match="nope"):
        vomkit.render(phantom, size=(16, 16), transfer_function="nope")
    with pytest.raises(ParameterError):
        vomkit.render(phantom, size=(0, 16))
    with pytest.raises(ParameterError):
        vomkit.render(phantom, size=(16, 16), background=(2.0, 0.0, 0.0))


# --- shade: the effects on kept buffers --------------------------------------------------------


def test_shade_with_the_frames_own_parameters_reproduces_its_image(frame):
    assert np.array_equal(vomkit.reshade(frame), frame.image)
    again = vomkit.reshade(frame, vicinity=frame.vicinity, halo=frame.halo, background=(1, 1, 1))
    assert np.array_equal(again, frame.image)


def test_shade_with_new_parameters_changes_the_image_without_casting_rays(
    phantom, frame, monkeypatch
):
    def no_rays(*args, **kwargs):
        raise AssertionError("shade must not cast rays")

    # ``vomkit.render`` and ``vomkit.raycast`` are the functions; patch the modules
    monkeypatch.setattr(
        importlib.import_module("vomkit.raycast.numba_backend"), "raycast_numba", no_rays
    )
    monkeypatch.setattr(
        importlib.import_module("vomkit.raycast.reference"), "raycast_reference", no_rays
    )
    monkeypatch.setattr(importlib.import_module("vomkit.render"), "raycast", no_rays)
    monkeypatch.setattr(vomkit, "raycast", no_rays)
    with pytest.raises(AssertionError, match="must not cast"):  # the patch is in effect
        vomkit.render(phantom, size=(8, 8))
    variants = {
        "halo size": dict(halo=HaloParams(size_px=4)),
        "halo color": dict(halo=HaloParams(color=(1.0, 0.0, 0.0))),
        "halo weight": dict(halo=HaloParams(weight=0.5)),
        "halo mode": dict(halo=HaloParams(mode="additive", color=(0.0, 0.0, 1.0))),
        "vicinity size": dict(vicinity=VicinityParams(size_px=3)),
        "vicinity factor": dict(vicinity=VicinityParams(factor=10.0)),
        "vicinity power": dict(vicinity=VicinityParams(power=2.0)),
        "vicinity color": dict(vicinity=VicinityParams(color=(0.0, 1.0, 1.0))),
        "both off": dict(vicinity=NO_VICINITY, halo=NO_HALO),
        "background": dict(background=(0.0, 0.0, 0.0)),
    }
    for what, kw in variants.items():
        image = vomkit.reshade(frame, **kw)
        assert image.shape == frame.image.shape and image.dtype == np.float32, what
        assert 0.0 <= image.min() and image.max() <= 1.0, what
        assert not np.array_equal(image, frame.image), f"{what} should change the image"
    # and the frame's own parameters still give its image back
    assert np.array_equal(vomkit.reshade(frame), frame.image)


def test_both_effects_off_is_the_color_over_the_background(frame):
    for bg in ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (0.2, 0.4, 0.6)):
        image = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO, background=bg)
        expected = over_background(frame.color, bg).astype(np.float32)
        assert np.array_equal(image, expected)
        assert np.allclose(image[frame.color[..., 3] == 0], bg)


def test_render_with_both_effects_off_is_the_color_over_the_background(phantom):
    f = vomkit.render(
        phantom, size=(32, 32), vicinity=NO_VICINITY, halo=NO_HALO, background=(0, 0, 0)
    )
    assert np.array_equal(f.image, over_background(f.color, (0, 0, 0)).astype(np.float32))


def test_vicinity_shading_darkens_foreground_only(frame):
    plain = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    shaded = vomkit.reshade(frame, halo=NO_HALO)
    diff = changed(plain, shaded)
    assert diff.any()
    assert np.all(frame.depth[diff] < 1.0), "vicinity shading acts on foreground pixels"
    assert np.all(shaded <= plain), "a white vicinity color only darkens"


def test_halos_change_background_only_and_stay_near_the_object(frame):
    plain = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    halo = HaloParams(size_px=5)
    haloed = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=halo)
    diff = changed(plain, haloed)
    assert diff.any()
    assert np.all(frame.depth[diff] == 1.0), "halos act on background pixels"
    assert np.all(within(frame.depth < 1.0, halo.size_px)[diff])
    assert np.all(haloed <= plain), "a black halo only darkens"


def test_zero_weight_halo_and_zero_factor_vicinity_change_nothing(frame):
    plain = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    zero = vomkit.reshade(frame, vicinity=VicinityParams(factor=0.0), halo=HaloParams(weight=0.0))
    assert np.array_equal(zero, plain)


def test_halos_restricted_to_a_structure_change_fewer_pixels(frame):
    plain = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    everywhere = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=HaloParams(size_px=6))
    vessels = vomkit.reshade(
        frame, vicinity=NO_VICINITY, halo=HaloParams(size_px=6, structures=(VESSELS,))
    )
    all_changed, vessel_changed = changed(plain, everywhere), changed(plain, vessels)
    assert 0 < vessel_changed.sum() < all_changed.sum()
    selected = (frame.depth < 1.0) & (frame.ids == VESSELS)
    assert not vessel_changed[selected].any(), "the selected structure itself gets no halo"
    assert np.all(within(selected, 6)[vessel_changed]), "halos lie around the selection"


def test_structure_selection_through_render(phantom):
    kw = dict(size=(48, 48), vicinity=NO_VICINITY)
    plain = vomkit.render(phantom, halo=NO_HALO, **kw)
    everywhere = vomkit.render(phantom, halo=HaloParams(size_px=6), **kw)
    vessels = vomkit.render(phantom, halo=HaloParams(size_px=6, structures=(VESSELS,)), **kw)
    assert np.array_equal(plain.color, vessels.color), "selection does not change the color map"
    n_all = changed(plain.image, everywhere.image).sum()
    n_vessels = changed(plain.image, vessels.image).sum()
    assert 0 < n_vessels < n_all


def test_vicinity_restricted_to_a_structure_changes_only_that_structure(frame):
    plain = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    skull = vomkit.reshade(frame, vicinity=VicinityParams(structures=(SKULL,)), halo=NO_HALO)
    diff = changed(plain, skull)
    assert diff.any()
    assert np.all(frame.ids[diff] == SKULL)


def test_structure_halo_color_tints_the_halo(frame):
    plain = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    red = HaloParams(structures=(VESSELS,), structure_colors={VESSELS: (1.0, 0.0, 0.0)})
    image = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=red)
    diff = changed(plain, image)
    assert diff.any()
    # blending towards red never lowers the red channel and lowers green and blue
    assert np.all(image[diff][:, 0] >= plain[diff][:, 0] - 1e-6)
    assert np.all(image[diff][:, 1:] < plain[diff][:, 1:])
    assert np.allclose(image[diff & (frame.color[..., 3] == 0)][:, 0], 1.0)


def test_additive_halos_add_the_halo_color(frame):
    black = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=NO_HALO, background=(0, 0, 0))
    blue = HaloParams(mode="additive", color=(0.0, 0.0, 1.0))
    image = vomkit.reshade(frame, vicinity=NO_VICINITY, halo=blue, background=(0, 0, 0))
    diff = changed(black, image)
    assert diff.any()
    assert np.all(image[diff][:, 2] > black[diff][:, 2])
    assert np.array_equal(image[..., :2], black[..., :2])


# --- transfer functions and scenes -------------------------------------------------------------


def test_transfer_function_json_round_trip(tmp_path):
    tf = TransferFunction(
        name="mine",
        description="a test ramp",
        shift=12.5,
        color_points=[(-100, 0.1, 0.2, 0.3), (0, 0.5, 0.5, 0.5), (400.25, 1.0, 0.9, 0.8)],
        opacity_points=[(-100, 0.0), (50, 0.3), (400.25, 0.9)],
    )
    path = tmp_path / "tf.json"
    save_transfer_function(tf, path)
    assert json.loads(path.read_text())["name"] == "mine"
    back = load_transfer_function(path)
    assert back == tf
    values = np.linspace(-200, 500, 101)
    assert np.array_equal(back.evaluate(values), tf.evaluate(values))
    for name in vomkit.preset_names():
        save_transfer_function(preset(name), tmp_path / f"{name}.json")
        assert load_transfer_function(tmp_path / f"{name}.json") == preset(name)
    assert not list(tmp_path.glob(".*")), "no temporary file is left behind"


def test_loading_a_bad_transfer_function_names_the_file(tmp_path):
    missing = tmp_path / "missing.json"
    with pytest.raises(VomkitError, match="missing.json"):
        load_transfer_function(missing)
    bad = tmp_path / "bad.json"
    bad.write_text('{"color_points": [[0, 2, 0, 0]], "opacity_points": [[0, 1]]}')
    with pytest.raises(VomkitError, match="bad.json"):
        load_transfer_function(bad)


def full_scene() -> Scene:
    """A Scene with every parameter away from its default."""
    tf = TransferFunction(
        name="custom",
        color_points=[(0, 0.1, 0.2, 0.3), (300, 0.9, 0.8, 0.7)],
        opacity_points=[(0, 0.0), (300, 0.6)],
        shift=-20.0,
    )
    return Scene(
        volume="scan.nii.gz",
        labels="labels.nii.gz",
        transfer_function=tf,
        shift=150.0,
        size=(96, 64),
        camera=Camera(
            azimuth=30,
            elevation=-20,
            roll=5,
            zoom=1.5,
            pan=(3.0, -4.0),
            projection="orthographic",
            view_angle=40,
        ),
        raycast=RaycastParams(
            sample_distance=0.75,
            opacity_threshold=0.8,
            termination=0.9,
            id_search=1.0,
            jitter=False,
            skip_empty=False,
        ),
        lighting=LightingParams(
            enabled=False,
            ambient=0.3,
            diffuse=0.5,
            specular=0.7,
            shininess=20,
            light_azimuth=10,
            light_elevation=15,
        ),
        vicinity=VicinityParams(
            enabled=False,
            size_px=7,
            factor=2.5,
            power=1.5,
            color=(0.5, 0.6, 0.7),
            structures=(3, 2),
            operator="vom-plane",
            size_mm=12.0,
        ),
        halo=HaloParams(
            enabled=False,
            size_px=9,
            weight=1.25,
            color=(0.1, 0.2, 0.3),
            mode="additive",
            structures=(5,),
            structure_colors={5: (1.0, 0.0, 0.0), 2: (0.0, 1.0, 0.0)},
        ),
        background=(0.25, 0.5, 0.75),
    )


@pytest.mark.parametrize(
    "scene",
    [Scene(), full_scene(), full_scene().replace(transfer_function="ct-vessels")],
    ids=["default", "full", "preset"],
)
def test_scene_dict_round_trip_keeps_every_parameter(scene):
    back = Scene.from_dict(scene.to_dict())
    assert back == scene
    for name in scene.__dataclass_fields__:
        assert getattr(back, name) == getattr(scene, name), name
    via_json = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert via_json == scene
    assert via_json.halo.structure_colors == scene.halo.structure_colors


def test_full_scene_sets_every_parameter():
    """So that the round trips above cover every field, nested ones included."""
    full, default = full_scene(), Scene()
    for name in Scene.__dataclass_fields__:
        a, b = getattr(full, name), getattr(default, name)
        assert a != b, name
        for sub in getattr(type(a), "__dataclass_fields__", {}):
            if name != "transfer_function":
                assert getattr(a, sub) != getattr(b, sub), f"{name}.{sub}"


def test_scene_file_round_trip(tmp_path):
    scene = full_scene()
    save_scene(scene, tmp_path / "scene.json")
    assert load_scene(tmp_path / "scene.json") == scene
    assert [p.name for p in tmp_path.iterdir()] == ["scene.json"]


def test_scene_resolve_tf_applies_the_shift(phantom):
    scene = Scene(transfer_function="ct-bone", shift=100.0)
    tf = scene.resolve_tf(phantom.data)
    assert tf.shift == preset("ct-bone").shift + 100.0
    assert Scene().resolve_tf(phantom.data) == preset("ct-bone")  # HU data: auto is ct-bone


def test_scene_from_dict_rejects_unknown_keys_and_versions():
    with pytest.raises(VomkitError, match="bogus"):
        Scene.from_dict({"bogus": 1})
    with pytest.raises(VomkitError, match="version"):
        Scene.from_dict({"vomkit_scene": 99})
    with pytest.raises(VomkitError):
        Scene.from_dict({"halo": {"mode": "x"}})
    with pytest.raises(VomkitError):
        Scene.from_dict({"vicinity": {"unknown_key": 1}})


# --- parameter validation ----------------------------------------------------------------------

BAD_PARAMETERS = {
    "halo mode": lambda: HaloParams(mode="x"),
    "halo size 0": lambda: HaloParams(size_px=0),
    "halo size fractional": lambda: HaloParams(size_px=2.5),
    "halo size too big": lambda: HaloParams(size_px=1000),
    "halo weight negative": lambda: HaloParams(weight=-1),
    "halo color out of range": lambda: HaloParams(color=(1.5, 0, 0)),
    "halo color two numbers": lambda: HaloParams(color=(1, 0)),
    "halo color text": lambda: HaloParams(color="red"),
    "halo structure 0": lambda: HaloParams(structures=(0,)),
    "halo structures empty": lambda: HaloParams(structures=()),
    "halo structure color bad": lambda: HaloParams(structure_colors={5: (2, 0, 0)}),
    "halo structure color id": lambda: HaloParams(structure_colors={"x": (1, 0, 0)}),
    "vicinity size 0": lambda: VicinityParams(size_px=0),
    "vicinity size bool": lambda: VicinityParams(size_px=True),
    "vicinity factor negative": lambda: VicinityParams(factor=-1),
    "vicinity factor nan": lambda: VicinityParams(factor=float("nan")),
    "vicinity power 0": lambda: VicinityParams(power=0),
    "vicinity color out of range": lambda: VicinityParams(color=(0, -0.1, 0)),
    "vicinity color nan": lambda: VicinityParams(color=(0, float("nan"), 0)),
    "vicinity structures text": lambda: VicinityParams(structures=("a",)),
    "camera zoom 0": lambda: Camera(zoom=0),
    "camera zoom negative": lambda: Camera(zoom=-1),
    "camera elevation": lambda: Camera(elevation=95),
    "camera projection": lambda: Camera(projection="fisheye"),
    "camera view angle": lambda: Camera(view_angle=0),
    "camera azimuth inf": lambda: Camera(azimuth=float("inf")),
    "camera pan three numbers": lambda: Camera(pan=(1, 2, 3)),
    "raycast sample distance 0": lambda: RaycastParams(sample_distance=0),
    "raycast opacity threshold": lambda: RaycastParams(opacity_threshold=1.5),
    "raycast id search": lambda: RaycastParams(id_search=-1),
    "shading shininess": lambda: LightingParams(shininess=0),
    "shading ambient": lambda: LightingParams(ambient=3),
    "scene size": lambda: Scene(size=(0, 10)),
    "scene background": lambda: Scene(background=(0, 0, 2)),
    "scene shift": lambda: Scene(shift="x"),
    "tf decreasing": lambda: TransferFunction(
        color_points=[(1, 0, 0, 0), (0, 1, 1, 1)], opacity_points=[(0, 0)]
    ),
    "tf opacity out of range": lambda: TransferFunction(
        color_points=[(0, 0, 0, 0)], opacity_points=[(0, 1.5)]
    ),
}


@pytest.mark.parametrize("make", BAD_PARAMETERS.values(), ids=BAD_PARAMETERS.keys())
def test_bad_parameters_raise_parameter_error(make):
    with pytest.raises(ParameterError):
        make()


def test_non_numeric_camera_pan_raises_parameter_error():
    with pytest.raises(ParameterError):
        Camera(pan=("a", "b"))


def test_parameters_are_frozen_and_replaceable():
    halo = HaloParams()
    with pytest.raises(AttributeError):
        halo.size_px = 3  # type: ignore[misc]
    assert replace(halo, size_px=3).size_px == 3
    with pytest.raises(ParameterError):
        replace(halo, mode="x")
    with pytest.raises(TypeError):
        HaloParams(12)  # type: ignore[misc]  # keyword-only


def test_good_parameters_are_normalised():
    v = VicinityParams(size_px=5.0, color=[1, 0, 0], structures=[3, 2, 3])
    assert v.size_px == 5 and isinstance(v.size_px, int)
    assert v.color == (1.0, 0.0, 0.0) and v.structures == (2, 3)
    h = HaloParams(structure_colors={"5": [0, 1, 0]})
    assert h.structure_colors == {5: (0.0, 1.0, 0.0)}
    assert RaycastParams(opacity_threshold=0.995, termination=0.99).termination == 0.995
