"""Depth refinement (``RaycastParams.refine_depth``): the depth sample, the structure id and
the normal of a cast at a large step against those of the converged cast (step 1/32, no
jitter), the numba kernel against the numpy oracle, and bricks against one pass.

The bound on the depth is 0.05 voxel, the mean over the pixels both casts hit; the depth
buffer is converted to voxels by the rays' own ``dz`` (depth units per mm, one voxel a mm).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _helpers import STEP_TF, as_read, blob_volume, sphere_volume

import vomkit
from vomkit.camera import Camera
from vomkit.params import LightingParams, RaycastParams
from vomkit.raycaster import cast_cpu, cast_reference, setup_rays
from vomkit.volume import Volume

FLAT = LightingParams(enabled=False)
CONVERGED = RaycastParams(sample_distance=1 / 32, jitter=False)
CAMERA = Camera(azimuth=30, elevation=20, projection="orthographic")
SIZE = (80, 80)


def soft_ball() -> tuple[Volume, vomkit.TransferFunction]:
    """A ball whose value ramps over 4 voxels across its surface, under a transfer function
    whose opacity ramps over about one voxel of it: the opacity accumulates over a
    step or more, where the coarse samples misplace the crossing most."""
    z, y, x = np.mgrid[:56, :56, :56].astype(np.float32)
    r = np.sqrt((x - 27.3) ** 2 + (y - 28.1) ** 2 + (z - 26.7) ** 2)
    data = np.clip((20 - r) * 250, 0, 1000).astype(np.int16)
    labels = (r < 17.9).astype(np.uint8) * 4  # its edge near the depth sample (r about 17.8)
    tf = vomkit.TransferFunction(
        color_points=[(0, 1, 1, 1), (1000, 1, 0.8, 0.6)],
        opacity_points=[(0, 0.0), (400, 0.0), (600, 0.9), (1000, 1.0)],
    )
    return Volume(data=data, labels=labels), tf


def hard_sphere() -> tuple[Volume, vomkit.TransferFunction]:
    """A sphere whose surface is a step of the transfer function (opaque past a value)."""
    vol, _, _ = sphere_volume(radius_mm=11.0, extent_mm=31.0)
    return vol, STEP_TF


def depth_error_voxels(vol, got, want) -> tuple[float, float]:
    """Mean and 99th percentile of |got - want| depth in voxels, where both hit."""
    rays = setup_rays(vol, CAMERA, SIZE[0], SIZE[1], CONVERGED, FLAT)
    both = (got.depth < 1) & (want.depth < 1)
    assert both.mean() > 0.2
    err = np.abs(got.depth - want.depth)[both] / np.abs(rays.dz[both])
    return float(err.mean()), float(np.percentile(err, 99))


@pytest.mark.parametrize("scene", [soft_ball, hard_sphere], ids=["soft", "hard"])
@pytest.mark.parametrize("step", [0.5, 1.0, 2.0])
def test_the_depth_at_large_steps_is_that_of_the_converged_cast(scene, step):
    vol, tf = scene()
    want = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=CONVERGED, lighting=FLAT)
    coarse = RaycastParams(sample_distance=step)
    plain = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=coarse, lighting=FLAT)
    refined = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=replace(coarse, refine_depth=True),
                       lighting=FLAT)  # fmt: skip
    mean, p99 = depth_error_voxels(vol, refined, want)
    plain_mean, _ = depth_error_voxels(vol, plain, want)
    assert mean <= 0.05, f"refined depth {mean:.3f} voxel off the converged cast"
    assert p99 <= 0.25
    # the coarse samples alone are off by about a quarter of a step (jitter: +-1/2 step)
    assert plain_mean > max(2 * mean, 0.08 * step)
    # the picture is the coarse cast's: only the depth sample moves
    np.testing.assert_array_equal(refined.color, plain.color)


@pytest.mark.parametrize("step", [1.0, 2.0])
def test_ids_and_normals_at_large_steps(step):
    """The id is looked up at the refined depth sample: the converged cast's ids on every
    pixel but a ring of edge pixels; the normal (the gradients summed up to the depth
    sample) within a few degrees."""
    vol, tf = soft_ball()
    kw = dict(lighting=FLAT, normals=True)
    want = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=CONVERGED, **kw)
    rp = RaycastParams(sample_distance=step, refine_depth=True, id_search=0.0)
    got = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=rp, **kw)
    plain = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=replace(rp, refine_depth=False),
                     **kw)  # fmt: skip
    strict = replace(CONVERGED, id_search=0.0)
    want_ids = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=strict, **kw).ids
    both = (got.depth < 1) & (want.depth < 1)
    wrong = (got.ids != want_ids) & both
    assert wrong.mean() <= 0.002
    assert ((plain.ids != want_ids) & both).mean() > 3 * wrong.mean()
    cos = np.clip(np.einsum("ijk,ijk->ij", got.normal, want.normal), -1.0, 1.0)[both]
    assert np.degrees(np.arccos(cos)).mean() < 3.0


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("lit", [True, False], ids=["lit", "flat"])
def test_numba_matches_the_numpy_oracle(projection, lit):
    vol = blob_volume()
    tf = vomkit.TransferFunction(
        color_points=[(0, 0.2, 0.4, 0.9), (120, 1, 1, 1)],
        opacity_points=[(0, 0.0), (20, 0.0), (60, 0.3), (120, 0.9)],
    )
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3, projection=projection)
    rp = RaycastParams(sample_distance=1.3, opacity_threshold=0.6, refine_depth=True)
    kw = dict(raycast_params=rp, lighting=LightingParams(enabled=lit), normals=True)
    got = cast_cpu(vol, tf, cam, (40, 32), **kw)
    want = cast_reference(as_read(vol), tf, cam, (40, 32), **kw)
    plain = cast_cpu(vol, tf, cam, (40, 32), **{**kw, "raycast_params": replace(rp,
        refine_depth=False)})  # fmt: skip
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    # a fine sample apart at most (1/32 voxel), on a few pixels
    close = np.abs(got.depth - want.depth) <= 2e-5
    assert close.mean() >= 0.99
    assert np.abs(got.depth - want.depth).max() < np.abs(plain.depth - got.depth).max()
    assert (got.depth != plain.depth).mean() > 0.05  # the refinement moved the depth


def test_pre_integrated_segments_ignore_it():
    """Pre-integration finds the crossing inside its segments from the integrals."""
    vol, tf = soft_ball()
    rp = RaycastParams(sample_distance=1.5, preintegrate=True)
    a = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=rp, lighting=FLAT)
    b = cast_cpu(vol, tf, CAMERA, SIZE, raycast_params=replace(rp, refine_depth=True),
                 lighting=FLAT)  # fmt: skip
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.ids, b.ids)


def test_the_option_reaches_the_command_line_and_is_validated():
    from vomkit.errors import ParameterError
    from vomkit.options import OPTIONS

    flags = {o.flag for o in OPTIONS}
    assert "--refine-depth" in flags
    with pytest.raises(ParameterError, match="refine_depth"):
        RaycastParams(refine_depth="yes")
