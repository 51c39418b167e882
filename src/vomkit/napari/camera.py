"""napari's 3-D camera as a :class:`vomkit.Camera`, and a vomkit camera as napari's.

napari draws its 3-D view with vispy's camera, from the model's ``center`` (world ``(z, y, x)``),
``view_direction`` and ``up_direction``, ``zoom`` (canvas pixels per world unit) and
``perspective`` (the vertical field of view in degrees, 0 for orthographic), on a view box of
``(width, height)`` pixels. In vispy's projection (``vispy.scene.cameras.perspective``) the
image height at the centre's plane is ``height / zoom`` world units in both projections, and a
perspective eye sits ``height / zoom / (2 tan(fov / 2))`` behind the centre along the view
direction. Pixel centres sample the image plane as vomkit's do.

:class:`vomkit.Camera` orbits the volume's box centre. The mapping (:func:`vomkit_camera`):

- ``forward`` and ``up`` are napari's directions in ``(x, y, z)``; azimuth and elevation give
  ``forward``, roll turns ``up`` into place (:func:`vomkit.camera.view_frame`);
- ``pan`` is napari's centre minus the box centre, along the image's right and up;
- orthographic: ``zoom`` makes vomkit's half height, ``radius / zoom``, napari's
  ``height / (2 zoom)``;
- perspective: vomkit's eye sits ``radius / sin(view_angle / 2)`` from its focal plane
  through the box centre, its field of view is ``2 atan(tan(view_angle / 2) / zoom)``; both
  are solved for napari's eye and field of view, exact while ``view_angle`` stays in
  [1, 120] degrees, i.e. while napari's eye is 1.155 to 114.6 box radii (``0.6`` times the
  box's longest side) from the box centre's plane. Nearer or further, the field of view at
  napari's centre is kept from the nearest distance vomkit allows, and
  :attr:`CameraMatch.exact` is False with a note saying so.

The picture is a camera's picture: right is ``forward x up``. napari's axis orientation
(``camera.orientation``) may instead show ``(x, y, z)`` as a left-handed frame, the mirror
image of any camera's view; its default, ``('towards', 'down', 'right')`` in ``(z, y, x)``, does
(napari calls it right-handed in its own axis order). :func:`vomkit_camera` refuses a mirrored
view (:func:`unmirrored_orientation` names the orientation that shows the same axes unmirrored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import Camera, view_frame
from ..errors import ParameterError

#: napari's default 3-D axis orientation (depth, vertical, horizontal), in ``(z, y, x)``.
NAPARI_DEFAULT_ORIENTATION = ("towards", "down", "right")
#: vomkit's view angle limits (``vomkit.Camera.view_angle``), degrees.
VIEW_ANGLE_RANGE = (1.0, 120.0)


def is_mirrored(orientation) -> bool:
    """Whether napari's axis ``orientation`` (depth, vertical, horizontal) shows world
    ``(x, y, z)`` as a left-handed frame: an even number of differences from napari's
    default, which is left-handed in ``(x, y, z)``."""
    flips = sum(str(a) != b for a, b in zip(orientation, NAPARI_DEFAULT_ORIENTATION, strict=True))
    return flips % 2 == 0


def unmirrored_orientation(orientation) -> tuple[str, str, str]:
    """``orientation`` with its depth axis reversed: the same vertical and horizontal axes on
    screen, ``(x, y, z)`` right-handed (napari's default before 0.6)."""
    depth, vertical, horizontal = (str(a) for a in orientation)
    return ("away" if depth == "towards" else "towards", vertical, horizontal)


@dataclass(frozen=True)
class NapariView:
    """napari's 3-D camera as its canvas draws it.

    Attributes:
        center: the centre of rotation, world ``(z, y, x)`` mm.
        view_direction, up_direction: unit vectors, world ``(z, y, x)``.
        zoom: canvas pixels per world millimetre, > 0.
        perspective: the vertical field of view in degrees; 0 is orthographic.
        canvas: the view box ``(width, height)`` in pixels.
        mirrored: the axis orientation shows ``(x, y, z)`` left-handed (:func:`is_mirrored`).
    """

    center: tuple[float, float, float]
    view_direction: tuple[float, float, float]
    up_direction: tuple[float, float, float]
    zoom: float
    perspective: float
    canvas: tuple[int, int]
    mirrored: bool = False


@dataclass(frozen=True)
class CameraMatch:
    """A vomkit camera for a napari view: ``exact`` when its rays are napari's, else ``note``
    says what differs."""

    camera: Camera
    exact: bool = True
    note: str = ""


def _unit(v) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if not np.isfinite(a).all() or n == 0.0:
        raise ParameterError(f"napari's camera direction {tuple(a)} is not a direction")
    return a / n


def _radius(corners: np.ndarray) -> float:
    """vomkit's framing radius of the box (``view_frame``'s: 1.2 times half the longest side)."""
    return view_frame(Camera(projection="orthographic"), corners).half_height


def _orientation(forward: np.ndarray, up: np.ndarray) -> tuple[float, float, float]:
    """(azimuth, elevation, roll) degrees whose ``view_frame`` looks along ``forward`` with
    ``up`` (both unit, orthogonal, world ``(x, y, z)``)."""
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, -float(forward[2])))))
    flat = math.hypot(float(forward[0]), float(forward[1]))
    azimuth = (
        math.degrees(math.atan2(float(forward[0]), -float(forward[1]))) if flat > 1e-12 else 0.0
    )
    u0 = view_frame(Camera(azimuth=azimuth, elevation=elevation), np.zeros((8, 3))).up
    angle = math.atan2(float(forward @ np.cross(u0, up)), float(u0 @ up))
    roll = -math.degrees(angle)
    return azimuth, elevation, roll


