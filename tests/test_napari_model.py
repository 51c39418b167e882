"""The napari plugin's parts that need no napari: geometry, the camera mapping, layers as a
volume, a layer's transfer function, the reader's claims and the import contract.

napari's projection is written out here from vispy's camera (``PerspectiveCamera`` and
``Base3DRotationCamera``): the image height at the centre's plane is ``height / zoom``, a
perspective eye sits ``height / zoom / (2 tan(fov / 2))`` behind the centre, right is
``view x up``. ``tests/test_napari.py`` checks the same against vispy's own transform.
"""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import tomllib

from vomkit.camera import Camera, view_frame
from vomkit.errors import ParameterError, VomkitError
from vomkit.lazy import LazyVolume
from vomkit.napari.camera import (
    NapariView,
    is_mirrored,
    napari_camera,
    unmirrored_orientation,
    vomkit_camera,
)
from vomkit.napari.geometry import layer_affine, layer_matrix, napari_affine, vomkit_affine
from vomkit.napari.layers import layer_transfer_function, layers_volume
from vomkit.napari.reader import SUFFIXES, StoreArray, get_reader
from vomkit.volume import Volume

ROOT = Path(__file__).resolve().parents[1]
CORNERS = np.array([[x, y, z] for x in (0, 40) for y in (-10, 30) for z in (5, 65)], float)


def rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def napari_pixel(view: NapariView, p: np.ndarray) -> np.ndarray:
    """Where napari draws world point ``p`` (x, y, z mm): (column, row) in pixels."""
    f = np.array(view.view_direction[::-1])
    u = np.array(view.up_direction[::-1])
    r = np.cross(f, u)
    c = np.array(view.center[::-1])
    w, h = view.canvas
    half = h / view.zoom / 2
    if view.perspective == 0:
        x, y = (p - c) @ r, (p - c) @ u
    else:
        eye_distance = 2 * half / (2 * math.tan(math.radians(view.perspective) / 2))
        q = p - (c - eye_distance * f)
        x, y = (q @ r) / (q @ f) * eye_distance, (q @ u) / (q @ f) * eye_distance
    return np.array([(x / (w / h * half) + 1) / 2 * w, (1 - y / half) / 2 * h])


def vomkit_pixel(camera: Camera, size, p: np.ndarray) -> np.ndarray:
    """Where vomkit's camera projects ``p``: the ray of ``camera.generate_rays`` through it."""
    fr = view_frame(camera, CORNERS)
    w, h = size
    if fr.perspective:
        q = p - (fr.center - fr.distance * fr.forward)
        d = q @ fr.forward
        x, y = (q @ fr.right) / d * fr.distance, (q @ fr.up) / d * fr.distance
    else:
        x, y = (p - fr.center) @ fr.right, (p - fr.center) @ fr.up
    half = fr.half_height
    return np.array([(x / (w / h * half) + 1) / 2 * w, (1 - y / half) / 2 * h])


def random_view(seed: int, perspective: float) -> NapariView:
    rng = np.random.default_rng(seed)
    rot = rotation(seed)
    return NapariView(
        center=tuple(rng.uniform(0, 50, 3)),
        view_direction=tuple(rot[:, 0]),
        up_direction=tuple(rot[:, 1]),
        zoom=float(rng.uniform(4, 12)),
        perspective=perspective,
        canvas=(int(rng.integers(100, 900)), int(rng.integers(100, 900))),
    )


@pytest.mark.parametrize("perspective", [0.0, 15.0, 30.0])
def test_vomkit_camera_projects_every_point_where_napari_draws_it(perspective):
    exact = 0
    for seed in range(60):
        view = random_view(seed, perspective)
        match = vomkit_camera(view, CORNERS)
        if not match.exact:
            continue
        exact += 1
        points = np.vstack([CORNERS, CORNERS.mean(axis=0), view.center[::-1]])
        for p in points:
            np.testing.assert_allclose(
                vomkit_pixel(match.camera, view.canvas, p), napari_pixel(view, p), atol=1e-6
            )
    assert exact >= 50


