"""The table of scene options (``vomkit.options``): every row reaches its scene field from the
command line and from the viewer, its default is the dataclass's, its errors name the flag or
the key, and the command line and the viewer make the same scene from the same settings."""

from __future__ import annotations

import argparse
import math
from dataclasses import MISSING, fields, is_dataclass, replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vomkit.cli import build_parser, scene_from_args
from vomkit.errors import ParameterError
from vomkit.options import (
    BY_HAND,
    CHOICE,
    COLOR,
    FILE_ONLY,
    FLAG,
    KINDS,
    NUMBER,
    OPTIONS,
    TEXT,
    WHOLE,
    command_line_options,
    option,
    viewer_options,
    with_options,
)
from vomkit.scene import Scene
from vomkit.viewer.state import SLIDER_UNITS, SLIDERS, hex_color, scene_from_ui, ui_from_scene

#: One value other than the default for every row: (command-line text, the field's value).
#: A switch's flag takes no text (None) and turns it off.
SAMPLES = {
    "size": ("96x64", (96, 64)),
    "transfer_function": ("ct-bone", "ct-bone"),
    "shift": ("-200", -200.0),
    "camera.azimuth": ("30", 30.0),
    "camera.elevation": ("-20", -20.0),
    "camera.roll": ("5", 5.0),
    "camera.zoom": ("2.5", 2.5),
    "camera.pan": ("-3,4", (-3.0, 4.0)),
    "camera.projection": ("orthographic", "orthographic"),
    "camera.view_angle": ("20", 20.0),
    "raycast_params.sample_distance": ("0.7", 0.7),
    "raycast_params.opacity_threshold": ("0.5", 0.5),
    "raycast_params.jitter": (None, False),
    "raycast_params.preintegrate": (None, True),
    "raycast_params.refine_depth": (None, True),
    "crop": ("-10,10,-20,20,-30,30", (-10.0, 10.0, -20.0, 20.0, -30.0, 30.0)),
    "lighting.enabled": (None, False),
    "lighting.ambient": ("0.3", 0.3),
    "lighting.diffuse": ("0.5", 0.5),
    "lighting.specular": ("1.5", 1.5),
    "lighting.shininess": ("40", 40.0),
    "lighting.shade_at": ("samples", "samples"),
    "background": ("0,0,0", (0.0, 0.0, 0.0)),
    "vicinity.enabled": (None, False),
    "vicinity.size_px": ("7", 7),
    "vicinity.factor": ("2.5", 2.5),
    "vicinity.power": ("2", 2.0),
    "vicinity.color": ("1,0,0", (1.0, 0.0, 0.0)),
    "vicinity.operator": ("hbao", "hbao"),
    "vicinity.size_mm": ("12.5", 12.5),
    "halo.enabled": (None, False),
    "halo.size_px": ("20", 20),
    "halo.weight": ("5.5", 5.5),
    "halo.color": ("0,0,1", (0.0, 0.0, 1.0)),
    "halo.mode": ("additive", "additive"),
}


def with_field(scene: Scene, path: str, value) -> Scene:
    """``scene`` with the field ``path`` set, by ``dataclasses.replace`` (not the table)."""
    if "." not in path:
        return replace(scene, **{path: value})
    group, name = path.split(".")
    return replace(scene, **{group: replace(getattr(scene, group), **{name: value})})


def cli_scene(*argv: str) -> Scene:
    """The scene ``vomkit render ARGV`` describes (no scan read: no structures)."""
    return scene_from_args(build_parser().parse_args(["render", *argv]), None, None, None)


def cli_args(option, text) -> list[str]:
    return [option.flag] if text is None else [f"{option.flag}={text}"]


def dataclass_default(path: str):
    """The default of ``path`` as its dataclass declares it (the field's default or factory)."""
    holder = Scene
    for name in path.split("."):
        f = {f.name: f for f in fields(holder)}[name]
        default = f.default if f.default is not MISSING else f.default_factory()
        holder = type(default)
    return default


# -- the table itself -------------------------------------------------------------------------


def test_every_row_is_well_formed():
    paths = [o.path for o in OPTIONS]
    assert len(set(paths)) == len(paths), "one row per field"
    flags = [o.flag for o in command_line_options()]
    keys = [o.key for o in viewer_options()]
    assert len(set(flags)) == len(flags) and len(set(keys)) == len(keys)
    for o in OPTIONS:
        assert o.kind in KINDS, o.path
        assert (o.kind == TEXT) == (o.parse is not None), o.path
        assert o.kind != CHOICE or o.options(), o.path
        # a switch on by default has a --no-... flag; one off by default, its plain name
        assert o.kind != FLAG or o.flag is None or o.flag.startswith("--no-") == o.default, o.path
        assert o.slider is None or o.key is not None, o.path
        if o.slider is not None:
            lo, hi, step = o.slider
            assert lo < hi and step > 0, o.path
            for end in (lo, hi):  # the slider's ends are values the field accepts
                value = None if end == o.none_as else (int(end) if o.kind == WHOLE else end)
                assert o.get(with_field(Scene(), o.path, value)) == value, o.path


