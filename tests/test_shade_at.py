"""Phong at the voxels (``LightingParams.shade_at``): the normal codes, the kernel against the
numpy oracle, the picture's convergence with the step, and the option."""

import numpy as np
import pytest
from _helpers import BLOB_TF, as_read, blob_volume

import vomkit
from vomkit import raycast
from vomkit.camera import Camera, view_frame
from vomkit.errors import ParameterError
from vomkit.params import LightingParams, RaycastParams
from vomkit.raycaster import normals
from vomkit.raycaster.reference import central_differences, normal_codes
from vomkit.raycaster.voxels import to_kernel_voxels

OBLIQUE = np.array([[0.9, 0.2, 0.0], [-0.1, 1.3, 0.3], [0.05, 0.0, 0.6]])


def exact_directions(data, gmat):
    """Each voxel's central differences (edges clamped) carried by ``gmat``, normalized."""
    w = np.stack(central_differences(data), axis=-1) @ gmat.T
    return w / np.linalg.norm(w, axis=-1, keepdims=True)


def test_a_code_holds_its_voxels_direction_within_two_thirds_of_a_degree():
    rng = np.random.default_rng(3)
    data = rng.normal(size=(20, 24, 28))
    codes = normals.encode_normals(data, OBLIQUE)
    got = normals.decode_normals(codes)
    cos = np.clip(np.einsum("...i,...i", got, exact_directions(data, OBLIQUE)), -1.0, 1.0)
    angle = np.degrees(np.arccos(cos))
    # the grid's points lie 2/254 apart on the unfolded octahedron: a direction is within
    # half a cell's diagonal of one, 0.32 degrees at the poles and up to about 0.64 where
    # the map stretches most (80^3 random directions: at most 0.636, 0.31 on average)
    assert angle.max() < 0.65
    assert 0.2 < np.median(angle) < 0.4  # a quantization, not an exact copy
    assert len(np.unique(codes)) > 0.8 * codes.size  # 13440 directions, 65025 codes


def test_flat_voxels_have_no_normal_and_the_table_lights_them_fully():
    data = np.zeros((6, 7, 8))
    data[:, :, 5:] = 1.0  # a step along x: normals where it is, none elsewhere
    codes = normals.encode_normals(data, np.eye(3))
    assert np.all(codes[:, :, :3] == normals.NONE) and np.all(codes[:, :, 4:6] != normals.NONE)
    light = np.array([1.0, 0.0, 0.0])
    table = normals.phong_table(light, light, 0.1, 0.9, 0.2, 10.0)
    assert tuple(table[normals.NONE]) == (pytest.approx(1.0), 0.0)
    # the step's normal is +x, the light's direction: the full diffuse and specular terms
    np.testing.assert_allclose(table[codes[0, 0, 4]], (1.0, 0.2), atol=1e-12)


@pytest.mark.parametrize("dtype", [np.int16, np.uint8, np.float32])
def test_the_kernels_codes_are_the_written_out_ones(dtype):
    vol = blob_volume()
    data = vol.data
    if dtype != np.float32:
        data = np.clip(data, 0, 120).astype(dtype)
    voxels = to_kernel_voxels(data)
    gmat = np.linalg.inv(vol.affine)[:3, :3].T
    assert np.array_equal(normals.encode_normals(voxels.data, gmat),
                          normal_codes(voxels.data, gmat))  # fmt: skip


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_numba_matches_the_reference(projection):
    vol = blob_volume()
    cam = Camera(azimuth=35, elevation=20, roll=10, zoom=1.3, projection=projection)
    kw = dict(
        raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
        lighting=LightingParams(light_azimuth=15, shade_at="voxels"),
    )
    got = raycast(vol, BLOB_TF, cam, (40, 32), **kw)
    want = raycast(as_read(vol), BLOB_TF, cam, (40, 32), backend="reference", **kw)
    np.testing.assert_allclose(got.color, want.color, atol=2e-5)
    np.testing.assert_allclose(got.depth, want.depth, atol=2e-5)
    other = raycast(vol, BLOB_TF, cam, (40, 32), raycast_params=kw["raycast_params"],
                    lighting=LightingParams(light_azimuth=15, shade_at="samples"))  # fmt: skip
    assert np.abs(got.color - other.color).max() > 0.01  # the two are different lightings