def test_the_camera_axes_are_napari_directions():
    view = random_view(3, 0.0)
    fr = view_frame(vomkit_camera(view, CORNERS).camera, CORNERS)
    f, u = np.array(view.view_direction[::-1]), np.array(view.up_direction[::-1])
    np.testing.assert_allclose(fr.forward, f, atol=1e-12)
    np.testing.assert_allclose(fr.up, u, atol=1e-12)
    np.testing.assert_allclose(fr.right, np.cross(f, u), atol=1e-12)


def test_looking_straight_down_or_up_maps_too():
    for sign in (1.0, -1.0):
        view = NapariView((30, 10, 20), (sign, 0, 0), (0, 0, 1), 5.0, 0.0, (300, 200))
        match = vomkit_camera(view, CORNERS)
        assert abs(abs(match.camera.elevation) - 90) < 1e-9
        p = CORNERS[5]
        np.testing.assert_allclose(
            vomkit_pixel(match.camera, view.canvas, p), napari_pixel(view, p), atol=1e-6
        )


def test_an_eye_closer_than_vomkit_allows_keeps_the_framing_and_says_so():
    view = NapariView((35, 10, 20), (0, -1, 0), (1, 0, 0), 40.0, 60.0, (400, 400))
    match = vomkit_camera(view, CORNERS)
    assert not match.exact and "nearer than" in match.note
    assert match.camera.view_angle == 120.0
    fr = view_frame(match.camera, CORNERS)
    assert fr.half_height == pytest.approx(400 / 40.0 / 2)


def test_a_mirrored_view_is_refused_with_its_remedy():
    view = NapariView((0, 0, 0), (1, 0, 0), (0, 1, 0), 1.0, 0.0, (10, 10), mirrored=True)
    with pytest.raises(ParameterError, match="mirrored.*orientation"):
        vomkit_camera(view, CORNERS)


def test_napari_orientations_mirrored_or_not():
    assert is_mirrored(("towards", "down", "right"))  # napari's default
    assert not is_mirrored(("away", "down", "right"))
    assert not is_mirrored(("towards", "up", "right"))
    assert is_mirrored(("away", "up", "right"))
    for o in [("towards", "down", "right"), ("away", "up", "left")]:
        flipped = unmirrored_orientation(o)
        assert flipped[1:] == o[1:] and is_mirrored(flipped) != is_mirrored(o)


@pytest.mark.parametrize("projection", ["orthographic", "perspective"])
def test_napari_camera_is_the_inverse(projection):
    cam = Camera(azimuth=35, elevation=-20, roll=12, zoom=1.7, pan=(4, -3), projection=projection)
    settings = napari_camera(cam, CORNERS, (320, 240))
    view = NapariView(canvas=(320, 240), **settings)
    back = vomkit_camera(view, CORNERS)
    assert back.exact
    for name in ("azimuth", "elevation", "roll", "zoom", "view_angle"):
        assert getattr(back.camera, name) == pytest.approx(getattr(cam, name), abs=1e-9)
    np.testing.assert_allclose(back.camera.pan, cam.pan, atol=1e-9)


def test_affines_convert_both_ways_exactly():
    a = np.eye(4)
    a[:3, :3] = rotation(1) @ np.diag([0.7, 1.1, 2.5])
    a[:3, 3] = (-12.5, 3.25, 100.0)
    n = napari_affine(a)
    assert np.array_equal(vomkit_affine(n), a)
    ijk = np.array([3.0, 5.0, 7.0, 1.0])
    zyx = np.array([7.0, 5.0, 3.0, 1.0])
    np.testing.assert_allclose((n @ zyx)[:3], (a @ ijk)[:3][::-1], atol=1e-12)
    with pytest.raises(VomkitError):
        napari_affine(np.eye(3))


class FakeColormap:
    """A napari colormap's ``map``: a linear ramp from black to ``top``."""

    name = "ramp"

    def __init__(self, top=(1.0, 0.5, 0.25)):
        self.top = np.array(top)

    def map(self, t):
        t = np.asarray(t, float).reshape(-1, 1)
        return np.hstack([t * self.top, np.ones_like(t)])


class FakeLabelColormap:
    def __init__(self, colors):
        self.colors = colors

    def map(self, values):
        return np.array([(*self.colors.get(int(v), (0.5, 0.5, 0.5)), 1.0) for v in values])


