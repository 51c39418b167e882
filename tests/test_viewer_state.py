"""The viewer without a browser: UI state <-> Scene, mouse -> camera, display modes, worker."""

from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from _helpers import Collector

import vomkit
from vomkit.camera import Camera, view_geometry
from vomkit.errors import ParameterError, VomkitError
from vomkit.occlusion import operator_names
from vomkit.params import HaloParams, LightingParams, VicinityParams
from vomkit.render import apply_effects
from vomkit.scene import Scene, load_scene, save_scene
from vomkit.transfer import TransferFunction, preset
from vomkit.viewer import display, require_viewer
from vomkit.viewer.interaction import CameraController, orbit, pan, zoom
from vomkit.viewer.state import (
    CUSTOM_TF,
    FIT,
    OPERATOR_TITLES,
    PIXEL_RATIO_CAPS,
    VIEWPORT_SIZES,
    StructureItem,
    cast_key,
    check_pixel_ratio_cap,
    fit_size,
    hex_color,
    rgb_color,
    scene_from_ui,
    structure_items,
    tf_items,
    ui_from_scene,
)
from vomkit.viewer.worker import (
    RenderRequest,
    RenderWorker,
    interactive_scale,
    scaled_scene,
    superseded,
)
from vomkit.volume import volume_from_array

OCCLUSION_OPERATORS = operator_names()

ITEMS = [StructureItem(i, n, "#ffffff") for i, n in ((1, "a"), (2, "b"), (3, "c"))]


@pytest.fixture(scope="module")
def small():
    return vomkit.sample(32)


def ui_for(scene: Scene | None = None, items=ITEMS) -> dict:
    return ui_from_scene(scene or Scene(), items)


# -- state <-> scene -----------------------------------------------------------------------


def test_default_scene_round_trips_through_the_ui():
    assert scene_from_ui(ui_for(), Scene(), ITEMS) == Scene()


def test_a_rich_scene_round_trips_through_the_ui():
    scene = Scene(
        transfer_function="ct-vessels",
        shift=120.0,
        size=(768, 768),
        vicinity=vomkit.VicinityParams(size_px=7, factor=2.5, power=2.0, color=(1.0, 0.0, 0.0)),
        halo=HaloParams(
            size_px=20,
            weight=5.0,
            color=(0.2, 0.4, 0.6),
            mode="additive",
            structures=(1, 3),
            structure_colors={3: (1.0, 0.0, 0.0)},
        ),
        background=(0.0, 0.0, 0.0),
    )
    ui = ui_for(scene)
    assert ui["s2_halo"] is False and ui["s1_halo"] and ui["s3_halo_color"] == "#ff0000"
    back = scene_from_ui(ui, Scene(), ITEMS)
    assert back.halo.color == pytest.approx((0.2, 0.4, 0.6), abs=1 / 255)
    assert back.replace(halo=replace(back.halo, color=scene.halo.color)) == scene


def test_widgets_map_onto_the_parameters():
    ui = ui_for()
    ui.update(
        preset="ct-bone",
        shift=-200,
        opacity_threshold=0.5,
        lighting=False,
        vicinity_on=False,
        halo_size=30,
        halo_weight=7.5,
        halo_color="#FF8000",
        halo_mode="additive",
        viewport=256,
        background="#000000",
    )
    scene = scene_from_ui(ui, Scene(), ITEMS, camera=Camera(azimuth=30.0))
    assert scene.transfer_function == "ct-bone" and scene.shift == -200.0
    assert (
        scene.raycast_params.opacity_threshold == 0.5 and scene.raycast_params.termination == 0.99
    )
    assert scene.lighting.enabled is False and scene.vicinity.enabled is False
    assert scene.halo.size_px == 30 and scene.halo.weight == 7.5 and scene.halo.mode == "additive"
    assert scene.halo.color == pytest.approx((1.0, 128 / 255, 0.0))
    assert scene.size == (256, 256) and scene.camera.azimuth == 30.0
    assert scene.background == (0.0, 0.0, 0.0)


