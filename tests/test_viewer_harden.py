"""No client can freeze ``vomkit view``, bloat it, wedge it, flood its log, hold its
connections, frame its page or re-run its start-up.

Pure parts first (the outbox, the log's budget, the gate and the keys' kinds, the
connection caps, the headers), then the app in-process, then a real ``vomkit view`` on
127.0.0.1 driven by wslink clients (:mod:`vomkit.viewer.wsclient`) and raw sockets
(``_helpers``), each test bounded in time; the browser test needs Debian's chromium.
"""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import io
import logging
import math
import re
import socket
import statistics
import threading
import time
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from _helpers import browser_missing, dropped, raw_websocket, viewer_stack_missing, ws_frame

import vomkit
from vomkit.errors import ParameterError
from vomkit.scene import Scene
from vomkit.viewer.access import make_policy, security_headers
from vomkit.viewer.connections import (
    HEADER_TIMEOUT_S,
    MAX_PER_ADDRESS,
    ConnectionLimits,
    address_group,
)
from vomkit.viewer.gate import EVENT_TYPES, PAGE_METHODS, Gate
from vomkit.viewer.keys import PAGE_KINDS, UI_KINDS, writable_kinds
from vomkit.viewer.logs import BoundedLog, Budget
from vomkit.viewer.outbox import Outbox
from vomkit.viewer.state import StructureItem, ui_from_scene

needs_server = pytest.mark.skipif(
    viewer_stack_missing() is not None, reason=str(viewer_stack_missing())
)
needs_browser = pytest.mark.skipif(
    viewer_stack_missing() is not None or browser_missing() is not None,
    reason=str(viewer_stack_missing() or browser_missing()),
)

ITEMS = [StructureItem(i, n, "#ffffff") for i, n in ((1, "a"), (2, "b"))]
#: One value of every JSON type (and msgpack's largest integer for "huge").
JSON_VALUES = {
    "null": None,
    "bool": True,
    "int": 3,
    "float": 2.5,
    "huge int": 2**64 - 1,
    "string": "text",
    "long string": "x" * 100_000,
    "list": [1, 2],
    "nested list": [[1, [2, [3, [4]]]], []],
    "object": {"a": 1},
    "nested object": {"a": {"b": {"c": [1, {"d": None}]}}},
}


# -- the outbox -------------------------------------------------------------------------------


def test_the_outbox_keeps_the_newest_frame_per_area_in_order_and_refuses_beyond_its_bounds():
    async def run():
        box = Outbox(max_messages=3, max_bytes=100)
        assert box.put(b"s1") and box.put(b"f1", frame="area") and box.put(b"s2")
        assert box.put(b"f2", frame="area") and box.put(b"g1", frame="other")
        got = [await box.get() for _ in range(len(box))]
        assert got == [b"s1", b"s2", b"f2", b"g1"] and box.replaced == 1  # f1: replaced
        for _ in range(3):
            assert box.put(b"m")
        assert not box.put(b"m")  # a fourth message: refused, nothing queued
        assert box.put(b"f", frame="area")  # frames are not counted as messages
        assert not box.put(b"x" * 200, frame="big")  # over the bytes
        assert box.waiting_bytes == 4 and len(box) == 4
        waiter = asyncio.ensure_future(Outbox().get())
        await asyncio.sleep(0.01)
        assert not waiter.done()  # get() waits for a message
        waiter.cancel()

    asyncio.run(run())


def test_the_intake_lets_a_page_through_and_slows_a_flood_and_junk():
    from vomkit.viewer.transport import Intake

    now = [0.0]
    intake = Intake((100.0, 200.0), (100_000.0, 400_000.0), clock=lambda: now[0])
    for _ in range(300):  # a page: 100 small messages a second, for 3 seconds
        assert intake.wait_s(200) == 0.0
        now[0] += 0.01
    flood = max(intake.wait_s(200) for _ in range(300))  # 300 at once: over the burst
    assert flood == pytest.approx(1.0, abs=0.05)  # 100 over it, at 100 a second
    now[0] += 10.0
    assert intake.wait_s(800_000) == pytest.approx(4.0)  # bytes: 400 kB over the burst
    now[0] += 10.0
    junk = [intake.wait_s(10, refused=1) for _ in range(30)]  # each counts as 11
    assert junk[0] == 0.0 and junk[-1] == pytest.approx((30 * 11 - 200) / 100)


# -- the log ----------------------------------------------------------------------------------


