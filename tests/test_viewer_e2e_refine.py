"""The full-quality frame of ``vomkit view`` when an interaction ends, end to end in headless
Chromium: letting go of the picture or of a slider's thumb asks for it at once, without the
refinement timer; a typed value renders it straight away.

The server runs with ``--refine-delay 600``: while a button is held still, no full-quality
frame may come for ten minutes, so a full-quality frame after the release can only be the
release's. Which request a frame answers is read from the server's own record
(``frame_timing``, shown hidden in ``.vk-timing``), the order of events from the page's
clock. The frames, PNG and JPEG already, are not deflated again on the websocket. One
server on 127.0.0.1 for the module, on the phantom at 256x256, stopped at the
end. Skips as ``test_viewer_e2e`` does when chromium, playwright or the viewer's stack is
missing.
"""

from __future__ import annotations

import json

import pytest
from _viewer_page import (
    START_TIMEOUT_S,
    frames,
    needs_browser,
    open_page,
    settle,
    type_value,
)

from vomkit.viewer.headless import serving

pytestmark = needs_browser

HOLD_MS = 1500
#: The page's clock for the picture's loads and the pointer's releases.
PAGE_CLOCKS = """
window.__loads = []; window.__ups = [];
document.addEventListener('load', (e) => {
  const t = e.target;
  if (t.tagName === 'IMG' && t.closest('.vk-area'))
    window.__loads.push([performance.now(), t.naturalWidth, t.naturalHeight]);
}, true);
addEventListener('pointerup', () => window.__ups.push(performance.now()), true);
window.__extensions = [];
const Native = window.WebSocket;
window.WebSocket = class extends Native {
  constructor(...args) {
    super(...args);
    this.addEventListener('open', () => window.__extensions.push(this.extensions));
  }
};
"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("viewer-refine")
    args = ["--refine-delay", "600"]
    try:
        with serving(folder, 256, timeout_s=START_TIMEOUT_S, args=args) as url:
            yield url
    except RuntimeError as e:
        pytest.fail(str(e))


@pytest.fixture(scope="module")
def page(browser, server):
    ctx, pg = open_page(browser, server, init_script=PAGE_CLOCKS)
    settle(pg, 0)
    yield pg
    ctx.close()


def timing(pg) -> dict:
    """The server's record of the last full-quality frame pushed."""
    return json.loads(pg.locator(".vk-timing").text_content() or "{}")


def hold_then_release(pg, press_at: tuple[float, float], moves: list[tuple[float, float]]):
    """Press, move through ``moves``, hold still for HOLD_MS (the button down), then let go.
    Returns (the record and the frame state while held, the page's time of the release)."""
    pg.mouse.move(*press_at)
    pg.mouse.down()
    for x, y in moves:
        pg.mouse.move(x, y)
        pg.wait_for_timeout(30)
    pg.wait_for_timeout(HOLD_MS)
    held = timing(pg), frames(pg)
    pg.mouse.up()
    up = pg.evaluate("window.__ups[window.__ups.length - 1]")
    return held, up


def test_releasing_the_picture_asks_for_the_full_frame_without_the_refine_delay(page):
    before, n = timing(page), frames(page)[0]
    box = page.locator(".vk-area").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    (held_timing, (held_n, held_settled)), up = hold_then_release(
        page, (cx, cy), [(cx + 6 * k, cy + 2 * (k % 3)) for k in range(1, 11)]
    )
    assert held_n > n and not held_settled  # reduced frames while dragging ...
    assert held_timing == before  # ... and no full-quality frame while held still
    settle(page, held_n)
    after = timing(page)
    assert after["cause"] == "end" and after["seq"] > before["seq"]
    loads = page.evaluate("window.__loads")
    assert [w for t, w, h in loads if t > up] == [256]  # one picture after the release: full
    assert "(reduced)" not in page.locator(".vk-stats").inner_text()


def test_letting_go_of_a_slider_asks_for_the_full_frame_without_the_refine_delay(page):
    thumb = page.locator(".vk-shift .v-slider-thumb")
    thumb.scroll_into_view_if_needed()
    box = thumb.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    before, n = timing(page), frames(page)[0]
    moves = [(x + 4 * k, y) for k in range(1, 9)]  # the shift re-casts: reduced frames
    (held_timing, (held_n, held_settled)), up = hold_then_release(page, (x, y), moves)
    assert held_n > n and not held_settled and held_timing == before
    settle(page, held_n)
    after = timing(page)
    assert after["cause"] == "end" and after["raycast_ms"] > 0  # the full frame re-cast
    loads = page.evaluate("window.__loads")
    assert [w for t, w, h in loads if t > up] == [256]


def test_a_typed_value_renders_the_full_frame_at_once(page):
    before, n = timing(page), frames(page)[0]
    type_value(page, "vk-shift", "35")
    settle(page, n)
    after = timing(page)
    assert after["cause"] == "change" and after["seq"] > before["seq"]
    assert frames(page)[0] == n + 1  # that frame only: no reduced one before it
    errors = [e for e in page.console_errors if "/paraview/" not in e]
    assert errors == []


def test_the_websocket_does_not_deflate_the_frames_again(page):
    assert page.evaluate("window.__extensions") == [""]  # no permessage-deflate
