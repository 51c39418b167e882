"""Where each pixel's depth sample lies in millimetres: the view geometry of a frame.

The buffers hold SPEC's normalized depth ``z`` (0 at the near side of the volume's bounding
box, 1 at its far side, background 1.0), so a difference of nearness is in units of the box's
*depth extent* along the view. Operators with a size in mm need that extent, and the
screen-space ones need each pixel's view-space position. Both come from the volume and camera
through ``camera.view_frame``, exactly as ``raycast.setup`` derives ``zmin``/``zmax``; the
ray caster and its buffers are left as they are.

View space: ``X`` along the image's right, ``Y`` along its up, ``Z`` the distance along the
view direction from the eye (perspective) or from the box's near side (orthographic), all mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..camera import Camera, view_frame
from ..volume import Volume


@dataclass(frozen=True, eq=False)
class ViewGeometry:
    """Pixel -> view-space mm for one (camera, volume, image size).

    Attributes:
        xs: (W,) float64, image-plane x of each pixel column at the focal plane, mm.
        ys: (H,) float64, image-plane y of each pixel row at the focal plane, mm (row 0 top).
        extent_mm: the bounding box's depth extent along the view (``zmax - zmin``), mm: one
            unit of SPEC's depth ``z``.
        z_offset_mm: view-space Z of depth ``z = 0`` (the box's near side), mm.
        focal_mm: eye to focal plane (perspective); 1.0 for orthographic (unused).
        perspective: whether the lateral scale grows with Z.
        to_world: (3, 4) float64, view space -> world mm (``world = M[:, :3] @ XYZ + M[:, 3]``),
            for the object-space operators; None when the volume and camera are unknown.
    """

    xs: np.ndarray
    ys: np.ndarray
    extent_mm: float
    z_offset_mm: float
    focal_mm: float
    perspective: bool
    to_world: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ys.shape[0], self.xs.shape[0])

    @property
    def pixel_mm(self) -> float:
        """Pixel pitch at the focal plane (the volume's centre), mm."""
        h = self.ys.shape[0]
        return float(abs(self.ys[0] - self.ys[-1]) / max(h - 1, 1)) if h > 1 else 1.0

    def positions(self, depth: np.ndarray) -> np.ndarray:
        """(H, W, 3) float64 view-space positions (X, Y, Z) mm of every depth sample."""
        z = self.z_offset_mm + np.asarray(depth, dtype=np.float64) * self.extent_mm
        scale = z / self.focal_mm if self.perspective else np.ones_like(z)
        return np.stack([self.xs[None, :] * scale, self.ys[:, None] * scale, z], axis=-1)

    def world_positions(self, depth: np.ndarray) -> np.ndarray:
        """(H, W, 3) float64 world positions (mm) of every depth sample."""
        if self.to_world is None:
            raise ValueError("this view geometry has no world frame (volume and camera unknown)")
        m = self.to_world
        return self.positions(depth) @ m[:, :3].T + m[:, 3]


def view_geometry(volume: Volume, camera: Camera, size: tuple[int, int]) -> ViewGeometry:
    """The geometry of a ``size = (width, height)`` frame of ``volume`` seen by ``camera``."""
    width, height = (int(v) for v in size)
    corners = volume.bounds_world()
    frame = view_frame(camera, corners)
    proj = corners @ frame.forward
    zmin, zmax = float(proj.min()), float(proj.max())
    extent = max(zmax - zmin, 1e-9)
    aspect = width / height
    xs = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * aspect * frame.half_height
    ys = (1.0 - (np.arange(height) + 0.5) / height * 2.0) * frame.half_height
    axes = np.stack([frame.right, frame.up, frame.forward], axis=1)  # columns: X, Y, Z
    if frame.perspective:
        eye = frame.center - frame.distance * frame.forward
        eye_z = float(eye @ frame.forward)
        to_world = np.concatenate([axes, eye[:, None]], axis=1)
        return ViewGeometry(xs, ys, extent, zmin - eye_z, frame.distance, True, to_world)
    # Orthographic Z counts from the box's near side: world = focal + X r + Y u + (Z + zmin
    # - focal . f) f.
    base = frame.center + (zmin - float(frame.center @ frame.forward)) * frame.forward
    to_world = np.concatenate([axes, base[:, None]], axis=1)
    return ViewGeometry(xs, ys, extent, 0.0, 1.0, False, to_world)


def default_geometry(shape: tuple[int, int]) -> ViewGeometry:
    """A stand-in when only the buffers are known: orthographic, 1 mm pixels, and a depth
    extent equal to the image's larger side (a volume's box seen face on, filling the image)."""
    h, w = shape
    xs = np.arange(w, dtype=np.float64) - (w - 1) / 2.0
    ys = (h - 1) / 2.0 - np.arange(h, dtype=np.float64)
    return ViewGeometry(xs, ys, float(max(h, w)), 0.0, 1.0, False)
