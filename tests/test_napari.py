"""The napari plugin in napari: the reader, the Depth cues widget, napari's camera.

Each test drives a real napari viewer (napari's ``make_napari_viewer``, pytest-qt) on a private
Xvfb display (``xvfb_display`` in conftest.py): ``QT_QPA_PLATFORM=offscreen`` gives vispy no
GL context, so the 3-D view needs an X server.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

napari = pytest.importorskip("napari")

import vomkit  # noqa: E402
from vomkit.camera import Camera, view_frame  # noqa: E402
from vomkit.cli import main  # noqa: E402
from vomkit.io.writers import write_volume  # noqa: E402
from vomkit.lazy import LazyVolume, from_array  # noqa: E402
from vomkit.napari.camera import camera_model, napari_view, vomkit_camera  # noqa: E402
from vomkit.napari.geometry import layer_affine, layer_matrix, napari_affine  # noqa: E402
from vomkit.params import HaloParams, VicinityParams  # noqa: E402
from vomkit.scene import load_scene  # noqa: E402
from vomkit.viewer.display import to_uint8  # noqa: E402
from vomkit.viewer.state import OPTIONS  # noqa: E402
from vomkit.volume import Structure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DOCS_IMAGE = ROOT / "docs" / "images" / "napari-depth-cues.png"

pytestmark = pytest.mark.napari


def private(obj, *names):
    """``obj.<names...>`` past napari's warning on private attributes: these tests reach
    the Qt window and vispy on purpose (the plugin itself uses napari's public API only)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        for name in names:
            obj = getattr(obj, name)
    return obj


@pytest.fixture(autouse=True)
def _display(xvfb_display):
    """Every test here runs on the private X display (before Qt starts)."""
    return xvfb_display


def wait(qtbot, condition, timeout: float = 120.0) -> None:
    qtbot.waitUntil(condition, timeout=int(timeout * 1000))


def sized(viewer, width: int = 1000, height: int = 640):
    """The window at a fixed size, the events that resize the canvas processed."""
    from qtpy.QtWidgets import QApplication

    private(viewer.window, "_qt_window").resize(width, height)
    QApplication.processEvents()
    return viewer


def rotated_affine() -> np.ndarray:
    """A voxel-to-world affine with rotation, anisotropic voxels and an origin."""
    c, s = np.cos(0.3), np.sin(0.3)
    a = np.eye(4)
    a[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ np.diag([1.2, 0.9, 1.5])
    a[:3, 3] = (-30.0, 12.0, 40.0)
    return a


def write_scan(folder: Path, affine: np.ndarray | None = None) -> tuple[Path, Path]:
    """A small phantom as ``scan.nrrd`` and its label map as ``labels.seg.nrrd`` (names and
    colors), on the same grid."""
    vol = vomkit.sample(48)
    affine = vol.affine if affine is None else affine
    scan, labels = folder / "scan.nrrd", folder / "labels.seg.nrrd"
    write_volume(scan, vol.data, affine)
    structures = tuple(
        Structure(id=s.id, name=s.name, color=s.color or (0.2, 0.6, 0.9))
        for s in vol.structures
        if s.id in vol.label_ids()
    )
    write_volume(labels, vol.labels, affine, structures)
    return scan, labels


def open_scan(viewer, *paths: Path):
    layers = []
    for path in paths:
        layers += viewer.open(str(path), plugin="vomkit")
    return layers


def depth_cues(viewer, *, resolution: float = 0.5):
    _, widget = viewer.window.add_plugin_dock_widget("vomkit", "Depth cues")
    widget.option_controls.set("resolution", resolution)
    return widget


def full_frame_of_now(qtbot, widget):
    """Wait for the full-quality frame of the scene the widget shows now."""
    wait(qtbot, lambda: widget.frame is not None and widget.idle())
    wait(qtbot, lambda: widget.frame.scene == widget.scene and widget.idle())
    return widget.frame


def test_the_manifest_validates():
    npe2 = shutil.which("npe2", path=str(Path(sys.executable).parent)) or shutil.which("npe2")
    assert npe2 is not None
    run = subprocess.run([npe2, "validate", "vomkit", "--imports"], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "valid" in run.stdout


def test_the_reader_gives_layers_in_world_mm_with_rotation_and_labels(tmp_path, make_napari_viewer):
    scan, labels = write_scan(tmp_path, rotated_affine())
    viewer = make_napari_viewer()
    image, seg = open_scan(viewer, scan, labels)
    loaded = vomkit.load(scan, labels=labels)
    assert isinstance(image, napari.layers.Image) and isinstance(seg, napari.layers.Labels)
    assert np.array_equal(layer_affine(image), loaded.affine)
    assert np.array_equal(np.asarray(image.data), loaded.data)
    k, j, i = 7, 11, 13
    world_zyx = np.asarray(image.data_to_world((k, j, i)))
    np.testing.assert_allclose(world_zyx[::-1], (loaded.affine @ [i, j, k, 1])[:3], atol=1e-9)
    assert np.array_equal(np.asarray(seg.data), loaded.labels)
    names = dict(zip(seg.features["index"], seg.features["name"], strict=True))
    for s in loaded.structures:
        if s.id in names:
            assert names[s.id] == s.name
            np.testing.assert_allclose(seg.colormap.map(np.array([s.id]))[0, :3], s.color,
                                       atol=1e-6)  # fmt: skip


@pytest.mark.filterwarnings("ignore:Non-orthogonal slicing:UserWarning")  # napari's 2-D display
def test_layer_matrix_is_naparis_own_composition():
    from napari.layers import Image

    layer = Image(np.zeros((3, 4, 5), np.float32), scale=(1.5, 0.5, 2.0), translate=(3, -2, 1),
                  rotate=(10.0, -20.0, 30.0), shear=(0.1, -0.2, 0.3),
                  affine=napari_affine(rotated_affine()))  # fmt: skip
    own = private(layer, "_data_to_world").affine_matrix
    np.testing.assert_allclose(layer_matrix(layer), own, atol=1e-12)


@pytest.mark.data
@pytest.mark.parametrize("scan", ["ct-head/CThead.nhdr", "ct-abdomen-dicom/series"])
def test_real_scans_open_with_vomkits_geometry(scan, shared_data, make_napari_viewer):
    path = shared_data / scan
    viewer = make_napari_viewer()
    (layer,) = open_scan(viewer, path)
    loaded = vomkit.load(path)
    a = loaded.affine
    if np.array_equal(a[:3, :3], np.diag(np.diag(a[:3, :3]))) and (np.diag(a)[:3] > 0).all():
        np.testing.assert_array_equal(layer.scale, np.diag(a)[:3][::-1])
        np.testing.assert_array_equal(layer.translate, a[:3, 3][::-1])
    assert np.array_equal(layer_affine(layer), a)
    last = np.array(layer.data.shape) - 1
    np.testing.assert_allclose(np.asarray(layer.data_to_world(last))[::-1],
                               (a @ [*last[::-1], 1])[:3], atol=1e-9)  # fmt: skip


def test_a_file_vomkit_cannot_read_is_one_notification_and_no_layer(tmp_path, make_napari_viewer):
    from napari.utils.notifications import notification_manager

    bad = tmp_path / "broken.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: nonsense\n\n")
    viewer = make_napari_viewer()
    before = len(notification_manager.records)
    assert open_scan(viewer, bad) == []
    messages = [str(n.message) for n in notification_manager.records[before:]]
    assert any("broken.nrrd" in m and "\n" not in m for m in messages), messages


def test_vomkits_camera_draws_each_point_where_napari_draws_it(make_napari_viewer):
    viewer = sized(make_napari_viewer(show=True))
    data = np.zeros((20, 30, 40), np.float32)
    data[4:16, 5:25, 6:34] = 1.0
    layer = viewer.add_image(data, affine=napari_affine(rotated_affine()))
    viewer.dims.ndisplay = 3
    node = private(viewer.window, "_qt_viewer", "canvas").layer_to_visual[layer].node
    corners = vomkit.Volume(data=data, affine=rotated_affine()).bounds_world()
    cases = [
        (("away", "down", "right"), 0.0, (10.0, 30.0, -50.0)),
        (("away", "down", "right"), 30.0, (10.0, 30.0, -50.0)),
        (("towards", "up", "right"), 20.0, (80.0, -20.0, 5.0)),
        (("towards", "down", "left"), 0.0, (-35.0, 60.0, 140.0)),
    ]
    for orientation, fov, angles in cases:
        camera_model(viewer).orientation = orientation
        camera_model(viewer).angles = angles
        camera_model(viewer).perspective = fov
        camera_model(viewer).zoom = camera_model(viewer).zoom * 1.05
        viewer.screenshot(canvas_only=True, flash=False)  # draws: the model and vispy agree
        view = napari_view(viewer)
        match = vomkit_camera(view, corners)
        assert match.exact
        transform = node.get_transform("visual", "canvas")
        for index in [(0, 0, 0), (19, 29, 39), (5, 20, 33), (19, 0, 7)]:
            p = transform.map(np.array(index[::-1], float))
            napari_px = p[:2] / p[3]
            world = (rotated_affine() @ [*index[::-1], 1.0])[:3]
            fr = view_frame(match.camera, corners)
            w, h = view.canvas
            if fr.perspective:
                q = world - (fr.center - fr.distance * fr.forward)
                x, y = (q @ fr.right, q @ fr.up) / (q @ fr.forward) * fr.distance
            else:
                x, y = (world - fr.center) @ fr.right, (world - fr.center) @ fr.up
            ours = ((x / (w / h * fr.half_height) + 1) / 2 * w, (1 - y / fr.half_height) / 2 * h)
            np.testing.assert_allclose(ours, napari_px, atol=1e-3)


def test_the_still_picture_is_the_command_lines_picture(tmp_path, qtbot, make_napari_viewer):
    scan, labels = write_scan(tmp_path)
    viewer = sized(make_napari_viewer(show=True))
    open_scan(viewer, scan, labels)
    widget = depth_cues(viewer)
    camera_model(viewer).angles = (15.0, -25.0, 40.0)
    camera_model(viewer).perspective = 25.0
    frame = full_frame_of_now(qtbot, widget)
    assert widget.camera_match.exact
    files = widget.save_scene(tmp_path / "view.json")
    saved = load_scene(tmp_path / "view.json")
    assert saved.volume == str(scan.resolve()) and saved.labels.endswith("view.labels.seg.nrrd")
    assert saved.camera == frame.scene.camera and saved.size == frame.image.shape[1::-1]
    assert len(files.written) == 2  # the label map and the scene; the scan is the file read
    out = tmp_path / "cli.png"
    assert main(["render", "--scene", str(tmp_path / "view.json"), "--backend", "cpu",
                 "-o", str(out)]) == 0  # fmt: skip
    from PIL import Image

    cli = np.asarray(Image.open(out).convert("RGB"))
    assert np.array_equal(cli, to_uint8(frame.image))
    shown = widget._pixmap
    assert (shown.width(), shown.height()) == frame.image.shape[1::-1]


def test_moving_napari_camera_renders_reduced_frames_then_the_full_one(qtbot, make_napari_viewer):
    viewer = sized(make_napari_viewer(show=True))
    vol = vomkit.sample(48)
    viewer.add_image(vol.data, affine=napari_affine(vol.affine))
    widget = depth_cues(viewer)
    first = full_frame_of_now(qtbot, widget)
    reduced = widget.reduced_frames
    for step in range(1, 200):  # a drag: camera events closer together than the settle time
        camera_model(viewer).angles = (0.0, 0.5 * step, 90.0)
        qtbot.wait(60)
        if widget.reduced_frames > reduced and step > 10:
            break
    assert widget.reduced_frames > reduced
    shown = widget.full_frames
    last = full_frame_of_now(qtbot, widget)
    assert widget.full_frames > shown
    assert last.scene.camera == vomkit_camera(napari_view(viewer), vol.bounds_world()).camera
    assert last.scene.camera != first.scene.camera
    assert np.abs(last.image - first.image).max() > 0.2
    again = vomkit.render(vol, last.scene)
    assert np.array_equal(to_uint8(again.image), to_uint8(last.image))


def two_structures():
    """A scan with two blobs apart, and its label map (1 left, 2 right)."""
    z, y, x = np.mgrid[:32, :32, :48]
    left = (z - 16) ** 2 + (y - 16) ** 2 + (x - 12) ** 2 < 49
    right = (z - 16) ** 2 + (y - 16) ** 2 + (x - 36) ** 2 < 49
    data = np.where(left | right, 1000, -1000).astype(np.int16)
    labels = (left * 1 + right * 2).astype(np.uint8)
    return data, labels


def test_a_labels_color_is_its_halo_color_and_unchecking_removes_its_halo(
    qtbot, make_napari_viewer
):
    data, labels = two_structures()
    viewer = sized(make_napari_viewer(show=True))
    viewer.add_image(data, name="blobs")
    green, blue = (0.0, 0.9, 0.0, 1.0), (0.0, 0.0, 1.0, 1.0)
    seg = viewer.add_labels(labels, name="blobs labels",
                            colormap={1: green, 2: blue, None: (0, 0, 0, 0)})  # fmt: skip
    widget = depth_cues(viewer, resolution=1.0)
    widget.controls.set("preset", "ct-bone")
    widget.controls.set("vicinity_on", False)
    widget.controls.set("halo_weight", 8.0)
    camera_model(viewer).angles = (0.0, 0.0, 90.0)
    both = full_frame_of_now(qtbot, widget)
    colors = both.scene.halo.structure_colors
    assert set(colors) == {1, 2}  # napari's float32 colors, as napari holds them
    np.testing.assert_allclose([colors[1], colors[2]], [green[:3], blue[:3]], atol=1e-6)
    assert both.scene.halo.structures is None
    widget.controls.set("s1_halo", False)
    only_blue = full_frame_of_now(qtbot, widget)
    assert only_blue.scene.halo.structures == (2,)
    changed = np.abs(both.image - only_blue.image).max(axis=2) > 0.02
    assert changed.any() and (both.ids[changed] == 0).all()  # halos: background pixels only
    greener = both.image[changed][:, 1] - only_blue.image[changed][:, 1]
    assert greener.mean() > 0.05
    seg.colormap = {1: (1.0, 0.0, 0.0, 1.0), 2: blue, None: (0, 0, 0, 0)}
    wait(qtbot, lambda: widget.idle() and widget.scene.halo.structure_colors[1] == (1.0, 0, 0))
    np.testing.assert_allclose(widget.scene.halo.structure_colors[2], blue[:3], atol=1e-6)


def notifications_since(start: int) -> list[str]:
    from napari.utils.notifications import notification_manager

    return [str(n.message) for n in notification_manager.records[start:]]


def test_layers_vomkit_cannot_render_give_one_message_and_stay_untouched(qtbot, make_napari_viewer):
    from napari.utils.notifications import notification_manager

    viewer = sized(make_napari_viewer(show=True))
    widget = depth_cues(viewer)
    flat = np.random.default_rng(0).random((40, 50)).astype(np.float32)
    rgb = np.random.default_rng(1).integers(0, 255, (8, 40, 50, 3), dtype=np.uint8)
    movie = np.random.default_rng(2).random((3, 8, 20, 30)).astype(np.float32)
    kept = [flat.copy(), rgb.copy(), movie.copy()]
    for add, what in [
        (lambda: viewer.add_image(flat, name="flat"), "has 2 dimensions"),
        (lambda: viewer.add_image(rgb, name="photo", rgb=True), "RGB"),
        (lambda: viewer.add_image(movie, name="movie"), "has 4 dimensions"),
    ]:
        start = len(notification_manager.records)
        add()
        wait(qtbot, lambda start=start: widget.idle() and bool(notifications_since(start)), 30)
        messages = notifications_since(start)
        assert any(what in m and "\n" not in m for m in messages), messages
        assert widget.volume is None and what in widget.message.text()
    for before, layer in zip(kept, list(viewer.layers), strict=True):
        assert np.array_equal(before, layer.data)
    viewer.layers.clear()
    data, labels = two_structures()
    viewer.add_image(data, name="blobs")
    start = len(notification_manager.records)
    far = viewer.add_labels(labels, name="elsewhere", translate=(500.0, 500.0, 500.0))
    wait(qtbot, lambda: widget.idle() and bool(notifications_since(start)), 30)
    assert any("elsewhere" in m and "does not overlap" in m for m in notifications_since(start))
    assert np.array_equal(far.data, labels)


class Guarded:
    """An array-like napari can slice, whose whole is never to be asked for."""

    def __init__(self, array: np.ndarray):
        self.array, self.shape, self.dtype, self.ndim = array, array.shape, array.dtype, 3
        self.size = array.size

    def __getitem__(self, key):
        return np.asarray(self.array[key])

    def __array__(self, dtype=None, copy=None):
        raise AssertionError("the whole of level 0 was asked for")


def test_dask_and_multiscale_layers_render_by_windows(qtbot, make_napari_viewer):
    da = pytest.importorskip("dask.array")
    vol = vomkit.sample(48)
    viewer = sized(make_napari_viewer(show=True))
    lazy = da.from_array(vol.data, chunks=16)
    layer = viewer.add_image(lazy, affine=napari_affine(vol.affine), name="dask")
    widget = depth_cues(viewer)
    frame = full_frame_of_now(qtbot, widget)
    assert isinstance(widget.volume, LazyVolume)
    assert widget.volume.levels[0].data.array is layer.data  # windows of the layer's own array
    expected = vomkit.render(from_array(lazy, affine=vol.affine), frame.scene)
    assert np.array_equal(to_uint8(expected.image), to_uint8(frame.image))
    viewer.layers.clear()
    fine = np.ascontiguousarray(vol.data)
    levels = [Guarded(fine), np.ascontiguousarray(fine[::2, ::2, ::2])]
    viewer.add_image(levels, multiscale=True, affine=napari_affine(vol.affine), name="pyramid")
    wait(qtbot, lambda: isinstance(widget.volume, LazyVolume) and widget.layer.name == "pyramid")
    frame = full_frame_of_now(qtbot, widget)
    assert len(widget.volume.levels) == 2 and frame.image.std() > 0.01


def test_setting_the_scene_moves_napari_and_every_control(qtbot, make_napari_viewer):
    viewer = sized(make_napari_viewer(show=True))
    vol = vomkit.sample(48)
    viewer.add_image(vol.data, affine=napari_affine(vol.affine))
    widget = depth_cues(viewer)
    full_frame_of_now(qtbot, widget)
    wanted = widget.scene.replace(
        camera=Camera(azimuth=40, elevation=25, roll=10, zoom=1.3, projection="perspective"),
        halo=HaloParams(size_px=7, weight=2.5),
        vicinity=VicinityParams(operator="vom-plane", factor=6.0),
        transfer_function="ct-skin-bone",
    )
    widget.scene = wanted
    frame = full_frame_of_now(qtbot, widget)
    cam = frame.scene.camera
    for name in ("azimuth", "elevation", "roll", "zoom", "view_angle"):
        assert getattr(cam, name) == pytest.approx(getattr(wanted.camera, name), abs=1e-6)
    forward = view_frame(wanted.camera, vol.bounds_world()).forward
    np.testing.assert_allclose(camera_model(viewer).view_direction, forward[::-1], atol=1e-9)
    assert frame.scene.halo.size_px == 7 and widget.controls.widgets["halo_size"].value() == 7
    # every option of vomkit view has its control
    assert {o.key for o in OPTIONS} <= set(widget.controls.widgets)
    assert frame.scene.vicinity.operator == "vom-plane"
    assert frame.scene.transfer_function == "ct-skin-bone"


def test_snapshot_and_turntable(tmp_path, qtbot, make_napari_viewer):
    from PIL import Image

    viewer = sized(make_napari_viewer(show=True))
    vol = vomkit.sample(48)
    viewer.add_image(vol.data, affine=napari_affine(vol.affine))
    widget = depth_cues(viewer, resolution=0.25)
    frame = full_frame_of_now(qtbot, widget)
    shot = widget.save_snapshot(tmp_path / "snap.png", edge=200)
    with Image.open(shot) as im:
        assert max(im.size) == 200
        w, h = frame.image.shape[1::-1]
        assert abs(im.size[0] / im.size[1] - w / h) < 0.02
    movie = widget.save_turntable(tmp_path / "turn.gif", frames=3)
    with Image.open(movie) as im:
        assert im.n_frames == 3 and im.size == (w, h)


def test_the_documentation_screenshot(tmp_path, qtbot, make_napari_viewer):
    """A real screenshot of napari with the widget: the built-in CT angiography, its aorta
    in a red halo. ``VOMKIT_DOCS_IMAGES=1`` writes it to docs/images/napari-depth-cues.png."""
    from PIL import Image

    from vomkit import data
    from vomkit.napari.reader import volume_layers

    volume = data.load("cta-aorta")
    viewer = sized(make_napari_viewer(show=True), 1400, 860)
    for array, kwargs, kind in volume_layers(volume, Path("cta-aorta.nii.gz")):
        getattr(viewer, f"add_{kind}")(array, **kwargs)
    viewer.layers.selection.active = viewer.layers[0]
    dock, widget = viewer.window.add_plugin_dock_widget("vomkit", "Depth cues")
    dock.setMinimumWidth(440)
    scene = data.scene("cta-aorta")
    widget.scene = widget.scene.replace(
        transfer_function=scene.transfer_function, halo=scene.halo, vicinity=scene.vicinity,
        shift=scene.shift, camera=replace(scene.camera, zoom=1.1),
    )  # fmt: skip
    frame = full_frame_of_now(qtbot, widget)
    assert frame.scene.halo.structures == scene.halo.structures
    viewer.layers["cta-aorta labels"].visible = False  # napari's own view: the scan alone
    viewer.layers["cta-aorta"].rendering = "attenuated_mip"
    widget.settings_area.ensureWidgetVisible(widget.controls.widgets["s1_halo"])
    qtbot.wait(300)
    shot = viewer.screenshot(canvas_only=False, flash=False)
    out = tmp_path / "napari-depth-cues.png"
    Image.fromarray(shot[..., :3]).save(out)
    picture = widget.picture.grab().toImage()
    assert picture.width() > 200 and picture.height() > 150
    assert shot.shape[0] >= 800 and shot[..., :3].std() > 20
    if os.environ.get("VOMKIT_DOCS_IMAGES"):
        shutil.copyfile(out, DOCS_IMAGE)
    assert DOCS_IMAGE.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert Image.open(DOCS_IMAGE).size[0] >= 1000
