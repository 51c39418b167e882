"""``vomkit view`` as users of 3D Slicer and VolView know it, end to end in headless Chromium:
render's options on the command line, typed slider values, a picture that fits the window
(and the screen's pixel ratio), level of detail while dragging with a still frame equal to
``vomkit render``'s, the orientation letters of the six axis views, an edited opacity curve,
a snapshot and the crop box, each checked against ``vomkit render``.

One server on 127.0.0.1 for the module, on the phantom, frames fitted to a small window so
that numba and the browser share two cores; stopped at the end of the module. Skips as
``test_viewer_e2e`` does when chromium, playwright or the viewer's stack is missing.
"""

from __future__ import annotations

import base64
import io
import json
import time
from pathlib import Path

import numpy as np
import pytest
from _viewer_page import (
    HARMLESS_CONSOLE,
    START_TIMEOUT_S,
    STEP_TIMEOUT_S,
    needs_browser,
    open_page,
    type_value,
)

from vomkit.viewer.headless import serving

pytestmark = needs_browser

#: A crop box (world mm) that cuts the phantom's right side off (its extent is +-111.3 mm).
CROP = "-111,60,-111,111,-111,111"
#: Render's options given to view: they must reach the first frame.
VIEW_ARGS = ["--azimuth", "30", "--elevation", "10", "--halo-size", "7", "--shift", "40",
             "--vicinity-factor", "5", "--background", "0.9,0.95,1",
             "--crop", CROP]  # fmt: skip
WINDOW = {"width": 900, "height": 620}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("viewer-features")
    try:
        with serving(folder, None, timeout_s=START_TIMEOUT_S, args=VIEW_ARGS) as url:
            yield {"url": url, "folder": folder}
    except RuntimeError as e:
        pytest.fail(str(e))


def _page(browser, url, **context):
    return open_page(browser, url, viewport=WINDOW, **context)


@pytest.fixture(scope="module")
def page(browser, server):
    ctx, pg = _page(browser, server["url"])
    settle(pg, 0, ratio=1.0)
    yield pg
    ctx.close()


def frames(pg) -> tuple[int, bool]:
    n, state = (pg.locator(".vk-frames").text_content() or "0 busy").split()
    return int(n), state == "settled"


def frame_size(pg) -> tuple[int, int]:
    """The size of the last frame, from the readout ``... · WxH``."""
    import re

    found = re.search(r"(\d+)x(\d+)", pg.locator(".vk-stats").text_content() or "")
    return (int(found.group(1)), int(found.group(2))) if found else (0, 0)


def expected_size(pg, ratio: float = 1.0) -> tuple[int, int]:
    box = pg.locator(".vk-area").bounding_box()
    return round(box["width"] * ratio), round(box["height"] * ratio)


def settle(pg, before: int, ratio: float | None = None) -> int:
    """Wait for a full-quality frame newer than ``before`` with nothing left to render (and
    that fills the area at ``ratio`` device pixels per CSS pixel, when given); returns the
    frame count."""
    deadline = time.monotonic() + STEP_TIMEOUT_S * 2
    while time.monotonic() < deadline:
        n, done = frames(pg)
        fits = ratio is None or frame_size(pg) == expected_size(pg, ratio)
        if n > before and done and fits:
            pg.wait_for_timeout(250)
            return n
        pg.wait_for_timeout(50)
    pytest.fail(f"no settled frame: {frames(pg)}, {pg.locator('.vk-stats').inner_text()}")


def shown_frame(pg) -> np.ndarray:
    """The frame the page shows, decoded from the image's own bytes (not a screenshot)."""
    from PIL import Image

    data = pg.evaluate(
        """async () => {
            const img = document.querySelector('.vk-area img');
            const bytes = new Uint8Array(await (await fetch(img.src)).arrayBuffer());
            let text = '';
            for (let i = 0; i < bytes.length; i += 8192)
                text += String.fromCharCode(...bytes.subarray(i, i + 8192));
            return btoa(text);
        }"""
    )
    image = Image.open(io.BytesIO(base64.b64decode(data)))
    assert image.format == "PNG"  # full-quality frames are lossless
    return np.asarray(image.convert("RGB"))


def cli_render(args: list[str], out: Path) -> np.ndarray:
    from PIL import Image

    from vomkit.cli import main

    assert main(["render", *args, "-o", str(out), "-q"]) == 0
    return np.asarray(Image.open(out).convert("RGB"))


def save_scene(pg, server) -> dict:
    pg.locator(".vk-save-scene").click()
    pg.wait_for_function(
        "document.querySelector('.vk-message').innerText.includes('vomkit-view.json')"
    )
    return json.loads((server["folder"] / "vomkit-view.json").read_text())