def test_occlusion_operator_and_size_mm_round_trip_through_the_ui():
    assert tuple(OPERATOR_TITLES) == OCCLUSION_OPERATORS
    ui = ui_for()
    assert ui["vicinity_operator"] == "vom" and ui["vicinity_size_mm"] == 0.0  # 0: pixels
    for operator, size_mm in (("hbao", 20.0), ("ssao", None), ("vom-plane", 7.5)):
        scene = Scene(vicinity=VicinityParams(operator=operator, size_mm=size_mm, size_px=6))
        ui = ui_for(scene)
        assert ui["vicinity_operator"] == operator
        assert ui["vicinity_size_mm"] == (size_mm or 0.0)
        assert scene_from_ui(ui, Scene(), ITEMS) == scene
    ui = ui_for()
    ui.update(vicinity_operator="vom-clamped", vicinity_size_mm=12)
    vic = scene_from_ui(ui, Scene(), ITEMS).vicinity
    assert vic.operator == "vom-clamped" and vic.size_mm == 12.0 and vic.size_px == 10
    ui["vicinity_size_mm"] = 0  # back to the size in pixels
    assert scene_from_ui(ui, Scene(), ITEMS).vicinity.size_mm is None
    ui["vicinity_size_mm"] = ""  # an emptied number field too
    assert scene_from_ui(ui, Scene(), ITEMS).vicinity.size_mm is None


def test_bad_operator_or_size_mm_raise_parameter_errors():
    for key, value in (
        ("vicinity_operator", "nope"),
        ("vicinity_size_mm", -3),
        ("vicinity_size_mm", "ten"),
        ("vicinity_size_mm", 5000),
    ):
        ui = ui_for()
        ui[key] = value
        with pytest.raises(ParameterError, match="operator|size_mm|size in mm"):
            scene_from_ui(ui, Scene(), ITEMS)


def test_structure_checkboxes_select_structures():
    ui = ui_for()
    assert scene_from_ui(ui, Scene(), ITEMS).halo.structures is None  # all: no restriction
    ui["s2_halo"] = False
    scene = scene_from_ui(ui, Scene(), ITEMS)
    assert scene.halo.structures == (1, 3) and scene.vicinity.structures is None
    ui["s1_halo"] = ui["s3_halo"] = False  # none: no halo at all
    assert scene_from_ui(ui, Scene(), ITEMS).halo.enabled is False
    ui["s1_vicinity"] = False
    assert scene_from_ui(ui, Scene(), ITEMS).vicinity.structures == (2, 3)


def test_per_structure_halo_colors():
    ui = ui_for()
    ui["s2_halo_color"] = "#00ff00"
    colors = scene_from_ui(ui, Scene(), ITEMS).halo.structure_colors
    assert colors == {2: (0.0, 1.0, 0.0)}
    ui["s2_halo_color"] = ""  # "use the halo color"
    assert scene_from_ui(ui, Scene(), ITEMS).halo.structure_colors == {}


def test_a_scene_transfer_function_shows_as_custom_and_is_kept():
    tf = TransferFunction(color_points=((0, 1, 1, 1),), opacity_points=((0, 0), (100, 1)))
    scene = Scene(transfer_function=tf)
    ui = ui_for(scene)
    assert ui["preset"] == CUSTOM_TF and CUSTOM_TF in tf_items(scene)
    assert scene_from_ui(ui, scene, ITEMS).transfer_function == tf
    assert CUSTOM_TF not in tf_items(Scene()) and "ct-bone" in tf_items(Scene())