def vomkit_camera(view: NapariView, corners: np.ndarray) -> CameraMatch:
    """The :class:`vomkit.Camera` that casts napari's rays through the box of ``corners``
    ((8, 3) world mm, ``Volume.bounds_world()``); see the module docstring.

    Raises:
        ParameterError: a mirrored view, a zoom that is not positive, or a canvas without
            pixels.
    """
    if view.mirrored:
        raise ParameterError(
            "napari's 3-D view shows the scan mirrored (its axis orientation is left-handed in "
            "x, y, z): no camera takes that picture; reverse napari's depth axis "
            "(camera.orientation) to see it unmirrored"
        )
    width, height = (int(v) for v in view.canvas)
    if width < 1 or height < 1:
        raise ParameterError(f"napari's canvas has no pixels ({width}x{height})")
    zoom_n = float(view.zoom)
    if not (zoom_n > 0 and math.isfinite(zoom_n)):
        raise ParameterError(f"napari's camera zoom must be positive, got {view.zoom}")
    forward = _unit(view.view_direction[::-1])
    up = _unit(view.up_direction[::-1])
    up = _unit(up - (up @ forward) * forward)
    right = np.cross(forward, up)
    center = np.asarray(view.center[::-1], dtype=np.float64)
    corners = np.asarray(corners, dtype=np.float64)
    box_center = corners.mean(axis=0)
    offset = center - box_center
    pan = (float(offset @ right), float(offset @ up))
    azimuth, elevation, roll = _orientation(forward, up)
    radius = _radius(corners)
    half_height = height / (2.0 * zoom_n)  # napari's, at the centre's plane
    angles = {"azimuth": azimuth, "elevation": elevation, "roll": roll, "pan": pan}
    fov = float(view.perspective)
    if fov <= 0.0:
        camera = Camera(**angles, zoom=radius / half_height, projection="orthographic")
        return CameraMatch(camera)
    tan_half = math.tan(math.radians(min(fov, 179.0)) / 2.0)
    eye_to_center = half_height / tan_half
    distance = eye_to_center - float(offset @ forward)  # napari's eye to the box centre's plane
    lo, hi = VIEW_ANGLE_RANGE
    angle = 2.0 * math.degrees(math.asin(radius / distance)) if distance > radius else math.inf
    if lo <= angle <= hi:
        zoom = math.tan(math.radians(angle) / 2.0) / tan_half
        return CameraMatch(Camera(**angles, zoom=zoom, view_angle=angle))
    near = angle > hi
    angle = hi if near else lo
    kept = radius / math.sin(math.radians(angle) / 2.0)
    zoom = kept * math.tan(math.radians(angle) / 2.0) / half_height
    where = "nearer than" if near else "further than"
    note = (
        f"napari's eye is {where} vomkit's camera can sit ({kept / radius:.4g} box radii from "
        "the box centre): the picture keeps napari's framing at its centre from there"
    )
    return CameraMatch(Camera(**angles, zoom=zoom, view_angle=angle), exact=False, note=note)


def napari_camera(camera: Camera, corners: np.ndarray, canvas: tuple[int, int]) -> dict:
    """napari's camera settings (``center``, ``view_direction``, ``up_direction``, ``zoom``,
    ``perspective``; world ``(z, y, x)``) that show what ``camera`` shows of the box of
    ``corners`` on a ``canvas`` of ``(width, height)`` pixels, with an unmirrored axis
    orientation: the inverse of :func:`vomkit_camera`."""
    height = int(canvas[1])
    frame = view_frame(camera, np.asarray(corners, dtype=np.float64))
    settings = {
        "center": tuple(float(v) for v in frame.center[::-1]),
        "view_direction": tuple(float(v) for v in frame.forward[::-1]),
        "up_direction": tuple(float(v) for v in frame.up[::-1]),
    }
    if not frame.perspective:
        return {**settings, "zoom": height / (2.0 * frame.half_height), "perspective": 0.0}
    fov = 2.0 * math.degrees(math.atan(frame.half_height / frame.distance))
    return {**settings, "zoom": height / (2.0 * frame.half_height), "perspective": fov}


def canvas_size(viewer) -> tuple[int, int]:
    """The ``(width, height)`` in pixels of the view box napari's 3-D camera draws into (the
    size napari's zoom refers to): the canvas model's (``viewer.canvas``, napari 0.9 on),
    else the viewer's own record of its canvas."""
    canvas = getattr(viewer, "canvas", None)
    if canvas is not None and hasattr(canvas, "viewbox_size"):
        h, w = canvas.viewbox_size(viewer.layers)
    else:
        h, w = viewer._canvas_size
    return max(int(round(float(w))), 1), max(int(round(float(h))), 1)


def camera_model(viewer):
    """napari's camera model: ``viewer.scene.camera`` (napari 0.9 on), else
    ``viewer.camera``."""
    camera = getattr(getattr(viewer, "scene", None), "camera", None)
    return camera if camera is not None else viewer.camera


def napari_view(viewer) -> NapariView:
    """The :class:`NapariView` of a napari viewer's camera and canvas now."""
    cam = camera_model(viewer)
    orientation = getattr(cam, "orientation", None)
    return NapariView(
        center=tuple(float(v) for v in cam.center[-3:]),
        view_direction=tuple(float(v) for v in cam.view_direction),
        up_direction=tuple(float(v) for v in cam.up_direction),
        zoom=float(cam.zoom),
        perspective=float(cam.perspective),
        canvas=canvas_size(viewer),
        mirrored=False if orientation is None else is_mirrored(orientation),
    )
