"""Ray set-up shared by every backend: rays in voxel space, box clipping, depth mapping.

Rays are generated in world millimetres by the camera and carried into voxel-index space by
the inverse of the volume's affine, so anisotropic or oblique grids look right. A ray is
parametrised by ``t``, the distance travelled in world mm; its voxel position is
``origin + t * direction`` (``direction`` in voxels per mm). The normalized depth of a sample
is affine in ``t``: ``z = z0 + t * dz``.

A crop box (``vomkit.crop``, world mm) narrows each ray's interval ``[t_enter, t_exit]`` to
where the ray is inside both the volume's box and the crop box: every backend samples only
there, so cropped space costs nothing and holds nothing. The depth normalization (``z0``,
``dz``) and the camera's framing stay those of the whole volume.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera, generate_rays, view_frame
from ..crop import clip_interval
from ..errors import ParameterError
from ..params import LightingParams, RaycastParams
from ..volume import Volume
from .rays import RaySetup, frame_fields

# Samples along the longest ray through a volume, at most. The step is a fraction of a voxel
# (RaycastParams.sample_distance): 1e-9 asks for 1e11 samples a ray and a frame that never
# ends, while steps below a tenth of a voxel leave the picture as it is. 65,536 samples
# allow a step of 0.014 voxels through a 512^3 volume's diagonal, 0.0068 through 256^3; a
# volume whose diagonal is longer than 16,384 voxels (a level 0 of a scan larger than memory)
# allows FINE_STEP voxels, finer than the default step, whatever its size.
MAX_SAMPLES_PER_RAY = 1 << 16
FINE_STEP = 0.25


def samples_allowed(diagonal_voxels: float) -> float:
    """The most samples a ray through a volume whose box diagonal is ``diagonal_voxels`` long
    (in voxels of its finest axis) may take: :data:`MAX_SAMPLES_PER_RAY`, or a step of
    :data:`FINE_STEP` along that diagonal where that is more."""
    return max(float(MAX_SAMPLES_PER_RAY), diagonal_voxels / FINE_STEP)


def check_samples_per_ray(volume: Volume, raycast_params: RaycastParams) -> None:
    """Refuse a sample distance that puts more than :func:`samples_allowed` samples on the
    longest ray through ``volume`` (its box diagonal), with the smallest one allowed."""
    corners = volume.bounds_world()
    diagonal_mm = float(np.max(np.linalg.norm(corners[:, None] - corners[None], axis=-1)))
    finest = min(volume.spacing)
    samples = diagonal_mm / (raycast_params.sample_distance * finest)
    allowed = samples_allowed(diagonal_mm / finest)
    if samples > allowed:
        nz, ny, nx = volume.shape
        smallest = diagonal_mm / finest / allowed
        raise ParameterError(
            f"sample distance {raycast_params.sample_distance:g} voxels puts {samples:,.0f} "
            f"samples on the longest ray through this {nx}x{ny}x{nz} volume, over the "
            f"{allowed:,.0f} allowed: use a sample distance of at least "
            f"{smallest:.2g}"
        )


def pixel_jitter(height: int, width: int) -> np.ndarray:
    """A fixed pseudo-random fraction in [0, 1) per pixel (an integer hash, no RNG state)."""
    idx = np.arange(height * width, dtype=np.uint64).reshape(height, width)
    h = (idx + np.uint64(0x9E3779B97F4A7C15)) * np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(31)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(29)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def setup_rays(
    volume: Volume,
    camera: Camera,
    width: int,
    height: int,
    raycast_params: RaycastParams,
    lighting: LightingParams,
    *,
    fast: bool = True,
    crop=None,
    frame_corners: np.ndarray | None = None,
) -> RaySetup:
    """Every ray of the frame; ``fast`` runs the numba kernel, else this numpy code (the
    reference the tests hold the kernel to). ``crop``: None or ``(x0, x1, y0, y1, z0, z1)``
    in world mm (``vomkit.crop``), the only part of the volume the rays sample.
    ``frame_corners``: the box (8, 3) world mm the camera frames and the depth is normalized
    by (default: ``volume``'s own; a level of a pyramid: level 0's).

    Raises:
        ParameterError: the sample distance puts more than :func:`samples_allowed` samples
            on a ray through the volume.
    """
    check_samples_per_ray(volume, raycast_params)
    if fast:
        from .setup_kernel import setup_rays_numba

        return setup_rays_numba(volume, camera, width, height, raycast_params, lighting, crop,
                                frame_corners)  # fmt: skip
    corners = volume.bounds_world() if frame_corners is None else frame_corners
    frame = view_frame(camera, corners)
    origins, dirs = generate_rays(frame, width, height)

    affine = volume.affine
    inv = np.linalg.inv(affine)
    o_vox = origins @ inv[:3, :3].T + inv[:3, 3]
    d_vox = dirs @ inv[:3, :3].T

    # Slab intersection with the box of voxel centres [0, n-1] per axis (x, y, z order).
    nz, ny, nx = volume.shape
    hi = np.array([nx - 1, ny - 1, nz - 1], dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_d = 1.0 / d_vox
        ta = (0.0 - o_vox) * inv_d
        tb = (hi - o_vox) * inv_d
    tmin = np.minimum(ta, tb)
    tmax = np.maximum(ta, tb)
    # A direction component of 0 inside the slab puts no bound; outside it, no hit.
    parallel = d_vox == 0
    inside = (o_vox >= 0) & (o_vox <= hi)
    tmin = np.where(parallel, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(parallel, np.where(inside, np.inf, -np.inf), tmax)
    t_enter = np.maximum(tmin.max(axis=-1), 0.0)
    t_exit = tmax.min(axis=-1)
    if crop is not None:  # the same slabs in world mm, for the crop box
        t_in, t_out = clip_interval(origins, dirs, crop)
        t_enter = np.maximum(t_enter, t_in)
        t_exit = np.minimum(t_exit, t_out)

    # Normalized depth along the view direction, 0..1 over the bounding box.
    proj = corners @ frame.forward
    zmin, zmax = float(proj.min()), float(proj.max())
    extent = max(zmax - zmin, 1e-9)
    z0 = (origins @ frame.forward - zmin) / extent
    dz = (dirs @ frame.forward) / extent

    step_mm = raycast_params.sample_distance * min(volume.spacing)
    if raycast_params.jittered:
        t_enter = t_enter + pixel_jitter(height, width) * step_mm
    fields = frame_fields(frame, volume, (width, height), raycast_params, lighting, t_enter,
                          t_exit, step_mm)  # fmt: skip
    return RaySetup(
        origin=np.ascontiguousarray(o_vox),
        direction=np.ascontiguousarray(d_vox),
        view_dir=np.ascontiguousarray(dirs),
        t_enter=np.ascontiguousarray(t_enter),
        t_exit=np.ascontiguousarray(t_exit),
        z0=np.ascontiguousarray(z0),
        dz=np.ascontiguousarray(dz),
        step_mm=float(step_mm),
        **fields,
    )