def test_viewport_keeps_the_scene_size_fits_the_window_and_rejects_others():
    own = Scene(size=(700, 500))
    ui = ui_for(own)
    assert ui["viewport"] == "700x500"
    assert scene_from_ui(ui, own, ITEMS).size == (700, 500)
    assert ui_for(Scene(size=(512, 512)))["viewport"] == 512
    fit = ui_from_scene(own, ITEMS, fit=True)
    assert fit["viewport"] == FIT
    assert scene_from_ui(fit, own, ITEMS, fitted=(333, 222)).size == (333, 222)
    assert scene_from_ui(fit, own, ITEMS).size == (700, 500)  # until the page reports
    for bad in (300, "512", "700x501", True):
        with pytest.raises(ParameterError, match="viewport"):
            scene_from_ui({**ui, "viewport": bad}, own, ITEMS)
    assert VIEWPORT_SIZES == (256, 512, 768, 1024)


def test_fit_size_follows_the_area_and_caps_the_pixel_ratio():
    assert fit_size(400, 300, 1.0, 2.0) == (400, 300)
    assert fit_size(400, 300, 2.0, 2.0) == (800, 600)  # HiDPI: device pixels
    assert fit_size(400, 300, 3.0, 1.5) == (600, 450)  # the cap wins
    w, h = fit_size(5000, 2500, 2.0, 2.0)
    assert (w, h) == (4096, 2048)  # longest side capped, aspect kept
    assert fit_size(3, 2, 1.0, 1.0) == (16, 16)
    for cap in PIXEL_RATIO_CAPS:
        assert check_pixel_ratio_cap(cap) == cap
    for bad in (0.5, 5, "2", True, float("nan")):
        with pytest.raises(ParameterError, match="pixel_ratio_cap"):
            check_pixel_ratio_cap(bad)


def test_out_of_range_values_raise_parameter_errors():
    ui = ui_for()
    ui["halo_color"] = "red"
    with pytest.raises(ParameterError, match="halo color"):
        scene_from_ui(ui, Scene(), ITEMS)
    ui = ui_for()
    ui["halo_size"] = 0
    with pytest.raises(ParameterError):
        scene_from_ui(ui, Scene(), ITEMS)


def test_colors_convert_both_ways():
    assert hex_color((1.0, 0.5, 0.0)) == "#ff8000"
    assert rgb_color("#FF800080") == pytest.approx((1.0, 128 / 255, 0.0))
    assert rgb_color({"r": 255, "g": 0, "b": 51, "a": 1}) == pytest.approx((1.0, 0.0, 0.2))
    assert rgb_color(hex_color((0.2, 0.4, 0.6))) == pytest.approx((0.2, 0.4, 0.6), abs=1 / 255)


def test_saved_ui_scene_is_what_the_cli_reads(tmp_path):
    ui = ui_for()
    ui.update(halo_size=25, s3_halo=False, s1_halo_color="#0000ff")
    base = Scene(volume="/data/ct.nii.gz", labels="/data/seg.nii.gz")
    scene = scene_from_ui(ui, base, ITEMS, camera=Camera(azimuth=45.0, zoom=2.0))
    save_scene(scene, tmp_path / "view.json")
    back = load_scene(tmp_path / "view.json")
    assert back == scene and back.volume == "/data/ct.nii.gz" and back.halo.structures == (1, 2)


def test_only_ray_casting_inputs_change_the_cast_key():
    scene = Scene()
    key = cast_key(scene)
    for changed in (
        scene.replace(halo=HaloParams(size_px=30)),
        scene.replace(vicinity=vomkit.VicinityParams(factor=9.0)),
        scene.replace(vicinity=vomkit.VicinityParams(operator="hbao")),
        scene.replace(vicinity=vomkit.VicinityParams(operator="ssao", size_mm=15.0)),
        scene.replace(background=(0.0, 0.0, 0.0)),
    ):
        assert cast_key(changed) == key
    for changed in (
        scene.replace(camera=Camera(azimuth=1.0)),
        scene.replace(shift=10.0),
        scene.replace(size=(256, 256)),
        scene.replace(raycast_params=replace(scene.raycast_params, opacity_threshold=0.5)),
        scene.replace(transfer_function=preset("ct-bone")),
        scene.replace(crop=(-50.0, 50.0, -50.0, 50.0, -50.0, 50.0)),
    ):
        assert cast_key(changed) != key


