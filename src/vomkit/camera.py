"""The camera: an orbit around the volume's centre, in world millimetres.

The base view looks at the patient's face: the camera sits on the anterior side (+y in RAS)
looking towards -y, with +z (superior) up, so the patient's right appears on the image's left,
as in an anterior photograph. ``azimuth`` turns the camera about the up axis (positive: the
camera moves towards the patient's left, showing the left side at 90), ``elevation`` raises it
(positive: looking down from above), ``roll`` turns the image about the view direction.

At ``zoom = 1`` the image height spans the longest side of the volume's box plus a 20% margin
(at the focal plane); ``zoom = 2`` shows half of that. ``pan`` moves the camera within the
image plane, in mm (right, up).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .errors import ParameterError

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
            if not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ParameterError(f"camera {name} must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not -90.0 <= self.elevation <= 90.0:
            raise ParameterError(f"camera elevation must be in [-90, 90], got {self.elevation}")
        if self.zoom <= 0:
            raise ParameterError(f"camera zoom must be positive, got {self.zoom}")
        if not 1.0 <= self.view_angle <= 120.0:
            raise ParameterError(f"camera view_angle must be in [1, 120], got {self.view_angle}")
        if self.projection not in PROJECTIONS:
            raise ParameterError(
                f"camera projection must be one of {', '.join(PROJECTIONS)}, "
                f"got {self.projection!r}"
            )
        try:
            pan = tuple(float(v) for v in self.pan)
        except (TypeError, ValueError):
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
