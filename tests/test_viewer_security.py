"""``vomkit view`` trusts no browser: Host/Origin checks, the token, the output folder, and
the validation of every UI value (pure functions first, then a real server on loopback).

The server tests run ``vomkit view`` in a subprocess on 127.0.0.1 (and 127.0.0.2 for the
token rule) and stop it; the browser tests need Debian's chromium and the ``playwright``
package and skip cleanly without them. The load test (last) drives the load of
``_viewer_load.py`` for ``VOMKIT_LOAD_SECONDS`` (default 20).
"""

from __future__ import annotations

import base64
import http.client
import math
import os
import tempfile
import time
import uuid
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from _helpers import browser_missing, viewer_stack_missing
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vomkit
from vomkit.errors import ParameterError, VomkitError
from vomkit.scene import Scene
from vomkit.viewer.access import (
    AccessPolicy,
    allowed,
    check_request,
    is_loopback,
    make_policy,
    origin_address,
    token_ok,
)
from vomkit.viewer.interaction import check_event
from vomkit.viewer.saving import OutputFolder, check_name
from vomkit.viewer.state import StructureItem, scene_from_ui, ui_from_scene

ITEMS = [StructureItem(i, n, "#ffffff") for i, n in ((1, "a"), (2, "b"), (3, "c"))]
PORT = 8123
SMALL = vomkit.sample(16)
LOCAL = make_policy("127.0.0.1", PORT)


needs_server = pytest.mark.skipif(
    viewer_stack_missing() is not None, reason=str(viewer_stack_missing())
)


def needs_browser(test):
    """The browser tier: Chromium through Playwright, skipped with the reason where it, or
    the viewer's stack, is missing."""
    missing = viewer_stack_missing() or browser_missing()
    return pytest.mark.browser(pytest.mark.skipif(missing is not None, reason=str(missing))(test))


# -- Host and Origin ------------------------------------------------------------------------


def test_loopback_policy_allows_the_served_addresses_only():
    for host in ("127.0.0.1:8123", "localhost:8123", "LOCALHOST:8123", "[::1]:8123"):
        assert allowed(None, host, LOCAL), host
        assert allowed("http://127.0.0.1:8123", host, LOCAL), host
    assert allowed("http://localhost:8123", "127.0.0.1:8123", LOCAL)
    for host in (None, "", "evil.example:8123", "127.0.0.1:8124", "127.0.0.1", "a@b:8123",
                 "127.0.0.1:8123/x", "127.0.0.1:99999", "evil.example"):  # fmt: skip
        assert not allowed(None, host, LOCAL), host
    for origin in ("http://evil.example", "http://evil.example:8123", "null", "",
                   "http://127.0.0.1:8124", "file://", "http://127.0.0.1:8123/path",
                   "chrome-extension://abc", "http://127.0.0.1.evil.example:8123"):  # fmt: skip
        assert not allowed(origin, "127.0.0.1:8123", LOCAL), origin


def test_dns_rebinding_is_refused_by_the_host_check():
    # evil.example re-pointed at 127.0.0.1: same-origin for the browser, but Host says so.
    assert not allowed("http://evil.example:8123", "evil.example:8123", LOCAL)


def test_bound_host_and_allow_origin_names():
    p = make_policy("10.1.2.3", 8123, ("viewer.lab:443", "tunnel"), token="t")
    assert allowed("http://10.1.2.3:8123", "10.1.2.3:8123", p)
    assert allowed("https://viewer.lab", "viewer.lab:443", p)
    assert allowed("http://tunnel:8123", "tunnel:8123", p)  # no port: the served one
    assert not allowed("http://tunnel:9000", "tunnel:8123", p)
    assert not allowed(None, "10.1.2.4:8123", p)
    for bad in ("http://x/y", "a b", "x:y", "-x", "a_b:80", "[zz]:80", ""):
        with pytest.raises(ParameterError, match="allow-origin"):
            make_policy("127.0.0.1", 8123, (bad,))
    assert allowed(None, "[::1]:8123", make_policy("::1", 8123))
    assert origin_address("https://[::1]:8443") == ("::1", 8443)


