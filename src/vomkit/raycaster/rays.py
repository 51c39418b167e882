"""The rays of one frame (:class:`RaySetup`) and the light that follows the camera.

Shared by the two ways of setting rays up (``setup.py`` in numpy, ``setup_kernel.py`` in
numba) and by the GPU backend, which generates the same rays in its shader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import LightingParams


@dataclass(frozen=True, eq=False)
class RaySetup:
    origin: np.ndarray  # (H, W, 3) float64 voxel coordinates (x, y, z index order) at t = 0
    direction: np.ndarray  # (H, W, 3) float64 voxels per mm
    view_dir: np.ndarray  # (H, W, 3) float64 unit world direction of each ray
    t_enter: np.ndarray  # (H, W) float64 mm; t_enter > t_exit where the ray misses the box
    t_exit: np.ndarray  # (H, W) float64 mm
    z0: np.ndarray  # (H, W) float64
    dz: np.ndarray  # (H, W) float64 per mm
    step_mm: float
    gradient_to_world: np.ndarray  # (3, 3): world gradient = G @ voxel-index gradient
    light: np.ndarray  # (3,) unit world vector towards the light
    # (H, W) float64 mm: each ray's own step, where pre-integration divides the ray's path
    # through the box into whole segments (``whole_segments``); None: ``step_mm`` for all.
    ray_step: np.ndarray | None = None
    # (4, 4) float64: the frame's ``screen_map`` (the occupied blocks' projection, ``hull``);
    # None: no such bound (rays not made by a camera).
    screen: np.ndarray | None = None

    def steps(self) -> np.ndarray:
        """(H, W) float64: each ray's step in mm."""
        if self.ray_step is not None:
            return self.ray_step
        return np.full(self.t_enter.shape, float(self.step_mm))

    def sample_counts(self) -> np.ndarray:
        """(H, W) int64: each ray's number of samples (0 where it misses the box): one a
        step from the entry, the last at or before the exit; with whole segments, the last
        at the exit."""
        span = self.t_exit - self.t_enter
        if self.ray_step is None:
            n = np.floor(np.maximum(span, 0.0) / self.step_mm).astype(np.int64) + 1
        else:
            n = np.rint(np.maximum(span, 0.0) / self.ray_step).astype(np.int64) + 1
        return np.where(span >= 0.0, n, 0)


def whole_segments(t_enter: np.ndarray, t_exit: np.ndarray, step_mm: float) -> np.ndarray:
    """(H, W) float64 mm: each ray's step for pre-integrated segments, its path through the
    box ``[t_enter, t_exit]`` in the fewest whole segments of at most ``step_mm``: the first
    sample at the entry, the last at the exit, none of the path left out (``step_mm`` where
    the ray misses the box or touches it at one point). A ray ``L`` mm long takes
    ``m = ceil(L / step_mm)`` segments of ``L / m``, the quotient taken
    :data:`WHOLE_SLACK` low: a path a whole number of steps long up to its rounding keeps
    the step (an axis-aligned ray's samples stay on the voxel planes where they fall)."""
    span = np.asarray(t_exit, np.float64) - np.asarray(t_enter, np.float64)
    m = np.maximum(np.ceil(span / step_mm * (1.0 - WHOLE_SLACK)), 1.0)
    return np.where(span > 0.0, span / m, float(step_mm))


#: The relative slack of :func:`whole_segments`' quotient (float64 rounding is 1e-16; the
#: GPU's float32 shader takes 1e-5).
WHOLE_SLACK = 1e-9


def gradient_to_world(affine: np.ndarray) -> np.ndarray:
    """(3, 3) C-contiguous: the matrix ``G`` that carries a gradient in voxel-index units to
    world axes (``RaySetup.gradient_to_world``), the transposed linear part of the inverse
    of the voxel-to-world ``affine``."""
    return np.ascontiguousarray(np.linalg.inv(affine)[:3, :3].T)


