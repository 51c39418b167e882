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


def gradient_to_world(affine: np.ndarray) -> np.ndarray:
    """(3, 3) C-contiguous: the matrix ``G`` that carries a gradient in voxel-index units to
    world axes (``RaySetup.gradient_to_world``), the transposed linear part of the inverse
    of the voxel-to-world ``affine``."""
    return np.ascontiguousarray(np.linalg.inv(affine)[:3, :3].T)


def light_direction(frame, lighting: LightingParams) -> np.ndarray:
    to_cam = -frame.forward
    az, el = np.radians(lighting.light_azimuth), np.radians(lighting.light_elevation)
    v = np.cos(el) * (np.cos(az) * to_cam + np.sin(az) * frame.right) + np.sin(el) * frame.up
    return v / np.linalg.norm(v)