def test_a_token_is_needed_beyond_loopback_and_random_per_launch():
    assert LOCAL.token is None and make_policy("localhost", 1).token is None
    a, b = make_policy("0.0.0.0", 1), make_policy("0.0.0.0", 1)
    assert a.token and b.token and a.token != b.token and len(a.token) >= 32
    assert make_policy("127.0.0.2", 1).token  # only the loopback names go without
    assert make_policy("127.0.0.1", 1, token="abc").token == "abc"  # --token on loopback
    assert make_policy("192.168.1.5", 1, token="abc").token == "abc"
    with pytest.raises(ParameterError, match="token"):
        make_policy("0.0.0.0", 1, token=" ")
    assert is_loopback("127.0.0.1") and is_loopback("[::1]") and not is_loopback("0.0.0.0")


def test_token_by_query_header_or_cookie():
    p = AccessPolicy(addresses=frozenset({("127.0.0.1", 1)}), port=1, token="s3cret")
    assert token_ok(p, "s3cret", None, None)
    assert token_ok(p, None, "token s3cret", None)
    assert token_ok(p, None, None, f"a=b; {p.cookie_name}={p.cookie_value}")
    for q, auth, cookie in ((None, None, None), ("s3cre", None, None), (None, "Bearer s3cret",
            None), (None, None, f"{p.cookie_name}=s3cret"), ("", "", "")):  # fmt: skip
        assert not token_ok(p, q, auth, cookie)
    assert token_ok(LOCAL, None, None, None)  # no token asked
    headers = {"Host": "127.0.0.1:1", "Origin": "http://127.0.0.1:1"}
    assert check_request(p, headers, "s3cret") is None
    assert "token" in check_request(p, headers, None)
    assert "Host/Origin" in check_request(p, {**headers, "Origin": "http://evil.example"}, "s3cret")


# -- the output folder ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "name",
    [
        "../x.png",
        "/tmp/x.png",
        "a/b.png",
        "x.txt",
        "..png",
        ".png",
        "x.png/",
        "a\\b.png",
        "x.png\x00",
        "~/x.png",
        ".hidden.png",
        "x" * 200 + ".png",
        3,
        None,
        "x.json",
    ],  # fmt: skip
)
def test_bad_png_names_are_refused(name):
    with pytest.raises(VomkitError) as e:
        check_name(name, ".png")
    assert "\n" not in str(e.value)


def test_output_folder_refuses_links_and_foreign_files(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "theirs.png").write_bytes(b"not ours")
    (out / "link.png").symlink_to(tmp_path / "outside.png")
    (out / "dangling.json").symlink_to(tmp_path / "nowhere.json")
    folder = OutputFolder(out)
    assert check_name("view-1_a.B.png", ".png") == "view-1_a.B.png"
    for name, suffix, why in (("theirs.png", ".png", "exists"), ("link.png", ".png", "link"),
                              ("dangling.json", ".json", "link")):  # fmt: skip
        with pytest.raises(VomkitError, match=why):
            folder.target(name, suffix)
    mine = folder.target("mine.png", ".png")
    assert mine == out.resolve() / "mine.png"
    mine.write_bytes(b"png")
    folder.wrote(mine)
    assert folder.target("mine.png", ".png") == mine  # ours: may be written again
    with pytest.raises(VomkitError, match="not a folder"):
        OutputFolder(tmp_path / "missing")


# -- every value the browser sends ------------------------------------------------------------

ANY_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats()
    | st.text(max_size=20)
    | st.text(min_size=200, max_size=2000),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=3), inner, max_size=4)
    ),  # fmt: skip
    max_leaves=8,
)
BASE_UI = ui_from_scene(Scene(), ITEMS)


