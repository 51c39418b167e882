"""Soak of ``vomkit view``: clients changing a setting while a junk client attacks it.

A real ``vomkit view`` (the phantom, ``--size`` square frames) on 127.0.0.1 in a subprocess,
and in this process ``--clients`` wslink clients (:mod:`vomkit.viewer.wsclient`, no browser)
and one junk client, for ``--seconds``:

- each client changes ``halo_weight`` to a value no other change uses, waits for a frame
  asked for after its change (the ``asked`` time of the server's ``frame_timing``, on the
  same clock): its **change-to-frame** time; then it looks at the frame for ``--pause``
  seconds (uniformly between the two, 0.5 to 1.5 by default), as a user trying settings
  does (eight of them on one viewer: some eight changes a second);
- the junk client, a process of its own, sends in turn as fast as the server reads it:
  new 200 KB state keys, new area names (``trame.rca.drop``) and event types
  (``trame.rca.event``), values of a type no key has (null, long texts, nested lists and
  objects) for every key, the server's own lifecycle events, ``application.exit``, unknown
  triggers, 100 KB error reports, text frames, chunk headers announcing huge messages
  (which close its connection: it reconnects), and it leaves behind clients that never
  read and half-open connections.

Before and after that, each client alone (the others connected and idle) makes half of
``--unloaded`` changes, with the same pauses: its unloaded change-to-frame time (both
halves, as the shared machine's own load drifts). The checks: the server's resident
memory after the soak stays within ``RSS_BUDGET_MIB`` of its start (after the first
unloaded half), no change goes without its frame, and every client's median
change-to-frame under load stays within ``LATENCY_RATIO`` times its unloaded median. The
report (``--json``) gives each client's figures, the RSS, the junk sent, the server's CPU
seconds and the machine's load.

    python benchmarks/bench_viewer_soak.py [--clients 8] [--seconds 60] [--size 256]
        [--unloaded 12] [--pause 0.5,1.5] [--no-junk] [--json out.json]

``tests/test_viewer_soak.py`` runs a short version (:func:`soak` with fewer clients and
seconds).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import math
import os
import random
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import urlsplit

from vomkit.outputs import write_text_atomic
from vomkit.viewer.headless import viewer_process
from vomkit.viewer.wsclient import CallError, ViewerClient

RSS_BUDGET_MIB = 50.0
LATENCY_RATIO = 2.0
#: Seconds a client waits for the frame of its change before it counts as lost.
FRAME_TIMEOUT_S = 10.0
#: Seconds a client looks at a frame before its next change (uniform between the two).
PAUSE_S = (0.5, 1.5)


def rss_mib(pid: int) -> float:
    """Resident set size of process ``pid`` in MiB (``VmRSS`` of ``/proc/PID/status``);
    NaN once it has exited."""
    with contextlib.suppress(OSError):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return math.nan


def cpu_s(pid: int) -> float:
    """CPU seconds (user and system) process ``pid`` has used (``/proc/PID/stat``); NaN
    once it has exited."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Changer:
    """One client moving ``halo_weight``: the seconds from each change to the first frame
    asked for after it."""

    values = itertools.count()

    def __init__(self, client: ViewerClient):
        self.client = client
        self.asked: list[tuple[float, float]] = []  # (wall ms asked, monotonic arrival)
        client.listeners.append(self._on_publish)

    def _on_publish(self, topic: str, result, t: float) -> None:
        if topic == "trame.state.topic" and isinstance(result, dict) and result.get("frame_timing"):
            with contextlib.suppress(ValueError, TypeError, KeyError):
                self.asked.append((float(json.loads(result["frame_timing"])["asked"]), t))

    async def change(self) -> float | None:
        """One change and its change-to-frame seconds (None: no frame in time)."""
        weight = (next(Changer.values) % 1999 + 1) / 100  # unique in (0, 20)
        n = len(self.asked)
        sent_wall, sent = time.time() * 1000.0, time.monotonic()
        try:
            await self.client.update(halo_weight=weight)
        except (OSError, CallError, asyncio.TimeoutError):  # refused, or the server is gone
            await asyncio.sleep(0.1)
            return None

        def done() -> bool:
            return any(asked >= sent_wall - 1.0 for asked, _ in self.asked[n:])

        if not await self.client.wait_for(done, FRAME_TIMEOUT_S):
            return None
        arrival = next(t for asked, t in self.asked[n:] if asked >= sent_wall - 1.0)
        return arrival - sent