def test_structure_items_come_from_the_labels(small):
    items = structure_items(small)
    assert [s.id for s in items] == small.label_ids()
    assert items[0].name == small.structure(items[0].id).name
    assert items[0].color == hex_color(small.structure(items[0].id).color)
    data = np.zeros((8, 8, 8), np.int16)
    labels = np.zeros((8, 8, 8), np.int16)
    labels[2:4, 2:4, 2:4] = 7
    unnamed = volume_from_array(data).with_labels(labels)
    (item,) = structure_items(unnamed)
    assert item.name == "label 7" and item.color.startswith("#")
    assert structure_items(volume_from_array(data)) == []


# -- mouse -> camera -----------------------------------------------------------------------


def test_orbit_pan_zoom():
    cam = Camera()
    turned = orbit(cam, 100, 0, 400, 400)
    assert turned.azimuth == pytest.approx(-45.0) and turned.elevation == 0.0
    assert orbit(cam, 0, 10_000, 400, 400).elevation == -90.0  # clamped
    assert pan(cam, 10, -5, 2.0).pan == (-20.0, 10.0)
    assert zoom(cam, -1).zoom > 1.0 > zoom(cam, 1).zoom


def _ev(kind, x=100, y=100, **kw):
    return {"type": kind, "x": x, "y": y, "w": 200, "h": 200, **kw}


def test_controller_drag_orbits_and_release_refines(small):
    ctl, cam = CameraController(small.bounds_world()), Camera()
    cam, phase = ctl.handle(_ev("LeftButtonPress"), cam)
    assert phase is None
    cam, phase = ctl.handle(_ev("MouseMove", x=150), cam)
    assert phase == "move" and cam.azimuth == pytest.approx(-45.0)
    cam2, phase = ctl.handle(_ev("LeftButtonRelease", x=150), cam)
    assert phase == "end" and cam2 == cam


def test_controller_shift_or_right_drag_pans_and_wheel_zooms(small):
    for press in (_ev("LeftButtonPress", shiftKey=1), _ev("RightButtonPress")):
        ctl = CameraController(small.bounds_world())
        cam, _ = ctl.handle(press, Camera())
        cam, phase = ctl.handle(_ev("MouseMove", x=120, y=90), cam)
        assert phase == "move" and cam.azimuth == 0.0
        assert cam.pan[0] < 0 < cam.pan[1]  # the volume follows the mouse
    cam, phase = CameraController(small.bounds_world()).handle(
        _ev("MouseWheel", spinY=-1), Camera()
    )
    assert phase == "move" and cam.zoom > 1.0


def test_key_events_and_idle_moves_never_ask_for_a_render(small):
    ctl = CameraController(small.bounds_world())
    for event in (
        {"type": "keyUp", "key": "a"},
        {"type": "keyDown", "key": "ArrowLeft"},
        _ev("MouseMove"),  # no button held
        _ev("LeftButtonRelease"),  # no press before
        {"type": "StartInteractionEvent"},
    ):
        assert ctl.handle(event, Camera()) == (Camera(), None)


# -- display modes -------------------------------------------------------------------------


def test_display_modes(small):
    frame = vomkit.render(small, size=(48, 48))
    bufs = frame.buffers
    assert display.display_image("final", bufs, frame.image, frame.halo, (1, 1, 1)) is frame.image
    color = display.display_image("color", bufs, frame.image, frame.halo, (1, 1, 1))
    assert np.allclose(color[bufs.color[..., 3] == 0], 1.0)  # empty rays show the background
    depth = display.depth_map(bufs)
    fg = bufs.depth < 1.0
    assert np.all(depth[~fg] == 0) and depth[fg].min() >= 0.15
    near = np.unravel_index(np.argmin(np.where(fg, bufs.depth, 2.0)), fg.shape)
    assert depth[near].max() == pytest.approx(1.0)
    avg = display.vom_average_depth(bufs, HaloParams(size_px=2))
    assert avg.shape == (48, 48, 3) and avg[0, 0, 0] == 0.0  # a corner far from the head
    with pytest.raises(ValueError):
        display.display_image("nope", bufs, frame.image, frame.halo, (1, 1, 1))
    assert display.to_uint8(np.array([[[0.0, 0.5, 1.0]]])).tolist() == [[[0, 128, 255]]]