def _valid_or_one_line_error(ui) -> None:
    try:
        scene = scene_from_ui(ui, Scene(), ITEMS)
    except VomkitError as e:  # ParameterError is one
        assert "\n" not in str(e) and len(str(e)) < 300, str(e)
        return
    assert isinstance(scene, Scene)
    assert scene == Scene.from_dict(scene.to_dict())  # the dataclasses accepted it
    assert all(math.isfinite(v) for v in (scene.shift, scene.halo.weight,
                                          scene.vicinity.factor, scene.vicinity.power))  # fmt: skip


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(sorted(BASE_UI)), value=ANY_JSON)
def test_any_value_for_any_key_is_a_scene_or_a_one_line_error(key, value):
    _valid_or_one_line_error({**BASE_UI, key: value})


#: One value of every JSON type, and the extremes msgpack and Python can carry.
EVERY_JSON_TYPE = {
    "null": None,
    "bool": False,
    "int": 7,
    "float": 0.5,
    "huge int": 10**400,
    "int64 max": 2**63 - 1,
    "string": "auto",
    "long string": "#" + "f" * 100_000,
    "list": [1.0, 0.5],
    "nested list": [[0, [1, [2, [3]]]], [[]]],
    "object": {"r": 1, "g": 2, "b": 3},
    "nested object": {"a": {"b": {"c": [1, {"d": None}]}}},
}


@pytest.mark.parametrize("kind", list(EVERY_JSON_TYPE))
def test_every_key_with_every_json_type_is_a_scene_or_a_one_line_error(kind):
    for key in sorted(BASE_UI):
        _valid_or_one_line_error({**BASE_UI, key: EVERY_JSON_TYPE[kind]})


@settings(max_examples=150, deadline=None)
@given(
    changes=st.dictionaries(
        st.sampled_from(sorted(BASE_UI)) | st.text(max_size=8),
        ANY_JSON | st.sampled_from([math.nan, math.inf, -math.inf, 10**400, -1e308, 1e308]),
        max_size=6,
    ),
    drop=st.lists(st.sampled_from(sorted(BASE_UI)), max_size=3),
)
def test_random_ui_states_are_scenes_or_one_line_errors(changes, drop):
    ui = {k: v for k, v in {**BASE_UI, **changes}.items() if k not in drop}
    _valid_or_one_line_error(ui)


@pytest.mark.parametrize(
    "key, value",
    [
        ("shift", math.nan),
        ("shift", math.inf),
        ("shift", "10"),
        ("opacity_threshold", True),
        ("halo_size", 10**12),
        ("halo_size", 2.5),
        ("vicinity_factor", -1.0),
        ("viewport", 300),
        ("viewport", "512"),
        ("preset", "nope"),
        ("preset", "custom"),
        ("vicinity_operator", 3),
        ("halo_mode", "glow"),
        ("display", "raw"),
        ("s9_halo", True),
        ("s1_halo", 1),
        ("background", "#zzzzzz"),
        ("halo_color", [10**400, 0, 0]),
        ("halo_color", "#" * 10**6),
        ("s2_halo_color", {"r": 1e309, "g": 0, "b": 0}),
        ("lighting", "yes"),
    ],  # fmt: skip
)
def test_known_bad_values_are_refused(key, value):
    with pytest.raises(ParameterError) as e:
        scene_from_ui({**BASE_UI, key: value}, Scene(), ITEMS)
    assert "\n" not in str(e.value) and len(str(e.value)) < 300


