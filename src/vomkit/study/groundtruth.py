"""The reference obscurance renderer: ground-truth ambient occlusion, slow and exact.

For every foreground pixel (docs/method.md: its ray reaches the opacity threshold):

1. the point is the depth sample (the first sample where accumulated opacity reaches the
   threshold), found by re-marching the pixel's ray exactly as the ray caster does;
2. the normal is the compositing-weighted gradient along the ray up to that sample (each
   sample's world gradient turned to face the viewer, weighted by ``(1 - A) * alpha``);
3. the start point moves along the normal out of the material, to the first point where the
   transfer function's opacity (per voxel, uncorrected) falls below 5%; where that fails
   within 10 mm the normal becomes the viewer-facing one (``-view``) and the start point moves
   back along the ray instead;
4. ``K`` rays (default 256, a Vogel spiral in the unit disk lifted to the hemisphere, i.e.
   cosine-distributed, turned by a fixed per-pixel angle) march through the transfer
   function's opacity (corrected for the step) to the radius ``R`` mm; the box's outside is
   empty;
5. occlusion = 1 - mean transmittance, in [0, 1]; NaN on background pixels.

``cached_ground_truth`` keeps each frame's result in the vomkit cache (``vomkit.cache``),
keyed by the volume's voxels and geometry, the transfer function, the camera, the settings
and this module's source: a study re-run on the same scenes reads it instead of re-marching.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit, prange

from ..cache import cached_arrays, source_digest
from ..camera import Camera
from ..params import LightingParams, RaycastParams
from ..raycaster.numba_backend import cell_value
from ..raycaster.setup import setup_rays
from ..transfer import TransferFunction
from ..volume import Volume

OUT_OF_MATERIAL = 0.05  # opacity per voxel below which a point counts as outside
MAX_PUSH_MM = 10.0


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _sample(data, x, y, z):
    """The ray caster's trilinear sample (the point is inside the grid)."""
    nz, ny, nx = data.shape
    i = min(int(x), nx - 2)
    j = min(int(y), ny - 2)
    k = min(int(z), nz - 2)
    return cell_value(data, i, j, k, x - i, y - j, z - k)


@njit(cache=True, nogil=True, inline="always")
def _inside(data, x, y, z):
    nz, ny, nx = data.shape
    return 0.0 <= x <= nx - 1.0 and 0.0 <= y <= ny - 1.0 and 0.0 <= z <= nz - 1.0


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _clamped(data, x, y, z):
    nz, ny, nx = data.shape
    return _sample(
        data, min(max(x, 0.0), nx - 1.0), min(max(y, 0.0), ny - 1.0), min(max(z, 0.0), nz - 1.0)
    )


@njit(cache=True, nogil=True, inline="always", fastmath=True)
def _alpha(lut, lo, inv, v):
    n = lut.shape[0]
    u = min(max((v - lo) * inv, 0.0), n - 1.0)
    li = min(int(u), n - 2)
    f = u - li
    return lut[li] * (1.0 - f) + lut[li + 1] * f


