"""Scenes: every parameter of a rendering, round-tripped through JSON."""

from __future__ import annotations

import json

import pytest

import vomkit
from vomkit import (
    Camera,
    HaloParams,
    LightingParams,
    RaycastParams,
    TransferFunction,
    VicinityParams,
    VomkitError,
)
from vomkit.scene import Scene, load_scene, save_scene
from vomkit.transfer import preset


@pytest.fixture(scope="module")
def phantom() -> vomkit.Volume:
    return vomkit.sample(64)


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
        raycast_params=RaycastParams(
            sample_distance=0.75,
            opacity_threshold=0.8,
            termination=0.9,
            id_search=1.0,
            jitter=False,
            skip_empty=False,
            level=2,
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
        crop=(-12.5, 40.0, -80.0, 0.0, 3.0, 3.5),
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


def test_scenes_of_another_version_or_with_old_keys_are_refused():
    old = full_scene().to_dict()
    old["vomkit_scene"] = 1
    with pytest.raises(VomkitError, match="unsupported scene version"):
        Scene.from_dict(old)
    del old["vomkit_scene"]
    old["shading"] = old.pop("lighting")
    with pytest.raises(VomkitError, match="unknown scene keys.*shading"):
        Scene.from_dict(old)
    assert not hasattr(full_scene(), "shading") and not hasattr(full_scene(), "raycast")
    assert full_scene().to_dict()["vomkit_scene"] == 2