def test_the_log_writes_one_short_line_per_record_within_its_budget():
    now = [0.0]
    out = io.StringIO()
    handler = BoundedLog(out, Budget(burst=5, rate=1.0, clock=lambda: now[0]))
    logger = logging.Logger("wslink.test")
    logger.addHandler(handler)
    for _ in range(10_000):  # a client's flood of bad messages, in no time
        logger.critical("wslink is not expecting text message:\n> %s", "x" * 4_000_000)
    lines = out.getvalue().splitlines()
    assert len(lines) == 5 and all(len(line) <= 300 for line in lines), lines[:2]
    now[0] += 3.0  # three seconds on: three more lines, the first counting what was left out
    try:
        raise OSError(24, "Too many open files\nsecond line")
    except OSError:
        for _ in range(100):
            logger.exception("socket.accept() out of system resource")
    lines = out.getvalue().splitlines()[5:]
    assert lines[0] == "vomkit view: 9995 log lines left out" and len(lines) == 4, lines
    assert "OSError" in lines[1] and "Traceback" not in out.getvalue()
    assert "second line" not in out.getvalue()


# -- the gate and the kinds of the keys -------------------------------------------------------


def _gate(kinds=None) -> Gate:
    keys = tuple(ui_from_scene(Scene(), ITEMS))
    return Gate(
        kinds=kinds or writable_kinds(keys, ITEMS),
        area="vomkit_view",
        has_trigger=lambda name: name == "trigger__1",
    )


def test_every_key_of_the_page_has_a_kind():
    keys = set(ui_from_scene(Scene(), ITEMS))
    kinds = writable_kinds(keys, ITEMS)
    assert keys | set(PAGE_KINDS) == set(kinds)
    assert {"s1_halo", "s2_vicinity", "s1_halo_color", "crop_x"} <= set(kinds)
    with pytest.raises(KeyError, match="no kind"):
        writable_kinds([*keys, "new_widget"], ITEMS)


@pytest.mark.parametrize("name", list(JSON_VALUES) + ["huge int 10**400", "nan", "inf"])
def test_every_key_with_every_json_type_is_accepted_or_refused_in_one_line(name):
    value = {"huge int 10**400": 10**400, "nan": math.nan, "inf": math.inf}.get(
        name, JSON_VALUES.get(name)
    )
    gate = _gate()
    for key, kind in gate.kinds.items():
        accepted, refused = gate.changes([{"key": key, "value": value}])
        assert len(accepted) + len(refused) == 1
        if refused:
            why = refused[0][1]
            assert key in why and "\n" not in why and len(why) < 200, why
        else:
            kind.check(key, value)  # what is let in has the key's kind
    # the kinds: a switch takes true or false only, a select a short text only, ...
    expect = {"lighting": ["bool"], "preset": ["string"], "halo_size": ["int", "float"],
              "crop_x": ["list"], "s1_halo_color": ["string"], "png_path": ["string"]}  # fmt: skip
    for key, names in expect.items():
        accepted, _ = gate.changes([{"key": key, "value": value}])
        big = name in ("huge int", "huge int 10**400", "nan", "inf")
        assert bool(accepted) == (name in names or (big and key == "halo_size")), (key, name)


def test_the_gate_lets_through_the_calls_of_the_page_only():
    gate = _gate()
    ok = [
        ("trame.state.update", [[]]),
        ("trame.state.get", []),
        ("trame.trigger", ["trigger__1", [], {}]),
        ("trame.lifecycle.update", ["client_connected"]),
        ("trame.lifecycle.update", ["client_exited"]),
        ("trame.error.client", ["TypeError: x"]),
        ("trame.rca.size", ["vomkit_view", "region", {"w": 10, "h": 10}]),
        ("trame.rca.event", ["vomkit_view", "region", {"type": "LeftButtonPress"}]),
        ("trame.rca.video.codecs", ["vomkit_view"]),
    ]
    for method, args in ok:
        gate.check(method, args, {})
    assert {m for m, _ in ok} | {"trame.rca.video.negotiate"} == PAGE_METHODS
    refused = [
        ("application.exit", []),
        ("application.exit.later", [0]),
        ("trame.lifecycle.update", ["server_ready"]),
        ("trame.lifecycle.update", [["server_ready"]]),
        ("trame.force.push", ["error"]),
        ("trame.rca.push", ["vomkit_view", {}, b"x"]),
        ("trame.rca.drop", ["vomkit_view", 1]),
        ("trame.rca.drop", ["area-" + "x" * 200_000, 1]),
        ("trame.rca.reset", ["vomkit_view"]),
        ("trame.rca.event", ["another_area", "region", {"type": "LeftButtonPress"}]),
        ("trame.rca.event", ["vomkit_view", "region", {"type": "NewType" + "x" * 200_000}]),
        ("trame.rca.event", ["vomkit_view", "region", "not an object"]),
        ("trame.rca.size", ["vomkit_view", "region"]),
        ("trame.trigger", ["no_such_trigger", [], {}]),
        ("trame.trigger", ["trigger__1", list(range(100)), {}]),
        ("trame.state.update", ["not a list"]),
        ("trame.state.get", [1]),
        ("no.such.method", []),
    ]
    for method, args in refused:
        with pytest.raises(ParameterError) as e:
            gate.check(method, args, {})
            if method == "trame.state.update":
                gate.changes(args[0])
        assert "\n" not in str(e.value) and len(str(e.value)) < 200, str(e.value)
    with pytest.raises(ParameterError, match="keyword"):
        gate.check("trame.state.get", [], {"x": 1})
    assert {"LeftButtonPress", "MouseWheel", "keyUp", "EndPinch"} <= EVENT_TYPES