@given(event=st.dictionaries(st.sampled_from(["type", "x", "y", "w", "h", "spinY"]), ANY_JSON))
@settings(max_examples=200, deadline=None)
def test_interaction_events_are_checked(event):
    from vomkit.camera import Camera
    from vomkit.viewer.interaction import CameraController

    try:
        checked = check_event(event)
    except ParameterError:
        return
    ctl = CameraController(SMALL.bounds_world())
    camera, _ = ctl.handle({"type": "LeftButtonPress", "x": 0, "y": 0}, Camera())
    moved = checked.get("x", 0) != 0 or checked.get("y", 0) != 0
    for kind, changes in (("MouseMove", moved), ("MouseWheel", bool(checked.get("spinY")))):
        camera, phase = ctl.handle({**checked, "type": kind}, camera)
        assert phase == ("move" if changes else None), (kind, phase)
        assert isinstance(camera, Camera)  # its own checks passed: a camera to render
        assert all(math.isfinite(v) for v in (camera.azimuth, camera.zoom, *camera.pan))


def test_the_worker_keeps_only_the_latest_request():
    from vomkit.viewer.worker import RenderWorker

    worker = RenderWorker(SMALL, lambda r: None)  # not started: nothing drains
    for i in range(500):
        worker.submit(Scene(shift=float(i)))
        assert worker.queued() == 1


# -- the app, without a browser ---------------------------------------------------------------


@needs_server
def test_the_app_saves_by_name_into_the_output_folder(tmp_path):
    import asyncio

    from vomkit.viewer.app import ViewerApp

    (tmp_path / "theirs.json").write_text("{}")
    app = ViewerApp(SMALL, Scene(size=(256, 256)), output_dir=str(tmp_path))
    try:
        for name in ("../x.json", "/tmp/x.json", "a/b.json", "theirs.json", "x.png"):
            app.state.scene_path = name
            app.save_scene()
            assert app.state.error and not app.state.message, name
        app.state.png_path = "../x.png"
        asyncio.run(app._save_png())
        assert "file name only" in app.state.error
        app.state.scene_path = "mine.json"
        app.save_scene()
        assert app.state.message == f"wrote {tmp_path.resolve() / 'mine.json'}"
        assert (tmp_path / "theirs.json").read_text() == "{}"
        good = app.state.halo_size
        app.state.halo_size = math.nan  # refused before it reaches the worker
        submitted = []
        app.worker.submit = lambda *a, **k: submitted.append(a)
        app.request()
        assert submitted == [] and "halo_size" in app.state.error
        assert app.state.halo_size == good  # the last good value is put back
        app.state.halo_size, app.state.display = 5, "raw"
        app.request()
        assert submitted == [] and "display" in app.state.error
        app.on_interaction({"type": "MouseWheel", "spinY": math.inf})
        assert "spinY" in app.state.error and submitted == []
    finally:
        app.close()


@needs_server
def test_run_viewer_refuses_bad_options_before_serving(tmp_path, monkeypatch):
    from trame_server.core import Server

    from vomkit.viewer.app import run_viewer

    def never(*_, **__):
        raise AssertionError("run_viewer started serving")

    monkeypatch.setattr(Server, "start", never)

    with pytest.raises(VomkitError, match="not a folder"):
        run_viewer(SMALL, output_dir=str(tmp_path / "missing"), open_browser=False)
    with pytest.raises(ParameterError, match="allow-origin"):
        run_viewer(SMALL, allow_origin=("a b",), open_browser=False)
    with pytest.raises(ParameterError, match="token"):
        run_viewer(SMALL, token="", open_browser=False)


def test_the_view_command_has_the_access_options():
    from vomkit.cli.parser import build_parser

    args = build_parser().parse_args(["view"])
    assert (args.host, args.token, args.allow_origin, args.output_dir) == (
        "127.0.0.1", None, [], ".")  # fmt: skip
    args = build_parser().parse_args(
        [
            "view",
            "--token",
            "t",
            "--allow-origin",
            "a:1",
            "--allow-origin",
            "b",
            "--output-dir",
            "out",
        ]  # fmt: skip
    )
    assert (args.token, args.allow_origin, args.output_dir) == ("t", ["a:1", "b"], "out")


