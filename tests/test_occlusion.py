"""Occlusion operators against ground truth: analytic scenes and numpy oracles."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from vomkit import Camera, HaloParams, VicinityParams
from vomkit.camera import default_geometry, view_geometry
from vomkit.effects import build_vom, over_background, vicinity_darkening
from vomkit.effects.reference import brute_halo, brute_vicinity
from vomkit.errors import ParameterError
from vomkit.occlusion import (
    lookups_per_pixel,
    occlusion_term,
    occlusion_term_reference,
    operator_names,
)
from vomkit.occlusion.operators import reads
from vomkit.raycaster import RayBuffers
from vomkit.render import apply_effects
from vomkit.scene import Scene
from vomkit.study import ground_truth_occlusion
from vomkit.study.compare import pearson, spearman
from vomkit.transfer import TransferFunction
from vomkit.volume import volume_from_array

# Integer data: an exact lookup table (one entry per value), opaque above 700.
TF = TransferFunction(
    color_points=[(0, 1, 1, 1), (1000, 1, 1, 1)],
    opacity_points=[(0, 0), (300, 0), (700, 1), (1000, 1)],
)

OPERATORS = operator_names()
ORTHO = Camera(projection="orthographic")  # looks along -y, image right = world -x
MC_TOL = 0.03  # 256 stratified rays; measured errors are below 0.02 away from edges


def _scene(signed_distance: np.ndarray):
    """Material where the signed distance (voxels, > 0 outside) is negative, 1-voxel ramp."""
    data = np.rint(np.clip(0.5 - signed_distance, 0.0, 1.0) * 1000).astype(np.int16)
    return volume_from_array(data)


def _grid(shape):
    k, j, i = np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")
    return i, j, k


def test_plane_has_no_occlusion():
    i, j, k = _grid((32, 32, 32))
    gt = ground_truth_occlusion(_scene(j - 12.5), TF, ORTHO, (12, 12), radius_mm=8)
    assert gt.foreground[2:-2, 2:-2].all()
    assert np.nanmax(gt.occlusion) < 0.01
    np.testing.assert_allclose(gt.normal[6, 6], [0, 1, 0], atol=1e-6)


def _segment(h):
    """Cosine-weighted fraction of the hemisphere that meets a wall at distance h * R."""
    h = np.clip(h, 0.0, 1.0)
    return (np.arccos(h) - h * np.sqrt(1 - h * h)) / np.pi


def test_inside_corner_is_half_occluded():
    # A floor (y <= 7.5) and a wall (x <= 10.5), both opaque; receivers on the floor.
    i, j, k = _grid((64, 48, 32))
    radius = 30.0
    gt = ground_truth_occlusion(
        _scene(np.minimum(j - 7.5, i - 10.5)), TF, ORTHO, (40, 40), radius_mm=radius
    )
    p = gt.point  # voxel index = world mm here
    floor = gt.foreground & (np.abs(p[..., 1] - 7.5) < 1) & (np.abs(p[..., 2] - 32) < 8)
    x = p[..., 0][floor] - 10.5
    near = (x > 2) & (x < 8)
    assert near.sum() >= 4
    np.testing.assert_allclose(gt.occlusion[floor][near], _segment(x[near] / radius), atol=MC_TOL)
    assert _segment(0.0) == pytest.approx(0.5)  # at the wall itself: exactly half


def _v_groove_expected(length, radius, beta, n=200_000):
    """Occlusion of a point on one wall of a V-groove, at ``length`` from the apex: the
    cosine-weighted share of directions that meet the other wall within ``radius``
    (closed-form ray-plane intersections, integrated over a fine random set)."""
    rng = np.random.default_rng(1)
    r, a = np.sqrt(rng.uniform(size=n)), 2 * np.pi * rng.uniform(size=n)
    t1 = np.array([np.cos(beta), np.sin(beta)])  # along wall 1, away from the apex
    n1 = np.array([-np.sin(beta), np.cos(beta)])
    n2 = np.array([np.sin(beta), np.cos(beta)])  # wall 2 through the apex
    up = np.sqrt(1 - r * r)
    d = r[:, None] * np.cos(a)[:, None] * t1 + up[:, None] * n1
    p = length * t1
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(p @ n2) / (d @ n2)
    hit_x = p[0] + t * d[:, 0]
    return float(np.mean((t > 0) & (t < radius) & (hit_x < 0)))


def test_v_groove_matches_its_closed_form():
    beta, radius = np.radians(30.0), 16.0
    assert _v_groove_expected(1e-6, 1e6, beta) == pytest.approx(np.sin(beta) ** 2, abs=0.005)
    i, j, k = _grid((48, 40, 64))
    ic, y0 = 31.5, 6.5
    sd1 = (j - y0) * np.cos(beta) - (i - ic) * np.sin(beta)
    sd2 = (j - y0) * np.cos(beta) + (i - ic) * np.sin(beta)
    gt = ground_truth_occlusion(_scene(np.minimum(sd1, sd2)), TF, ORTHO, (48, 48), radius_mm=radius)
    p = gt.point
    wall = gt.foreground & (np.abs(p[..., 2] - 24) < 6) & (p[..., 0] > ic + 3.5)
    wall &= p[..., 0] < ic + 10
    length = (p[..., 0][wall] - ic) / np.cos(beta)
    expected = np.array([_v_groove_expected(L, radius, beta, 40_000) for L in length])
    assert wall.sum() >= 4
    np.testing.assert_allclose(gt.occlusion[wall], expected, atol=MC_TOL)


def _tiny_buffers(seed=0, shape=(13, 15)):
    """A bumpy surface with a hole and a step, background around it."""
    rng = np.random.default_rng(seed)
    h, w = shape
    y, x = np.mgrid[0:h, 0:w]
    depth = 0.4 + 0.02 * x + 0.15 * (x > w // 2) + 0.01 * rng.standard_normal(shape)
    depth[(y - 6) ** 2 + (x - 4) ** 2 < 5] += 0.2
    depth[:, :2] = 1.0
    depth[:2, 10:] = 1.0
    return depth.astype(np.float32)


# The operators that read only the depth buffer (vom-volume: tests/test_vom_volume.py).
SCREEN_OPERATORS = tuple(n for n in OPERATORS if "volume" not in reads(n))


@pytest.mark.parametrize("name", SCREEN_OPERATORS)
@pytest.mark.parametrize("perspective", [False, True], ids=["ortho", "persp"])
def test_operator_matches_numpy_reference(name, perspective):
    depth = _tiny_buffers()
    mask = depth < 1.0
    mask[5, 7] = False  # a receiver left out of the selection still occludes others
    if perspective:
        vol = volume_from_array(np.zeros((20, 20, 20), np.int16), spacing=(1.5, 1.5, 1.5))
        geometry = view_geometry(vol, Camera(azimuth=20), depth.shape[::-1])
    else:
        geometry = default_geometry(depth.shape)
    for size_px, size_mm in ((2, None), (3, 7.0)):
        got = occlusion_term(name, depth, mask, geometry, size_px=size_px, size_mm=size_mm)
        want = occlusion_term_reference(
            name, depth, mask, geometry, size_px=size_px, size_mm=size_mm
        )
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        assert (got[~mask] == 0).all() and (got >= 0).all()


def test_vom_operator_is_todays_vicinity_shading():
    depth = _tiny_buffers(1)
    mask = depth < 1.0
    params = VicinityParams(size_px=3, factor=2.5)
    term = occlusion_term("vom", depth, mask, default_geometry(depth.shape), size_px=3)
    dark = vicinity_darkening(depth, mask, build_vom(depth, mask), params)
    np.testing.assert_allclose(2.5 * term, dark, atol=1e-9)


def _buffers(depth):
    rng = np.random.default_rng(3)
    fg = depth < 1.0
    color = np.zeros(depth.shape + (4,), np.float32)
    color[..., :3] = rng.uniform(0.3, 0.9, depth.shape + (3,)) * fg[..., None]
    color[..., 3] = fg
    return RayBuffers(color=color, depth=depth, ids=np.zeros(depth.shape, np.int32))


def test_operators_compose_with_halos():
    buffers = _buffers(_tiny_buffers(2))
    halo = HaloParams(size_px=2)
    for name in SCREEN_OPERATORS:
        # No darkening: exactly the halo-only image, so the halo pass sees the shaded RC.
        zero = VicinityParams(operator=name, factor=0.0)
        want = apply_effects(buffers, replace(zero, enabled=False), halo)
        got = apply_effects(buffers, zero, halo, (1.0, 1.0, 1.0))
        np.testing.assert_allclose(got, want, atol=2e-6)
    # The default operator is the paper's own: eq. 5-7, then the halos of eq. 9-10, here by
    # brute force over each pixel's window.
    vom = VicinityParams(size_px=3)
    assert vom.operator == "vom"
    depth, mask = buffers.depth.astype(np.float64), buffers.depth < 1.0
    rc = over_background(buffers.color, (1.0, 1.0, 1.0))
    shaded = brute_vicinity(rc, depth, mask, vom.size_px, vom.factor, vom.power, vom.color)
    want = brute_halo(shaded, depth, mask, halo.size_px, halo.weight, halo.color, halo.mode)
    assert np.abs(want - rc).max() > 0.05  # both effects reach the picture
    np.testing.assert_allclose(apply_effects(buffers, vom, halo), want, atol=2e-6)


def test_operator_cost_does_not_grow_with_radius():
    # The algorithmic property behind the timings: a fixed number of reads per pixel.
    for name in SCREEN_OPERATORS:
        assert lookups_per_pixel(name) <= 40
    # vom-volume: depth and normal, at most 12 lookups of the distance table each way out of
    # the material (8 reads each), one lookup per box (three boxes)
    assert lookups_per_pixel("vom-volume") <= 4 + 8 * (2 * 12 + 3)
    depth = _tiny_buffers()
    g = default_geometry(depth.shape)
    for name in SCREEN_OPERATORS:  # and the radius changes the result, not the work
        small = occlusion_term(name, depth, depth < 1, g, size_mm=2.0)
        large = occlusion_term(name, depth, depth < 1, g, size_mm=6.0)
        assert np.abs(large - small).max() > 1e-3, name


def test_metrics():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    assert pearson(a, 2 * a + 1) == pytest.approx(1.0)
    assert spearman(a, a**3) == pytest.approx(1.0)
    assert spearman(a, np.array([1.0, 1.0, 2.0, 2.0])) == pytest.approx(0.894427, abs=1e-6)


def test_params_validate_and_serialize():
    with pytest.raises(ParameterError, match="vicinity operator"):
        VicinityParams(operator="nope")
    with pytest.raises(ParameterError, match="size_mm"):
        VicinityParams(size_mm=0)
    scene = Scene(vicinity=VicinityParams(operator="hbao", size_mm=12.5))
    back = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert back.vicinity.operator == "hbao" and back.vicinity.size_mm == 12.5


def test_hbao_smooth_sees_no_occlusion_on_a_plane_and_some_in_a_groove():
    g = default_geometry((24, 24))
    yy, xx = np.mgrid[0:24, 0:24]
    slanted = (0.3 + 0.004 * xx + 0.002 * yy).astype(np.float32)
    term = occlusion_term("hbao-smooth", slanted, slanted < 1, g, size_mm=6.0)
    np.testing.assert_allclose(term[4:-4, 4:-4], 0.0, atol=1e-6)
    groove = (0.8 - 0.04 * np.abs(xx - 12)).astype(np.float32)  # a V-groove, 44-degree walls
    term = occlusion_term("hbao-smooth", groove, groove < 1, g, size_mm=6.0)
    assert term[12, 12] > 0.05 and term[12, 12] > term[12, 3]
    # Constant cost: a fixed number of reads whatever the radius.
    assert lookups_per_pixel("hbao-smooth") == lookups_per_pixel("hbao") + 10


def test_reshade_keeps_the_term_while_only_its_use_changes(monkeypatch):
    import vomkit
    from vomkit.occlusion import memo, operators
    from vomkit.render import reapply_effects

    memo.forget()
    calls = []
    real = operators.get_operator

    def counting(name):
        op = real(name)

        def term(*a, **k):
            calls.append(name)
            return op.term(*a, **k)

        return replace(op, term=term)

    monkeypatch.setattr(operators, "get_operator", counting)
    vol = vomkit.sample(48)
    vic = VicinityParams(operator="vom-volume", size_mm=12.0)
    frame = vomkit.render(vol, size=(48, 48), vicinity=vic)
    assert calls == ["vom-volume"]
    # factor, power, color and the halos act after the term: it is not computed again
    changed = replace(vic, factor=9.0, power=1.7, color=(0.2, 0.0, 0.4))
    kept = reapply_effects(frame, vicinity=changed, halo=HaloParams(size_px=3))
    assert calls == ["vom-volume"]
    memo.forget()
    fresh = reapply_effects(frame, vicinity=changed, halo=HaloParams(size_px=3))
    assert calls == ["vom-volume"] * 2 and np.array_equal(kept, fresh)
    assert not np.array_equal(kept, frame.image)
    # a new radius, a new selection, an equal geometry built anew, other buffers
    reapply_effects(frame, vicinity=replace(vic, size_mm=6.0))
    assert len(calls) == 3
    reapply_effects(frame, vicinity=replace(vic, size_mm=6.0, structures=(1,)))
    assert len(calls) == 4
    same = replace(frame, geometry=view_geometry(vol, Camera(), (48, 48)))
    reapply_effects(same, vicinity=replace(vic, size_mm=6.0, structures=(1,), factor=2.0))
    assert len(calls) == 4
    other = vomkit.render(vol, size=(48, 48), vicinity=vic)
    assert len(calls) == 5 and np.array_equal(other.image, frame.image)
    turned = replace(frame, geometry=view_geometry(vol, Camera(azimuth=10), (48, 48)))
    reapply_effects(turned)
    assert len(calls) == 6
    memo.forget()