def _junk_calls(blob: str, keys: list[str], n: int) -> list[tuple]:
    """The junk client's calls, round ``n``: one large one (in turn: a new 200 KB state key,
    a new 50 KB area name, a new 50 KB event type, a 100 KB error report), then small ones."""
    # of a type no key has: every one is refused (a client sending good values at a high
    # rate is a user keeping the server busy, which SECURITY.md leaves out)
    wrong = [None, "x" * 5000, [1, [2]], {"a": {"b": 1}}]
    large = [
        ("trame.state.update", [{"key": f"junk{n}", "value": blob}]),
        ("trame.rca.drop", f"area{n}{blob[:50_000]}", 1),
        ("trame.rca.event", "vomkit_view", "x", {"type": f"Type{n}Press{blob[:50_000]}"}),
        ("trame.error.client", blob[:100_000]),
    ]
    return [
        large[n % len(large)],
        ("trame.state.update", [{"key": f"new{n}", "value": n}]),
        ("trame.rca.drop", f"area{n}", 1),
        ("trame.rca.event", "vomkit_view", "x", {"type": f"Type{n}Press"}),
        *(("trame.state.update", [{"key": k, "value": wrong[n % len(wrong)]}]) for k in keys[:8]),
        ("trame.state.update", [{"key": keys[n % len(keys)], "value": wrong[n % len(wrong)]}]),
        ("trame.lifecycle.update", "server_ready"),
        ("application.exit",),
        ("trame.trigger", "no_such_trigger", [], {}),
    ]