@needs_server
def test_the_middleware_goes_first_on_aiohttp_only():
    from aiohttp import web

    from vomkit.viewer.access import mount

    class Server:
        app = web.Application(middlewares=[web.normalize_path_middleware()])

    mount(Server, LOCAL)
    assert Server.app.middlewares[0].__name__ == "vomkit_access"
    with pytest.raises(RuntimeError, match="aiohttp"):
        mount(object(), LOCAL)


# -- a real server ----------------------------------------------------------------------------


def _request(url: str, headers: dict, *, websocket: bool = False, path: str | None = None):
    """Status of a GET (or a WebSocket upgrade of /ws) to ``url``'s server."""
    parts = urlsplit(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=10)
    h = dict(headers)
    if websocket:
        h |= {"Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Version": "13",
              "Sec-WebSocket-Key": base64.b64encode(os.urandom(16)).decode()}  # fmt: skip
    query = f"?{parts.query}" if parts.query else ""
    target = path or ("/ws" if websocket else "/index.html") + query
    try:
        conn.putrequest("GET", target, skip_host="Host" in h)
        for k, v in h.items():
            conn.putheader(k, v)
        conn.endheaders()
        return conn.getresponse().status
    finally:
        conn.close()


@pytest.fixture(scope="module")
def local(tmp_path_factory):
    """``vomkit view`` on 127.0.0.1 with ``--output-dir out``, where a foreign file and a
    link pointing out of the folder already sit."""
    from vomkit.viewer.headless import viewer_process

    folder = tmp_path_factory.mktemp("local")
    out = folder / "out"
    out.mkdir()
    (out / "theirs.png").write_bytes(b"someone else's")
    (out / "link.png").symlink_to(folder / "escaped.png")
    with viewer_process(folder, 64, args=["--output-dir", "out"]) as server:
        yield server


# slow: a server of its own; allowed() above holds the rules, and the notebook viewer's
# server refuses the same Host and Origin (test_notebook_viewer), both fast
@pytest.mark.slow
@needs_server
def test_evil_origin_and_bad_host_are_refused(local):
    port = urlsplit(local.url).port
    own = {"Host": f"127.0.0.1:{port}", "Origin": f"http://127.0.0.1:{port}"}
    for ws in (False, True):
        assert _request(local.url, {**own, "Origin": "http://evil.example"}, websocket=ws) == 403
        assert _request(local.url, {**own, "Host": f"evil.example:{port}"}, websocket=ws) == 403
        assert _request(local.url, {**own, "Host": "evil.example", "Origin":
                        "http://evil.example"}, websocket=ws) == 403  # fmt: skip
    assert _request(local.url, own) == 200
    assert _request(local.url, {**own, "Origin": f"http://localhost:{port}"}) == 200
    assert _request(local.url, own, websocket=True) == 101
    assert _request(local.url, {"Host": f"localhost:{port}"}, websocket=True) == 101


@pytest.mark.slow  # a server of its own (token_ok and check_request above: the fast tier's)
@needs_server
def test_token_beyond_loopback(tmp_path):
    from vomkit.viewer.headless import viewer_process

    with viewer_process(tmp_path, 64, host="127.0.0.2") as server:
        log = (tmp_path / "server.log").read_text()
        assert "warning: listening on 127.0.0.2" in log and "ssh -L" in log
        parts = urlsplit(server.url)
        token = parts.query.removeprefix("token=")
        assert parts.hostname == "127.0.0.2" and len(token) >= 32
        bare = server.url.split("?")[0]
        own = {"Host": parts.netloc, "Origin": f"http://{parts.netloc}"}
        assert _request(bare, own) == 403
        assert _request(bare, own, websocket=True) == 403
        assert _request(bare, {**own, "Authorization": "token wrong"}) == 403
        assert _request(bare + "?token=wrong", own, websocket=True) == 403
        assert _request(server.url, own) == 200
        assert _request(server.url, own, websocket=True) == 101
        assert _request(bare, {**own, "Authorization": f"token {token}"}) == 200
        assert _request(server.url, {**own, "Origin": "http://evil.example"}) == 403