def test_the_frame_half_vector_is_the_view_axis_s():
    vol = blob_volume()
    cam = Camera(azimuth=35, elevation=20, view_angle=50)
    rays = vomkit.raycaster.setup_rays(vol, cam, 40, 32, RaycastParams(), LightingParams())
    frame = view_frame(cam, vol.bounds_world())
    half = normals.frame_half(rays.light, rays.view_dir)
    want = rays.light - frame.forward
    np.testing.assert_allclose(half, want / np.linalg.norm(want), atol=1e-9)


def _errors(vol, tf, cam, shade_at, steps, size=(64, 64)):
    from vomkit.effects import over_background

    lighting = LightingParams(shade_at=shade_at)

    def picture(step):
        rp = RaycastParams(sample_distance=step, jitter=False)
        buf = raycast(vol, tf, cam, size, raycast_params=rp, lighting=lighting)
        return over_background(buf.color, (1, 1, 1)).astype(np.float64)

    ref = picture(0.125)
    return [float(np.abs(picture(s) - ref).mean()) for s in steps]


@pytest.mark.parametrize("azimuth", [30, 200])
def test_the_lit_picture_converges_faster_at_the_voxels(azimuth):
    """Each lighting against its own picture at 1/8: at the voxels the error is smaller at
    every step and falls as the step shrinks."""
    vol = vomkit.sample(64)
    tf = vomkit.Scene(transfer_function="auto").resolve_tf(vol.data)
    cam = Camera(azimuth=azimuth, elevation=20, projection="orthographic")
    steps = (2.0, 1.0, 0.5, 0.25)
    at_voxels = _errors(vol, tf, cam, "voxels", steps)
    at_samples = _errors(vol, tf, cam, "samples", steps)
    assert all(a < b for a, b in zip(at_voxels[1:], at_voxels, strict=False))
    assert all(v < 0.8 * s for v, s in zip(at_voxels, at_samples, strict=True))


def test_flat_pictures_and_the_normal_buffer_do_not_depend_on_it():
    vol = blob_volume()
    cam = Camera(azimuth=35, elevation=20)
    kw = dict(raycast_params=RaycastParams(sample_distance=0.4, opacity_threshold=0.6),
              normals=True)  # fmt: skip
    flat = [raycast(vol, BLOB_TF, cam, (40, 32), lighting=LightingParams(enabled=False,
            shade_at=s), **kw) for s in ("voxels", "samples")]  # fmt: skip
    assert np.array_equal(flat[0].color, flat[1].color)
    lit = [raycast(vol, BLOB_TF, cam, (40, 32), lighting=LightingParams(shade_at=s), **kw)
           for s in ("voxels", "samples")]  # fmt: skip
    assert np.array_equal(lit[0].normal, lit[1].normal)
    assert np.array_equal(lit[0].depth, lit[1].depth)


def test_a_bad_choice_is_refused_by_name():
    with pytest.raises(ParameterError, match="shade_at must be one of samples, voxels"):
        LightingParams(shade_at="pixels")
    assert LightingParams().shade_at == "voxels"


def test_phong_at_the_samples_is_a_kernel_variant_of_its_own():
    from vomkit import backends, jit
    from vomkit.raycaster import numba_backend

    assert backends.ray_variant(LightingParams(), False) == jit.LIT
    assert backends.ray_variant(LightingParams(shade_at="samples"), True) == jit.LIT + "-samples"
    vol = blob_volume()
    for shade_at in ("voxels", "samples"):
        raycast(vol, BLOB_TF, Camera(), (8, 8), lighting=LightingParams(shade_at=shade_at))
    kernel = numba_backend._brick_kernel
    import inspect

    names = list(inspect.signature(kernel.py_func).parameters)
    lit = [s for s in kernel.signatures if str(s[names.index("lighting")]) != "none"]
    codes = {str(s[names.index("codes")]) == "none" for s in lit}
    assert codes == {True, False}  # one compiled with the codes, one without
