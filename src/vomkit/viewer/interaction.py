"""Mouse events -> camera: drag to orbit, shift-drag or right-drag to pan, wheel to zoom.

Events are the dicts trame-rca forwards from vtk.js's remote interactor style:
``type`` (``LeftButtonPress``, ``MouseMove``, ``LeftButtonRelease``, ``MouseWheel``, ...),
``x``, ``y`` in pixels with y pointing up, the area's ``w``, ``h``, ``shiftKey``, ``spinY``.
Key events (``keyDown``, ...; trame-rca forwards the page's key-ups too) never move the
camera. Pure functions and one small state machine, no GUI import.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..camera import Camera, view_frame
from ..errors import ParameterError

#: Degrees of azimuth (elevation) per viewport width (height) of drag.
ORBIT_DEGREES = 180.0
#: Zoom factor per wheel notch (spinY = 1).
ZOOM_STEP = 1.15
ZOOM_RANGE = (0.1, 50.0)

_PRESS = {"LeftButtonPress": "left", "MiddleButtonPress": "middle", "RightButtonPress": "right"}
_RELEASE = {"LeftButtonRelease", "MiddleButtonRelease", "RightButtonRelease"}


def orbit(camera: Camera, dx: float, dy: float, width: float, height: float) -> Camera:
    """Turn the camera by a drag of (dx, dy) pixels (y up) over a ``width`` x ``height`` area.

    The volume turns with the mouse, as in VTK's trackball camera: dragging right lowers the
    azimuth, dragging up lowers the elevation (the camera goes under the volume, whose front
    follows the mouse up). Elevation stops at +-90 degrees.
    """
    az = camera.azimuth - ORBIT_DEGREES * dx / max(width, 1.0)
    el = camera.elevation - ORBIT_DEGREES * dy / max(height, 1.0)
    az = (az + 180.0) % 360.0 - 180.0
    return replace(camera, azimuth=az, elevation=float(np.clip(el, -90.0, 90.0)))


def pan(camera: Camera, dx: float, dy: float, mm_per_pixel: float) -> Camera:
    """Move the view by a drag of (dx, dy) pixels (y up): the volume follows the mouse."""
    px, py = camera.pan
    return replace(camera, pan=(px - dx * mm_per_pixel, py - dy * mm_per_pixel))


def zoom(camera: Camera, spin: float) -> Camera:
    """Wheel: ``spin > 0`` (wheel towards the user) zooms out, ``< 0`` zooms in."""
    z = camera.zoom / ZOOM_STEP ** float(spin)
    return replace(camera, zoom=float(np.clip(z, *ZOOM_RANGE)))


def mm_per_pixel(camera: Camera, corners: np.ndarray, height: float) -> float:
    """Millimetres at the focal plane per pixel of a ``height``-pixel-high view."""
    frame = view_frame(camera, corners)
    return 2.0 * frame.half_height / max(height, 1.0)


#: Event fields that must be numbers when present, and their largest magnitude.
_NUMERIC_FIELDS = {"x": 1e5, "y": 1e5, "w": 1e5, "h": 1e5, "spinY": 100.0}


def check_event(event: Any) -> dict:
    """An interaction event from the page, if it is an object whose position, size and
    wheel fields are finite numbers; ParameterError (one line) otherwise."""
    if not isinstance(event, dict):
        raise ParameterError("interaction event must be an object")
    for key, limit in _NUMERIC_FIELDS.items():
        v = event.get(key, 0.0)
        if v is None and key in ("w", "h", "spinY"):
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"interaction event: {key} must be a number")
        try:
            ok = math.isfinite(v) and abs(v) <= limit
        except OverflowError:
            ok = False
        if not ok:
            raise ParameterError(f"interaction event: {key} out of range")
    if not isinstance(event.get("type", ""), str):
        raise ParameterError("interaction event: type must be text")
    return event


@dataclass
class CameraController:
    """Turns a stream of events into camera changes.

    :meth:`handle` returns the new camera and the phase: ``"move"`` while dragging or
    wheeling (render at reduced resolution), ``"end"`` when the button is released (refine),
    or ``None`` when the event changes nothing (no render is requested).
    """

    corners: np.ndarray
    button: str | None = None
    panning: bool = False
    last: tuple[float, float] = (0.0, 0.0)

    def handle(self, event: dict, camera: Camera) -> tuple[Camera, str | None]:
        kind = str(event.get("type", ""))
        x, y = float(event.get("x", 0.0)), float(event.get("y", 0.0))
        if kind in _PRESS:
            self.button = _PRESS[kind]
            self.panning = self.button in ("right", "middle") or bool(event.get("shiftKey"))
            self.last = (x, y)
            return camera, None
        if kind == "MouseMove" and self.button is not None:
            dx, dy = x - self.last[0], y - self.last[1]
            self.last = (x, y)
            if dx == 0 and dy == 0:
                return camera, None
            w, h = float(event.get("w", 1.0) or 1.0), float(event.get("h", 1.0) or 1.0)
            if self.panning:
                return pan(camera, dx, dy, mm_per_pixel(camera, self.corners, h)), "move"
            return orbit(camera, dx, dy, w, h), "move"
        if kind in _RELEASE and self.button is not None:
            self.button = None
            return camera, "end"
        if kind == "MouseWheel":
            spin = float(event.get("spinY", 0.0) or 0.0)
            if spin:
                return zoom(camera, spin), "move"
            return camera, None
        if kind == "EndMouseWheel":
            return camera, "end"
        return camera, None
