"""``vomkit view`` end to end: a real server in a subprocess, driven by headless Chromium.

Needs Debian's ``chromium`` (``apt-get install chromium``; ``.ci/run`` installs it) and the
``playwright`` Python package (the test extra); never ``playwright install``. Skips cleanly
when either, or the viewer's trame stack, is missing. The viewport is 256x256 so that
numba and the browser can share two cores.
"""

from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np
import pytest
from _viewer_page import (
    HARMLESS_CONSOLE,
    START_TIMEOUT_S,
    frames,
    needs_browser,
    open_page,
    picture,
    settle,
)

from vomkit.viewer.headless import serving
from vomkit.viewer.state import OPERATOR_TITLES

pytestmark = needs_browser


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """``vomkit view`` on the phantom at 256x256, in a subprocess, cwd a temporary folder."""
    folder = tmp_path_factory.mktemp("viewer")
    try:
        with serving(folder, 256, timeout_s=START_TIMEOUT_S) as url:
            yield {"url": url, "folder": folder, "port": urlsplit(url).port}
    except RuntimeError as e:
        pytest.fail(str(e))


@pytest.fixture(scope="module")
def page(browser, server):
    """One page for the module, with every request and console message recorded."""
    ctx, pg = open_page(browser, server["url"], requests=True)
    settle(pg, 0)
    yield pg
    ctx.close()


def test_page_loads_with_no_request_leaving_localhost(page, server):
    hosts = {urlsplit(u).netloc for u in page.requests if urlsplit(u).scheme in ("http", "https")}
    sockets = {urlsplit(u).netloc for u in page.requests if urlsplit(u).scheme in ("ws", "wss")}
    assert hosts | sockets == {f"127.0.0.1:{server['port']}"}, page.requests
    other = [u for u in page.requests if urlsplit(u).scheme not in ("http", "https", "ws", "wss")]
    assert all(u.startswith(("blob:", "data:")) for u in other), other
    errors = [e for e in page.console_errors if not any(h in e for h in HARMLESS_CONSOLE)]
    assert errors == []
    assert "ray casting" in page.locator(".vk-stats").inner_text()
    assert page.locator(".vk-backend").inner_text().startswith("cpu (numba")  # which backend
    img = picture(page)
    assert img.shape[:2] == (256, 256) and img.std() > 10  # a real picture, not a blank


def test_halo_size_slider_changes_the_picture_without_recasting(page):
    before_img, n = picture(page), frames(page)[0]
    track = page.locator(".vk-halo-size .v-slider-track")
    track.scroll_into_view_if_needed()
    box = track.bounding_box()
    page.mouse.click(box["x"] + 0.6 * box["width"], box["y"] + box["height"] / 2)
    settle(page, n)
    after = picture(page)
    assert np.abs(after - before_img).mean() > 0.5
    assert "ray casting kept" in page.locator(".vk-stats").inner_text()


def test_drag_orbits_the_camera(page):
    before_cam = page.locator(".vk-camera").inner_text()
    before_img, n = picture(page), frames(page)[0]
    box = page.locator(".vk-area").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 60, cy + 20, steps=6)
    page.mouse.up()
    settle(page, n)
    after_cam = page.locator(".vk-camera").inner_text()
    assert after_cam != before_cam and "azimuth 0.0°" not in after_cam
    assert np.abs(picture(page) - before_img).mean() > 1.0


def test_unchecking_a_structure_removes_its_halo(page):
    # Keep the halo on the skull only, then uncheck the skull too.
    for sid in (1, 3, 4, 5):
        n = frames(page)[0]
        page.locator(f".vk-halo-{sid} input").uncheck()
        settle(page, n)
    with_halo = picture(page)
    n = frames(page)[0]
    page.locator(".vk-halo-2 input").uncheck()
    settle(page, n)
    without = picture(page)
    brighter = (without - with_halo).max(axis=2)
    # The skull's halo was dark (black, blend): removing it only brightens pixels.
    assert (brighter > 40).sum() > 200
    assert (brighter < -40).sum() < 20