def _open(browser, url):
    ctx = browser.new_context(viewport={"width": 1280, "height": 1000})
    page = ctx.new_page()
    page.set_default_timeout(20_000)
    page.goto(url)
    page.wait_for_selector(".vk-area img", state="attached")
    deadline = time.monotonic() + 30
    while "settled" not in (page.locator(".vk-frames").text_content() or ""):
        assert time.monotonic() < deadline, "no settled frame"
        page.wait_for_timeout(100)
    return ctx, page


def _save(page, kind: str, name: str) -> tuple[str, str]:
    """Type ``name`` in the PNG or scene field, click save; (message, error) shown."""
    page.evaluate("async () => { await window.trame.state.update({message: '', error: ''}) }")
    page.wait_for_function("() => !document.querySelector('.vk-message').textContent")
    page.locator(f".vk-{kind}-path input").fill(name)
    page.wait_for_timeout(150)  # the field's value reaches the server
    page.locator(f".vk-save-{kind}").click()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        msg = page.locator(".vk-message").inner_text()
        err = page.locator(".vk-error").inner_text()
        if msg or err:
            return msg, err
        page.wait_for_timeout(50)
    pytest.fail(f"no message after saving {name!r}")


@needs_browser
def test_save_names_in_the_page(browser, local):
    out = local.folder / "out"
    absolute = Path(tempfile.gettempdir()) / f"vomkit-escape-{uuid.uuid4().hex}.png"
    ctx, page = _open(browser, local.url)
    try:
        for kind, name in (("png", "../x.png"), ("png", str(absolute)), ("png", "a/b.png"),
                           ("png", "x.txt"), ("png", "link.png"), ("png", "theirs.png"),
                           ("scene", "../s.json"), ("scene", "s.png")):  # fmt: skip
            msg, err = _save(page, kind, name)
            assert err and not msg, (name, msg, err)
        assert not (local.folder / "escaped.png").exists() and not absolute.exists()
        assert (out / "theirs.png").read_bytes() == b"someone else's"
        for kind, name in (("png", "good.png"), ("png", "good.png"), ("scene", "good.json")):
            msg, err = _save(page, kind, name)
            assert msg.startswith("wrote ") and not err, (name, msg, err)
            assert str(out.resolve() / name) in msg
        assert (out / "good.png").read_bytes()[:4] == b"\x89PNG"
        assert Scene.from_dict(__import__("json").loads((out / "good.json").read_text()))
        assert sorted(p.name for p in out.iterdir()) == [
            "good.json", "good.png", "link.png", "theirs.png"]  # fmt: skip
    finally:
        ctx.close()


@needs_browser
def test_a_bad_value_from_the_page_is_shown_and_not_rendered(browser, local):
    ctx, page = _open(browser, local.url)
    try:
        n = int((page.locator(".vk-frames").text_content() or "0").split()[0])
        page.evaluate("() => { window.trame.state.set('halo_size', 1e9) }")
        page.wait_for_function(
            "() => document.querySelector('.vk-error').textContent"
            ".includes('halo_size must be in [1, 64]')",
            timeout=10_000,
        )
        page.wait_for_function("() => window.trame.state.get('halo_size') < 1e9")  # put back
        page.evaluate("() => { window.trame.state.set('halo_size', 5) }")
        page.wait_for_function(
            "() => document.querySelector('.vk-error').textContent === ''", timeout=10_000
        )
        page.evaluate("() => { window.trame.state.set('display', 'raw') }")
        page.wait_for_function(
            "() => document.querySelector('.vk-error').textContent.includes('display')",
            timeout=10_000,
        )
        page.evaluate("() => { window.trame.state.set('display', 'final') }")
        assert int((page.locator(".vk-frames").text_content() or "0").split()[0]) >= n
    finally:
        ctx.close()