def test_state_changes_are_refused_key_by_key():
    gate = _gate()
    accepted, refused = gate.changes(
        [
            {"key": "halo_size", "value": 20},
            {"key": "new_key_" + "x" * 100, "value": "y" * 200_000},
            {"key": "preset", "value": ["ct-bone"]},
            {"key": "frames", "value": 1},  # a server-side readout: the page never writes it
            {"key": "display", "value": "depth"},
        ]
    )
    assert accepted == [{"key": "halo_size", "value": 20}, {"key": "display", "value": "depth"}]
    assert [k for k, _ in refused] == ["new_key_" + "x" * 100, "preset", "frames"]
    assert "no setting" in refused[0][1] and "preset must be a text" in refused[1][1]
    with pytest.raises(ParameterError):
        gate.changes([{"value": 1}])


# -- connections and headers ------------------------------------------------------------------


def test_connections_count_per_address_or_ipv6_network():
    assert address_group(("127.0.0.1", 5000)) == "127.0.0.1"
    assert address_group(("::ffff:10.0.0.7", 1, 0, 0)) == "10.0.0.7"
    a = address_group(("2001:db8:1:2::1", 1, 0, 0))
    assert a == address_group(("2001:db8:1:2:ffff::9", 1, 0, 0)) == "2001:db8:1:2::/64"
    assert address_group(("2001:db8:1:3::1", 1, 0, 0)) != a
    assert address_group(None) == "?"
    limits = ConnectionLimits(per_address=2, total=3)
    assert limits.admit("a") and limits.admit("a") and not limits.admit("a")
    assert limits.admit("b") and not limits.admit("c")  # the cap in all
    limits.release("a")
    assert limits.admit("c") and limits.refused == 2 and sum(limits.open.values()) == 3


def test_the_page_may_be_framed_by_its_own_origin_only():
    h = security_headers(make_policy("127.0.0.1", 8123))
    csp = h["Content-Security-Policy"]
    assert h["X-Frame-Options"] == "SAMEORIGIN" and "frame-ancestors 'self'" in csp
    assert "default-src 'self'" in csp and "connect-src 'self'" in csp and "*" not in csp
    notebook = security_headers(make_policy("127.0.0.1", 8123, frame_ancestors=("http://x:*",)))
    assert "X-Frame-Options" not in notebook
    assert "frame-ancestors 'self' http://x:*" in notebook["Content-Security-Policy"]


# -- the app, in-process ----------------------------------------------------------------------


@needs_server
@pytest.mark.slow
def test_every_key_with_every_json_type_never_wedges_the_app(tmp_path):
    """What the gate lets in reaches the app's callbacks without an exception, and a good
    change afterwards still reaches the render worker."""
    from vomkit.viewer.app import ViewerApp

    app = ViewerApp(vomkit.sample(16), Scene(size=(64, 64)), output_dir=str(tmp_path))
    try:
        submitted = []
        app.worker.submit = lambda *a, **k: submitted.append(a) or len(submitted)
        app.state.ready()  # as the server does: flushing runs the change callbacks
        start = {k: app.state[k] for k in app.gate.kinds}
        values = [*JSON_VALUES.values(), 10**400, math.nan, -math.inf, "ct-bone", 700.0]
        for key in app.gate.kinds:
            for value in values:
                accepted, _ = app.gate.changes([{"key": key, "value": value}])
                if accepted:
                    app.state.update({key: value})
                    app.state.flush()  # runs the change callbacks, as a client's update does
                app.state.update({key: start[key]})
                app.state.flush()
        submitted.clear()
        app.state.halo_size = 33 if app.state.halo_size != 33 else 34
        app.state.flush()
        assert submitted, "a good change after every bad one still renders"
        assert not app.state.error or "halo" not in app.state.error
    finally:
        app.close()


