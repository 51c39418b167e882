"""Named and numbered cameras for ``--views``: ``front,left,top`` and/or ``0,90,180``.

A view changes the camera's azimuth and elevation only; zoom, pan, roll and projection stay
the scene's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError
from ..scene import Scene

# (azimuth, elevation) in degrees, in camera.py's convention: front is the anterior view,
# azimuth 90 shows the patient's left side.
NAMED_VIEWS = {
    "front": (0.0, 0.0),
    "left": (90.0, 0.0),
    "back": (180.0, 0.0),
    "right": (-90.0, 0.0),
    "top": (0.0, 90.0),
    "bottom": (0.0, -90.0),
}


@dataclass(frozen=True, kw_only=True)
class View:
    """One camera of a batch: ``name`` (in file names), azimuth and elevation in degrees.

    ``azimuth``/``elevation`` None keep the scene's value.
    """

    name: str
    azimuth: float | None = None
    elevation: float | None = None

    def __post_init__(self) -> None:
        if self.elevation is not None and not -90.0 <= self.elevation <= 90.0:
            raise ParameterError(f"view {self.name}: elevation must be in [-90, 90]")

    def apply(self, scene: Scene) -> Scene:
        cam = {}
        if self.azimuth is not None:
            cam["azimuth"] = self.azimuth
        if self.elevation is not None:
            cam["elevation"] = self.elevation
        if not cam:
            return scene
        from dataclasses import replace

        return scene.replace(camera=replace(scene.camera, **cam))


SCENE_VIEW = View(name="view")


def _number(text: str) -> float | None:
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _label(v: float) -> str:
    return f"{v:g}".replace("-", "m").replace(".", "p")


def parse_views(text: str | None) -> tuple[View, ...]:
    """``front,left,30,120:20`` -> views; a number is an azimuth, ``AZ:EL`` both."""
    if not text:
        return (SCENE_VIEW,)
    views = []
    for item in (t.strip().lower() for t in text.split(",")):
        if not item:
            continue
        if item in NAMED_VIEWS:
            az, el = NAMED_VIEWS[item]
            views.append(View(name=item, azimuth=az, elevation=el))
            continue
        az_text, sep, el_text = item.partition(":")
        az = _number(az_text)
        el = _number(el_text) if sep else None
        if az is None or (sep and el is None):
            names = ", ".join(NAMED_VIEWS)
            raise ParameterError(
                f"--views: {item!r} is not a view ({names}, an azimuth or AZIMUTH:ELEVATION)"
            )
        name = f"az{_label(az)}" + (f"-el{_label(el)}" if el is not None else "")
        views.append(View(name=name, azimuth=az, elevation=el))
    if not views:
        raise ParameterError("--views: no view given")
    if len({v.name for v in views}) != len(views):
        raise ParameterError("--views: a view is given twice")
    return tuple(views)
