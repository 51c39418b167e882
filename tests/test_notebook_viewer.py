"""``vomkit.show`` without a notebook and in real JupyterLab.

The JupyterLab test runs ``jupyter lab`` on 127.0.0.1 (a token, every Jupyter folder in a
temporary one), opens a notebook in Debian's chromium through Playwright, runs
``vomkit.show`` in the kernel, moves the halo-size slider of the viewer in the output cell
and reads ``viewer.scene`` back in the next cell. It skips when jupyterlab, playwright or
chromium is missing (the test extra installs the first two, ``.ci/run`` the last).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import subprocess
import sys
import time
import urllib.error
import urllib.request
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest
from _helpers import screenshot_rgb

import vomkit
from vomkit.viewer.headless import CHROMIUM, free_port, stop
from vomkit.viewer.notebook import NOTEBOOK_PACKAGES, Viewer, show, why_still

ROOT = Path(__file__).resolve().parents[1]
LAB_START_S = 90.0
STEP_S = 60.0


def _missing(extra=()) -> str | None:
    for mod, pip in {**NOTEBOOK_PACKAGES, **dict(extra)}.items():
        if find_spec(mod) is None:
            return f"{pip} is not installed (pip install -e '.[test]')"
    return None


needs_viewer = pytest.mark.skipif(_missing() is not None, reason=str(_missing()))


def test_outside_a_notebook_show_says_why_and_is_the_still_picture(capsys):
    volume = vomkit.sample(64)
    viewer = show(volume, vomkit.Scene(size=(64, 64)), display=False)
    assert not viewer.live and viewer.url is None
    err = capsys.readouterr().err
    assert err.startswith("vomkit.show: ") and "still picture" in err
    data, _ = viewer._repr_mimebundle_()
    assert "image/png" in data and data["text/plain"].startswith(viewer.reason)
    before = viewer.frame.image
    viewer.scene = viewer.scene.replace(halo=vomkit.HaloParams(size_px=30, weight=8))
    assert viewer.scene.halo.size_px == 30
    assert np.abs(viewer.frame.image - before).mean() > 1e-3  # re-rendered with it


def test_the_reason_names_what_to_install(monkeypatch):
    import vomkit.viewer.notebook as nb

    monkeypatch.setattr(nb, "NOTEBOOK_PACKAGES", {"no_such_module_xyz": "no-such-pkg"})
    assert nb.why_still(notebook=True) == (
        "the viewer needs no-such-pkg: pip install 'vomkit[notebook]'"
    )


@needs_viewer
def test_the_page_keeps_the_viewer_access_checks_and_the_scene_round_trips():
    assert why_still(notebook=True) is None
    with Viewer(vomkit.sample(64), vomkit.Scene(size=(64, 64))).start() as viewer:
        assert viewer.live and viewer.url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(viewer.url, timeout=10) as page:
            assert page.status == 200
        for headers in ({"Host": "evil.example"}, {"Origin": "http://evil.example"}):
            with pytest.raises(urllib.error.HTTPError) as refused:
                urllib.request.urlopen(urllib.request.Request(viewer.url, headers=headers))
            assert refused.value.code == 403
            refused.value.close()
        assert viewer.scene.halo.size_px == 12
        viewer.scene = viewer.scene.replace(
            halo=vomkit.HaloParams(size_px=31), camera=vomkit.Camera(azimuth=40)
        )
        got = viewer.scene
        assert got.halo.size_px == 31 and got.camera.azimuth == 40
        html = viewer._repr_mimebundle_()["text/html"]
        assert f'<iframe src="{viewer.url}"' in html
        url = viewer.url
    assert not viewer.live
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=5)


# --- real JupyterLab in chromium ----------------------------------------------------------------

LAB_MISSING = _missing({"jupyterlab": "jupyterlab", "playwright": "playwright"}) or (
    None if Path(CHROMIUM).is_file() else f"chromium not found at {CHROMIUM}"
)

NOTEBOOK = {
    "cells": [
        {
            "cell_type": "code",
            "id": "show",
            "metadata": {},
            "execution_count": None,
            "outputs": [],
            "source": "import vomkit\n"
            "viewer = vomkit.show(vomkit.sample(64), vomkit.Scene(size=(256, 256)), height=640)",
        },
        {
            "cell_type": "code",
            "id": "scene",
            "metadata": {},
            "execution_count": None,
            "outputs": [],
            "source": "print('halo size', viewer.scene.halo.size_px)\nviewer.close()",
        },
    ],
    "metadata": {
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"},
        "language_info": {"name": "python"},
    },
    "nbformat": 4,
    "nbformat_minor": 5,
}


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """``jupyter lab`` on 127.0.0.1 in a temporary folder, stopped after the module."""
    if LAB_MISSING:
        pytest.skip(LAB_MISSING)
    root = tmp_path_factory.mktemp("lab")
    (root / "show.ipynb").write_text(json.dumps(NOTEBOOK))
    env = dict(os.environ)
    for name in ("JUPYTER_CONFIG_DIR", "JUPYTER_DATA_DIR", "JUPYTER_RUNTIME_DIR", "IPYTHONDIR"):
        env[name] = str(root / f".{name.lower()}")
    env["JUPYTERLAB_WORKSPACES_DIR"] = str(root / ".workspaces")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    port, token = free_port(), secrets.token_urlsafe(16)
    cmd = [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1"]
    cmd += [f"--ServerApp.port={port}", f"--IdentityProvider.token={token}"]
    cmd += [f"--ServerApp.root_dir={root}", "--LabApp.news_url=", "--ServerApp.port_retries=0"]
    cmd += ["--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate", "--allow-root"]
    with open(root / "lab.log", "wb") as log:
        proc = subprocess.Popen(cmd, cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            base = f"http://127.0.0.1:{port}"
            deadline = time.monotonic() + LAB_START_S
            while True:
                if proc.poll() is not None:
                    pytest.fail(f"jupyter lab exited: {(root / 'lab.log').read_text()[-3000:]}")
                try:
                    with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=2):
                        break
                except (urllib.error.URLError, OSError):
                    if time.monotonic() > deadline:
                        pytest.fail(f"jupyter lab did not answer: {(root / 'lab.log').read_text()}")
                    time.sleep(0.5)
            yield {"url": f"{base}/lab/tree/show.ipynb?token={token}", "root": root}
        finally:
            stop(proc, timeout_s=20)


def _run_cell(pg, index: int) -> None:
    cell = pg.locator(".jp-Notebook .jp-Cell").nth(index)
    cell.locator(".jp-InputArea-editor").click()
    pg.keyboard.press("Shift+Enter")


def _frames(viewer) -> tuple[int, bool]:
    text = viewer.locator(".vk-frames").text_content() or "0 busy"
    n, state = text.split()
    return int(n), state == "settled"


def _settle(pg, viewer, before: int) -> int:
    deadline = time.monotonic() + STEP_S
    while time.monotonic() < deadline:
        n, done = _frames(viewer)
        if n > before and done:
            pg.wait_for_timeout(300)
            return n
        pg.wait_for_timeout(100)
    pytest.fail(f"no settled frame in the output cell after {STEP_S} s ({_frames(viewer)})")


def _picture(viewer) -> np.ndarray:
    return screenshot_rgb(viewer.locator(".vk-area"))


@pytest.mark.docs  # JupyterLab (and the browser tier, by the browser fixture)
def test_show_in_jupyterlab_slider_updates_picture_and_scene(browser, lab):
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
    try:
        pg = ctx.new_page()
        pg.set_default_timeout(STEP_S * 1000)
        pg.goto(lab["url"])
        pg.wait_for_selector(".jp-Notebook .jp-Cell .jp-InputArea-editor")
        choose = pg.locator(".jp-Dialog .jp-mod-accept")  # "Select Kernel", when it asks
        with contextlib.suppress(PlaywrightTimeout):
            choose.wait_for(timeout=5000)
            choose.click()
        idle = ".jp-Notebook-ExecutionIndicator[data-status='idle']"
        pg.wait_for_selector(idle, state="attached")
        _run_cell(pg, 0)
        try:
            pg.wait_for_selector("iframe.vomkit-viewer")
        except Exception:
            pg.screenshot(path=str(lab["root"] / "failed.png"))
            cell = pg.locator(".jp-Notebook .jp-Cell").nth(0)
            pytest.fail(f"no viewer in the output cell: {cell.inner_text()[-3000:]}")
        viewer = pg.frame_locator("iframe.vomkit-viewer")
        viewer.locator(".vk-area img").wait_for(state="attached")
        n = _settle(pg, viewer, 0)
        before = _picture(viewer)
        assert before.std() > 10  # a rendered picture in the output cell
        track = viewer.locator(".vk-halo-size .v-slider-track")
        box = track.bounding_box()
        track.click(position={"x": 0.85 * box["width"], "y": box["height"] / 2})
        _settle(pg, viewer, n)
        assert np.abs(_picture(viewer) - before).mean() > 0.5
        _run_cell(pg, 1)
        out = pg.locator(".jp-Notebook .jp-Cell").nth(1).locator(".jp-OutputArea-output")
        out.filter(has_text="halo size").wait_for()
        size = int(out.inner_text().split("halo size")[1].split()[0])
        assert size > 40, out.inner_text()  # 85% along the 1..64 slider, default 12
    finally:
        ctx.close()
