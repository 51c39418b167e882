"""Scene JSON and transfer-function files: any wrong type, out-of-range value, missing or
unknown key is one line naming the file and the field (a VomkitError), never a traceback from
deep inside; every other file loads.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from _helpers import full_scene
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vomkit.errors import VomkitError
from vomkit.scene import Scene, load_scene
from vomkit.transfer import TransferFunction, preset
from vomkit.transfer_files import load_transfer_function

FUZZ = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
GROUPS = ("camera", "raycast_params", "lighting", "vicinity", "halo")
TOP = ("volume", "labels", "transfer_function", "shift", "size", "background", "crop")
# Fields holding text: a number is their wrong type; every other field refuses a string.
TEXT_FIELDS = {
    "volume",
    "labels",
    "projection",
    "operator",
    "mode",
    "name",
    "description",
    "shade_at",
}


def valid_scene() -> dict:
    d = Scene(volume="scan.nii.gz", transfer_function=preset("ct-bone")).to_dict()
    d["halo"]["structures"] = [1, 2]
    d["halo"]["structure_colors"] = {"1": [1.0, 0.0, 0.0]}
    return json.loads(json.dumps(d))


def valid_tf() -> dict:
    return json.loads(json.dumps(preset("ct-bone").to_dict()))


def leaves(d: dict) -> list[tuple[str, ...]]:
    """Paths of the fields of a scene (groups one level deep, the transfer function too)."""
    out = []
    for key, value in d.items():
        if key == "vomkit_scene":
            continue
        if isinstance(value, dict) and key != "transfer_function":
            out.extend((key, field) for field in value)
        elif key == "transfer_function":
            out.extend((key, field) for field in value)
        else:
            out.append((key,))
    return out


SCENE_LEAVES = leaves(valid_scene())
TF_LEAVES = [(k,) for k in valid_tf()]


def with_value(d: dict, path: tuple[str, ...], value) -> dict:
    d = json.loads(json.dumps(d))
    target = d
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return d


def write(tmp: Path, d, name: str = "scene.json") -> Path:
    path = tmp / name
    path.write_text(json.dumps(d))
    return path


def assert_names(err: BaseException, path: Path, *names: str) -> None:
    """One line, starting with the file, naming each of ``names``, raised from None."""
    message = str(err)
    assert isinstance(err, VomkitError), repr(err)
    assert message.startswith(f"{path}: "), message
    assert "\n" not in message, message
    for name in names:
        assert name in message, (name, message)
    assert err.__cause__ is None
    assert err.__context__ is None or err.__suppress_context__


def wrong_type(field: str):
    return 5 if field in TEXT_FIELDS else "wrong"


def test_the_valid_files_load(tmp_path):
    scene = load_scene(write(tmp_path, valid_scene()))
    assert scene.halo.structure_colors == {1: (1.0, 0.0, 0.0)}
    assert isinstance(load_transfer_function(write(tmp_path, valid_tf())), TransferFunction)


@pytest.mark.parametrize("path", SCENE_LEAVES, ids=".".join)
def test_every_scene_field_of_the_wrong_type_is_named(tmp_path, path):
    file = write(tmp_path, with_value(valid_scene(), path, wrong_type(path[-1])))
    with pytest.raises(VomkitError) as info:
        load_scene(file)
    assert_names(info.value, file, *path)


OUT_OF_RANGE = {
    ("shift",): math.nan,
    ("size",): [0, 16],
    ("background",): [2, 0, 0],
    ("camera", "azimuth"): math.inf,
    ("camera", "elevation"): 91,
    ("camera", "roll"): -math.inf,
    ("camera", "zoom"): 0,
    ("camera", "pan"): [math.nan, 0],
    ("camera", "projection"): "fisheye",
    ("camera", "view_angle"): 0.5,
    ("raycast_params", "sample_distance"): 9,
    ("raycast_params", "opacity_threshold"): 1.5,
    ("raycast_params", "termination"): 0,
    ("raycast_params", "id_search"): 99,
    ("raycast_params", "jitter"): 2,
    ("raycast_params", "skip_empty"): -1,
    ("raycast_params", "preintegrate"): "yes",
    ("raycast_params", "refine_depth"): "no",
    ("raycast_params", "level"): -1,
    ("lighting", "enabled"): 3,
    ("lighting", "ambient"): 2.5,
    ("lighting", "diffuse"): -1,
    ("lighting", "specular"): 10**400,
    ("lighting", "shininess"): 0.5,
    ("lighting", "light_azimuth"): 400,
    ("lighting", "light_elevation"): -91,
    ("lighting", "shade_at"): "everywhere",
    ("vicinity", "enabled"): 2,
    ("vicinity", "size_px"): 0,
    ("vicinity", "factor"): 101,
    ("vicinity", "power"): 0,
    ("vicinity", "color"): [0, 0, -0.5],
    ("vicinity", "structures"): [0],
    ("vicinity", "operator"): "magic",
    ("vicinity", "size_mm"): -1,
    ("halo", "enabled"): 7,
    ("halo", "size_px"): 257,
    ("halo", "weight"): -0.1,
    ("halo", "color"): [0, 0],
    ("halo", "mode"): "subtract",
    ("halo", "structures"): [-3],
    ("halo", "structure_colors"): {"0": [1, 1, 1]},
    ("transfer_function", "color_points"): [[0, 2, 0, 0]],
    ("transfer_function", "opacity_points"): [[1, 0.5], [0, 0.5]],
    ("transfer_function", "shift"): math.inf,
    ("transfer_function", "name"): None,
    ("transfer_function", "description"): ["a", "b"],
    ("volume",): ["a.nii"],
    ("labels",): {"path": "l.nii"},
    ("crop",): [0, 10, 5, 5, 0, 1],
    ("transfer_function",): 3,
}


def test_every_scene_field_has_an_out_of_range_case():
    assert sorted(OUT_OF_RANGE) == sorted(SCENE_LEAVES + [("transfer_function",)])


@pytest.mark.parametrize(("path", "value"), OUT_OF_RANGE.items(), ids=lambda v: str(v)[:30])
def test_every_scene_field_out_of_range_is_named(tmp_path, path, value):
    file = write(tmp_path, with_value(valid_scene(), path, value))
    with pytest.raises(VomkitError) as info:
        load_scene(file)
    assert_names(info.value, file, *path)


# The transfer function's points have no default (the next test); every other key has one.
OPTIONAL = [
    p
    for p in [*SCENE_LEAVES, *((k,) for k in GROUPS), ("transfer_function",)]
    if p[-1] not in ("color_points", "opacity_points")
]


def default_of(path: tuple[str, ...]):
    """The value a scene takes for the field at ``path`` when its key is missing."""
    if path[0] == "transfer_function" and len(path) == 2:
        (field,) = (f for f in dataclasses.fields(TransferFunction) if f.name == path[1])
        return field.default
    value = getattr(Scene(), path[0])
    return getattr(value, path[1]) if len(path) == 2 else value


@pytest.mark.parametrize("path", OPTIONAL, ids=".".join)
def test_a_missing_scene_key_takes_its_default(tmp_path, path):
    full = full_scene()  # every field away from its default: a kept value would show
    d = json.loads(json.dumps(full.to_dict()))
    target = d if len(path) == 1 else d[path[0]]
    del target[path[-1]]
    scene = load_scene(write(tmp_path, d))

    def field(s):
        value = getattr(s, path[0])
        return getattr(value, path[1]) if len(path) == 2 else value

    assert field(scene) == default_of(path) != field(full)


@pytest.mark.parametrize("key", ["color_points", "opacity_points"])
def test_a_missing_transfer_function_key_is_named(tmp_path, key):
    d = valid_scene()
    del d["transfer_function"][key]
    file = write(tmp_path, d)
    with pytest.raises(VomkitError) as info:
        load_scene(file)
    assert_names(info.value, file, "transfer_function", key)
    tf = valid_tf()
    del tf[key]
    file = write(tmp_path, tf, "tf.json")
    with pytest.raises(VomkitError) as info:
        load_transfer_function(file)
    assert_names(info.value, file, key)


@pytest.mark.parametrize("where", [(), *((g,) for g in GROUPS), ("transfer_function",)])
def test_an_unknown_key_is_named(tmp_path, where):
    d = valid_scene()
    (d[where[0]] if where else d)["colour"] = 1
    file = write(tmp_path, d)
    with pytest.raises(VomkitError) as info:
        load_scene(file)
    assert_names(info.value, file, *where, "colour")


def test_a_group_s_bad_field_is_named_with_its_group(tmp_path):
    file = write(tmp_path, {"raycast_params": {"sample_distance": 9}})
    with pytest.raises(VomkitError) as info:
        load_scene(file)
    assert_names(info.value, file, "raycast_params.sample_distance")
    file = write(tmp_path, {"lighting": {"ambient": "x"}})
    with pytest.raises(VomkitError) as info:
        load_scene(file)
    assert_names(info.value, file, "lighting.ambient")
    assert load_scene(write(tmp_path, {"lighting": {"ambient": 0.3}})).lighting.ambient == 0.3


@pytest.mark.parametrize(
    ("content", "problem"),
    [("[1, 2]", "a scene must be a JSON object"), ("{", r"not valid JSON \(line 1")],
)
def test_not_a_scene_object(tmp_path, content, problem):
    file = tmp_path / "scene.json"
    file.write_text(content)
    with pytest.raises(VomkitError, match=problem) as info:
        load_scene(file)
    assert_names(info.value, file)
    with pytest.raises(VomkitError) as info:
        load_scene(write(tmp_path, {"vomkit_scene": "two"}))
    assert_names(info.value, tmp_path / "scene.json", "vomkit_scene")


@pytest.mark.parametrize("path", TF_LEAVES, ids=".".join)
def test_every_transfer_function_field_of_the_wrong_type_is_named(tmp_path, path):
    file = write(tmp_path, with_value(valid_tf(), path, wrong_type(path[-1])), "tf.json")
    with pytest.raises(VomkitError) as info:
        load_transfer_function(file)
    assert_names(info.value, file, *path)


# --- property-based: any JSON value in any field -------------------------------------------------

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)


def _scene_or_named_error(file: Path, *names: str) -> None:
    try:
        scene = load_scene(file)
    except VomkitError as err:
        assert_names(err, file, *names)
        return
    assert isinstance(scene, Scene)


@FUZZ
@given(path=st.sampled_from(SCENE_LEAVES), value=json_values)
def test_any_value_in_any_scene_field(tmp_path_factory, path, value):
    file = write(tmp_path_factory.mktemp("scene"), with_value(valid_scene(), path, value))
    _scene_or_named_error(file, *path)


@FUZZ
@given(
    dropped=st.sets(st.sampled_from(SCENE_LEAVES), max_size=6),
    version=st.sampled_from([None, 2]),
)
def test_any_keys_missing(tmp_path_factory, dropped, version):
    d = valid_scene()
    d.pop("vomkit_scene")
    if version is not None:
        d["vomkit_scene"] = version
    for path in dropped:
        (d if len(path) == 1 else d[path[0]]).pop(path[-1], None)
    file = write(tmp_path_factory.mktemp("scene"), d)
    tf_keys = {p[1] for p in dropped if p[0] == "transfer_function"}
    required = sorted(tf_keys & {"color_points", "opacity_points"})
    if required:
        with pytest.raises(VomkitError) as info:
            load_scene(file)
        assert_names(info.value, file, "transfer_function", *required)
    else:
        assert isinstance(load_scene(file), Scene)


@FUZZ
@given(path=st.sampled_from(TF_LEAVES), value=json_values)
def test_any_value_in_any_transfer_function_field(tmp_path_factory, path, value):
    file = write(tmp_path_factory.mktemp("tf"), with_value(valid_tf(), path, value), "tf.json")
    try:
        tf = load_transfer_function(file)
    except VomkitError as err:
        assert_names(err, file, *path)
        return
    assert isinstance(tf, TransferFunction)