def fake_layer(data, matrix=None, **kw):
    """A stand-in of a napari layer: its data, name and transform (all in ``affine``)."""
    matrix = np.eye(4) if matrix is None else matrix
    defaults = {"name": "scan", "rgb": False, "multiscale": False}
    if "ndim" not in kw:
        defaults["ndim"] = np.ndim(data)
    return SimpleNamespace(
        data=data, affine=SimpleNamespace(affine_matrix=matrix), **{**defaults, **kw}
    )


def test_layer_transfer_function_follows_limits_colormap_gamma_opacity():
    layer = SimpleNamespace(contrast_limits=(100.0, 300.0), colormap=FakeColormap(), gamma=2.0,
                            opacity=0.5, name="scan")  # fmt: skip
    tf = layer_transfer_function(layer)
    rgba = tf.evaluate(np.array([50.0, 100.0, 200.0, 300.0, 400.0]))
    np.testing.assert_allclose(rgba[:, 3], [0, 0, 0.25 * 0.5, 0.5, 0.5], atol=0.02)
    np.testing.assert_allclose(rgba[2, :3], 0.25 * np.array([1.0, 0.5, 0.25]), atol=0.02)
    np.testing.assert_allclose(rgba[3, :3], [1.0, 0.5, 0.25], atol=1e-9)


def test_an_image_layer_becomes_a_volume_over_the_same_array_and_its_geometry():
    data = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)
    a = np.diag([0.5, 0.7, 2.0, 1.0])
    a[:3, 3] = (1, 2, 3)
    made = layers_volume(fake_layer(data, napari_affine(a)))
    assert isinstance(made.volume, Volume)
    assert np.shares_memory(made.volume.data, data)
    assert np.array_equal(made.volume.affine, a)


@pytest.mark.parametrize(
    ("kw", "message"),
    [({"rgb": True}, "RGB"), ({"ndim": 2}, "2 dimensions"), ({"ndim": 4}, "4 dimensions")],
)
def test_images_vomkit_cannot_render_are_refused_in_one_line(kw, message):
    data = np.zeros((4, 5, 6), np.float32)
    with pytest.raises(VomkitError, match=message) as e:
        layers_volume(fake_layer(data, **kw))
    assert "\n" not in str(e.value) and "'scan'" in str(e.value)


def test_labels_layers_become_structures_with_their_colors_and_distinct_ids():
    data = np.zeros((6, 6, 6), np.int16)
    first = np.zeros((6, 6, 6), np.uint8)
    first[1:3, 1:3, 1:3] = 1
    first[4:, 4:, 4:] = 2
    second = np.zeros((6, 6, 6), np.uint8)
    second[0, 0, 0] = 1
    red, blue = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)
    labels = [
        fake_layer(first, name="organs", colormap=FakeLabelColormap({1: red, 2: blue}),
                   features={"index": [1, 2], "name": ["liver", "kidney"]}),
        fake_layer(second, name="tumour", colormap=FakeLabelColormap({1: blue}), features={}),
    ]  # fmt: skip
    before = [first.copy(), second.copy()]
    made = layers_volume(fake_layer(data), labels)
    names = {s.id: (s.name, s.color) for s in made.structures}
    assert names == {1: ("liver", red), 2: ("kidney", blue), 3: ("tumour 1", blue)}
    assert made.volume.labels[0, 0, 0] == 3 and made.volume.labels[5, 5, 5] == 2
    assert np.array_equal(first, before[0]) and np.array_equal(second, before[1])


def test_labels_on_another_grid_are_resampled_through_world_space():
    data = np.zeros((8, 8, 8), np.int16)
    coarse = np.zeros((4, 4, 4), np.uint8)
    coarse[1, 1, 1] = 1
    layer = fake_layer(coarse, napari_affine(np.diag([2.0, 2.0, 2.0, 1.0])), name="mask",
                       colormap=FakeLabelColormap({}), features={})  # fmt: skip
    made = layers_volume(fake_layer(data), [layer])
    assert made.volume.labels[2, 2, 2] == 1 and made.volume.labels[0, 0, 0] == 0
    assert any("another grid" in n for n in made.notes)
    moved = np.eye(4)
    moved[:3, 3] = 1000.0
    far = fake_layer(coarse, moved, name="far", colormap=FakeLabelColormap({}), features={})
    with pytest.raises(VomkitError, match="does not overlap"):
        layers_volume(fake_layer(data), [far])