def test_renders_options_reach_the_first_frame_and_it_fills_the_area(page, server, tmp_path):
    assert "azimuth 30.0°, elevation 10.0°" in page.locator(".vk-camera").inner_text()
    w, h = frame_size(page)
    assert (w, h) == expected_size(page) and w > h  # the window's aspect, not a square
    assert page.locator(".vk-halo-size-value input").input_value() == "7"
    shown = shown_frame(page)
    start = str(server["folder"] / "start.json")  # the command line of the view, as render
    cli = cli_render(["--scene", start, *VIEW_ARGS, "--size", f"{w}x{h}"], tmp_path / "a.png")
    assert shown.shape == cli.shape and np.array_equal(shown, cli)
    errors = [e for e in page.console_errors if not any(s in e for s in HARMLESS_CONSOLE)]
    assert errors == []


def test_typed_slider_value_changes_the_picture_and_out_of_range_is_refused(page):
    before, n = shown_frame(page), frames(page)[0]
    field = type_value(page, "vk-halo-size", "15")
    n = settle(page, n)
    assert np.abs(shown_frame(page).astype(int) - before).mean() > 0.3
    assert "ray casting kept" in page.locator(".vk-stats").inner_text()
    field.fill("999")
    field.press("Enter")
    page.wait_for_selector(".vk-halo-size-value.vk-number-refused")
    assert "999 is not in [1, 64]" in page.locator(".vk-halo-size-value").inner_text()
    page.wait_for_timeout(300)
    assert field.input_value() == "15" and frames(page)[0] == n  # nothing sent
    assert page.evaluate("document.querySelector('.vk-shift-value .vk-number-unit').innerText")
    field.fill("12.5")
    field.press("Enter")
    assert "not a whole number" in page.locator(".vk-halo-size-value").inner_text()


def test_window_resize_and_pixel_ratio_change_the_frame_size(page, browser, server):
    n = frames(page)[0]
    before = frame_size(page)
    page.set_viewport_size({"width": 820, "height": 560})
    n = settle(page, n, ratio=1.0)
    assert frame_size(page) == expected_size(page) != before
    page.set_viewport_size(WINDOW)
    settle(page, n, ratio=1.0)
    # A HiDPI screen: frames in device pixels, the ratio capped by the page's setting.
    ctx, hi = _page(browser, server["url"], device_scale_factor=3)
    try:
        settle(hi, 0, ratio=2.0)  # the default cap is 2
        n = frames(hi)[0]
        hi.locator(".vk-pixel-ratio-cap").click()
        hi.get_by_role("option", name="1.5", exact=True).click()
        settle(hi, n, ratio=1.5)
        hi.locator(".vk-pixel-ratio-cap").click()
        hi.get_by_role("option", name="2", exact=True).click()
    finally:
        ctx.close()
    n = frames(page)[0]
    page.reload()  # the other page left the shared state at its own area: take it back
    page.wait_for_selector(".vk-area img", state="attached")
    settle(page, 0, ratio=1.0)


def test_drag_frames_are_reduced_and_the_still_frame_is_the_clis(page, server, tmp_path):
    page.evaluate(
        "window.__sizes = []; document.querySelectorAll('.vk-area img').forEach(i => "
        "i.addEventListener('load', () => window.__sizes.push([i.naturalWidth, i.naturalHeight])))"
    )
    full = frame_size(page)
    box = page.locator(".vk-area").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    n = frames(page)[0]
    page.mouse.move(cx, cy)
    page.mouse.down()
    for k in range(12):
        page.mouse.move(cx + 8 * (k + 1), cy + 2 * (k % 3))
        page.wait_for_timeout(60)
    page.mouse.up()
    settle(page, n, ratio=1.0)
    sizes = page.evaluate("window.__sizes")
    assert any(w < full[0] and h < full[1] for w, h in sizes), sizes  # reduced while dragging
    assert list(sizes[-1]) == list(full)  # then the full frame
    scene = save_scene(page, server)
    assert scene["camera"]["azimuth"] != 30.0 and scene["size"] == list(full)
    cli = cli_render(["--scene", str(server["folder"] / "vomkit-view.json")], tmp_path / "b.png")
    assert np.array_equal(shown_frame(page), cli)


AXIS_LETTERS = {  # left, right, top, bottom of the picture, as test_viewer_features states
    "anterior": "R L S I",
    "posterior": "L R S I",
    "left": "A P S I",
    "right": "P A S I",
    "superior": "L R A P",
    "inferior": "R L A P",
}


def test_orientation_letters_of_the_six_axis_views(page):
    for side, letters in AXIS_LETTERS.items():
        n = frames(page)[0]
        page.locator(f".vk-view-{side}").click()
        settle(page, n)
        shown = [page.locator(f".vk-orient-{e}").inner_text() for e in ("left", "right", "top",
                 "bottom")]  # fmt: skip
        assert " ".join(shown) == letters, side


