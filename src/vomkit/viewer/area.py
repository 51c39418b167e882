"""The picture in the page: frames to bytes, and the glue to trame-rca's remote area.

trame-rca pitfalls with a CPU renderer, and what this module does about each:

- its scheduler calls the window's render *on the server's event loop*: here the RCA window
  (:class:`Area`) only hands over the last finished frame;
  :class:`~vomkit.viewer.worker.RenderWorker` renders on its own thread and the app pushes
  the encoded frame on the loop; the latest request wins, nothing queues up;
- it forwards page-wide key events to the view and renders after every event: the adapter is
  told not to render on interaction, and renders are requested explicitly when the camera
  or a parameter changes;
- its default event throttle (25 ms) and target fps (30) cap the frame rate: the scheduler is
  replaced by :class:`Bridge` (no fps cap) and the client's throttle is set to 10 ms;
- it reports the area's size in CSS pixels with the screen's ``devicePixelRatio``, unchecked:
  :class:`Adapter` checks both (:func:`check_area_size`) and hands them to the app, which
  renders a frame that fills the area (``state.fit_size``).

Frames: a reduced (interactive) frame is a JPEG; a full-quality frame is a PNG
(:func:`~vomkit.viewer.png.png_bytes`, about 3 ms at 512x512), so the picture on screen is
exactly the one ``vomkit render`` writes for the same scene.
"""

from __future__ import annotations

import io
import math
import time
from typing import Any

import numpy as np

from ..errors import ParameterError
from .png import png_bytes

JPEG_QUALITY = 75  # reduced frames
#: The area's size the page may report: CSS pixels per side, and the pixel ratio.
MAX_CSS_EDGE = 20000
PIXEL_RATIO_RANGE = (0.25, 8.0)


def encode_frame(image: np.ndarray, reduced: bool) -> tuple[bytes, dict]:
    """(h, w, 3) uint8 -> the bytes pushed to the page and the meta trame-rca's image
    display expects: JPEG for a ``reduced`` frame, PNG (lossless) for a full-quality one."""
    if reduced:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(image).save(buf, format="JPEG", quality=JPEG_QUALITY)
        data = buf.getvalue()
    else:
        data = png_bytes(image)
    h, w = image.shape[:2]
    meta = {
        "type": "image/jpeg" if reduced else "image/png",
        "codec": "",
        "w": w,
        "h": h,
        "st": int(time.time() * 1000),
        "key": "key",
        "quality": JPEG_QUALITY if reduced else 100,
    }
    return data, meta


def check_area_size(size: Any) -> tuple[float, float, float]:
    """The area's size the page reported, ``{"w", "h", "p"}`` (CSS pixels and the screen's
    ``devicePixelRatio``), as ``(w, h, p)``; ParameterError (one line) when it is not an
    object of finite numbers in range."""
    if not isinstance(size, dict):
        raise ParameterError("area size must be an object")
    out = []
    for key, lo, hi, default in (
        ("w", 1.0, MAX_CSS_EDGE, None),
        ("h", 1.0, MAX_CSS_EDGE, None),
        ("p", *PIXEL_RATIO_RANGE, 1.0),
    ):
        v = size.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ParameterError(f"area size: {key} must be a number")
        try:
            ok = math.isfinite(v) and lo <= v <= hi
        except OverflowError:
            ok = False
        if not ok:
            raise ParameterError(f"area size: {key} out of range")
        out.append(float(v))
    return out[0], out[1], out[2]


class Area:
    """The window trame-rca's adapter talks to (``RemoteControlledAreaProtocol``)."""

    def __init__(self, app):
        self._app = app

    @property
    def img_cols_rows(self):
        img = self._app.last_image
        if img is None:
            img = np.zeros((1, 1, 3), np.uint8)
        return img, img.shape[1], img.shape[0]

    def process_resize_event(self, width: int, height: int) -> None:
        pass  # the checked size reaches the app through Adapter.update_size

    def process_interaction_event(self, event: dict) -> None:
        self._app.on_interaction(event)


class Bridge:
    """Stands in for trame-rca's image scheduler: no render on the loop, no fps cap.

    ``schedule_render`` (called by the adapter after a resize, i.e. when a client connects
    or the area changes size) re-sends the last frame, or asks for one.
    """

    def __init__(self, area: Area, app):
        self.rca = area
        self._app = app
        self.push = None
        self.target_fps = 0.0

    def set_push_callback(self, callback) -> None:
        self.push = callback

    def schedule_render(self) -> None:
        self._app.on_client_size()

    def update_quality(self, interactive=None, still=None) -> None:
        pass

    def reset(self) -> None:
        pass

    async def close(self) -> None:
        pass


def make_adapter(app, name: str):
    """trame-rca's view adapter for ``app``'s area ``name``, whose size reports are checked
    and handed to ``app.on_area_size(w, h, p)`` before a frame is asked for."""
    from trame_rca.view_adapter import RcaViewAdapter

    class Adapter(RcaViewAdapter):
        def update_size(self, _origin, size):
            try:
                w, h, p = check_area_size(size)
            except ParameterError:
                return  # a malformed report changes nothing
            self._current_size = (w, h, p)
            app.on_area_size(w, h, p)
            self._scheduler.schedule_render()

    area = Area(app)
    return Adapter(area, name, scheduler=Bridge(area, app), do_schedule_render_on_interaction=False)