# -- the render worker ---------------------------------------------------------------------


@pytest.fixture()
def worker(small):
    out = Collector()
    w = RenderWorker(small, out, refine_delay_s=0.05).start()
    w.out = out
    yield w
    w.close()


def test_a_worker_closed_from_its_own_result_callback_ends(small):
    """A window gone while a frame renders closes the worker from that frame's callback."""
    errors: list[BaseException] = []
    got = threading.Event()

    def on_result(result):
        try:
            w.close(timeout=0.0)
        except BaseException as e:  # noqa: BLE001 - the test reports it
            errors.append(e)
        got.set()

    w = RenderWorker(small, on_result, refine_delay_s=3600.0).start()
    w.submit(Scene(size=(16, 16)))
    assert got.wait(60)
    w._thread.join(10)
    assert errors == [] and not w._thread.is_alive()


def test_vom_changes_reshade_kept_buffers_and_match_render(worker, small):
    scene = Scene(size=(40, 40))
    worker.submit(scene)
    (first,) = worker.out.wait(1)
    assert first.recast and first.error is None and first.image.shape == (40, 40, 3)
    bigger = scene.replace(halo=HaloParams(size_px=20, color=(0.8, 0.1, 0.1)))
    worker.submit(bigger)
    second = worker.out.wait(2)[1]
    assert not second.recast and second.raycast_s == 0.0 and worker.casts == 1
    expected = vomkit.render(
        small, transfer_function=bigger.resolve_tf(small.data), size=(40, 40), halo=bigger.halo
    )
    assert np.array_equal(second.image, display.to_uint8(expected.image))


def test_operator_changes_reshade_kept_buffers_like_shade_buffers(worker, small):
    scene = Scene(size=(40, 40), camera=Camera(azimuth=30.0, zoom=1.3))
    worker.submit(scene)
    (vom,) = worker.out.wait(1)
    hbao = scene.replace(vicinity=VicinityParams(operator="hbao", size_px=4))
    worker.submit(hbao)
    shaded = worker.out.wait(2)[1]
    assert not shaded.recast and worker.casts == 1 and shaded.error is None
    assert np.abs(shaded.image.astype(int) - vom.image).mean() > 0.5  # a different term
    buffers, _ = worker._cache[cast_key(hbao)]
    geometry = view_geometry(small, hbao.camera, hbao.size)
    expected = apply_effects(buffers, hbao.vicinity, hbao.halo, hbao.background, geometry=geometry)
    assert np.array_equal(shaded.image, display.to_uint8(expected))


def test_vom_volume_reshades_kept_buffers_and_matches_render(worker, small):
    # Phong at the samples: the normal buffer comes free with every cast, so the switch
    # re-shades.
    scene = Scene(size=(40, 40), lighting=LightingParams(shade_at="samples"))
    worker.submit(scene)
    worker.out.wait(1)
    vv = scene.replace(vicinity=VicinityParams(operator="vom-volume", size_mm=10.0))
    worker.submit(vv)
    shaded = worker.out.wait(2)[1]
    assert shaded.error is None and not shaded.recast and worker.casts == 1
    expected = vomkit.render(small, transfer_function=vv.resolve_tf(small.data), size=(40, 40),
                             vicinity=vv.vicinity, halo=vv.halo,
                             lighting=scene.lighting)  # fmt: skip
    assert np.array_equal(shaded.image, display.to_uint8(expected.image))
    # Phong at the voxels (the default) and shading off: the switch casts once (for the
    # normals), a new radius only re-shades, and back to the operator before the buffers
    # with normals serve it.
    n = 2
    for lighting in (LightingParams(), LightingParams(enabled=False)):
        plain = scene.replace(lighting=lighting)
        plain_vv = plain.replace(vicinity=vv.vicinity)
        wider = plain.replace(vicinity=replace(vv.vicinity, size_mm=20.0))
        casts = worker.casts
        for s in (plain, plain_vv, wider, plain):
            worker.submit(s)
            n += 1
            worker.out.wait(n)
        results = worker.out.results[n - 4 : n]
        assert [r.recast for r in results] == [True, True, False, False]
        assert worker.casts == casts + 2 and all(r.error is None for r in results)
    assert all(r.error is None for r in results)
    assert np.abs(results[2].image.astype(int) - results[1].image).max() > 0