def screen_map(frame, affine: np.ndarray, width: int, height: int) -> np.ndarray:
    """(4, 4) float64 ``S``: for a voxel index position ``v = (x, y, z, 1)``, ``S @ v`` is
    ``(col * w, row * w, t, w)``, where ``(col, row)`` is where it projects on the image (the
    pixel whose centre it projects to is ``(col - 0.5, row - 0.5)``, as ``camera``'s rays are
    made) and ``t`` is at most its distance in mm along that pixel's ray (exact for an
    orthographic camera; for a perspective one, its depth in front of the eye). ``w`` is 1
    (orthographic) or that depth (perspective): a position at ``w <= 0`` projects nowhere."""
    linear = np.asarray(affine, np.float64)[:3, :3]
    eye = frame.center - frame.distance * frame.forward
    offset = np.asarray(affine, np.float64)[:3, 3] - eye

    def along(axis) -> np.ndarray:  # dot(world(v) - eye, axis) as a row over v
        return np.append(linear.T @ axis, offset @ axis)

    one = np.array([0.0, 0.0, 0.0, 1.0])
    depth = along(frame.forward)
    scale = height / (2.0 * frame.half_height)  # pixels per mm at the focal plane
    if frame.perspective:
        w, scale = depth, scale * frame.distance
    else:
        w = one
    return np.stack([width / 2.0 * w + scale * along(frame.right),
                     height / 2.0 * w - scale * along(frame.up), depth, w])  # fmt: skip


def project_boxes(lo: np.ndarray, hi: np.ndarray, screen: np.ndarray) -> np.ndarray:
    """(8, N, 4): the screen map ``screen`` (:func:`screen_map`) of the 8 corners of each of
    N boxes ``[lo, hi]`` ((N, 3) voxel coordinates, x y z), corner ``n`` taking the high face
    along axis ``a`` where bit ``a`` of ``n`` is set. Each coordinate's term is formed once
    a face and summed per corner."""
    screen = np.asarray(screen, np.float64)
    terms = [(lo[:, a : a + 1] * screen[:, a], hi[:, a : a + 1] * screen[:, a]) for a in range(3)]
    return np.stack([screen[:, 3] + terms[0][n & 1] + terms[1][(n >> 1) & 1]
                     + terms[2][n >> 2] for n in range(8)])  # fmt: skip


def box_footprints(projected: np.ndarray, size: tuple[int, int], near: float = 0.0) -> np.ndarray:
    """(N, 4) int64: each box's image footprint ``(row0, row1, col0, col1)`` (ends exclusive,
    clipped to the image), the pixels whose rays may meet it, from its corners' screen map
    (:func:`project_boxes`): the bounding rectangle of its 8 projected corners, one pixel
    wider (the rounding of the projection); the whole image for a box with a corner at a
    depth ``w`` of ``near`` or less (reaching behind the eye). ``size``: ``(width, height)``."""
    width, height = size
    w = projected[..., 3]
    behind = (w <= near).any(axis=0)
    w = np.where(w > near, w, 1.0)
    cols = projected[..., 0] / w - 0.5  # pixel index of the centre the corner projects to
    rows = projected[..., 1] / w - 0.5
    out = np.empty((projected.shape[1], 4), dtype=np.int64)
    out[:, 0] = np.floor(rows.min(axis=0)) - 1
    out[:, 1] = np.ceil(rows.max(axis=0)) + 2
    out[:, 2] = np.floor(cols.min(axis=0)) - 1
    out[:, 3] = np.ceil(cols.max(axis=0)) + 2
    out[behind] = (0, height, 0, width)
    out[:, 0:2] = np.clip(out[:, 0:2], 0, height)
    out[:, 2:4] = np.clip(out[:, 2:4], 0, width)
    return out


def frame_fields(frame, volume, size, raycast_params, lighting: LightingParams, t_enter,
                 t_exit, step_mm: float) -> dict:  # fmt: skip
    """The :class:`RaySetup` fields both ray set-ups (numpy and numba) make the same way from
    the frame (``size``: ``(width, height)``): the gradient's and the light's directions,
    each ray's own step (whole segments where ``raycast_params.preintegrate``) and the screen
    map."""
    width, height = size
    whole = raycast_params.preintegrate
    return dict(
        gradient_to_world=gradient_to_world(volume.affine),
        light=light_direction(frame, lighting),
        ray_step=whole_segments(t_enter, t_exit, step_mm) if whole else None,
        screen=screen_map(frame, volume.affine, width, height),
    )


def light_direction(frame, lighting: LightingParams) -> np.ndarray:
    to_cam = -frame.forward
    az, el = np.radians(lighting.light_azimuth), np.radians(lighting.light_elevation)
    v = np.cos(el) * (np.cos(az) * to_cam + np.sin(az) * frame.right) + np.sin(el) * frame.up
    return v / np.linalg.norm(v)