@njit(cache=True, nogil=True, parallel=True, fastmath=True, error_model="numpy")
def _obscurance_kernel(
    data, alpha_step, alpha_voxel, lut_lo, lut_inv, origin, direction, view_dir,
    t_enter, t_exit, step, threshold, gmat, world_to_voxel, radius, disk, rotation,
    occlusion, normal, point,
):  # fmt: skip
    height, width = t_enter.shape
    k_rays = disk.shape[0]
    n_march = int(radius / step)
    n_push = int(math.ceil(MAX_PUSH_MM / step))
    for row in prange(height):
        for col in range(width):
            occlusion[row, col] = np.nan
            t0 = t_enter[row, col]
            t1 = t_exit[row, col]
            if t1 < t0:
                continue
            ox, oy, oz = origin[row, col, 0], origin[row, col, 1], origin[row, col, 2]
            dx, dy, dzv = direction[row, col, 0], direction[row, col, 1], direction[row, col, 2]
            vx, vy, vz = view_dir[row, col, 0], view_dir[row, col, 1], view_dir[row, col, 2]
            # 1-2. re-march to the depth sample, summing the compositing-weighted gradient.
            acc = 0.0
            gsx = 0.0
            gsy = 0.0
            gsz = 0.0
            hit = False
            px = py = pz = 0.0
            n_steps = int(math.floor((t1 - t0) / step)) + 1
            for s in range(n_steps):
                t = t0 + s * step
                x = ox + t * dx
                y = oy + t * dy
                z = oz + t * dzv
                a = _alpha(alpha_step, lut_lo, lut_inv, _clamped(data, x, y, z))
                if a <= 0.0:
                    continue
                gx = 0.5 * (_clamped(data, x + 1.0, y, z) - _clamped(data, x - 1.0, y, z))
                gy = 0.5 * (_clamped(data, x, y + 1.0, z) - _clamped(data, x, y - 1.0, z))
                gz = 0.5 * (_clamped(data, x, y, z + 1.0) - _clamped(data, x, y, z - 1.0))
                wx = gmat[0, 0] * gx + gmat[0, 1] * gy + gmat[0, 2] * gz
                wy = gmat[1, 0] * gx + gmat[1, 1] * gy + gmat[1, 2] * gz
                wz = gmat[2, 0] * gx + gmat[2, 1] * gy + gmat[2, 2] * gz
                if wx * vx + wy * vy + wz * vz > 0.0:  # face the viewer
                    wx, wy, wz = -wx, -wy, -wz
                w = (1.0 - acc) * a
                gsx += w * wx
                gsy += w * wy
                gsz += w * wz
                acc += w
                if acc >= threshold:
                    hit = True
                    px, py, pz = x, y, z
                    break
            if not hit:
                continue
            gl = math.sqrt(gsx * gsx + gsy * gsy + gsz * gsz)
            if gl > 1e-12:
                nx_, ny_, nz_ = gsx / gl, gsy / gl, gsz / gl
            else:
                nx_, ny_, nz_ = -vx, -vy, -vz
            # 3. move the start point out of the material along the normal.
            sx = px
            sy = py
            sz = pz
            out = False
            mvx = (
                world_to_voxel[0, 0] * nx_ + world_to_voxel[0, 1] * ny_ + world_to_voxel[0, 2] * nz_
            )
            mvy = (
                world_to_voxel[1, 0] * nx_ + world_to_voxel[1, 1] * ny_ + world_to_voxel[1, 2] * nz_
            )
            mvz = (
                world_to_voxel[2, 0] * nx_ + world_to_voxel[2, 1] * ny_ + world_to_voxel[2, 2] * nz_
            )
            for s in range(n_push + 1):
                qx = px + s * step * mvx
                qy = py + s * step * mvy
                qz = pz + s * step * mvz
                if not _inside(data, qx, qy, qz) or (
                    _alpha(alpha_voxel, lut_lo, lut_inv, _sample(data, qx, qy, qz))
                    < OUT_OF_MATERIAL
                ):
                    sx, sy, sz = qx, qy, qz
                    out = True
                    break
            if not out:  # fall back to the viewer-facing hemisphere, back along the ray
                nx_, ny_, nz_ = -vx, -vy, -vz
                for s in range(n_push + 1):
                    qx = px - s * step * dx
                    qy = py - s * step * dy
                    qz = pz - s * step * dzv
                    sx, sy, sz = qx, qy, qz
                    if not _inside(data, qx, qy, qz) or (
                        _alpha(alpha_voxel, lut_lo, lut_inv, _sample(data, qx, qy, qz))
                        < OUT_OF_MATERIAL
                    ):
                        break
            normal[row, col, 0] = nx_
            normal[row, col, 1] = ny_
            normal[row, col, 2] = nz_
            point[row, col, 0] = px
            point[row, col, 1] = py
            point[row, col, 2] = pz
            # 4. a tangent frame (t1, t2, n), turned by the pixel's angle.
            if abs(nx_) < 0.9:
                ax, ay, az = 1.0, 0.0, 0.0
            else:
                ax, ay, az = 0.0, 1.0, 0.0
            t1x = ay * nz_ - az * ny_
            t1y = az * nx_ - ax * nz_
            t1z = ax * ny_ - ay * nx_
            tl = math.sqrt(t1x * t1x + t1y * t1y + t1z * t1z)
            t1x /= tl
            t1y /= tl
            t1z /= tl
            t2x = ny_ * t1z - nz_ * t1y
            t2y = nz_ * t1x - nx_ * t1z
            t2z = nx_ * t1y - ny_ * t1x
            ca = math.cos(rotation[row, col])
            sa = math.sin(rotation[row, col])
            total = 0.0
            for r in range(k_rays):
                u = ca * disk[r, 0] - sa * disk[r, 1]
                v = sa * disk[r, 0] + ca * disk[r, 1]
                h = math.sqrt(max(1.0 - u * u - v * v, 0.0))
                ex = u * t1x + v * t2x + h * nx_
                ey = u * t1y + v * t2y + h * ny_
                ez = u * t1z + v * t2z + h * nz_
                evx = (
                    world_to_voxel[0, 0] * ex
                    + world_to_voxel[0, 1] * ey
                    + world_to_voxel[0, 2] * ez
                )
                evy = (
                    world_to_voxel[1, 0] * ex
                    + world_to_voxel[1, 1] * ey
                    + world_to_voxel[1, 2] * ez
                )
                evz = (
                    world_to_voxel[2, 0] * ex
                    + world_to_voxel[2, 1] * ey
                    + world_to_voxel[2, 2] * ez
                )
                trans = 1.0
                for s in range(n_march):
                    tm = (s + 0.5) * step
                    qx = sx + tm * evx
                    qy = sy + tm * evy
                    qz = sz + tm * evz
                    if not _inside(data, qx, qy, qz):
                        break
                    trans *= 1.0 - _alpha(alpha_step, lut_lo, lut_inv, _sample(data, qx, qy, qz))
                    if trans < 1e-3:
                        trans = 0.0
                        break
                total += trans
            occlusion[row, col] = 1.0 - total / k_rays