def test_size_mm_shades_as_render_does(worker, small):
    # render() computes the view geometry itself: the worker must hand over the same one.
    camera = Camera(elevation=20.0, zoom=1.5)
    for operator in ("vom", "hbao"):
        vicinity = VicinityParams(operator=operator, size_mm=9.0, factor=6.0)
        scene = Scene(size=(40, 40), camera=camera, vicinity=vicinity)
        result = worker.render_now(scene)
        expected = vomkit.render(
            small,
            transfer_function=scene.resolve_tf(small.data),
            camera=camera,
            size=(40, 40),
            vicinity=vicinity,
        )
        assert np.array_equal(result.image, display.to_uint8(expected.image)), operator
    assert worker.casts == 1


def test_latest_request_wins(worker):
    scenes = [Scene(size=(32, 32), shift=float(s)) for s in range(5)]
    with worker._render_lock:  # hold the worker inside its first frame
        worker.submit(scenes[0])
        deadline = time.monotonic() + 10
        while not worker._busy and time.monotonic() < deadline:  # until it took the first
            time.sleep(0.005)
        for s in scenes[1:]:
            worker.submit(s)
    worker.out.wait(2)
    deadline = time.monotonic() + 10
    while not worker.idle() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert [r.request.scene.shift for r in worker.out.results] == [0.0, 4.0]


def test_interactive_frames_are_smaller_and_refined(worker):
    worker.seconds_per_ray = 1.0  # pretend ray casting is slow: the smallest scale
    scene = Scene(size=(256, 256), halo=HaloParams(size_px=16))
    worker.submit(scene, interactive=True)
    fast, refined = worker.out.wait(2)
    assert fast.scale == 1 / 8 and fast.image.shape == (32, 32, 3)
    assert refined.scale == 1.0 and refined.image.shape == (256, 256, 3)
    assert refined.request.scene is scene and not refined.request.interactive


