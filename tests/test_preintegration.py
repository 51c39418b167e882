"""Pre-integrated sampling: the segment integrals against numerical integrals, an analytic slab
at steps from 1/8 to 2, the kernel against the numpy reference, and the skipping grids bit for
bit."""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import BLOB_TF, as_read, blob_volume

import vomkit
from vomkit import raycast
from vomkit.camera import Camera
from vomkit.params import LightingParams, RaycastParams
from vomkit.raycaster import cast_cpu
from vomkit.raycaster.numba_backend import raycast_numba
from vomkit.raycaster.setup import setup_rays
from vomkit.raycaster.skipping import block_ranges, cell_levels, classify_blocks
from vomkit.transfer import TransferFunction, segment_integrals
from vomkit.volume import Volume

FLAT = LightingParams(enabled=False)


def segment_by_the_table(tf, lo, hi, size, v1, v2, length):
    """A segment's opacity and premultiplied color from ``segment_integrals``, the value going
    linearly from ``v1`` to ``v2`` over ``length`` voxels (the kernels' formula)."""
    seg = segment_integrals(tf, lo, hi, size)
    per = (size - 1) / (hi - lo)
    u1, u2 = (v1 - lo) * per, (v2 - lo) * per

    def at(u):
        i = min(int(u), size - 2)
        return seg[i] + (u - i) * (seg[i + 1] - seg[i])

    diff = at(u2) - at(u1)
    alpha = -np.expm1(-length * diff[0] / (u2 - u1))
    return alpha, alpha * diff[1:] / diff[0]


def segment_by_quadrature(tf, v1, v2, length, n=4000):
    """The same segment composited front to back in ``n`` pieces, the transfer function
    evaluated at each piece's middle value: the integral the table stands for."""
    x = (np.arange(n) + 0.5) / n
    rgba = tf.evaluate(v1 + (v2 - v1) * x)
    tau = -np.log1p(-np.minimum(rgba[:, 3], 1 - 1e-12))
    a = -np.expm1(-tau * length / n)
    through = np.concatenate([[1.0], np.cumprod(1.0 - a)[:-1]])
    return 1.0 - np.prod(1.0 - a), (through * a) @ rgba[:, :3]


@pytest.mark.parametrize("length", [0.125, 0.5, 1.0, 2.0])
@pytest.mark.parametrize("per_value", [1, 10])
def test_segment_integrals_match_a_numerical_integral(length, per_value):
    """Opacity exactly where a segment's ends fall on entries (one per value: integer scans)
    and, between entries, to the table's resolution (the integrals are linear inside an
    entry: checked on a table of 10 entries a value); the color as the segment's
    extinction-weighted mean, which leaves out only the order the colors come in: as exact
    for one color, and within the colors' spread over the entries touched otherwise."""
    rng = np.random.default_rng(3)
    lo, hi = 0.0, 150.0
    size = 150 * per_value + 1
    one_color = TransferFunction(color_points=[(0, 0.8, 0.5, 0.2)],
                                 opacity_points=BLOB_TF.opacity_points)  # fmt: skip
    worst_alpha, worst_one_color = 0.0, 0.0
    for _ in range(40):
        v1, v2 = rng.uniform(0, 150, 2)
        if per_value == 1:
            v1, v2 = np.round(v1), np.round(v2) + (np.round(v1) == np.round(v2))
        for tf in (BLOB_TF, one_color):
            a, c = segment_by_the_table(tf, lo, hi, size, v1, v2, length)
            qa, qc = segment_by_quadrature(tf, v1, v2, length)
            worst_alpha = max(worst_alpha, abs(a - qa))
            if tf is one_color:
                worst_one_color = max(worst_one_color, np.abs(c / a - qc / qa).max())
            else:
                step = 1.0 / per_value
                v_lo = np.floor(min(v1, v2) / step) * step
                v_hi = np.ceil(max(v1, v2) / step) * step
                path = tf.evaluate(np.linspace(v_lo, v_hi, 400))[:, :3]
                spread = path.max(axis=0) - path.min(axis=0)
                assert np.all(np.abs(c / a - qc / qa) <= spread + 1e-6)
    if per_value == 1:
        assert worst_alpha < 1e-6 and worst_one_color < 1e-6
    else:
        assert worst_alpha < 1e-4 and worst_one_color < 1e-4


