"""``setup_rays`` as one parallel numba pass: the numpy version built a dozen (H, W, 3)
temporaries and cost 64 ms at 512x512, a third of an empty frame; this costs ~1 ms."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..camera import Camera, view_frame
from ..crop import crop_arrays
from ..params import LightingParams, RaycastParams
from ..pool import split
from ..volume import Volume
from .rays import RaySetup, frame_fields


@njit(cache=True, nogil=True)
def _setup_kernel(
    center, forward, right, up, distance, half_height, perspective, inv3, inv_t, hi,
    crop_on, crop_lo, crop_hi, zmin, extent, jitter, step, origin, direction, view_dir,
    t_enter, t_exit, z0, dz, r0, r1,
):  # fmt: skip
    height, width = t_enter.shape
    aspect = width / height
    for row in range(r0, r1):  # image rows r0..r1-1
        ys = (1.0 - (row + 0.5) / height * 2.0) * half_height
        for col in range(width):
            xs = ((col + 0.5) / width * 2.0 - 1.0) * aspect * half_height
            # Scalars, not small arrays: three np.empty(3) a pixel were most of this pass.
            px = center[0] + xs * right[0] + ys * up[0]
            py = center[1] + xs * right[1] + ys * up[1]
            pz = center[2] + xs * right[2] + ys * up[2]
            if perspective:
                ox = center[0] - distance * forward[0]
                oy = center[1] - distance * forward[1]
                oz = center[2] - distance * forward[2]
                dx = px - ox
                dy = py - oy
                dz_ = pz - oz
                norm = math.sqrt(dx * dx + dy * dy + dz_ * dz_)
                dx /= norm
                dy /= norm
                dz_ /= norm
            else:
                ox = px - distance * forward[0]
                oy = py - distance * forward[1]
                oz = pz - distance * forward[2]
                dx = forward[0]
                dy = forward[1]
                dz_ = forward[2]
            t0 = -np.inf
            t1 = np.inf
            for a in range(3):
                ov = inv3[a, 0] * ox + inv3[a, 1] * oy + inv3[a, 2] * oz + inv_t[a]
                dv = inv3[a, 0] * dx + inv3[a, 1] * dy + inv3[a, 2] * dz_
                origin[row, col, a] = ov
                direction[row, col, a] = dv
                if dv == 0.0:
                    if ov < 0.0 or ov > hi[a]:
                        t0 = np.inf
                        t1 = -np.inf
                else:
                    ta = (0.0 - ov) / dv
                    tb = (hi[a] - ov) / dv
                    t0 = max(t0, min(ta, tb))
                    t1 = min(t1, max(ta, tb))
            if crop_on:  # the crop box's slabs, in world mm (vomkit.crop.clip_interval)
                w = (ox, oy, oz)
                v = (dx, dy, dz_)
                for a in range(3):
                    if v[a] == 0.0:
                        if w[a] < crop_lo[a] or w[a] > crop_hi[a]:
                            t0 = np.inf
                            t1 = -np.inf
                    else:
                        ta = (crop_lo[a] - w[a]) / v[a]
                        tb = (crop_hi[a] - w[a]) / v[a]
                        t0 = max(t0, min(ta, tb))
                        t1 = min(t1, max(ta, tb))
            view_dir[row, col, 0] = dx
            view_dir[row, col, 1] = dy
            view_dir[row, col, 2] = dz_
            t0 = max(t0, 0.0)
            if jitter:
                h = np.uint64(row * width + col) + np.uint64(0x9E3779B97F4A7C15)
                h = h * np.uint64(0xBF58476D1CE4E5B9)
                h ^= h >> np.uint64(31)
                h = h * np.uint64(0x94D049BB133111EB)
                h ^= h >> np.uint64(29)
                t0 += float(h >> np.uint64(11)) / 9007199254740992.0 * step
            t_enter[row, col] = t0
            t_exit[row, col] = t1
            z0[row, col] = (ox * forward[0] + oy * forward[1] + oz * forward[2] - zmin) / extent
            dz[row, col] = (dx * forward[0] + dy * forward[1] + dz_ * forward[2]) / extent


def setup_rays_numba(
    volume: Volume,
    camera: Camera,
    width: int,
    height: int,
    raycast_params: RaycastParams,
    lighting: LightingParams,
    crop=None,
    frame_corners=None,
):
    """:func:`~vomkit.raycaster.setup.setup_rays` in one numba pass (``crop``: None or the
    box in world mm; ``frame_corners``: the box the camera frames, default the volume's)."""
    corners = volume.bounds_world() if frame_corners is None else frame_corners
    frame = view_frame(camera, corners)
    inv = np.linalg.inv(volume.affine)
    nz, ny, nx = volume.shape
    hi = np.array([nx - 1, ny - 1, nz - 1], dtype=np.float64)
    crop_lo, crop_hi = crop_arrays(crop) if crop is not None else (np.zeros(3), np.zeros(3))
    proj = corners @ frame.forward
    zmin, zmax = float(proj.min()), float(proj.max())
    extent = max(zmax - zmin, 1e-9)
    step_mm = raycast_params.sample_distance * min(volume.spacing)
    shape2, shape3 = (height, width), (height, width, 3)
    origin, direction, view_dir = (np.empty(shape3) for _ in range(3))
    t_enter, t_exit, z0, dz = (np.empty(shape2) for _ in range(4))
    args = (
        frame.center, frame.forward, frame.right, frame.up, frame.distance, frame.half_height,
        frame.perspective, np.ascontiguousarray(inv[:3, :3]), np.ascontiguousarray(inv[:3, 3]),
        hi, crop is not None, crop_lo, crop_hi, zmin, extent, raycast_params.jittered, step_mm,
        origin, direction, view_dir, t_enter, t_exit, z0, dz,
    )  # fmt: skip
    split(height, lambda r0, r1: _setup_kernel(*args, r0, r1))
    fields = frame_fields(frame, volume, (width, height), raycast_params, lighting, t_enter,
                          t_exit, step_mm)  # fmt: skip
    return RaySetup(
        origin=origin,
        direction=direction,
        view_dir=view_dir,
        t_enter=t_enter,
        t_exit=t_exit,
        z0=z0,
        dz=dz,
        step_mm=float(step_mm),
        **fields,
    )