# -- a real server ----------------------------------------------------------------------------


def _run(coro, timeout: float = 120.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


def _log(server) -> str:
    return (server.folder / "server.log").read_text(errors="replace")


def _rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for {pid}")


async def _frame_after(client, change: dict, timeout: float = 10.0) -> float | None:
    """Seconds from ``change`` to the next frame the client gets (None: none in time)."""
    n = client.frames
    t0 = time.monotonic()
    await client.update(**change)
    if await client.wait_for(lambda: client.frames > n, timeout):
        return time.monotonic() - t0
    return None


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """``vomkit view`` on 127.0.0.1 with 256x256 frames, its first frame rendered."""
    from vomkit.viewer.headless import viewer_process
    from vomkit.viewer.wsclient import ViewerClient

    folder = tmp_path_factory.mktemp("harden")

    async def settled(url):
        async with await ViewerClient.open(url, timeout=60) as c:
            assert await c.wait_for(lambda: c.state.get("settled") is True, 180), c.state

    with viewer_process(folder, 256, timeout_s=90) as server:
        _run(settled(server.url), 200)
        yield server


@needs_server
@pytest.mark.slow
def test_a_client_that_never_reads_is_dropped_while_another_keeps_getting_frames(served):
    """The stalled client (a raw socket with a 4 KiB receive buffer, past the hello) is
    dropped within SEND_STALL_S + 10 s while frames flow; every change of the other client
    gets its frame within 5 s meanwhile."""
    from vomkit.viewer.transport import SEND_STALL_S
    from vomkit.viewer.wsclient import ViewerClient

    stalled = raw_websocket(served.url, rcvbuf=4096)

    async def drive():
        latencies = []
        async with await ViewerClient.open(served.url) as c:
            end = time.monotonic() + SEND_STALL_S + 10
            step = 0
            while time.monotonic() < end:
                step += 1
                latencies.append(await _frame_after(c, {"halo_weight": (step % 190) / 10}, 5.0))
        return latencies

    try:
        latencies = _run(drive())
        assert None not in latencies, f"{latencies.count(None)} changes got no frame in 5 s"
        assert dropped(stalled, 5.0), "the client that never reads was not dropped"
    finally:
        stalled.close()
    assert statistics.median(latencies) < 1.0, latencies
    assert "dropped a client" in _log(served)


@needs_server
@pytest.mark.slow
def test_junk_keys_areas_and_event_types_leave_the_memory_flat(served):
    """Recipe: new 200 KB state keys, new area names in trame.rca.drop, new event types in
    trame.rca.event (576 of them, 115 MB, from 48 clients at once: the server reads one
    client's junk slowly); none is kept (the server's RSS grows less than 30 MiB) and the
    page's state holds none of them."""
    from vomkit.viewer.wsclient import CallError, ViewerClient

    blob = "x" * 200_000

    async def one(n: int):
        async with await ViewerClient.open(served.url) as c:
            calls = []
            for i in range(n * 4, n * 4 + 4):
                calls += [
                    ("trame.state.update", [{"key": f"k{i}", "value": blob}]),
                    ("trame.rca.drop", f"a{i}{blob}", 1),
                    ("trame.rca.event", "vomkit_view", "x", {"type": f"t{i}{blob}Press"}),
                ]
            for method, *args in calls:
                with contextlib.suppress(CallError):
                    await c.call(method, *args, timeout=60)
            await asyncio.sleep(0.6)  # the page's error line: at most every 0.5 s
            return c.state.get("error")

    async def junk():
        errors = await asyncio.gather(*(one(n) for n in range(48)))
        async with await ViewerClient.open(served.url) as c:
            state = (await c.call("trame.state.get"))["state"]
        assert not [k for k in state if re.fullmatch(r"k\d+", k)]
        return errors[-1]

    before = _rss_mib(served.proc.pid)
    error = _run(junk(), 300)
    grown = _rss_mib(served.proc.pid) - before
    assert grown < 30.0, f"RSS grew {grown:.0f} MiB"
    assert "no setting" in (error or ""), error  # the page says what it refused


@needs_server
@pytest.mark.slow
def test_a_frame_over_the_size_cap_closes_the_connection(served):
    """The page's messages are a few KiB: a WebSocket frame over 256 KiB (here a text
    frame, which wslink would otherwise log whole) closes the connection."""
    sock = raw_websocket(served.url)
    try:
        sock.sendall(ws_frame(b"x" * 300_000, opcode=1))
        assert dropped(sock, 5.0)
    finally:
        sock.close()


@needs_server
@pytest.mark.slow
def test_a_wrongly_typed_value_is_refused_shown_and_put_back_and_frames_go_on(served):
    """Recipe: ``preset`` set to a list or a dict. The page shows the error, the value is
    put back on the page, the next change renders a frame, and nothing is printed as a
    traceback."""
    from vomkit.viewer.wsclient import ViewerClient

    async def run():
        async with await ViewerClient.open(served.url) as c:
            good = c.state["preset"]
            for bad in (["ct-bone"], {"name": "ct-bone"}):
                await c.update(preset=bad)  # the client holds it, until it is put back
                shown = await c.wait_for(
                    lambda: c.state["preset"] == good and "preset must" in c.state["error"], 5
                )
                assert shown, (c.state["preset"], c.state["error"])
                assert await _frame_after(c, {"halo_size": 7 + len(str(bad)) % 9}) is not None

    _run(run())
    assert "Traceback" not in _log(served)


def _page_keys(state: dict) -> list[str]:
    pattern = re.compile(r"s\d+_(halo|vicinity|halo_color)")
    return [k for k in state if k in UI_KINDS or k in PAGE_KINDS or pattern.fullmatch(k)]


@needs_server
@pytest.mark.slow
def test_every_key_with_every_json_type_over_the_websocket(served):
    """Each page key gets a value of each JSON type (the keys shared among six clients);
    afterwards each client's values are all good ones again, a change renders a frame, and
    the log holds no traceback."""
    from vomkit.viewer.wsclient import ViewerClient

    async def one(part: int, parts: int):
        async with await ViewerClient.open(served.url) as c:
            keys = _page_keys(c.state)
            assert len(keys) > 30 and "preset" in keys and "s1_halo" in keys
            keys = keys[part::parts]  # each client its share of the keys
            start = {k: c.state[k] for k in keys}
            for key in keys:
                for value in JSON_VALUES.values():
                    await c.update(**{key: value})
                await c.update(**{key: start[key]})
            await asyncio.sleep(0.5)
            return {k: c.state[k] for k in keys if c.state[k] != start[k]}

    async def run():
        changed = {}
        for part in await asyncio.gather(*(one(i, 6) for i in range(6))):
            changed.update(part)
        async with await ViewerClient.open(served.url) as c:
            assert await _frame_after(c, {"halo_size": 19}, 20) is not None
        return changed

    changed = _run(run(), 300)
    assert set(changed) <= {"halo_size", "error", "message"}, changed
    assert "Traceback" not in _log(served)


@needs_server
@pytest.mark.slow
def test_text_frames_and_failed_calls_make_one_short_line_each(served):
    """Recipe: text frames are not copied to the log (it grows by less than 20 KB for 50
    frames of 200 KB), and a failed call gets back one line, without a traceback."""
    from vomkit.viewer.wsclient import CallError, ViewerClient

    size = len(_log(served))
    sock = raw_websocket(served.url)
    try:
        for _ in range(50):
            sock.sendall(ws_frame(b"x" * 200_000, opcode=1))
    finally:
        sock.close()

    async def failing_call():
        async with await ViewerClient.open(served.url) as c:
            template = c.state["trame__template_main"]
            name = re.search(r"trigger\('(trigger__\d+)'\)", template).group(1)
            with pytest.raises(CallError) as e:
                await c.call("trame.trigger", name, [1, 2, 3], {})  # takes no arguments
            return e.value

    error = _run(failing_call())
    time.sleep(0.5)
    assert "TypeError" in error.message and "\n" not in error.message
    assert "Traceback" not in str(error.data) and "File " not in error.message
    assert len(_log(served)) - size < 20_000


def _partial_request(url: str, source: str = "127.0.0.1") -> socket.socket:
    parts = urlsplit(url)
    sock = socket.create_connection((parts.hostname, parts.port), 5, (source, 0))
    sock.sendall(f"GET /index.html HTTP/1.1\r\nHost: {parts.netloc}\r\nX-a: ".encode())
    return sock


@needs_server
@pytest.mark.slow
def test_half_open_connections_time_out_and_one_address_cannot_hold_them_all(served):
    """Recipe: slowloris. Connections beyond the cap of one address are closed at once,
    the rest within the header timeout (plus 5 s), though they trickle a byte a second;
    another address gets its page meanwhile."""
    socks = [_partial_request(served.url) for _ in range(MAX_PER_ADDRESS + 20)]
    try:
        t0 = time.monotonic()
        early = [s for s in socks if dropped(s, 0.05)]
        assert len(early) >= 20, f"{len(early)} closed at once"
        parts = urlsplit(served.url)
        conn = http.client.HTTPConnection(
            parts.hostname, parts.port, timeout=5, source_address=("127.0.0.2", 0)
        )
        try:
            conn.request("GET", "/index.html")
            assert conn.getresponse().status == 200  # another address is let in
        finally:
            conn.close()
        alive = [s for s in socks if s not in early]
        while alive and time.monotonic() - t0 < HEADER_TIMEOUT_S + 5:
            for s in alive:
                try:
                    s.sendall(b"b")  # one more byte of the header line
                except OSError:
                    pass
            time.sleep(1.0)
            alive = [s for s in alive if not dropped(s, 0.01)]
        assert not alive, f"{len(alive)} half-open connections still held"
    finally:
        for s in socks:
            s.close()
    time.sleep(0.5)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=5)
    try:
        conn.request("GET", "/index.html")
        assert conn.getresponse().status == 200  # the address is let in again
    finally:
        conn.close()