def ramp_volume(slope: int = 8, n: int = 40) -> Volume:
    """int16 values ``slope * j`` (j the y index): along a ray down the y axis the value grows
    linearly (trilinear interpolation is exact on it), with no kink between two samples."""
    j = np.arange(n, dtype=np.int16) * slope
    data = np.broadcast_to(j[None, :, None], (24, n, 24)).copy()
    return Volume(data=data, affine=np.eye(4))


def slab_tf(v1: float, v2: float, alpha: float) -> TransferFunction:
    return TransferFunction(
        color_points=[(0, 0.8, 0.5, 0.2)],
        opacity_points=[(v1 - 1, 0.0), (v1, alpha), (v2, alpha), (v2 + 1, 0.0)],
    )


def slab_opacity(v1: float, v2: float, alpha: float, slope: float) -> float:
    """The analytic opacity through the slab where ``v1 <= value <= v2`` (and the one-value
    ramps at its faces): ``1 - exp(-(integral of tau over the values) / slope)``."""
    tau = -np.log1p(-alpha)
    ramp = 1.0 + (1.0 - alpha) * np.log1p(-alpha) / alpha  # integral of -ln(1 - alpha x), 0..1
    return 1.0 - np.exp(-((v2 - v1) * tau + 2.0 * ramp) / slope)


@pytest.mark.parametrize("step", [0.125, 0.25, 0.5, 1.0, 1.5, 2.0])
def test_a_slab_has_its_analytic_opacity_at_every_step(step):
    vol = ramp_volume()
    v1, v2, alpha, slope = 100.0, 130.0, 0.3, 8.0  # 3.75 voxels thick, in the middle
    tf = slab_tf(v1, v2, alpha)
    cam = Camera(projection="orthographic", zoom=2.0)  # looking down -y: along the ramp
    rp = RaycastParams(sample_distance=step, preintegrate=True)  # jitter on: every offset
    buf = raycast(vol, tf, cam, (24, 24), raycast_params=rp, lighting=FLAT)
    want = slab_opacity(v1, v2, alpha, slope)
    assert 0.6 < want < 0.9
    centre = buf.color[6:18, 6:18]
    np.testing.assert_allclose(centre[..., 3], want, atol=2e-5)
    color = np.broadcast_to(want * np.array([0.8, 0.5, 0.2]), centre[..., :3].shape)
    np.testing.assert_allclose(centre[..., :3], color, atol=2e-5)
    # The reference follows the same segments.
    ref = raycast(vol, tf, cam, (24, 24), raycast_params=rp, lighting=FLAT, backend="reference")
    np.testing.assert_allclose(ref.color[6:18, 6:18, 3], want, atol=2e-5)


@pytest.mark.parametrize("step", [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.5])
@pytest.mark.parametrize("backend", ["cpu", "reference"])
def test_a_medium_filling_the_box_has_its_analytic_opacity_from_entry_to_exit(step, backend):
    """Pre-integrated rays cross the volume's box in whole segments, jitter on or off: the
    first sample at the entry, the last at the exit. A medium that fills the box then has
    its analytic opacity at any step, here 1 - 0.98 ** 39 = 0.545 over the 39 voxels down
    the ramp; a first sample offset into the box, or a last one a step short of the exit,
    would leave up to a step of it out (1.3% less opacity at a step of 1.5)."""
    vol = ramp_volume()
    alpha = 0.02
    tf = TransferFunction(color_points=[(0, 0.8, 0.5, 0.2)],
                          opacity_points=[(-1000, alpha), (1000, alpha)])  # fmt: skip
    cam = Camera(projection="orthographic", zoom=2.0)  # down -y: 39 voxels through the box
    want = 1.0 - (1.0 - alpha) ** 39
    for jitter in (True, False):
        rp = RaycastParams(sample_distance=step, preintegrate=True, jitter=jitter)
        assert not rp.jittered
        buf = raycast(vol, tf, cam, (24, 24), raycast_params=rp, lighting=FLAT, backend=backend)
        centre = buf.color[6:18, 6:18]
        np.testing.assert_allclose(centre[..., 3], want, atol=2e-5)
        np.testing.assert_allclose(centre[..., 0], want * 0.8, atol=2e-5)
    # point sampling keeps its jitter
    assert RaycastParams(sample_distance=step).jittered