def test_a_multiscale_list_becomes_a_lazy_volume_of_its_levels():
    fine = np.random.default_rng(0).random((8, 10, 12)).astype(np.float32)
    coarse = fine[::2, ::2, ::2].copy()
    made = layers_volume(fake_layer([fine, coarse], multiscale=True, ndim=3))
    volume = made.volume
    assert isinstance(volume, LazyVolume) and len(volume.levels) == 2
    assert volume.levels[1].spacing == pytest.approx((2.0, 2.0, 2.0))
    np.testing.assert_allclose(volume.levels[1].affine[:3, 3], [0.5, 0.5, 0.5])


def test_layer_affine_composes_napari_transforms():
    m = napari_affine(np.diag([2.0, 3.0, 4.0, 1.0]))
    assert np.array_equal(layer_affine(fake_layer(np.zeros((2, 2, 2)), m)), np.diag([2, 3, 4, 1.0]))
    layer = fake_layer(np.zeros((2, 2, 2)), m, scale=(1.0, 2.0, 0.5), translate=(5.0, 0.0, -1.0),
                       shear=(0.1, 0.0, 0.2), rotate=np.eye(3))  # fmt: skip
    zyx = np.array([1.0, 1.0, 1.0])
    inner = np.array([[1, 0.1, 0], [0, 1, 0.2], [0, 0, 1]]) @ (zyx * [1.0, 2.0, 0.5]) + [5, 0, -1]
    expected = np.diag([4.0, 3.0, 2.0]) @ inner
    np.testing.assert_allclose((layer_matrix(layer) @ [*zyx, 1.0])[:3], expected, atol=1e-12)


def test_store_array_reads_only_the_window_asked_for():
    from vomkit.lazy import ArrayStore

    asked = []

    class Counting(ArrayStore):
        def read(self, box):
            asked.append(box)
            return super().read(box)

    base = np.arange(5 * 6 * 7).reshape(5, 6, 7)
    arr = StoreArray(Counting(base))
    assert arr.shape == base.shape and arr.ndim == 3
    assert np.array_equal(arr[1:4, 2, ::3], base[1:4, 2, ::3])
    assert np.array_equal(arr[-1], base[-1])
    assert asked[0] == (slice(1, 4), slice(2, 3), slice(0, 7))
    assert arr[3:1].shape == (0, 6, 7)
    assert np.array_equal(np.asarray(arr), base)


def test_the_reader_claims_vomkit_formats_and_leaves_napari_its_own(tmp_path):
    from vomkit.io.writers import write_volume

    nrrd = tmp_path / "a.nrrd"
    write_volume(nrrd, np.zeros((3, 4, 5), np.int16), np.eye(4))
    assert get_reader(str(nrrd)) is not None and get_reader([str(nrrd)]) is not None
    assert all(get_reader(str(tmp_path / f"x{s}")) is not None for s in SUFFIXES)
    for name in ("a.tif", "a.tiff", "a.npy", "a.png"):
        assert get_reader(str(tmp_path / name)) is None
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "notes.txt").write_text("not a scan")
    assert get_reader(str(tmp_path / "plain")) is None
    assert get_reader([str(nrrd), str(nrrd)]) is None


def test_the_manifest_claims_what_the_reader_claims():
    yaml = pytest.importorskip("yaml")

    manifest = yaml.safe_load((ROOT / "src/vomkit/napari/napari.yaml").read_text())
    (reader,) = manifest["contributions"]["readers"]
    assert sorted(p.removeprefix("*") for p in reader["filename_patterns"]) == sorted(SUFFIXES)
    assert reader["accepts_directories"] is True


def test_every_module_but_the_plugin_is_kept_from_napari():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    (contract,) = [c for c in config["contracts"] if "napari" in c["name"]]
    listed = set(contract["source_modules"])
    package = ROOT / "src" / "vomkit"
    modules = {
        f"vomkit.{p.stem}"
        for p in package.iterdir()
        if (p.suffix == ".py" or (p / "__init__.py").exists()) and not p.name.startswith("__")
    }
    assert modules - {"vomkit.napari"} == listed
    assert "napari" in contract["forbidden_modules"] and "qtpy" in contract["forbidden_modules"]