def test_defaults_are_the_dataclasses():
    for o in OPTIONS:
        assert o.default == dataclass_default(o.path), o.path
    assert option("halo.size_px").default_text() == "12"
    assert option("background").default_text() == "1,1,1"
    assert option("size").default_text() == "512x512"
    assert option("vicinity.enabled").default_text() is None  # a switch


def test_the_table_and_the_hand_written_options_cover_every_scene_field():
    leaves = set()
    for f in fields(Scene):
        value = getattr(Scene(), f.name)
        if is_dataclass(value):
            leaves |= {f"{f.name}.{g.name}" for g in fields(value)}
        else:
            leaves.add(f.name)
    table = {o.path for o in OPTIONS}
    assert not table & set(FILE_ONLY) and not table & set(BY_HAND)
    assert table | set(FILE_ONLY) | set(BY_HAND) == leaves


def test_every_row_has_a_sample_value():
    assert set(SAMPLES) == {o.path for o in OPTIONS}
    for o in OPTIONS:
        assert SAMPLES[o.path][1] != o.default, o.path


def test_sliders_and_units_come_from_the_table():
    assert SLIDERS == {o.key: o.slider for o in viewer_options() if o.slider}
    assert SLIDERS["halo_size"] == option("halo.size_px").slider
    assert SLIDER_UNITS["vicinity_size_mm"] == "mm" and "shift" not in SLIDER_UNITS


# -- the command line -------------------------------------------------------------------------


@pytest.mark.parametrize("opt", command_line_options(), ids=lambda o: o.flag)
def test_every_flag_parses_into_its_scene_field(opt):
    text, value = SAMPLES[opt.path]
    scene = cli_scene(*cli_args(opt, text))
    assert opt.get(scene) == value
    assert scene == with_field(Scene(), opt.path, value)  # and nothing else changed


def test_no_flag_is_the_default_scene():
    assert cli_scene() == Scene()


def test_level_a_reading_option_sets_the_scene_field_by_hand():
    assert cli_scene("--level", "2").raycast_params.level == 2
    assert cli_scene("--level", "auto", "--opacity-threshold", "0.5").raycast_params == replace(
        Scene().raycast_params, opacity_threshold=0.5
    )


def test_help_shows_the_dataclass_default():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    help_text = sub.choices["render"].format_help()
    flat = " ".join(help_text.split())
    assert "--halo-size HALO_SIZE window half-size in pixels (default 12)" in flat
    assert "(default 0.95)" in flat and "(default vom)" in flat


#: A value each row refuses on the command line (a switch has none; argparse itself refuses
#: a choice's unknown name).
BAD_TEXT = {NUMBER: "nan", WHOLE: "0", COLOR: "2,0,0"}
BAD_TEXT_OF = {
    "size": "10",
    "transfer_function": "nope",
    "camera.pan": "1",
    "crop": "1,2",
}


@pytest.mark.parametrize(
    "opt", [o for o in command_line_options() if o.kind not in (FLAG, CHOICE)], ids=lambda o: o.flag
)
def test_a_bad_value_is_one_line_naming_the_flag(opt):
    text = BAD_TEXT_OF[opt.path] if opt.kind == TEXT else BAD_TEXT[opt.kind]
    with pytest.raises(ParameterError) as e:
        cli_scene(f"{opt.flag}={text}")
    message = str(e.value)
    assert message.startswith(f"{opt.flag}: ") or message.startswith(f"{opt.flag} "), message
    assert "\n" not in message and message.count(opt.flag) == 1, message


def test_the_classes_hold_the_ranges_the_command_line_checked():
    with pytest.raises(ParameterError, match=r"^--occlusion-size-mm: size_mm must be in \(0"):
        cli_scene("--occlusion-size-mm=-3")
    with pytest.raises(ParameterError, match=r"^--occlusion-size-mm: size_mm .* got 5000"):
        cli_scene("--occlusion-size-mm=5000")


# -- the viewer -------------------------------------------------------------------------------


def shown(opt, value):
    """What ``opt``'s widget shows for ``value``."""
    if value is None:
        return opt.none_as
    return hex_color(value) if opt.kind == COLOR else value


