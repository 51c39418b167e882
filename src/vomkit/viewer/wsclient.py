"""A wslink client of a running ``vomkit view``, without a browser: for tests, benchmarks and
scripts that drive the server as a page would (or as a hostile client could).

:meth:`ViewerClient.open` connects to the viewer's WebSocket (``/ws``, with the ``Origin``
of the viewer's own address and its token when the URL has one), says wslink's hello and
reads the state; the client then keeps :attr:`~ViewerClient.state` as the server pushes it,
counts the frames, and :meth:`~ViewerClient.call` makes a call and returns its result (or
raises :class:`CallError` with the server's one-line message). Needs aiohttp and msgpack
(the ``viewer`` extra).
"""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit

#: wslink's default secret: what trame's page says in its hello.
SECRET = "wslink-secret"
FRAME_TOPIC = "trame.rca.topic.stream"
STATE_TOPIC = "trame.state.topic"


class CallError(Exception):
    """The server answered a call with an error: its ``code`` and one-line ``message``."""

    def __init__(self, code: int, message: str, data: Any = None):
        super().__init__(message)
        self.code, self.message, self.data = code, message, data


def ws_url(url: str) -> tuple[str, str]:
    """The viewer's page URL -> (its WebSocket URL, the ``Origin`` a page of it sends)."""
    parts = urlsplit(url)
    query = f"?{parts.query}" if parts.query else ""
    return f"ws://{parts.netloc}/ws{query}", f"http://{parts.netloc}"


class ViewerClient:
    """One WebSocket client (see the module). ``listeners``: callables ``(topic, result,
    t)`` called with each message the server publishes (``t``: ``time.monotonic()``)."""

    def __init__(self, session, ws):
        from wslink.chunking import UnChunker

        self._session, self.ws = session, ws
        self._unchunker = UnChunker()
        self._unchunker.set_max_message_size(1 << 30)
        self._ids = itertools.count(1)
        self._replies: dict[str, asyncio.Future] = {}
        self.state: dict[str, Any] = {}
        self.frames = 0
        self.frame_bytes = 0
        self.listeners: list[Callable[[str, Any, float], None]] = []
        self.closed = asyncio.Event()
        self._news = asyncio.Event()
        self._reader = asyncio.ensure_future(self._read())

    @classmethod
    async def open(
        cls, url: str, *, hello: bool = True, secret: str = SECRET, timeout: float = 20.0
    ) -> ViewerClient:
        """Connect to the viewer at ``url`` (its page's URL), say hello and read the state."""
        import aiohttp

        target, origin = ws_url(url)
        session = aiohttp.ClientSession()
        try:
            connect = session.ws_connect(
                target, headers={"Origin": origin}, max_msg_size=0,
                timeout=aiohttp.ClientWSTimeout(ws_close=timeout),
            )  # fmt: skip
            ws = await asyncio.wait_for(connect, timeout)
        except BaseException:
            await session.close()
            raise
        client = cls(session, ws)
        if hello:
            await client.call("wslink.hello", {"secret": secret}, system=True, timeout=timeout)
            reply = await client.call("trame.state.get", timeout=timeout)
            client.state.update(reply.get("state", {}))
        return client

    async def close(self) -> None:
        self._reader.cancel()
        await self.ws.close()
        await self._session.close()

    async def __aenter__(self) -> ViewerClient:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    # -- sending -------------------------------------------------------------------------

    async def send(self, method: str, *args, system: bool = False, rpcid: str = "") -> str:
        """Send a call without waiting for its answer; its id."""
        import msgpack
        from wslink.chunking import generate_chunks

        rpcid = rpcid or f"{'system' if system else 'rpc'}:c0:{next(self._ids)}"
        message = {"wslink": "1.0", "id": rpcid, "method": method, "args": list(args)}
        message["kwargs"] = {}
        for chunk in generate_chunks(msgpack.packb(message), 4 * 1024 * 1024):
            await self.ws.send_bytes(chunk)
        return rpcid

    async def call(self, method: str, *args, system: bool = False, timeout: float = 10.0):
        """Call ``method``; its result, or CallError; TimeoutError after ``timeout`` s."""
        rpcid = f"{'system' if system else 'rpc'}:c0:{next(self._ids)}"
        future = asyncio.get_running_loop().create_future()
        self._replies[rpcid] = future
        try:
            await self.send(method, *args, rpcid=rpcid)
            return await asyncio.wait_for(future, timeout)
        finally:
            self._replies.pop(rpcid, None)

    async def update(self, **changes) -> None:
        """Change state keys as the page does (``trame.state.update``): in its own state
        first, then on the server (which puts back what it refuses)."""
        self.state.update(changes)
        await self.call("trame.state.update", [{"key": k, "value": v} for k, v in changes.items()])

    # -- receiving -----------------------------------------------------------------------

    async def _read(self) -> None:
        import aiohttp

        try:
            async for msg in self.ws:
                if msg.type != aiohttp.WSMsgType.BINARY:
                    continue
                message = self._unchunker.process_chunk(msg.data)
                if message is not None:
                    self._dispatch(message, time.monotonic())
        finally:
            self.closed.set()
            self._news.set()
            for future in self._replies.values():
                if not future.done():
                    future.set_exception(ConnectionError("the connection closed"))

    def _dispatch(self, message: dict, t: float) -> None:
        rpcid = str(message.get("id", ""))
        if rpcid.startswith("publish:"):
            topic = rpcid.split(":")[1]
            result = message.get("result")
            if topic == STATE_TOPIC and isinstance(result, dict):
                self.state.update(result)
            elif topic == FRAME_TOPIC and isinstance(result, dict):
                self.frames += 1
                self.frame_bytes += len(result.get("content") or b"")
            for listener in self.listeners:
                listener(topic, result, t)
        future = self._replies.get(rpcid)
        if future is not None and not future.done():
            if "error" in message:
                e = message["error"] or {}
                future.set_exception(CallError(e.get("code"), e.get("message"), e.get("data")))
            else:
                future.set_result(message.get("result"))
        self._news.set()

    async def wait_for(self, predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
        """Wait until ``predicate()`` holds (checked at each message); whether it did."""
        end = time.monotonic() + timeout
        while not predicate():
            left = end - time.monotonic()
            if left <= 0 or self.closed.is_set():
                return predicate()
            self._news.clear()
            try:
                await asyncio.wait_for(self._news.wait(), left)
            except asyncio.TimeoutError:
                return predicate()
        return True
