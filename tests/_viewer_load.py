"""The load on ``vomkit view`` of ``test_viewer_security``'s load test, on 127.0.0.1 only:
browser pages moving a slider without pause while a raw WebSocket client sends malformed
messages (:func:`run_load`).

Bounded in time: ``VOMKIT_LOAD_SECONDS`` (default 20, for a 2-core CI; the full check is
8 pages for 60 s: ``VOMKIT_LOAD_SECONDS=60``), ``VOMKIT_LOAD_PAGES`` (default 8), all
pages in one Chromium.
"""

from __future__ import annotations

import asyncio
import json
import os
import time
from pathlib import Path

from vomkit.viewer.headless import CHROMIUM, CHROMIUM_ARGS

LOAD_SECONDS = float(os.environ.get("VOMKIT_LOAD_SECONDS", "20"))
PAGES = int(os.environ.get("VOMKIT_LOAD_PAGES", "8"))
#: RSS the server may gain over the load (MiB): frames, JIT and sockets come and go; a
#: queue of requests or frames would grow without bound instead.
RSS_GROWTH_MIB = 150.0
#: The slowest frame (seconds) after a slider move, with every page and the bad client busy.
MAX_LATENCY_S = 10.0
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
        box = await track.bounding_box()
        out["ready"] += 1
        while "end" not in out:
            await asyncio.sleep(0.05)
        step = index
        while time.monotonic() < out["end"]:
            before = _frames(await page.locator(".vk-frames").text_content())
            x = box["x"] + (0.1 + 0.8 * ((step * 37) % 100) / 100) * box["width"]
            t0 = time.monotonic()
            await page.mouse.click(x, box["y"] + box["height"] / 2)
            await page.wait_for_function(
                f"() => parseInt(document.querySelector('.vk-frames').textContent) > {before}",
                timeout=MAX_LATENCY_S * 1000,
            )
            out["latency"].append(time.monotonic() - t0)
            out["queued"].append(int(await page.locator(".vk-queued").text_content() or 0))
            step += 1
    finally:
        await ctx.close()


async def _bad_client(port: int, deadline: float, out: dict) -> None:
    """A WebSocket client sending garbage: text, binary noise, a frame over the size limit,
    JSON-RPC to unknown methods and with bad arguments. Reconnects when closed."""
    import aiohttp

    origin = f"http://127.0.0.1:{port}"
    junk = [
        "garbage {{{",
        json.dumps({"wslink": "1.0", "id": "rpc:1", "method": "no.such.method", "args": []}),
        json.dumps(
            {
                "wslink": "1.0",
                "id": "rpc:2",
                "method": "trame.state.update",
                "args": [[{"key": "halo_size", "value": "x" * 1000}]],
            }
        ),  # fmt: skip
        json.dumps({"wslink": "1.0", "id": "rpc:3", "method": "trame.trigger", "args": [7]}),
        b"\x00\xff" * 512,
        b"\x93" * 50_000,
        "x" * (6 * 1024 * 1024),  # over wslink's 4 MiB message limit: the server closes
    ]
    async with aiohttp.ClientSession() as session:
        while time.monotonic() < deadline:
            try:
                async with session.ws_connect(
                    f"ws://127.0.0.1:{port}/ws",
                    headers={"Origin": origin},
                    timeout=aiohttp.ClientWSTimeout(ws_close=5),
                ) as ws:
                    out["connects"] += 1
                    for msg in junk:
                        if time.monotonic() >= deadline or ws.closed:
                            break
                        await (ws.send_bytes(msg) if isinstance(msg, bytes) else ws.send_str(msg))
                        out["sent"] += 1
                        await asyncio.sleep(0.05)
            except (aiohttp.ClientError, asyncio.TimeoutError, ConnectionError):
                out["closed"] += 1  # the server dropped it (e.g. the oversized frame)
                await asyncio.sleep(0.2)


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