async def _stalled(url: str) -> socket.socket:
    """A client past the hello that never reads (left open until the server drops it)."""
    from vomkit.viewer.wsclient import SECRET

    parts = urlsplit(url)
    loop = asyncio.get_running_loop()
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.setblocking(False)
    await loop.sock_connect(sock, (parts.hostname, parts.port))
    head = (
        f"GET /ws HTTP/1.1\r\nHost: {parts.netloc}\r\nOrigin: http://{parts.netloc}\r\n"
        "Upgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    await loop.sock_sendall(sock, head.encode())
    await asyncio.sleep(0.2)
    import msgpack
    from wslink.chunking import generate_chunks

    hello = {"wslink": "1.0", "id": "system:c0:0", "method": "wslink.hello",
             "args": [{"secret": SECRET}], "kwargs": {}}  # fmt: skip
    for chunk in generate_chunks(msgpack.packb(hello), 0):
        mask = b"\x00\x00\x00\x00"  # a zero mask: the payload as it is
        await loop.sock_sendall(sock, bytes([0x82, 0x80 | len(chunk)]) + mask + chunk)
    return sock


async def _half_open(url: str) -> socket.socket:
    """A connection that never finishes its request headers."""
    parts = urlsplit(url)
    loop = asyncio.get_running_loop()
    sock = socket.socket()
    sock.setblocking(False)
    await loop.sock_connect(sock, (parts.hostname, parts.port))
    await loop.sock_sendall(sock, f"GET / HTTP/1.1\r\nHost: {parts.netloc}\r\nX: ".encode())
    return sock


async def junk_client(url: str, keys: list[str], end: float, out: dict) -> None:
    """Send junk until ``end`` (monotonic); counts in ``out``."""
    blob = "j" * 200_000
    left: list[socket.socket] = []
    n = 0
    try:
        while time.monotonic() < end:
            try:
                async with await ViewerClient.open(url) as c:
                    out["connects"] += 1
                    while time.monotonic() < end and not c.closed.is_set():
                        n += 1
                        for method, *args in _junk_calls(blob, keys, n):
                            await c.send(method, *args)
                            out["sent"] += 1
                            await asyncio.sleep(0.005)
                        if n % 10 == 0:  # text frames
                            await c.ws.send_str("garbage " * 10_000)
                            out["sent"] += 1
                        if n % 25 == 0:  # announces 4 GiB: the server closes the connection
                            await c.ws.send_bytes((7).to_bytes(4, "little") * 2 + b"\xff" * 4)
                            out["sent"] += 1
                        if n % 20 == 0 and len(left) < 40:
                            left.append(await _stalled(url))
                            left.append(await _half_open(url))
            except (OSError, asyncio.TimeoutError, CallError, ConnectionError):
                out["closed"] += 1
                await asyncio.sleep(0.05)
    finally:
        for s in left:
            s.close()


async def run_soak(
    url: str,
    pid: int,
    clients: int,
    seconds: float,
    unloaded: int,
    junk_on: bool = True,
    pause: tuple[float, float] = PAUSE_S,
) -> dict:
    """The soak against the viewer at ``url`` (server process ``pid``): the raw figures."""
    opened = [await ViewerClient.open(url, timeout=60) for _ in range(clients)]
    try:
        assert await opened[0].wait_for(lambda: opened[0].state.get("settled") is True, 180)
        changers = [Changer(c) for c in opened]
        keys = [k for k in opened[0].state if not k.startswith("trame__")][:60]
        for ch in changers:  # warm: the first changes re-shade kept buffers
            await ch.change()
        rng = random.Random(len(changers))

        async def alone(n: int) -> list[list[float]]:
            """``n`` changes of each client alone, with the same pauses (a CPU that idles
            between changes wakes more slowly than one kept busy)."""
            out = []
            for ch in changers:
                lat = []
                for _ in range(n):
                    lat.append(await ch.change())
                    await asyncio.sleep(rng.uniform(*pause))
                out.append([x for x in lat if x is not None])
            return out

        before = await alone(unloaded // 2)
        rss_start, cpu_start, load_start = rss_mib(pid), cpu_s(pid), os.getloadavg()[0]
        junk = {"connects": 0, "sent": 0, "closed": 0}
        end = time.monotonic() + seconds
        rss_max = [rss_start]

        async def watch():
            while time.monotonic() < end:
                rss = rss_mib(pid)
                if rss > rss_max[0]:  # NaN (the server is gone) is never larger
                    rss_max[0] = rss
                await asyncio.sleep(0.5)

        async def user(ch: Changer, seed: int) -> list:
            rng, lat = random.Random(seed), []
            while time.monotonic() < end:
                lat.append(await ch.change())
                await asyncio.sleep(rng.uniform(*pause))
            return lat

        junker = None
        if junk_on:  # a process of its own at the lowest priority, as an attacker on
            # another machine: its own CPU time is not the server's (handling its junk is)
            cmd = ["nice", "-n", "19", sys.executable, __file__, "--junk", url]
            cmd += ["--seconds", str(seconds)]
            junker = await asyncio.create_subprocess_exec(
                *cmd, *(a for k in keys for a in ("--key", k)), stdout=asyncio.subprocess.PIPE
            )
        loaded = await asyncio.gather(*(user(ch, i) for i, ch in enumerate(changers)), watch())
        if junker is not None:
            out, _ = await asyncio.wait_for(junker.communicate(), 60)
            junk.update(json.loads(out.decode().strip().splitlines()[-1]))
        server_cpu = cpu_s(pid) - cpu_start
        load_end = os.getloadavg()[0]
        await asyncio.sleep(1.0)
        rss_end = rss_mib(pid)
        frames = [c.frames for c in opened]
        after = await alone(unloaded - unloaded // 2)  # the machine's load drifts: both
    finally:
        for c in opened:
            await c.close()
    return {
        "unloaded": [b + a for b, a in zip(before, after, strict=True)],
        "loaded": loaded[:clients],
        "rss_start": rss_start,
        "rss_end": rss_end,
        "rss_max": rss_max[0],
        "junk": junk,
        "frames": frames,
        "server_cpu_s": server_cpu,
        "pause": pause,
        "loadavg": (load_start, load_end),
    }


def report(raw: dict, clients: int, seconds: float) -> dict:
    """The soak's figures and whether it passed (:data:`RSS_BUDGET_MIB`,
    :data:`LATENCY_RATIO`)."""
    rows = []
    for i, (base, loaded) in enumerate(zip(raw["unloaded"], raw["loaded"], strict=True)):
        got = [x for x in loaded if x is not None]
        b = statistics.median(base) if base else float("nan")
        m = statistics.median(got) if got else float("inf")
        rows.append({
            "client": i,
            "unloaded_median_ms": round(b * 1000, 1),
            "loaded_median_ms": round(m * 1000, 1),
            "ratio": round(m / b, 2) if b else None,
            "changes": len(loaded),
            "lost": len(loaded) - len(got),
        })  # fmt: skip
    growth = raw["rss_end"] - raw["rss_start"]
    ok_latency = all(r["ratio"] is not None and r["ratio"] <= LATENCY_RATIO for r in rows)
    ok_lost = all(r["lost"] == 0 for r in rows)
    return {
        "clients": clients,
        "seconds": seconds,
        "pause_s": list(raw["pause"]),
        "per_client": rows,
        "worst_ratio": max(r["ratio"] or float("inf") for r in rows),
        "rss_start_mib": round(raw["rss_start"], 1),
        "rss_end_mib": round(raw["rss_end"], 1),
        "rss_max_mib": round(raw["rss_max"], 1),
        "rss_growth_mib": round(growth, 1),
        "junk": raw["junk"],
        "frames_per_client": raw["frames"],
        "server_cpu_s_under_load": round(raw["server_cpu_s"], 1),
        "machine_load_1min": [round(x, 1) for x in raw["loadavg"]],
        "passed": growth <= RSS_BUDGET_MIB and ok_latency and ok_lost,
    }


def soak(
    clients: int = 8,
    seconds: float = 60.0,
    size: int = 256,
    unloaded: int = 12,
    junk: bool = True,
    pause: tuple[float, float] = PAUSE_S,
) -> dict:
    """Run the soak against a fresh ``vomkit view``; :func:`report`'s dict (and the server
    log's tail as ``log_tail``)."""
    with tempfile.TemporaryDirectory(prefix="vomkit-soak-") as tmp:
        folder = Path(tmp)
        with viewer_process(folder, size, timeout_s=120) as server:
            raw = asyncio.run(
                run_soak(server.url, server.proc.pid, clients, seconds, unloaded, junk, pause)
            )
            alive = server.proc.poll() is None
        out = report(raw, clients, seconds)
        log = (folder / "server.log").read_text(errors="replace")
    out["server_alive"] = alive
    out["tracebacks"] = log.count("Traceback")
    out["log_bytes"] = len(log)
    out["log_tail"] = log[-1500:]
    out["passed"] = out["passed"] and alive and out["tracebacks"] == 0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=8, help="clients changing a setting (8)")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the soak (60 s)")
    ap.add_argument("--size", type=int, default=256, help="frame edge in pixels (256)")
    ap.add_argument("--unloaded", type=int, default=12, help="unloaded changes per client (12)")
    ap.add_argument("--no-junk", action="store_true", help="leave the junk client out")
    ap.add_argument("--pause", default="0.5,1.5", help="seconds between changes: LO,HI")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    ap.add_argument("--junk", metavar="URL", help=argparse.SUPPRESS)  # the junk process
    ap.add_argument("--key", action="append", default=[], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.junk:
        counts = {"connects": 0, "sent": 0, "closed": 0}
        end = time.monotonic() + args.seconds
        asyncio.run(junk_client(args.junk, args.key or ["halo_size"], end, counts))
        counts["cpu_s"] = round(time.process_time(), 1)
        print(json.dumps(counts), flush=True)
        return 0
    lo, hi = (float(x) for x in args.pause.split(","))
    out = soak(args.clients, args.seconds, args.size, args.unloaded, not args.no_junk, (lo, hi))
    tail = out.pop("log_tail")
    print(json.dumps(out, indent=1))
    if not out["passed"]:
        print(f"soak failed; the server log ends:\n{tail}", file=sys.stderr)
    if args.json:
        write_text_atomic(Path(args.json), json.dumps(out, indent=1) + "\n")
    return 0 if out["passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