@needs_browser
def test_the_page_works_through_the_token_url(browser, tmp_path):
    from vomkit.viewer.headless import viewer_process

    with viewer_process(tmp_path, 64, host="127.0.0.2") as server:
        ctx, page = _open(browser, server.url)  # scripts and socket: the cookie
        try:
            assert "ray casting" in page.locator(".vk-stats").inner_text()
            page.reload()
            page.wait_for_selector(".vk-area img", state="attached")
        finally:
            ctx.close()
        ctx = browser.new_context()
        try:
            response = ctx.new_page().goto(server.url.split("?")[0])
            assert response.status == 403
        finally:
            ctx.close()


# -- under load -------------------------------------------------------------------------------


@needs_browser
def test_pages_and_a_bad_client_under_load(tmp_path):
    """Every page's slider moves get frames, the bad client gets no crash, RSS stays within
    RSS_GROWTH_MIB, the worker never holds more than one request, and SIGTERM stops the
    server cleanly. Figures: printed (``-s``) and in ``load-report.json``."""
    import asyncio
    import json
    import signal
    import statistics
    import threading
    import urllib.request

    from _viewer_load import (
        LOAD_SECONDS,
        MAX_LATENCY_S,
        PAGES,
        RSS_GROWTH_MIB,
        SHUTDOWN_S,
        rss_mib,
        run_load,
    )

    from vomkit.viewer.headless import stop, viewer_process

    print(f"\nviewer load: {PAGES} pages for {LOAD_SECONDS} s (VOMKIT_LOAD_SECONDS)")
    with viewer_process(tmp_path, 256) as server:
        port = int(server.url.split(":")[2].split("/")[0])
        out: dict = {}  # a thread of its own: the sync Playwright of the tests above runs
        # an event loop on this one
        worker = threading.Thread(
            target=lambda: out.update(asyncio.run(run_load(server.url, port, server.proc.pid)))
        )
        worker.start()
        worker.join(LOAD_SECONDS + 200)
        assert not worker.is_alive() and "seconds" in out, "the load did not finish"
        out["rss_end"] = rss_mib(server.proc.pid)
        with urllib.request.urlopen(server.url, timeout=10) as r:  # still answering
            assert r.status == 200
        t = time.monotonic()
        code = stop(server.proc, SHUTDOWN_S)
        out["shutdown_s"] = time.monotonic() - t
        out["exit"] = code
    lat = sorted(out["latency"])
    report = {
        "pages": PAGES,
        "seconds": round(out["seconds"], 1),
        "slider_moves": len(lat),
        "latency_median_s": round(statistics.median(lat), 3),
        "latency_p95_s": round(lat[int(0.95 * (len(lat) - 1))], 3),
        "latency_max_s": round(lat[-1], 3),
        "bad_client": {k: out[k] for k in ("connects", "sent", "closed")},
        "rss_start_mib": round(out["rss_start"], 1),
        "rss_end_mib": round(out["rss_end"], 1),
        "rss_growth_mib": round(out["rss_end"] - out["rss_start"], 1),
        "max_queued": max(out["queued"]),
        "shutdown_s": round(out["shutdown_s"], 2),
        "exit": out["exit"],
    }
    (tmp_path / "load-report.json").write_text(json.dumps(report, indent=1))
    print(f"\nviewer load: {json.dumps(report)}")
    assert len(lat) >= PAGES, report  # every page moved its slider and got frames
    assert report["latency_max_s"] < MAX_LATENCY_S, report
    assert out["sent"] > 0 and out["connects"] > 0, report
    assert report["rss_growth_mib"] < RSS_GROWTH_MIB, report
    assert report["max_queued"] <= 1, report  # the worker keeps the latest request only
    assert out["exit"] in (0, -signal.SIGTERM) and out["shutdown_s"] < SHUTDOWN_S, report