def _wait_until(condition, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_the_end_of_an_interaction_renders_the_full_frame_without_the_refine_delay(small):
    out = Collector()
    w = RenderWorker(small, out, refine_delay_s=3600.0).start()  # the timer never fires here
    try:
        w.seconds_per_ray = 1.0  # the smallest scale
        scene = Scene(size=(128, 128))
        w.submit(scene, interactive=True)
        (reduced,) = out.wait(1)
        assert reduced.reduced and not w.idle()  # a refinement is due, in an hour
        seq = w.submit(scene)  # the button or the slider let go
        full = out.wait(2)[1]
        assert not full.reduced and full.request.seq == seq and not full.request.refine
        assert full.image.shape == (128, 128, 3) and w.idle()
    finally:
        w.close()


def test_a_reduced_frame_in_flight_stops_for_the_full_frame_of_the_end(worker):
    worker.seconds_per_ray = 1.0
    scene = Scene(size=(128, 128))
    with worker._render_lock:  # hold the worker inside its reduced frame
        worker.submit(scene, interactive=True)
        _wait_until(lambda: worker._busy)
        seq = worker.submit(scene)  # the end: a full-quality request waits
    (full,) = worker.out.wait(1)
    _wait_until(worker.idle)
    assert worker.interrupted == 1 and len(worker.out.results) == 1  # the reduced one: not sent
    assert not full.reduced and full.request.seq == seq


def test_a_refinement_stops_for_a_newer_move_and_follows_it():
    gate, reached = threading.Event(), threading.Event()

    class Gated(Collector):
        def __call__(self, r):
            super().__call__(r)
            if len(self.results) == 1:  # hold the worker after the first reduced frame
                reached.set()
                assert gate.wait(10)

    out = Gated()
    volume = vomkit.sample(64)
    w = RenderWorker(volume, out, refine_delay_s=0.0).start()
    try:
        w.seconds_per_ray = 1.0
        scene = Scene(size=(128, 128))
        w.submit(scene, interactive=True)
        assert reached.wait(30)
        with w._render_lock:  # the refinement starts and waits here
            gate.set()
            _wait_until(lambda: w._current is not None and w._current.refine)
            moved = scene.replace(camera=Camera(azimuth=10.0))
            w.submit(moved, interactive=True)
        results = out.wait(3)
        assert w.interrupted == 1
        assert results[1].reduced and results[1].request.scene is moved  # not the refinement
        assert results[2].request.refine and results[2].request.scene is moved
    finally:
        w.close()


def test_which_newer_request_stops_a_render():
    scene = Scene(size=(32, 32))
    move, end = RenderRequest(scene, interactive=True), RenderRequest(scene)
    refine = RenderRequest(scene, refine=True)
    assert superseded(refine, False, move) and superseded(refine, False, end)
    assert superseded(move, True, end) and not superseded(move, True, move)  # drags go on
    assert not superseded(end, False, end) and not superseded(end, False, move)
    assert not superseded(refine, False, None)


def test_a_full_request_for_the_frame_shown_or_in_flight_is_not_rendered_again(worker):
    scene = Scene(size=(48, 48))
    first = worker.submit(scene)
    worker.out.wait(1)
    assert worker.submit(scene) == first and worker.skipped == 1  # the frame shown
    assert worker.idle() and worker.frames == 1
    other = scene.replace(shift=5.0)
    with worker._render_lock:
        second = worker.submit(other)
        _wait_until(lambda: worker._busy)
        assert worker.submit(other) == second  # the frame in flight
        assert worker.submit(other, interactive=True) != second  # a move is a new request
        assert worker.submit(other) == second and worker.queued() == 0  # the move dropped
    worker.out.wait(2)
    _wait_until(worker.idle)
    assert worker.frames == 2 and worker.skipped == 3


def test_worker_reports_errors_and_goes_on(worker):
    worker.submit(Scene(size=(32, 32), transfer_function="no-such-preset"))
    assert "no-such-preset" in worker.out.wait(1)[0].error
    worker.submit(Scene(size=(32, 32)))
    assert worker.out.wait(2)[1].error is None


def test_interactive_scale_and_scaled_scene():
    assert interactive_scale(1e-9, (512, 512), 0.05) == 1.0
    assert interactive_scale(4e-6, (512, 512), 0.07) == 1 / 4  # 1 s frames -> 128 px
    assert interactive_scale(1.0, (256, 256), 0.05) == 1 / 8  # never under 32 px
    assert interactive_scale(1.0, (64, 64), 0.05) == 1 / 2
    s = scaled_scene(Scene(size=(512, 512), halo=HaloParams(size_px=12)), 1 / 4)
    assert s.size == (128, 128) and s.halo.size_px == 3 and s.vicinity.size_px == 2
    mm = Scene(size=(512, 512), vicinity=VicinityParams(operator="ssao", size_mm=20.0))
    assert scaled_scene(mm, 1 / 4).vicinity == replace(mm.vicinity, size_px=2)  # mm kept


# -- the CLI and the app layer -------------------------------------------------------------


def test_view_command_options():
    from vomkit.cli import build_parser

    args = build_parser().parse_args(["view"])
    assert (args.host, args.port, args.no_browser, args.scan) == ("127.0.0.1", 8080, False, None)
    args = build_parser().parse_args(["view", "ct.nii", "--port", "9000", "--no-browser"])
    assert (args.scan, args.port, args.no_browser) == ("ct.nii", 9000, True)


def test_missing_viewer_stack_is_one_clear_error(monkeypatch, capsys):
    import vomkit.viewer as viewer
    from vomkit.cli import main

    monkeypatch.setitem(viewer.VIEWER_PACKAGES, "vomkit_no_such_module", "no-such-pkg")
    with pytest.raises(VomkitError, match="no-such-pkg.*vomkit\\[viewer\\]"):
        require_viewer()
    assert main(["view", "--no-browser"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'vomkit[viewer]'" in err


def test_app_requests_renders_for_drags_but_not_for_keys(small):
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    pytest.importorskip("trame_rca", reason="the viewer extra is not installed")
    from vomkit.viewer.app import ViewerApp

    app = ViewerApp(small, Scene(size=(256, 256)))
    try:
        submitted = []
        real = app.worker.submit
        app.worker.submit = lambda *a, **k: submitted.append(k) or real(*a, **k)
        app.on_interaction({"type": "keyUp", "key": "x"})
        app.on_interaction({"type": "keyDown", "key": "r"})
        assert submitted == []
        app.on_interaction(_ev("LeftButtonPress"))
        app.on_interaction(_ev("MouseMove", x=140))
        app.on_interaction(_ev("LeftButtonRelease", x=140))
        assert submitted == [{"interactive": True}, {"interactive": False}]
        assert app.camera.azimuth < 0 and "azimuth -36.0°" in app.state.camera_text
        app.state.halo_size = 30
        assert app.current_scene().halo.size_px == 30
        app.reset_camera()
        assert app.camera == Camera()
    finally:
        app.close()


def test_app_downloads_the_png_and_the_scene(small):
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    pytest.importorskip("trame_rca", reason="the viewer extra is not installed")
    import asyncio
    import io
    import json

    from PIL import Image

    from vomkit.viewer import layout
    from vomkit.viewer.app import DOWNLOAD_PNG, DOWNLOAD_SCENE, ViewerApp

    app = ViewerApp(small, Scene(size=(256, 256)))
    try:
        app.state.vicinity_operator = "hbao"
        click = layout._download_click(app, app.download_png, DOWNLOAD_PNG, "image/png")
        assert click.startswith("trigger('") and f"utils.download('{DOWNLOAD_PNG}'" in click
        png = asyncio.run(app.download_png())
        image = Image.open(io.BytesIO(png))
        assert image.format == "PNG" and image.size == (256, 256)
        assert DOWNLOAD_PNG in app.state.message and app.state.error == ""
        scene = Scene.from_dict(json.loads(app.download_scene()))
        assert scene == app.current_scene() and scene.vicinity.operator == "hbao"
        assert DOWNLOAD_SCENE in app.state.message
        app.state.vicinity_size_mm = -1  # not a radius: no download, the error shown
        assert app.download_scene() is None and "size_mm" in app.state.error
    finally:
        app.close()


def test_app_shows_a_compile_in_the_page_and_clears_it_with_the_first_frame(small, monkeypatch):
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    pytest.importorskip("trame_rca", reason="the viewer extra is not installed")
    from numba import njit

    from vomkit import jit
    from vomkit.viewer.app import ViewerApp

    def fresh(x):
        return x - 1

    def later(x):
        return x + 7

    monkeypatch.setitem(jit.GROUPS, "tests", ("a test kernel", 1))
    monkeypatch.setattr(fresh, "__module__", "tests.viewer")
    monkeypatch.setattr(later, "__module__", "tests.viewer")
    app = ViewerApp(small, Scene(size=(64, 64)))
    try:
        app.worker.close()  # no frame arrives by itself: this test delivers them
        assert njit(fresh)(3) == 2  # a real compile: numba's event reaches the app
        assert app.state.message.startswith("compiling a test kernel for first use")
        app._deliver(app.worker.render_now(app.current_scene()))
        assert app.state.message == ""
    finally:
        app.close()
    assert njit(later)(1) == 8  # compiled after close: the app's listener is gone
    assert app.state.message == ""
