"""The viewer's browser tests' page helpers: what they need installed, and driving a page."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from _helpers import record_console_errors, screenshot_rgb

from vomkit.viewer import VIEWER_PACKAGES
from vomkit.viewer.headless import CHROMIUM

START_TIMEOUT_S = 60.0
STEP_TIMEOUT_S = 20.0


def _missing() -> str | None:
    from importlib.util import find_spec

    for mod, pip in {**VIEWER_PACKAGES, "playwright": "playwright"}.items():
        if find_spec(mod) is None:
            return f"{pip} is not installed (pip install -e '.[test]')"
    if not Path(CHROMIUM).is_file():
        return f"chromium not found at {CHROMIUM} (apt-get install chromium)"
    return None


#: The browser tests' mark: skipped with the reason where chromium or playwright is missing.
needs_browser = [
    pytest.mark.browser,
    pytest.mark.skipif(_missing() is not None, reason=str(_missing())),
]

#: Console errors that do not mean anything is wrong: trame's client first asks a launcher
#: endpoint (POST /paraview/) for its session, gets 405 from a plain server, and connects
#: straight to the websocket instead.
HARMLESS_CONSOLE = ("/paraview/",)


def open_page(browser, url, *, viewport=None, init_script=None, requests=False, **context):
    """A page of its own context at ``url``, its console errors recorded (``requests``: every
    request's URL too, in ``pg.requests``), once the picture is there; (context, page)."""
    ctx = browser.new_context(viewport=viewport or {"width": 1280, "height": 1000}, **context)
    pg = ctx.new_page()
    pg.set_default_timeout(STEP_TIMEOUT_S * 1000)
    if requests:
        pg.requests = []
        pg.on("request", lambda r: pg.requests.append(r.url))
    record_console_errors(pg)
    if init_script is not None:
        pg.add_init_script(init_script)
    pg.goto(url)
    pg.wait_for_selector(".vk-area img", state="attached")
    return ctx, pg


def type_value(pg, field: str, text: str):
    """Type ``text`` into the page's number field ``field`` (a class: ``vk-shift``) and press
    Enter; the field's input."""
    box = pg.locator(f".{field}-value input")
    box.scroll_into_view_if_needed()
    box.fill(text)
    box.press("Enter")
    return box


def frames(pg) -> tuple[int, bool]:
    text = pg.locator(".vk-frames").text_content() or "0 busy"
    n, state = text.split()
    return int(n), state == "settled"


def settle(pg, before: int) -> int:
    """Wait until a full-resolution frame newer than ``before`` is shown and nothing is left
    to render; returns the frame count."""
    deadline = time.monotonic() + STEP_TIMEOUT_S
    while time.monotonic() < deadline:
        n, done = frames(pg)
        if n > before and done:
            pg.wait_for_timeout(250)  # the last frame's decode and paint
            return n
        pg.wait_for_timeout(50)
    pytest.fail(f"no settled frame after {STEP_TIMEOUT_S} s (frames, settled = {frames(pg)})")


def picture(pg) -> np.ndarray:
    return screenshot_rgb(pg.locator(".vk-area"))
