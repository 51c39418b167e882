"""The Python API: ``render`` chains the stages, ``reapply_effects`` re-applies the effects only.

Everything runs on the small built-in phantom (``vomkit.sample(64)``) at 64 x 64 pixels or less.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from _helpers import changed, within

import vomkit
from vomkit import (
    Frame,
    HaloParams,
    LightingParams,
    ParameterError,
    RaycastParams,
    VicinityParams,
    VomkitError,
)
from vomkit.effects import over_background
from vomkit.phantom import BRAIN, SKIN, SKULL, VENTRICLES, VESSELS
from vomkit.transfer import preset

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
    assert set(frame.timings) >= {"raycast", "effects"}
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
    assert np.array_equal(vomkit.reapply_effects(frame), frame.image)
    again = vomkit.reapply_effects(
        frame, vicinity=frame.vicinity, halo=frame.halo, background=(1, 1, 1)
    )
    assert np.array_equal(again, frame.image)


def test_shade_with_new_parameters_changes_the_image_without_casting_rays(
    phantom, frame, monkeypatch
):
    def no_rays(*args, **kwargs):
        raise AssertionError("shade must not cast rays")

    # ``vomkit.render`` and ``vomkit.raycast`` are the functions; patch the modules
    monkeypatch.setattr(
        importlib.import_module("vomkit.raycaster.numba_backend"), "raycast_numba", no_rays
    )
    monkeypatch.setattr(
        importlib.import_module("vomkit.raycaster.reference"), "raycast_reference", no_rays
    )
    monkeypatch.setattr(importlib.import_module("vomkit.backends"), "raycast", no_rays)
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
        image = vomkit.reapply_effects(frame, **kw)
        assert image.shape == frame.image.shape and image.dtype == np.float32, what
        assert 0.0 <= image.min() and image.max() <= 1.0, what
        assert not np.array_equal(image, frame.image), f"{what} should change the image"
    # and the frame's own parameters still give its image back
    assert np.array_equal(vomkit.reapply_effects(frame), frame.image)


def test_both_effects_off_is_the_color_over_the_background(frame):
    for bg in ((1.0, 1.0, 1.0), (0.0, 0.0, 0.0), (0.2, 0.4, 0.6)):
        image = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO, background=bg)
        expected = over_background(frame.color, bg).astype(np.float32)
        assert np.array_equal(image, expected)
        assert np.allclose(image[frame.color[..., 3] == 0], bg)


def test_render_with_both_effects_off_is_the_color_over_the_background(phantom):
    f = vomkit.render(
        phantom, size=(32, 32), vicinity=NO_VICINITY, halo=NO_HALO, background=(0, 0, 0)
    )
    assert np.array_equal(f.image, over_background(f.color, (0, 0, 0)).astype(np.float32))


def test_vicinity_shading_darkens_foreground_only(frame):
    plain = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    shaded = vomkit.reapply_effects(frame, halo=NO_HALO)
    diff = changed(plain, shaded)
    assert diff.any()
    assert np.all(frame.depth[diff] < 1.0), "vicinity shading acts on foreground pixels"
    assert np.all(shaded <= plain), "a white vicinity color only darkens"


def test_halos_change_background_only_and_stay_near_the_object(frame):
    plain = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    halo = HaloParams(size_px=5)
    haloed = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=halo)
    diff = changed(plain, haloed)
    assert diff.any()
    assert np.all(frame.depth[diff] == 1.0), "halos act on background pixels"
    assert np.all(within(frame.depth < 1.0, halo.size_px)[diff])
    assert np.all(haloed <= plain), "a black halo only darkens"


def test_zero_weight_halo_and_zero_factor_vicinity_change_nothing(frame):
    plain = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    zero = vomkit.reapply_effects(
        frame, vicinity=VicinityParams(factor=0.0), halo=HaloParams(weight=0.0)
    )
    assert np.array_equal(zero, plain)


def test_halos_restricted_to_a_structure_change_fewer_pixels(frame):
    plain = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    everywhere = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=HaloParams(size_px=6))
    vessels = vomkit.reapply_effects(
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
    plain = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    skull = vomkit.reapply_effects(
        frame, vicinity=VicinityParams(structures=(SKULL,)), halo=NO_HALO
    )
    diff = changed(plain, skull)
    assert diff.any()
    assert np.all(frame.ids[diff] == SKULL)


def test_structure_halo_color_tints_the_halo(frame):
    plain = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO)
    red = HaloParams(structures=(VESSELS,), structure_colors={VESSELS: (1.0, 0.0, 0.0)})
    image = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=red)
    diff = changed(plain, image)
    assert diff.any()
    # blending towards red never lowers the red channel and lowers green and blue
    assert np.all(image[diff][:, 0] >= plain[diff][:, 0] - 1e-6)
    assert np.all(image[diff][:, 1:] < plain[diff][:, 1:])
    assert np.allclose(image[diff & (frame.color[..., 3] == 0)][:, 0], 1.0)


def test_additive_halos_add_the_halo_color(frame):
    black = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=NO_HALO, background=(0, 0, 0))
    blue = HaloParams(mode="additive", color=(0.0, 0.0, 1.0))
    image = vomkit.reapply_effects(frame, vicinity=NO_VICINITY, halo=blue, background=(0, 0, 0))
    diff = changed(black, image)
    assert diff.any()
    assert np.all(image[diff][:, 2] > black[diff][:, 2])
    assert np.array_equal(image[..., :2], black[..., :2])


def test_render_takes_a_scene_and_field_overrides(phantom):
    scene = vomkit.Scene(size=(24, 16), halo=HaloParams(size_px=5))
    by_scene = vomkit.render(phantom, scene)
    by_fields = vomkit.render(phantom, size=(24, 16), halo=HaloParams(size_px=5))
    assert np.array_equal(by_scene.image, by_fields.image)
    assert by_scene.scene == scene and by_scene.image.shape == (16, 24, 3)
    overridden = vomkit.render(phantom, scene, size=(12, 12))
    assert overridden.image.shape == (12, 12, 3) and overridden.scene.halo.size_px == 5
    with pytest.raises(TypeError, match="colour"):
        vomkit.render(phantom, colour=1)
    with pytest.raises(ParameterError, match="must be a vomkit.Scene"):
        vomkit.render(phantom, {"size": (8, 8)})


def test_no_deprecated_names_are_left(phantom):
    for gone in ("shade", "reshade", "ShadingParams"):
        assert not hasattr(vomkit, gone), gone
    from vomkit import params, render

    assert not hasattr(params, "ShadingParams")
    assert not hasattr(render, "shade_buffers")
    with pytest.raises(TypeError, match="tf"):
        vomkit.render(phantom, size=(16, 16), tf="ct-bone")