def test_whole_segments_cross_the_box_in_the_fewest_segments_of_at_most_the_step():
    from vomkit.raycaster.rays import whole_segments

    t_enter = np.array([[0.0, 2.0, 5.0, 1.0]])
    t_exit = np.array([[39.0, 2.0, 4.0, 1.0 + 1e-12]])
    step = whole_segments(t_enter, t_exit, 1.5)
    np.testing.assert_allclose(step[0, 0], 39.0 / 26)  # 26 segments of exactly 1.5
    assert step[0, 1] == 1.5 and step[0, 2] == 1.5  # one point; a miss
    assert 0.0 < step[0, 3] < 2e-12  # a graze: one tiny segment
    ragged = whole_segments(np.zeros((1, 1000)), np.linspace(0.7, 100.0, 1000)[None], 0.7)
    assert (ragged <= 0.7 * (1 + 1e-9)).all() and (ragged > 0.35).all()
    # a path of 125 steps up to its rounding (187.50000000000003 mm) keeps the step
    np.testing.assert_allclose(whole_segments(np.array([199.65]), np.array([387.15]), 1.5),
                               1.5, rtol=1e-12)  # fmt: skip


def test_point_sampling_misses_the_slab_s_opacity_at_large_steps():
    """What the analytic test guards against: the same slab sampled point by point."""
    vol = ramp_volume()
    tf = slab_tf(100.0, 130.0, 0.3)
    cam = Camera(projection="orthographic", zoom=2.0)
    want = slab_opacity(100.0, 130.0, 0.3, 8.0)
    buf = raycast(vol, tf, cam, (24, 24), raycast_params=RaycastParams(sample_distance=2.0),
                  lighting=FLAT)  # fmt: skip
    assert np.abs(buf.color[6:18, 6:18, 3] - want).max() > 0.05