@needs_server
@pytest.mark.slow
def test_every_response_says_only_the_viewers_own_origin_may_frame_it(served):
    parts = urlsplit(served.url)
    for path in ("/index.html", "/no-such-file.js"):
        conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=5)
        try:
            conn.request("GET", path)
            response = conn.getresponse()
            response.read()
        finally:
            conn.close()
        csp = response.getheader("Content-Security-Policy") or ""
        assert response.getheader("X-Frame-Options") == "SAMEORIGIN", path
        assert "frame-ancestors 'self'" in csp and "default-src 'self'" in csp, path


@needs_server
@pytest.mark.slow
def test_clients_cannot_rerun_the_start_up_or_stop_the_server(served):
    """Recipe: ``trame.lifecycle.update("server_ready")`` re-printed the URL with its token
    (and opened a browser); ``application.exit`` stopped the server."""
    from vomkit.viewer.wsclient import CallError, ViewerClient

    async def run():
        async with await ViewerClient.open(served.url) as c:
            for method, args in (
                ("trame.lifecycle.update", ["server_ready"]),
                ("trame.lifecycle.update", ["server_bind"]),
                ("application.exit", []),
                ("trame.force.push", ["error"]),
            ):
                with pytest.raises(CallError, match="refused"):
                    await c.call(method, *args)
            await c.call("trame.lifecycle.update", "client_connected")  # the page's own

    _run(run())
    time.sleep(0.5)
    assert _log(served).count("vomkit view: serving") == 1
    assert served.proc.poll() is None  # still serving


@needs_browser
@pytest.mark.slow
@pytest.mark.browser
def test_a_page_on_another_local_port_cannot_frame_the_viewer(served, browser):
    """Recipe: a frame of the viewer inside a page on another local port (a click in it
    wrote vomkit-view.png). The browser refuses to show the viewer in the frame."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    page = f'<html><body><iframe src="{served.url}" width="800" height="600"></iframe></body>'

    class Evil(BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(page.encode())

        def log_message(self, *args):
            pass

    evil = ThreadingHTTPServer(("127.0.0.1", 0), Evil)
    thread = threading.Thread(target=evil.serve_forever, daemon=True)
    thread.start()
    ctx = browser.new_context()
    try:
        pg = ctx.new_page()
        pg.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
        pg.wait_for_timeout(3000)
        inner = [f for f in pg.frames if f != pg.main_frame]
        assert inner, "no frame"
        shown = [f for f in inner if f.url.startswith("http://127.0.0.1") and
                 f.evaluate("() => !!document.querySelector('#app')")]  # fmt: skip
        assert not shown, "the viewer's page was shown inside another site's frame"
    finally:
        ctx.close()
        evil.shutdown()
        evil.server_close()