@pytest.mark.parametrize("opt", viewer_options(), ids=lambda o: o.key)
def test_every_viewer_key_maps_both_ways(opt):
    _, value = SAMPLES[opt.path]
    scene = with_field(Scene(), opt.path, value)
    ui = ui_from_scene(scene, [])
    assert ui[opt.key] == shown(opt, value)
    assert scene_from_ui(ui, Scene(), []) == scene  # the widget's value gives the field back
    default_ui = ui_from_scene(Scene(), [])
    assert default_ui[opt.key] == shown(opt, opt.default)
    changed = scene_from_ui({**default_ui, opt.key: shown(opt, value)}, Scene(), [])
    assert changed == scene


@pytest.mark.parametrize(
    "opt", [o for o in viewer_options() if o.kind in (NUMBER, WHOLE, COLOR)], ids=lambda o: o.key
)
def test_a_bad_widget_value_is_one_line_naming_the_key(opt):
    bad = "red" if opt.kind == COLOR else math.nan
    with pytest.raises(ParameterError) as e:
        scene_from_ui({**ui_from_scene(Scene(), []), opt.key: bad}, Scene(), [])
    name = opt.key.replace("_", " ") if opt.kind == COLOR else opt.key
    assert str(e.value).startswith(name) and "\n" not in str(e.value), str(e.value)


def test_optional_keys_left_out_take_the_dataclass_default():
    for opt in viewer_options():
        ui = ui_from_scene(with_field(Scene(), opt.path, SAMPLES[opt.path][1]), [])
        del ui[opt.key]
        if opt.optional:
            assert opt.get(scene_from_ui(ui, Scene(), [])) == opt.default, opt.key
        else:
            with pytest.raises(ParameterError, match=f"^{opt.key}: missing"):
                scene_from_ui(ui, Scene(), [])


def test_with_options_names_the_option_the_class_refused():
    halo_size = option("halo.size_px")
    with pytest.raises(ParameterError, match=r"^halo_size: size_px must be in \[1, 256\]"):
        with_options(Scene(), [(option("shift"), 5.0), (halo_size, 0)], lambda o: o.key)
    with pytest.raises(ParameterError, match=r"^--halo-size: size_px"):
        with_options(Scene(), [(halo_size, 0)], lambda o: o.flag)
    scene = with_options(Scene(), [(option("shift"), 5.0), (halo_size, 3)], lambda o: o.key)
    assert scene == Scene(shift=5.0, halo=replace(Scene().halo, size_px=3))


# -- the command line and the viewer agree ----------------------------------------------------

BOTH = [o for o in OPTIONS if o.flag is not None and o.key is not None]


def test_the_command_line_and_the_viewer_make_the_same_scene_for_every_shared_option():
    argv, ui = [], ui_from_scene(Scene(), [])
    for o in BOTH:
        text, value = SAMPLES[o.path]
        argv += cli_args(o, text)
        ui[o.key] = shown(o, value)
    from_cli = cli_scene(*argv)
    assert from_cli == scene_from_ui(ui, Scene(), [])
    assert all(o.get(from_cli) == SAMPLES[o.path][1] for o in BOTH)


def _setting(o):
    """A strategy of (command-line arguments, widget value) for one shared option: any value
    within the widget's range."""
    if o.kind == FLAG:
        return st.booleans().map(lambda on: ([] if on else [o.flag], on))
    if o.kind == CHOICE:
        return st.sampled_from(o.options()).map(lambda v: ([f"{o.flag}={v}"], v))
    if o.kind == COLOR:
        rgb = st.tuples(*[st.integers(0, 255).map(lambda k: k / 255)] * 3)
        return rgb.map(lambda c: ([f"{o.flag}={','.join(map(repr, c))}"], hex_color(c)))
    lo, hi, _ = o.slider
    if o.kind == WHOLE:
        return st.integers(int(lo), int(hi)).map(lambda v: ([f"{o.flag}={v}"], v))
    values = st.floats(lo, hi, allow_nan=False).filter(lambda v: v != o.none_as)
    if o.none_as is not None:
        values = st.none() | values
    return values.map(
        lambda v: ([] if v is None else [f"{o.flag}={v!r}"], o.none_as if v is None else v)
    )


@settings(max_examples=60, deadline=None)
@given(st.fixed_dictionaries({o.path: _setting(o) for o in BOTH}))
def test_any_shared_settings_make_the_same_scene(settings_):
    argv, ui = [], ui_from_scene(Scene(), [])
    for path, (args, shown_value) in settings_.items():
        argv += args
        ui[option(path).key] = shown_value
    assert cli_scene(*argv) == scene_from_ui(ui, Scene(), [])