@pytest.mark.parametrize(("step", "color_tol"), [(0.5, 3e-3), (2.0, 1.5e-2)])
def test_preintegrated_render_converges_to_the_fine_point_sampled_one(step, color_tol):
    """On the ramp (no kink between samples) with color varying across the slab, a segment
    of 2 voxels has the opacity of point samples 1/32 voxel apart, and their color but for
    the order the colors come in inside a segment (half the slab's here)."""
    vol = ramp_volume()
    tf = TransferFunction(color_points=[(100, 0.2, 0.4, 0.9), (130, 1.0, 0.7, 0.2)],
                          opacity_points=[(95, 0.0), (115, 0.35), (130, 0.1),
                                          (135, 0.0)])  # fmt: skip
    cam = Camera(projection="orthographic", zoom=2.0)
    rp = RaycastParams(sample_distance=step, preintegrate=True)
    got = raycast(vol, tf, cam, (24, 24), raycast_params=rp, lighting=FLAT)
    fine = RaycastParams(sample_distance=1 / 32, jitter=False)
    want = raycast(vol, tf, cam, (24, 24), raycast_params=fine, lighting=FLAT,
                   backend="reference")  # fmt: skip
    sl = (slice(6, 18), slice(6, 18))
    assert want.color[sl][..., 3].min() > 0.5
    np.testing.assert_allclose(got.color[sl][..., 3], want.color[sl][..., 3], atol=2e-4)
    np.testing.assert_allclose(got.color[sl][..., :3], want.color[sl][..., :3], atol=color_tol)
    coarse = raycast(vol, tf, cam, (24, 24), raycast_params=RaycastParams(sample_distance=step),
                     lighting=FLAT)  # fmt: skip
    if step == 2.0:  # point sampling at the same step: its opacity 100 times as far off
        assert np.abs(coarse.color[sl][..., 3] - want.color[sl][..., 3]).max() > 0.02


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("lighting", ["voxels", "samples", "flat"])
@pytest.mark.parametrize("step", [0.4, 1.7])
def test_numba_matches_the_reference(projection, lighting, step):
    vol = blob_volume()
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3, projection=projection)
    shading = (LightingParams(enabled=False) if lighting == "flat"
               else LightingParams(light_azimuth=15, shade_at=lighting))  # fmt: skip
    kw = dict(raycast_params=RaycastParams(sample_distance=step, opacity_threshold=0.6,
                                           preintegrate=True),
              lighting=shading, normals=True)  # fmt: skip
    got = raycast(vol, BLOB_TF, cam, (40, 32), **kw)
    want = raycast(as_read(vol), BLOB_TF, cam, (40, 32), backend="reference", **kw)
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    np.testing.assert_allclose(got.depth, want.depth, atol=2e-5)
    assert np.mean(got.ids != want.ids) < 0.005
    fg = got.depth < 1
    np.testing.assert_allclose(got.normal[fg], want.normal[fg], atol=1e-4)
    assert 0.05 < fg.mean() < 0.95


@pytest.mark.parametrize("lit", [True, False], ids=["lit", "flat"])
@pytest.mark.parametrize("step", [0.5, 2.0, 3.3])
def test_skipping_leaves_every_buffer_bit_identical(lit, step):
    vol = vomkit.sample(64)
    tf = vomkit.preset("ct-bone")
    cam = Camera(azimuth=40, elevation=25)
    kw = dict(lighting=LightingParams(enabled=lit), normals=True)
    rp = RaycastParams(sample_distance=step, preintegrate=True)
    skip = raycast(vol, tf, cam, (48, 48), raycast_params=rp, **kw)
    every = raycast(vol, tf, cam, (48, 48), raycast_params=RaycastParams(
        sample_distance=step, preintegrate=True, skip_empty=False), **kw)  # fmt: skip
    for name in ("color", "depth", "ids", "normal"):
        assert np.array_equal(getattr(skip, name), getattr(every, name)), name
    assert skip.foreground.mean() > 0.05


def edge_volume() -> Volume:
    """A step from 0 to 1000 between two voxels across y (20 and 21), and a transfer function
    seeing only 400..600: every cell but those of the step is transparent, on both sides of
    it."""
    data = np.zeros((24, 40, 24), np.int16)
    data[:, 21:] = 1000
    return Volume(data=data, affine=np.eye(4))


def test_the_segment_grids_keep_a_surface_between_two_empty_cells():
    """At a step of 2 voxels two samples can straddle the one occupied layer of cells: the
    segment between them crosses 400..600, although neither sample's cell is occupied. The
    grids of segments keep it; the grids of samples would skip both ends of it. (The 39
    voxels down y take 20 whole segments of 1.95: samples at y = 21.45 and 19.5 straddle
    the cell from 20 to 21.)"""
    vol = edge_volume()
    tf = TransferFunction(color_points=[(0, 1, 1, 1)],
                          opacity_points=[(399, 0), (400, 0.9), (600, 0.9), (601, 0)])  # fmt: skip
    cam = Camera(projection="orthographic", zoom=2.0)
    rp = RaycastParams(sample_distance=2.0, preintegrate=True, jitter=False)
    got = cast_cpu(vol, tf, cam, (24, 24), raycast_params=rp, lighting=FLAT)
    every = cast_cpu(vol, tf, cam, (24, 24), lighting=FLAT,
                     raycast_params=RaycastParams(sample_distance=2.0, preintegrate=True,
                                                  jitter=False, skip_empty=False))  # fmt: skip
    assert np.array_equal(got.color, every.color)
    assert (got.color[6:18, 6:18, 3] > 0.1).all()  # the surface is there at every pixel
    # The same rays through the grids of samples: the surface is gone.
    lut = vomkit.raycaster.lookup_table(vol, tf, rp)
    rays = setup_rays(vol, cam, 24, 24, rp, FLAT)
    cells, bricks = cell_levels(vol.data, lut)
    blocks = classify_blocks(*block_ranges(vol.data), lut)
    wrong = raycast_numba(vol.data, None, lut, rays, rp, FLAT, blocks, 8, cells, bricks=bricks)
    assert wrong.color[6:18, 6:18, 3].max() == 0.0


