"""The load on ``vomkit view`` of ``test_viewer_security``'s load test, on 127.0.0.1 only:
browser pages moving a slider without pause while a raw WebSocket client sends malformed
messages (:func:`run_load`).

Bounded in time: ``VOMKIT_LOAD_SECONDS`` (default 20) and ``VOMKIT_LOAD_PAGES`` (default
6), sized for a 2-core CI; the full check is ``VOMKIT_LOAD_PAGES=8 VOMKIT_LOAD_SECONDS=60``.
All pages share one Chromium.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import time
from pathlib import Path

from vomkit.viewer.headless import CHROMIUM, CHROMIUM_ARGS
from vomkit.viewer.state import SLIDERS

LOAD_SECONDS = float(os.environ.get("VOMKIT_LOAD_SECONDS", "20"))
PAGES = int(os.environ.get("VOMKIT_LOAD_PAGES", "6"))
#: RSS the server may gain over the load (MiB): frames, JIT and sockets come and go; a
#: queue of requests or frames would grow without bound instead.
RSS_GROWTH_MIB = 150.0
#: The slowest frame (seconds) after a slider move, with every page and the bad client busy
#: (8 pages on 2 cores: a few seconds; the bound is for "still answering").
MAX_LATENCY_S = 20.0
SHUTDOWN_S = 10.0


def rss_mib(pid: int) -> float:
    """Resident set size of process ``pid`` in MiB (``VmRSS`` of ``/proc/PID/status``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for {pid}")


def _frames(text: str | None) -> int:
    return int((text or "0").split()[0])


async def _slider_page(browser, url: str, index: int, out: dict) -> None:
    """One page: once every page is loaded, click along the halo-size slider until
    ``out["end"]``; after each click, the seconds until a newer frame is shown."""
    ctx = await browser.new_context(viewport={"width": 1280, "height": 1000})
    try:
        page = await ctx.new_page()
        page.set_default_timeout(30_000)
        await page.goto(url)
        await page.wait_for_selector(".vk-area img", state="attached")
        await page.wait_for_function(
            "() => (document.querySelector('.vk-frames')?.textContent || '').includes('settled')"
        )
        track = page.locator(".vk-halo-size .v-slider-track")
        await track.scroll_into_view_if_needed()
        box = await track.bounding_box()
        out["ready"] += 1
        while "end" not in out:
            await asyncio.sleep(0.05)
        step = index
        lo, hi, _ = SLIDERS["halo_size"]
        while time.monotonic() < out["end"]:
            step += 1
            value = lo + 1 + (index * 7 + step * 13) % (hi - lo - 1)  # inside the track
            current = await page.evaluate("() => window.trame.state.get('halo_size')")
            if abs(value - current) < 10:
                continue  # a click on (or next to) the thumb changes nothing: no frame
            before = _frames(await page.locator(".vk-frames").text_content())
            x = box["x"] + (value - lo) / (hi - lo) * box["width"]
            t0 = time.monotonic()
            await page.mouse.click(x, box["y"] + box["height"] / 2)
            await page.wait_for_function(
                f"() => parseInt(document.querySelector('.vk-frames').textContent) > {before}",
                timeout=MAX_LATENCY_S * 1000,
                polling=20,  # not requestAnimationFrame: throttled for pages in the back
            )
            out["latency"].append(time.monotonic() - t0)
            out["queued"].append(int(await page.locator(".vk-queued").text_content() or 0))
    finally:
        await ctx.close()


def _rpc(n: int, method: str, *args) -> list[bytes]:
    """A wslink message (msgpack, in wslink's chunks)."""
    import msgpack
    from wslink.chunking import generate_chunks

    rpc = {"wslink": "1.0", "id": f"{'system' if method == 'wslink.hello' else 'rpc'}:c0:{n}",
           "method": method, "args": list(args), "kwargs": {}}  # fmt: skip
    return list(generate_chunks(msgpack.packb(rpc), 0))


def _header(key: int, offset: int, size: int) -> bytes:
    """A chunk header announcing a message of ``size`` bytes (and no content)."""
    return b"".join(v.to_bytes(4, "little") for v in (key, offset, size))


def _junk() -> list[str | bytes | list[bytes]]:
    """What the bad client sends, in order, on each connection."""
    state = [
        {"key": "halo_size", "value": math.nan},
        {"key": "halo_size", "value": 10**12},
        {"key": "shift", "value": math.inf},
        {"key": "viewport", "value": "huge"},
        {"key": "display", "value": {"x": [1, 2]}},
        {"key": "png_path", "value": "../../escape.png"},
        {"key": "vicinity_operator", "value": None},
    ]
    return [
        "garbage {{{",
        json.dumps({"wslink": "1.0", "id": "rpc:1", "method": "no.such.method", "args": []}),
        b"\x00\xff" * 512,
        _rpc(0, "wslink.hello", {"secret": "wrong"}),
        _rpc(1, "wslink.hello", {"secret": "wslink-secret"}),  # wslink's default: accepted
        _rpc(2, "no.such.method", 1, 2),
        _rpc(3, "trame.state.update", "not a list"),
        _rpc(4, "trame.state.update", [{"no": "key"}]),
        *(_rpc(5 + k, "trame.state.update", [change]) for k, change in enumerate(state)),
        _rpc(20, "trame.trigger", "no_such_trigger", [], {}),
        [_header(1000 + k, 0, 200_000) for k in range(12)],  # unfinished messages pile up
        _header(7, 0, 0xFFFFFFF0),  # announces 4 GiB
        b"\x93" * 50_000,
        "x" * (6 * 1024 * 1024),  # over the 4 MiB frame limit: the server closes
    ]


def _closes(msg) -> bool:
    """Whether the server is expected to drop the connection on ``msg``: binary that is
    not a valid chunk, or a frame over the size limit."""
    return isinstance(msg, list) and len(msg) > 1 or isinstance(msg, bytes) or len(msg) > 1e6


async def _closed(ws, wait_s: float) -> bool:
    """Read what the server sends for ``wait_s``; whether it closed the connection."""
    from aiohttp import WSMsgType

    end = time.monotonic() + wait_s
    while (left := end - time.monotonic()) > 0:
        try:
            reply = await ws.receive(timeout=left)
        except asyncio.TimeoutError:
            return False
        if reply.type in (WSMsgType.CLOSE, WSMsgType.CLOSING, WSMsgType.CLOSED, WSMsgType.ERROR):
            return True
    return False


async def _bad_client(port: int, deadline: float, out: dict) -> None:
    """A WebSocket client sending garbage: text, binary noise, JSON-RPC to unknown methods
    and with bad arguments (also after wslink's hello), headers announcing huge or many
    unfinished messages, a frame over the size limit. Reconnects when closed."""
    import aiohttp

    origin = f"http://127.0.0.1:{port}"
    junk = _junk()
    async with aiohttp.ClientSession() as session:
        start = 0
        while time.monotonic() < deadline:
            try:
                async with session.ws_connect(
                    f"ws://127.0.0.1:{port}/ws",
                    headers={"Origin": origin},
                    timeout=aiohttp.ClientWSTimeout(ws_close=5),
                ) as ws:
                    out["connects"] += 1
                    if start:  # after a drop, say hello again before the rest
                        for chunk in junk[4]:
                            await ws.send_bytes(chunk)
                    for msg in junk[start:]:
                        if time.monotonic() >= deadline or ws.closed:
                            break
                        start = (start + 1) % len(junk)  # a new connection goes on from there
                        for part in msg if isinstance(msg, list) else [msg]:
                            send = ws.send_bytes if isinstance(part, bytes) else ws.send_str
                            await send(part)
                        out["sent"] += 1
                        if await _closed(ws, 1.0 if _closes(msg) else 0.05):
                            out["closed"] += 1
                            break
            except (aiohttp.ClientError, asyncio.TimeoutError, ConnectionError):
                out["closed"] += 1  # the server dropped it while it was sent
                await asyncio.sleep(0.1)


async def run_load(url: str, port: int, pid: int) -> dict:
    """Load the viewer at ``url`` (server process ``pid``) for :data:`LOAD_SECONDS` once its
    pages are loaded; the raw figures (latencies, queued samples, RSS at the start, the bad
    client's counts, seconds)."""
    from playwright.async_api import async_playwright

    out = {"latency": [], "queued": [], "ready": 0, "connects": 0, "sent": 0, "closed": 0}
    async with async_playwright() as p:
        browser = await p.chromium.launch(
            executable_path=CHROMIUM, args=CHROMIUM_ARGS, timeout=30_000
        )
        try:
            setup = time.monotonic() + 90  # the pages load, then the load runs
            pages = asyncio.gather(*(_slider_page(browser, url, i, out) for i in range(PAGES)))
            while out["ready"] < PAGES and time.monotonic() < setup and not pages.done():
                await asyncio.sleep(0.1)
            out["rss_start"] = rss_mib(pid)
            t0 = time.monotonic()
            out["end"] = t0 + LOAD_SECONDS
            bad = asyncio.ensure_future(_bad_client(port, out["end"], out))
            await asyncio.gather(pages, bad)
            out["seconds"] = time.monotonic() - t0
        finally:
            await browser.close()
    return out
