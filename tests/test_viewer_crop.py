"""The viewer's crop box without a browser: the sliders' ranges, the UI pairs to and from
the scene's crop, the server's checks of browser-sent pairs, "reset crop", the saved scene,
and the level-of-detail switch."""

from __future__ import annotations

import json
import math

import pytest

import vomkit
from vomkit.crop import crop_bounds
from vomkit.errors import ParameterError
from vomkit.scene import Scene
from vomkit.viewer.cropping import CROP_KEYS, crop_from_ui, crop_sliders, crop_step, crop_ui
from vomkit.viewer.state import scene_from_ui, ui_from_scene
from vomkit.viewer.values import ordered_pair


@pytest.fixture(scope="module")
def small():
    return vomkit.sample(32)


def test_the_sliders_span_the_extent_rounded_out_to_their_step_and_hold_the_scenes_crop(small):
    extent = crop_bounds(small)
    sliders = crop_sliders(extent)
    step = crop_step(extent)
    for n, key in enumerate(CROP_KEYS):
        lo, hi, s = sliders.ranges[key]
        assert s == step and lo <= extent[2 * n] and hi >= extent[2 * n + 1]
        assert extent[2 * n] - lo < step and hi - extent[2 * n + 1] < step
        assert lo / step == pytest.approx(round(lo / step)) and hi / step == pytest.approx(
            round(hi / step)
        )
    wide = (extent[0] - 40.0, 0.0, -5.0, 5.0, -5.0, extent[5] + 30.25)
    held = crop_sliders(extent, wide)
    assert held.ranges["crop_x"][0] <= wide[0] and held.ranges["crop_z"][1] >= wide[5]
    assert crop_step((0, 5, 0, 5, 0, 5)) == 0.01 and crop_step((0, 50, 0, 5, 0, 5)) == 0.1


def test_ui_pairs_to_and_from_the_scenes_crop(small):
    sliders = crop_sliders(crop_bounds(small))
    ui = ui_from_scene(Scene(), [], crop=sliders)
    assert [ui[k] for k in CROP_KEYS] == [list(v[:2]) for v in sliders.ranges.values()]
    assert scene_from_ui(ui, Scene(), [], crop=sliders).crop is None  # whole extent: no crop
    ui["crop_x"] = [-10.0, ui["crop_x"][1]]
    crop = scene_from_ui(ui, Scene(), [], crop=sliders).crop
    assert crop is not None and crop[:2] == (-10.0, sliders.ranges["crop_x"][1])
    # a starting crop (vomkit view --crop) shows exactly and comes back exactly
    base = Scene(crop=(-12.3, 4.56, -7.0, 9.0, -11.0, 3.0))
    start = crop_sliders(crop_bounds(small), base.crop)
    ui = ui_from_scene(base, [], crop=start)
    assert ui["crop_x"] == [-12.3, 4.56]
    assert scene_from_ui(json.loads(json.dumps(ui)), base, [], crop=start).crop == base.crop
    assert crop_from_ui(crop_ui(None, None), None) is None  # no sliders, no crop
    assert crop_from_ui(crop_ui(base.crop, None), None) == base.crop


@pytest.mark.parametrize(
    ("pair", "problem"),
    [
        ([5.0, -5.0], "low end 5 must be below the high end -5"),
        ([3.0, 3.0], "low end 3 must be below the high end 3"),
        ([-1e6, 0.0], "must be in ["),
        ([0.0, math.nan], "finite"),
        ([0.0, "1"], "must be a number"),
        ([True, 2.0], "must be a number"),
        ([0.0, 1.0, 2.0], "two numbers"),
        ({"lo": 0}, "two numbers"),
        (None, "two numbers"),
    ],
)
def test_a_bad_crop_pair_is_refused_in_one_line(small, pair, problem):
    sliders = crop_sliders(crop_bounds(small))
    ui = ui_from_scene(Scene(), [], crop=sliders)
    ui["crop_y"] = pair
    with pytest.raises(ParameterError) as e:
        scene_from_ui(ui, Scene(), [], crop=sliders)
    assert problem in str(e.value) and "crop_y" in str(e.value) and "\n" not in str(e.value)


def test_ordered_pair_reads_two_ordered_numbers():
    assert ordered_pair({"k": [1, 2.5]}, "k") == (1.0, 2.5)
    assert ordered_pair({"k": (-3, 3)}, "k", -3, 3) == (-3.0, 3.0)
    with pytest.raises(ParameterError, match="must be in"):
        ordered_pair({"k": [-4, 3]}, "k", -3, 3)


def test_the_app_crops_refuses_a_bad_pair_resets_and_saves_the_crop(small, tmp_path):
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    pytest.importorskip("trame_rca", reason="the viewer extra is not installed")
    from vomkit.scene import load_scene
    from vomkit.viewer.app import ViewerApp

    start = (-8.0, 8.0, -20.0, 20.0, -20.0, 6.5)
    app = ViewerApp(small, Scene(size=(64, 64), crop=start), output_dir=str(tmp_path))
    try:
        assert app.current_scene().crop == start  # the starting scene's crop
        assert app.state.crop_x == [-8.0, 8.0]
        assert app.state.crop_ranges["crop_x"][0] <= crop_bounds(small)[0]
        submitted = []
        app.worker.submit = lambda scene, *a, **k: submitted.append((scene, k))
        app.state.crop_z = [0.0, 6.5]
        app.request()
        assert submitted[-1][0].crop == (-8.0, 8.0, -20.0, 20.0, 0.0, 6.5)
        app.state.crop_z = [7.0, 6.5]  # a low end above the high end: refused, put back
        app.request()
        assert len(submitted) == 1 and "crop_z" in app.state.error
        assert app.state.crop_z == [0.0, 6.5]
        app.state.scene_path = "cropped.json"
        app.save_scene()
        assert load_scene(tmp_path / "cropped.json").crop == (-8.0, 8.0, -20.0, 20.0, 0.0, 6.5)
        app.reset_crop()
        assert app.current_scene().crop is None
        # dragging renders reduced frames unless level of detail is switched off
        app.state.dragging = True
        app.request(interactive=True)
        app.state.level_of_detail = False
        app.request(interactive=True)
        assert [k for _, k in submitted[-2:]] == [{"interactive": True}, {"interactive": False}]
        app.state.level_of_detail = "yes"
        app.request(interactive=True)
        assert "level_of_detail must be true or false" in app.state.error
        assert app.state.level_of_detail is False  # put back: the next change renders again
        app.state.display = "nonsense"
        app.request()
        assert "display" in app.state.error and app.state.display == "final"
        n = len(submitted)
        app.state.halo_size = 20
        app.request()
        assert len(submitted) == n + 1
    finally:
        app.close()