def cosine_disk(k: int) -> np.ndarray:
    """``k`` points of a Vogel spiral, uniform in the unit disk: lifted onto the hemisphere
    (``h = sqrt(1 - u^2 - v^2)``) they are cosine-distributed (Malley's method), stratified."""
    i = np.arange(k, dtype=np.float64)
    r = np.sqrt((i + 0.5) / k)
    a = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.ascontiguousarray(np.stack([r * np.cos(a), r * np.sin(a)], axis=-1))


def pixel_angles(height: int, width: int, seed: int = 0) -> np.ndarray:
    """A fixed per-pixel angle in [0, 2 pi) that turns each pixel's sampling pattern."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 2.0 * np.pi, size=(height, width))


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The reference obscurance of one frame.

    Attributes:
        occlusion: (H, W) float64 in [0, 1], 1 - mean transmittance within ``radius_mm``;
            NaN on background pixels.
        normal: (H, W, 3) float64 unit world normal used at each foreground pixel.
        point: (H, W, 3) float64 voxel-index position (x, y, z order) of the depth sample.
        radius_mm, rays: the settings.
    """

    occlusion: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    radius_mm: float
    rays: int

    @property
    def foreground(self) -> np.ndarray:
        return np.isfinite(self.occlusion)


def ground_truth_occlusion(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (256, 256),
    *,
    radius_mm: float = 20.0,
    rays: int = 256,
    params: RaycastParams | None = None,
    seed: int = 0,
) -> GroundTruth:
    """Ground-truth obscurance of every pixel of a ``size = (width, height)`` frame.

    Uses the same rays (camera, jitter, step, opacity threshold) as ``raycast`` with
    ``params``, so its foreground is the ray caster's.
    """
    params = params or RaycastParams()
    if not radius_mm > 0:
        raise ValueError("radius_mm must be positive")
    width, height = (int(v) for v in size)
    setup = setup_rays(volume, camera, width, height, params, LightingParams())
    lo, hi = volume.value_range
    integers = bool(np.issubdtype(volume.data.dtype, np.integer))
    lut = tf.lookup_table(lo, hi, params.sample_distance, integers=integers)
    lut_voxel = tf.lookup_table(lo, hi, 1.0, size=lut.table.shape[0])
    occlusion = np.empty((height, width))
    normal = np.zeros((height, width, 3))
    point = np.zeros((height, width, 3))
    inv = np.linalg.inv(volume.affine)
    _obscurance_kernel(
        np.ascontiguousarray(volume.data),
        np.ascontiguousarray(lut.table[:, 3], dtype=np.float64),
        np.ascontiguousarray(lut_voxel.table[:, 3], dtype=np.float64),
        lut.lo, lut.inv_step, setup.origin, setup.direction, setup.view_dir,
        setup.t_enter, setup.t_exit, setup.step_mm, params.opacity_threshold,
        setup.gradient_to_world, np.ascontiguousarray(inv[:3, :3]), float(radius_mm),
        cosine_disk(int(rays)), pixel_angles(height, width, seed), occlusion, normal, point,
    )  # fmt: skip
    return GroundTruth(occlusion, normal, point, float(radius_mm), int(rays))


def _scene_key(volume, tf, camera, size, radius_mm, rays, params, seed) -> str:
    data = np.ascontiguousarray(volume.data)
    settings = {"tf": tf.to_dict(), "camera": camera.to_dict(), "size": list(size),
                "radius_mm": float(radius_mm), "rays": int(rays), "params": params.to_dict(),
                "seed": int(seed)}  # fmt: skip
    return source_digest(
        str(data.dtype), repr(data.shape), data.tobytes(), volume.affine.tobytes(),
        json.dumps(settings, sort_keys=True),
    )  # fmt: skip


def cached_ground_truth(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (256, 256),
    *,
    radius_mm: float = 20.0,
    rays: int = 256,
    params: RaycastParams | None = None,
    seed: int = 0,
) -> GroundTruth:
    """:func:`ground_truth_occlusion`, read from the vomkit cache when the same frame was
    computed before by the same code (``VOMKIT_CACHE_DIR=none``: always computed)."""
    params = params or RaycastParams()
    width, height = (int(v) for v in size)
    key = _scene_key(volume, tf, camera, (width, height), radius_mm, rays, params, seed)
    code = source_digest(Path(__file__).read_bytes(), np.__version__)

    def compute() -> dict[str, np.ndarray]:
        gt = ground_truth_occlusion(volume, tf, camera, (width, height), radius_mm=radius_mm,
                                    rays=rays, params=params, seed=seed)  # fmt: skip
        return {"occlusion": gt.occlusion, "normal": gt.normal, "point": gt.point}

    def valid(a: dict[str, np.ndarray]) -> bool:
        shapes = {"occlusion": (height, width), "normal": (height, width, 3),
                  "point": (height, width, 3)}  # fmt: skip
        return all(k in a and a[k].shape == s for k, s in shapes.items())

    arrays = cached_arrays(f"groundtruth-{key}", code, compute, valid)
    return GroundTruth(arrays["occlusion"], arrays["normal"], arrays["point"],
                       float(radius_mm), int(rays))  # fmt: skip
