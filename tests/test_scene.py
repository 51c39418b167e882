"""Scenes: every parameter of a rendering, round-tripped through JSON."""

from __future__ import annotations

import dataclasses
import json

import pytest
from _helpers import full_scene

import vomkit
from vomkit import TransferFunction, VomkitError
from vomkit.scene import Scene, load_scene, save_scene
from vomkit.transfer import preset


@pytest.fixture(scope="module")
def phantom() -> vomkit.Volume:
    return vomkit.sample(64)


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
    tf_defaults = {f.name: f.default for f in dataclasses.fields(TransferFunction)}
    for sub in ("shift", "name", "description"):  # the fields with a default
        assert getattr(full.transfer_function, sub) != tf_defaults[sub], sub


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