def test_error_falls_as_the_step_shrinks_on_the_phantom():
    vol = vomkit.sample(64)
    tf = vomkit.Scene().resolve_tf(vol.data)
    cam = Camera(azimuth=30, elevation=20, projection="orthographic")

    def image(step, lit):
        rp = RaycastParams(sample_distance=step, preintegrate=True)
        buf = raycast(vol, tf, cam, (64, 64), raycast_params=rp,
                      lighting=LightingParams(enabled=lit))  # fmt: skip
        return buf.color[..., :3].astype(np.float64)

    for lit in (False, True):
        converged = image(1 / 16, lit)
        errors = [np.abs(image(s, lit) - converged).mean() for s in (2.0, 1.0, 0.5, 0.25)]
        assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
        assert errors[-1] < 0.25 * errors[0]


@pytest.mark.parametrize(("shade_at", "least", "steps"),
                         [("voxels", 2.8, (1.0, 0.5, 0.25)),
                          ("samples", 2.35, (0.5, 0.25, 0.125))])  # fmt: skip
def test_lit_segments_converge_at_second_order_on_the_phantom(shade_at, least, steps):
    """Lit, a segment takes the mean of its two ends' Phong terms (the trapezoid rule): at
    the voxels its error falls about four times at each halving of the step, as the flat
    picture's does (3.2 and 3.7 here). The back end's terms alone shift the shading half a
    step along the ray, an error that only halves (1.9 and 2.0 at the voxels, 2.1 and 2.2
    at the samples, measured with rays a step into the box). At the samples the trapezoid
    gives 2.6 and 2.6 from step 1/2 (2.3 from step 1): the normalized gradient's own changes
    from sample to sample keep it under the second order."""
    vol = vomkit.sample(64)
    tf = vomkit.Scene().resolve_tf(vol.data)
    cam = Camera(azimuth=30, elevation=20, projection="orthographic")
    lit = LightingParams(shade_at=shade_at)

    def image(step, preintegrate=True):
        rp = RaycastParams(sample_distance=step, preintegrate=preintegrate, jitter=False)
        buf = raycast(vol, tf, cam, (96, 96), raycast_params=rp, lighting=lit)
        return buf.color[..., :3].astype(np.float64)

    converged = image(1 / 16, preintegrate=False)
    errors = [np.abs(image(s) - converged).mean() for s in steps]
    ratios = [a / b for a, b in zip(errors, errors[1:], strict=False)]
    assert min(ratios) > least, (errors, ratios)


def test_point_and_pre_integrated_rays_share_one_lines_kernel():
    """The rays' lines compile once for both samplings: point sampling's stand-in for the
    rays' own steps has the type of the steps pre-integration passes."""
    from vomkit.raycaster import numba_backend

    volume, tf = vomkit.sample(32), vomkit.preset("ct-bone")
    for pre in (False, True):
        raycast(volume, tf, Camera(), (8, 8), raycast_params=RaycastParams(preintegrate=pre))
    assert len(numba_backend._lines_kernel.signatures) == 1, numba_backend._lines_kernel.signatures
