"""The camera: an orbit around the volume's centre, in world millimetres.

The base view looks at the patient's face: the camera sits on the anterior side (+y in RAS)
looking towards -y, with +z (superior) up, so the patient's right appears on the image's left,
as in an anterior photograph. ``azimuth`` turns the camera about the up axis (positive: the
camera moves towards the patient's left, showing the left side at 90), ``elevation`` raises it
(positive: looking down from above), ``roll`` turns the image about the view direction.

At ``zoom = 1`` the image height spans the longest side of the volume's box plus a 20% margin
(at the focal plane); ``zoom = 2`` shows half of that. ``pan`` moves the camera within the
image plane, in mm (right, up).

:class:`ViewGeometry` maps a frame's pixels and normalized depths to millimetres. The
buffers hold the normalized depth ``z`` of ``docs/method.md`` (0 at the near side of the
volume's bounding box, 1 at its far side, background 1.0), so a difference of nearness is in
units of the box's *depth extent* along the view. Operators with a size in mm need that
extent, and the screen-space ones need each pixel's view-space position. Both come from the
volume and camera through :func:`view_frame`, exactly as ``raycast.setup`` derives
``zmin``/``zmax``.

View space: ``X`` along the image's right, ``Y`` along its up, ``Z`` the distance along the
view direction from the eye (perspective) or from the box's near side (orthographic), all mm.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import ParameterError

if TYPE_CHECKING:
    from .volume import Volume

PROJECTIONS = ("perspective", "orthographic")


@dataclass(frozen=True, kw_only=True)
class Camera:
    """Orbit camera.

    Attributes:
        azimuth: degrees about the up axis, any value (typical -180..180).
        elevation: degrees above the horizontal, -90..90.
        roll: degrees about the view direction.
        zoom: magnification, > 0 (1 fits the volume's longest side with a margin).
        pan: (right, up) offset of the view centre in mm.
        projection: ``"perspective"`` or ``"orthographic"``.
        view_angle: vertical field of view in degrees for perspective, 1..120 (default 30).
    """

    azimuth: float = 0.0
    elevation: float = 0.0
    roll: float = 0.0
    zoom: float = 1.0
    pan: tuple[float, float] = (0.0, 0.0)
    projection: str = "perspective"
    view_angle: float = 30.0

    def __post_init__(self) -> None:
        for name in ("azimuth", "elevation", "roll", "zoom", "view_angle"):
            v = getattr(self, name)
            try:
                finite = isinstance(v, (int, float)) and bool(np.isfinite(float(v)))
            except OverflowError:  # an integer beyond the float range
                finite = False
            if not finite or isinstance(v, bool):
                raise ParameterError(f"camera {name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not -90.0 <= self.elevation <= 90.0:
            raise ParameterError(f"camera elevation must be in [-90, 90], got {self.elevation}")
        if self.zoom <= 0:
            raise ParameterError(f"camera zoom must be positive, got {self.zoom}")
        if not 1.0 <= self.view_angle <= 120.0:
            raise ParameterError(f"camera view_angle must be in [1, 120], got {self.view_angle}")
        if not isinstance(self.projection, str) or self.projection not in PROJECTIONS:
            raise ParameterError(
                f"camera projection must be one of {', '.join(PROJECTIONS)}, "
                f"got {self.projection!r}"
            )
        try:
            pan = tuple(float(v) for v in self.pan)
        except (TypeError, ValueError, OverflowError):
            raise ParameterError(
                f"camera pan must be two finite numbers (right, up) in mm, got {self.pan!r}"
            ) from None
        if len(pan) != 2 or not np.isfinite(pan).all():
            raise ParameterError("camera pan must be two finite numbers (right, up) in mm")
        object.__setattr__(self, "pan", pan)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pan"] = list(self.pan)
        return d


def _rotate(v: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues rotation of v about a unit axis."""
    a = np.radians(degrees)
    axis = axis / np.linalg.norm(axis)
    return (
        v * np.cos(a) + np.cross(axis, v) * np.sin(a) + axis * np.dot(axis, v) * (1.0 - np.cos(a))
    )


@dataclass(frozen=True, eq=False)
class ViewFrame:
    """Where the camera is for one volume: orthonormal basis and framing, world mm."""

    center: np.ndarray  # focal point
    forward: np.ndarray  # unit view direction
    right: np.ndarray  # unit, image +x
    up: np.ndarray  # unit, image +y
    distance: float  # eye to focal point (perspective), or a safe offset (orthographic)
    half_height: float  # half the image height at the focal plane, mm
    perspective: bool


def view_frame(camera: Camera, corners: np.ndarray) -> ViewFrame:
    """Place ``camera`` around the box with world ``corners`` (8, 3)."""
    corners = np.asarray(corners, dtype=np.float64)
    center = corners.mean(axis=0)
    # Frame the largest side of the box with a 20% margin: the bounding sphere of a box
    # leaves the content small, and scans rarely fill their box's corners.
    radius = 1.2 * 0.5 * float(np.max(corners.max(axis=0) - corners.min(axis=0)))
    radius = max(radius, 1e-6)
    to_eye = np.array([0.0, 1.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    to_eye = _rotate(to_eye, up, camera.azimuth)
    right = np.cross(-to_eye, up)
    to_eye = _rotate(to_eye, right, -camera.elevation)
    up = _rotate(up, right, -camera.elevation)
    forward = -to_eye
    up = _rotate(up, forward, -camera.roll)
    right = np.cross(forward, up)
    forward, right, up = (v / np.linalg.norm(v) for v in (forward, right, up))
    focal = center + camera.pan[0] * right + camera.pan[1] * up
    if camera.projection == "perspective":
        half = np.radians(camera.view_angle) / 2.0
        distance = radius / np.sin(half)
        half_height = distance * np.tan(half) / camera.zoom
        return ViewFrame(focal, forward, right, up, float(distance), float(half_height), True)
    return ViewFrame(focal, forward, right, up, 2.0 * radius, radius / camera.zoom, False)


def generate_rays(frame: ViewFrame, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel ray origins and unit directions, (H, W, 3) float64 world mm.

    Pixel (row 0, col 0) is the top-left; pixel centres sample the image plane.
    """
    aspect = width / height
    xs = ((np.arange(width) + 0.5) / width * 2.0 - 1.0) * aspect * frame.half_height
    ys = (1.0 - (np.arange(height) + 0.5) / height * 2.0) * frame.half_height
    plane = frame.center + xs[None, :, None] * frame.right + ys[:, None, None] * frame.up
    if frame.perspective:
        eye = frame.center - frame.distance * frame.forward
        dirs = plane - eye
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        origins = np.broadcast_to(eye, dirs.shape).copy()
    else:
        origins = plane - frame.distance * frame.forward
        dirs = np.broadcast_to(frame.forward, origins.shape).copy()
    return origins, dirs


@dataclass(frozen=True, eq=False)
class ViewGeometry:
    """Pixel -> view-space mm for one (camera, volume, image size).

    Attributes:
        xs: (W,) float64, image-plane x of each pixel column at the focal plane, mm.
        ys: (H,) float64, image-plane y of each pixel row at the focal plane, mm (row 0 top).
        extent_mm: the bounding box's depth extent along the view (``zmax - zmin``), mm: one
            unit of the normalized depth ``z``.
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