def test_occlusion_operator_and_size_mm_reshade_without_recasting(page):
    before_img, n = picture(page), frames(page)[0]
    page.locator(".vk-vicinity-operator").click()
    page.get_by_role("option", name=OPERATOR_TITLES["hbao"], exact=True).click()
    n = settle(page, n)
    hbao = picture(page)
    assert np.abs(hbao - before_img).mean() > 0.5
    assert "ray casting kept" in page.locator(".vk-stats").inner_text()
    track = page.locator(".vk-vicinity-size-mm .v-slider-track")  # 0..100 mm: about 20 mm
    track.scroll_into_view_if_needed()
    box = track.bounding_box()
    page.mouse.click(box["x"] + 0.2 * box["width"], box["y"] + box["height"] / 2)
    settle(page, n)
    assert np.abs(picture(page) - hbao).mean() > 0.2
    assert "ray casting kept" in page.locator(".vk-stats").inner_text()
    assert "v-input--disabled" in (page.locator(".vk-vicinity-size").get_attribute("class") or "")


def test_vom_volume_is_one_click_and_back_keeps_the_ray_casting(page):
    # Choosing the object-space operator casts the rays once more, for the normal buffer
    # (with Phong at the voxels it does not come with the lighting); back to hbao, those
    # buffers serve it and only the effects are applied again.
    before_img, n = picture(page), frames(page)[0]
    page.locator(".vk-vicinity-operator").click()
    page.get_by_role("option", name=OPERATOR_TITLES["vom-volume"], exact=True).click()
    settle(page, n)
    shaded = picture(page)
    assert np.abs(shaded - before_img).mean() > 0.5
    assert "error" not in page.locator(".vk-message").inner_text().lower()
    n = frames(page)[0]  # back to hbao, which the tests after this one keep
    page.locator(".vk-vicinity-operator").click()
    page.get_by_role("option", name=OPERATOR_TITLES["hbao"], exact=True).click()
    settle(page, n)
    assert "ray casting kept" in page.locator(".vk-stats").inner_text()
    assert np.abs(picture(page) - before_img).mean() < 0.5


def test_saved_scene_rerenders_identically_from_the_cli(page, server, tmp_path):
    from PIL import Image

    from vomkit.cli import main

    folder = server["folder"]
    for sid in (1, 2, 3, 4, 5):  # halos on the brain only: a selection, saved in the scene
        box = page.locator(f".vk-halo-{sid} input")
        if box.is_checked() != (sid == 3):
            n = frames(page)[0]
            box.set_checked(sid == 3)
            settle(page, n)
    area = page.locator(".vk-area").bounding_box()
    page.mouse.move(area["x"] + area["width"] / 2, area["y"] + area["height"] / 2)
    n = frames(page)[0]
    page.mouse.wheel(0, -120)  # zoom in
    settle(page, n)
    page.locator(".vk-save-png").click()
    page.wait_for_function(
        "document.querySelector('.vk-message').innerText.includes('vomkit-view.png')"
    )
    page.locator(".vk-save-scene").click()
    page.wait_for_function(
        "document.querySelector('.vk-message').innerText.includes('vomkit-view.json')"
    )
    scene = json.loads((folder / "vomkit-view.json").read_text())
    assert scene["halo"]["structures"] == [3] and scene["size"] == [256, 256]
    assert scene["camera"]["zoom"] > 1.0
    assert scene["vicinity"]["operator"] == "hbao" and 10 < scene["vicinity"]["size_mm"] < 30
    out = tmp_path / "cli.png"
    assert main(["render", "--scene", str(folder / "vomkit-view.json"), "-o", str(out), "-q"]) == 0
    viewer = np.asarray(Image.open(folder / "vomkit-view.png").convert("RGB")).astype(int)
    cli = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert viewer.shape == cli.shape == (256, 256, 3)
    diff = np.abs(viewer - cli)
    assert diff.max() <= 2 and (diff > 0).mean() < 0.001


def test_downloads_the_png_and_the_scene(page):
    from PIL import Image

    from vomkit.scene import Scene

    errors_before = len(page.console_errors)
    with page.expect_download() as info:
        page.locator(".vk-download-png").click()
    png = info.value
    assert png.suggested_filename == "vomkit-view.png"
    image = Image.open(png.path())
    assert image.format == "PNG" and image.size == (256, 256)
    shown = picture(page)  # the viewport's JPEG, so close but not equal
    assert np.abs(np.asarray(image.convert("RGB")).astype(np.int16) - shown).mean() < 3
    with page.expect_download() as info:
        page.locator(".vk-download-scene").click()
    scene_file = info.value
    assert scene_file.suggested_filename == "vomkit-view.json"
    scene = Scene.from_dict(json.loads(Path(scene_file.path()).read_text()))
    assert scene.vicinity.operator == "hbao" and scene.vicinity.size_mm is not None
    assert scene.size == (256, 256)
    assert page.console_errors[errors_before:] == []
