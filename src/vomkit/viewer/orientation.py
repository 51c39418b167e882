"""Orientation marker: the patient directions at the picture's edges, and the six axis views.

World coordinates are the volume affine's RAS+ millimetres (:mod:`vomkit.volume`: +x the
patient's Right, +y Anterior, +z Superior; a DICOM scan's LPS is converted on load), and
the camera orbits in world space (:mod:`vomkit.camera`). So the direction that points to an
edge of the picture is one of the camera frame's axes in world coordinates (``right``,
``-right``, ``up``, ``-up``), and its letters follow from their signs, as 3D Slicer and
DICOM viewers label them: the letter of each axis the direction leans along by more than
22.5 degrees' worth (a component of at least sin 22.5 degrees), the strongest first; a
direction within 22.5 degrees of an axis has one letter. Correct for any camera (azimuth,
elevation, roll, projection) and any affine (oblique, flipped). No GUI import.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..camera import Camera, view_frame

#: Letters of world -axis / +axis, for x, y, z (RAS+).
AXIS_LETTERS = (("L", "R"), ("P", "A"), ("I", "S"))
#: A component of a unit direction at least this large names its axis.
LEAN = math.sin(math.radians(22.5))

#: The six axis views: name -> (azimuth, elevation) of the camera looking *from* that side
#: (anterior: the base view, facing the patient), with 3D Slicer's up vectors (its 3D view's
#: axis buttons): superior up from the four sides, anterior up from above and from below.
#: So the superior view shows the patient's right on the picture's right (L R A P at the
#: left, right, top and bottom edges) and the inferior view on its left (R L A P).
AXIS_VIEWS = {
    "anterior": (0.0, 0.0),
    "posterior": (180.0, 0.0),
    "left": (90.0, 0.0),
    "right": (-90.0, 0.0),
    "superior": (180.0, 90.0),
    "inferior": (0.0, -90.0),
}


def direction_letters(direction) -> str:
    """The patient-direction letters of a world direction (RAS+), strongest axis first:
    ``(1, 0, 0)`` -> ``"R"``, ``(-1, 1, 0)`` -> ``"LA"``."""
    v = np.asarray(direction, dtype=np.float64)
    n = float(np.linalg.norm(v))
    if not n > 0:
        return ""
    v = v / n
    order = np.argsort(-np.abs(v), kind="stable")
    return "".join(AXIS_LETTERS[i][int(v[i] > 0)] for i in order if abs(v[i]) >= LEAN - 1e-9)


def edge_letters(camera: Camera, corners: np.ndarray) -> dict[str, str]:
    """The letters at the picture's ``left``, ``right``, ``top`` and ``bottom`` edges for
    ``camera`` around the box with world ``corners`` (8, 3): the directions the picture's
    -x, +x, +y, -y point to in the patient."""
    frame = view_frame(camera, corners)
    return {
        "left": direction_letters(-frame.right),
        "right": direction_letters(frame.right),
        "top": direction_letters(frame.up),
        "bottom": direction_letters(-frame.up),
    }


def axis_view(camera: Camera, name: str) -> Camera:
    """``camera`` looking from the side ``name`` of :data:`AXIS_VIEWS` (roll 0; zoom, pan and
    projection kept)."""
    azimuth, elevation = AXIS_VIEWS[name]
    return replace(camera, azimuth=azimuth, elevation=elevation, roll=0.0)