def test_an_edited_opacity_curve_renders_the_same_from_the_saved_scene(page, server, tmp_path):
    point = page.locator(".vk-curve-point-2")
    point.scroll_into_view_if_needed()
    before, n = shown_frame(page), frames(page)[0]
    box = point.bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(5):
        page.mouse.move(x - 6 * (k + 1), y + 4 * (k + 1))
        page.wait_for_timeout(40)
    page.mouse.up()
    settle(page, n)
    page.wait_for_selector(".vk-curve-edited", state="visible")
    assert np.abs(shown_frame(page).astype(int) - before).mean() > 0.3
    scene = save_scene(page, server)
    tf = scene["transfer_function"]
    assert isinstance(tf, dict) and tf["name"].endswith("(edited)")
    cli = cli_render(["--scene", str(server["folder"] / "vomkit-view.json")], tmp_path / "c.png")
    assert np.array_equal(shown_frame(page), cli)


def test_snapshot_at_a_chosen_size_leaves_the_view_alone(page, server):
    from PIL import Image

    import vomkit
    from vomkit import data
    from vomkit.scene import load_scene
    from vomkit.viewer.display import to_uint8
    from vomkit.viewer.exports import snapshot_scene

    save_scene(page, server)
    n, size, shown = frames(page)[0], frame_size(page), shown_frame(page)
    type_value(page, "vk-snapshot-edge", "320")
    page.locator(".vk-save-snapshot").click()
    page.wait_for_function(
        "document.querySelector('.vk-message').innerText.includes('vomkit-snapshot.png')"
    )
    snap = np.asarray(Image.open(server["folder"] / "vomkit-snapshot.png").convert("RGB"))
    assert max(snap.shape[:2]) == 320 and snap.shape[1] / snap.shape[0] == pytest.approx(
        size[0] / size[1], rel=0.02
    )
    assert frames(page)[0] == n and frame_size(page) == size  # the view did not change
    assert np.array_equal(shown_frame(page), shown)
    scene = load_scene(Path(server["folder"] / "vomkit-view.json"))
    expected = vomkit.render(data.load("phantom"), snapshot_scene(scene, 320)).image
    assert np.array_equal(snap, to_uint8(expected))


def test_a_crop_slider_changes_the_picture_and_the_saved_scene_renders_the_same(
    page, server, tmp_path
):
    # view --crop reached the first frame (compared with render in the first test): the
    # sliders show it
    assert page.locator(".vk-crop-x-high-value input").input_value() == "60.0"
    assert page.locator(".vk-crop-x-low-value input").input_value() == "-111.0"
    page.evaluate(
        "window.__sizes = []; document.querySelectorAll('.vk-area img').forEach(i => "
        "i.addEventListener('load', () => window.__sizes.push([i.naturalWidth, i.naturalHeight])))"
    )
    full = frame_size(page)
    track = page.locator(".vk-crop-z .v-slider-track")
    track.scroll_into_view_if_needed()
    thumb = page.locator(".vk-crop-z .v-slider-thumb").first.bounding_box()
    width = track.bounding_box()["width"]
    before, n = shown_frame(page), frames(page)[0]
    x, y = thumb["x"] + thumb["width"] / 2, thumb["y"] + thumb["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    for k in range(8):  # the low end of z (inferior) moves up: the bottom is cut away
        page.mouse.move(x + width * 0.05 * (k + 1), y)
        page.wait_for_timeout(60)
    page.mouse.up()
    settle(page, n)
    sizes = page.evaluate("window.__sizes")
    assert any(w < full[0] and h < full[1] for w, h in sizes), sizes  # reduced while dragging
    assert np.abs(shown_frame(page).astype(int) - before).mean() > 0.3
    scene = save_scene(page, server)
    crop = scene["crop"]
    low_z = float(page.locator(".vk-crop-z-low-value input").input_value())
    assert crop[:5] == [-111.0, 60.0, -111.0, 111.0, crop[4]] and crop[5] == 111.0
    assert crop[4] == pytest.approx(low_z, abs=0.05) and crop[4] > -60.0
    cli = cli_render(["--scene", str(server["folder"] / "vomkit-view.json")], tmp_path / "d.png")
    assert np.array_equal(shown_frame(page), cli)
    # a typed low end above the high end is refused in the page
    n = frames(page)[0]
    field = page.locator(".vk-crop-x-low-value input")
    field.fill("70")
    field.press("Enter")
    page.wait_for_selector(".vk-crop-x-low-value.vk-number-refused")
    assert "70 is not in [-111.5, 60]" in page.locator(".vk-crop-x-low-value").inner_text()
    page.wait_for_timeout(300)
    assert frames(page)[0] == n and field.input_value() == "-111.0"
    # reset crop: each slider at its two ends, nothing cropped
    page.locator(".vk-reset-crop").click()
    settle(page, n)
    assert page.locator(".vk-crop-x-high-value input").input_value() == "111.5"
    saved = server["folder"] / "vomkit-view.json"
    saved.unlink()  # the message of the last save is still shown: wait for the file
    page.locator(".vk-save-scene").click()
    deadline = time.monotonic() + STEP_TIMEOUT_S
    while not saved.exists() and time.monotonic() < deadline:
        page.wait_for_timeout(50)
    assert json.loads(saved.read_text())["crop"] is None
