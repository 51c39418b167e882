"""The viewer's WebSocket and HTTP server: wslink's aiohttp backend, with bounds.

As shipped (checked with wslink 2.7.0, trame-server 4.2.0, trame-rca 2.11.8 and aiohttp
3.14.5), wslink's aiohttp backend

- sends every message to every client in turn, on one path under one lock, waiting for
  each socket to drain: one client that stops reading holds up every other client's
  replies and frames, and the heartbeat cannot drop it (closing waits on the same drain);
- runs any registered method for any client that said hello (:mod:`~vomkit.viewer.gate`
  says which), sends a failed call's whole Python traceback back, logs each unexpected
  text frame whole, and lets a malformed message end the connection with a traceback;
- holds a connection that has not finished its request headers for an hour (aiohttp's
  keep-alive timeout), with no cap on connections.

:func:`install` replaces, in this process, the two classes of ``wslink.backends.aiohttp``
that its ``create_webserver`` builds the server from (so every trame server started
afterwards uses them) by the subclasses here:

- :class:`GuardedHandler`, the WebSocket handler: each client has its own
  :class:`~vomkit.viewer.outbox.Outbox` (the newest frame only; bounded) and a task that
  sends it; a client whose outbox overflows, or whose socket takes no data for
  :data:`SEND_STALL_S`, is dropped (its connection aborted, which frees its socket even with
  data unsent). A message is checked by the viewer's :class:`~vomkit.viewer.gate.Gate`
  before trame sees it; refused state changes are put back on that client and shown in the
  page; errors go back as one line; log lines are bounded (:mod:`~vomkit.viewer.logs`); a
  WebSocket frame over :data:`MAX_FRAME_BYTES` closes the connection; a client sending
  more than :class:`Intake` allows (a refused message counts as :data:`REFUSED_COST`) is
  read more slowly.
- :class:`GuardedServer`, the web server: aiohttp's keep-alive timeout is the header
  timeout, and every connection passes :mod:`~vomkit.viewer.connections` first.

The tests check the behaviour (``tests/test_viewer_harden.py``), not these classes.
"""

from __future__ import annotations

import asyncio
import inspect
import logging
import os
import time
import uuid
import weakref
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import VomkitError
from .connections import HEADER_TIMEOUT_S, ConnectionLimits, guarded_factory
from .gate import Gate
from .logs import one_line
from .messages import MAX_MESSAGE_BYTES, bound_messages
from .outbox import Outbox

#: Seconds a client's socket may take no data while a message waits for it; then it is
#: dropped. A chunk is at most wslink's 4 MiB: a client must read 0.4 MB/s or more.
SEND_STALL_S = 10.0
#: The largest WebSocket frame a client may send (a chunk of the largest message).
MAX_FRAME_BYTES = MAX_MESSAGE_BYTES + 12
#: The topic of trame-rca's frames: one waiting per area and client (the newest).
FRAME_TOPIC = "trame.rca.topic.stream"
#: What one client's messages may cost the server: messages and bytes a second, and the
#: burst above that. A page sends a few hundred bytes a message, at most some 150 a second
#: while the mouse drags; a client sending more is read more slowly (it waits).
INTAKE_MESSAGES_S = (400.0, 800.0)
INTAKE_BYTES_S = (256.0 * 1024.0, 2.0 * 1024.0 * 1024.0)
#: What a refused message costs beyond its own count: a page sends none; a client sending
#: only junk gets some 36 through a second (after a burst of 72).
REFUSED_COST = 10.0

log = logging.getLogger("wslink.vomkit")


class Intake:
    """Two token buckets (messages, bytes) for one client's incoming messages:
    :meth:`wait_s` is how long to wait before reading the next one."""

    def __init__(self, messages=INTAKE_MESSAGES_S, size=INTAKE_BYTES_S, clock=time.monotonic):
        (self.rate_m, self.burst_m), (self.rate_b, self.burst_b) = messages, size
        self.clock = clock
        self.m, self.b, self.at = self.burst_m, self.burst_b, clock()

    def wait_s(self, nbytes: int, refused: int = 0) -> float:
        """Count one message of ``nbytes`` (which had ``refused`` calls or changes refused);
        seconds until both buckets are out of debt."""
        now = self.clock()
        dt, self.at = now - self.at, now
        cost = 1.0 + REFUSED_COST * refused
        self.m = min(self.burst_m, self.m + dt * self.rate_m) - cost
        self.b = min(self.burst_b, self.b + dt * self.rate_b) - nbytes
        return max(0.0, -self.m / self.rate_m, -self.b / self.rate_b)


@dataclass(frozen=True)
class Guard:
    """What one viewer lets its clients do: its ``gate``, and ``refused(lines)``, which
    shows refused state changes in the page (on the server's loop)."""

    gate: Gate
    refused: Callable[[list[str]], None]


_GUARDS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def guard(server, gate: Gate, refused: Callable[[list[str]], None]) -> None:
    """Check the messages of trame ``server``'s clients with ``gate``."""
    _GUARDS[server] = Guard(gate, refused)


def install() -> None:
    """Make wslink's aiohttp backend build :class:`GuardedServer` and
    :class:`GuardedHandler` from now on (in this process), and bound its messages
    (:func:`~vomkit.viewer.messages.bound_messages`)."""
    from wslink.backends import aiohttp as backend

    bound_messages()
    handler, server = _classes()
    backend.AioHttpWsHandler = handler
    backend.WebAppServer = server


_CLASSES: tuple | None = None


def _classes():
    """The two subclasses (built once, on first use: they need wslink and aiohttp)."""
    global _CLASSES
    if _CLASSES is None:
        _CLASSES = _build()
    return _CLASSES


def _build():
    import aiohttp
    import msgpack
    from aiohttp import web
    from wslink.backends import aiohttp as backend
    from wslink.chunking import generate_chunks
    from wslink.protocol import (
        AUTHENTICATION_ERROR,
        EXCEPTION_ERROR,
        MAX_MSG_SIZE,
        METHOD_NOT_FOUND,
        RESULT_SERIALIZE_ERROR,
    )

    base_handler = getattr(backend.AioHttpWsHandler, "_vomkit_base", backend.AioHttpWsHandler)
    base_server = getattr(backend.WebAppServer, "_vomkit_base", backend.WebAppServer)

    class GuardedHandler(base_handler):
        _vomkit_base = base_handler

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.outboxes: dict[str, Outbox] = {}
            self.transports: dict[str, asyncio.Transport] = {}
            self.refusals: dict[str, int] = {}  # per client, since its last message
            self.dropped = 0

        def _guard(self) -> Guard | None:
            server = getattr(self.serverProtocol, "server", None)
            return None if server is None else _GUARDS.get(server)

        # -- the connection ------------------------------------------------------------

        async def handleWsRequest(self, request):
            client_id = uuid.uuid4().hex
            ws = web.WebSocketResponse(
                max_msg_size=MAX_FRAME_BYTES,
                heartbeat=backend.HEART_BEAT,
                compress=self.web_app.ws_compress,
            )
            self.connections[client_id] = ws
            self.outboxes[client_id] = outbox = Outbox()
            if request.transport is not None:
                self.transports[client_id] = request.transport
            self.web_app.shutdown_cancel()
            sender, connected = None, False
            try:
                await ws.prepare(request)
                sender = asyncio.ensure_future(self._send_all(client_id, ws, outbox))
                await self.onConnect(request, client_id)
                connected = True
                intake = Intake()
                async for msg in ws:
                    self.refusals[client_id] = 0
                    await self.onMessage(backend.is_binary(msg), msg, client_id)
                    size = len(msg.data) if isinstance(msg.data, (bytes, str)) else 0
                    # one client's burst never starves the others; a flood, or junk, waits
                    await asyncio.sleep(intake.wait_s(size, self.refusals.get(client_id, 0)))
            finally:
                if sender is not None:
                    sender.cancel()
                if connected:
                    await self.onClose(client_id)
                self.connections.pop(client_id, None)
                self.outboxes.pop(client_id, None)
                self.transports.pop(client_id, None)
                self.refusals.pop(client_id, None)
                self.authentified_client_ids.discard(client_id)
                if not self.connections:
                    self.web_app.shutdown_schedule()
            return ws

        def drop(self, client_id: str, why: str) -> None:
            """Abort ``client_id``'s connection (its unsent data is let go)."""
            transport = self.transports.pop(client_id, None)
            outbox = self.outboxes.get(client_id)
            if outbox is not None:
                outbox.clear()
            if transport is None:
                return
            if not transport.is_closing():
                self.dropped += 1
                log.warning("dropped a client: %s", why)
            transport.abort()

        async def disconnectClients(self):
            """Close every connection at shutdown; abort those that do not close within
            a second (a client that stopped reading never takes the close frame)."""
            for client_id, ws in list(self.connections.items()):
                try:
                    await asyncio.wait_for(
                        ws.close(code=aiohttp.WSCloseCode.GOING_AWAY, message=b"Server shutdown"),
                        1.0,
                    )
                except Exception:  # noqa: BLE001 - gone or stalled: abort it
                    self.drop(client_id, "it did not take the close frame")
            self.publishManager.unregisterProtocol(self)

        async def _send_all(self, client_id: str, ws, outbox: Outbox) -> None:
            try:
                while True:
                    data = await outbox.get()
                    for chunk in generate_chunks(data, MAX_MSG_SIZE):
                        await asyncio.wait_for(ws.send_bytes(chunk), SEND_STALL_S)
            except asyncio.CancelledError:
                raise
            except asyncio.TimeoutError:
                self.drop(client_id, f"it took no data for {SEND_STALL_S:g} s")
            except Exception as e:  # noqa: BLE001 - a closed socket: the client is gone
                self.drop(client_id, f"its connection failed ({e.__class__.__name__})")

        # -- what the server sends -----------------------------------------------------

        def _targets(self, client_id, skip_last_active_client) -> list[str]:
            last = self.web_app.last_active_client_id if skip_last_active_client else None
            ids = [client_id] if client_id else list(self.connections)
            return [c for c in ids if self.isClientAuthenticated(c) and c != last]

        def _post(self, client_ids, packed: bytes, frame=None) -> None:
            for cid in client_ids:
                outbox = self.outboxes.get(cid)
                if outbox is not None and not outbox.put(packed, frame):
                    self.drop(cid, "it fell behind (its outbox is full)")

        def publish(self, topic, data, client_id=None, skip_last_active_client=False):
            """Pack ``data`` once and queue it for every client it goes to, now (wslink
            packs and sends it once per client, each on a task of its own)."""
            try:
                asyncio.get_running_loop()
            except RuntimeError:  # not on the server's loop: wslink's own way
                return super().publish(topic, data, client_id, skip_last_active_client)
            targets = self._targets(client_id, skip_last_active_client)
            if targets:
                self._wrap(f"publish:{topic}:0", data, targets)

        def _wrap(self, rpcid, content, targets) -> bool:
            """Queue the result ``content`` for ``targets``; False if it cannot be packed."""
            try:
                packed = msgpack.packb({"wslink": "1.0", "id": rpcid, "result": content})
            except Exception:  # noqa: BLE001 - as wslink: the result cannot be sent
                return False
            frame = None
            if rpcid.startswith(f"publish:{FRAME_TOPIC}:") and isinstance(content, dict):
                frame = str(content.get("name"))
            self._post(targets, packed, frame)
            self.network_monitor.network_call_completed()
            return True

        async def sendWrappedMessage(
            self, rpcid, content, method="", client_id=None, skip_last_active_client=False
        ):
            if not self._wrap(rpcid, content, self._targets(client_id, skip_last_active_client)):
                await self.sendWrappedError(
                    rpcid, RESULT_SERIALIZE_ERROR, "Method result cannot be serialized",
                    method, client_id=client_id,
                )  # fmt: skip

        async def sendWrappedError(self, rpcid, code, message, data=None, client_id=None):
            error = {"code": code, "message": one_line(str(message))}
            if data and not isinstance(data, dict):  # wslink sends a method name here
                error["data"] = one_line(str(data))
            packed = msgpack.packb({"wslink": "1.0", "id": rpcid, "error": error})
            self._post([client_id] if client_id else list(self.connections), packed)
            self.network_monitor.network_call_completed()

        # -- what a client sends -------------------------------------------------------

        async def onMessage(self, is_binary, msg, client_id):
            if msg.type == aiohttp.WSMsgType.TEXT:
                log.warning("refused a text frame of %d characters", len(msg.data))
                self._refused(client_id)
                return
            if not is_binary:
                return
            unchunker = self.unchunkers.get(client_id)
            if unchunker is None:
                return
            try:
                message = unchunker.process_chunk(msg.data)
            except Exception as e:  # noqa: BLE001 - any malformed chunk ends the connection
                self.drop(client_id, f"a malformed message ({one_line(str(e), 120)})")
                return
            if message is not None:
                with self.network_monitor:
                    try:
                        await self.onCompleteMessage(message, client_id)
                    except Exception as e:  # noqa: BLE001 - one line, and the client goes
                        self.drop(client_id, f"{e.__class__.__name__}: {one_line(str(e), 120)}")

        async def onCompleteMessage(self, rpc, client_id):
            rpcid = rpc.get("id") if isinstance(rpc, dict) else None
            method = rpc.get("method") if isinstance(rpc, dict) else None
            if not isinstance(rpcid, str) or len(rpcid) > 128 or not isinstance(method, str):
                log.warning("refused a message without an id and a method")
                self._refused(client_id)
                return
            args = rpc.get("args", [])
            args = args if isinstance(args, list) else []
            kwargs = rpc.get("kwargs", {})
            if await self.handleSystemMessage(rpcid, method, args, client_id):
                return
            if not self.isClientAuthenticated(client_id):
                await self.sendWrappedError(
                    rpcid, AUTHENTICATION_ERROR, "Unauthorized: Skip message processing",
                    client_id=client_id,
                )  # fmt: skip
                return
            guard = self._guard()
            if guard is None:  # not a viewer's server: wslink's own dispatch
                await super().onCompleteMessage(rpc, client_id)
                return
            try:
                guard.gate.check(method, args, kwargs)
                if method == "trame.state.update":
                    accepted, refused = guard.gate.changes(args[0])
                    if refused:  # a key the page writes goes back to its good value
                        keys = [k for k, _ in refused if k in guard.gate.kinds]
                        await self._put_back(client_id, keys)
                        lines = [why for _, why in refused]
                        log.warning("refused %s", "; ".join(lines))
                        guard.refused(lines)
                        self._refused(client_id)
                    if not accepted:
                        await self.sendWrappedMessage(rpcid, None, method, client_id=client_id)
                        return
                    args = [accepted]
            except VomkitError as e:
                log.warning("refused a call: %s", e)
                self._refused(client_id)
                await self.sendWrappedError(rpcid, METHOD_NOT_FOUND, str(e), client_id=client_id)
                return
            await self._call(rpcid, method, args, client_id)

        def _refused(self, client_id: str) -> None:
            self.refusals[client_id] = self.refusals.get(client_id, 0) + 1

        async def _put_back(self, client_id: str, keys: list[str]) -> None:
            """Send ``client_id`` the server's values of ``keys`` (those it has)."""
            state = self.serverProtocol.server.state
            values = {k: state[k] for k in keys if k in state}
            if values:
                await self.sendWrappedMessage(
                    "publish:trame.state.topic:0", values, client_id=client_id
                )

        async def _call(self, rpcid: str, method: str, args: list, client_id: str) -> None:
            """Run ``method`` as wslink does; a failure goes back as one line."""
            if method not in self.functionMap:
                await self.sendWrappedError(
                    rpcid, METHOD_NOT_FOUND, "Unregistered method called", client_id=client_id
                )
                return
            obj, func = self.functionMap[method]
            self.web_app.last_active_client_id = client_id
            try:
                results = func(obj, *args)
                if inspect.isawaitable(results):
                    with self.network_monitor:
                        results = await results
            except Exception as e:  # noqa: BLE001 - the client gets one line, not a trace
                line = one_line(f"{method}: {e.__class__.__name__}: {e}")
                log.warning("a call failed: %s", line)
                await self.sendWrappedError(rpcid, EXCEPTION_ERROR, line, client_id=client_id)
                return
            ws = self.connections.get(client_id)
            if ws is None or ws.closed:
                return
            await self.sendWrappedMessage(rpcid, results, method=method, client_id=client_id)

    class GuardedRunner(web.AppRunner):
        """aiohttp's runner whose protocol factory lets each connection pass
        :class:`~vomkit.viewer.connections.Guarded` first."""

        def __init__(self, app, *, limits: ConnectionLimits, **kwargs):
            super().__init__(app, **kwargs)
            self.limits = limits

        @property
        def server(self):
            inner = super().server
            return None if inner is None else guarded_factory(inner, self.limits)

    class GuardedServer(base_server):
        """wslink's web server, started as wslink 2.7's ``WebAppServer.start`` starts it,
        with the header timeout and the connection caps."""

        _vomkit_base = base_server

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.limits = ConnectionLimits()

        async def start(self, port_callback=None):
            if self._default_routes:
                self.app.add_routes(self._default_routes)
                self._default_routes = []
            self._runner = GuardedRunner(
                self.app, limits=self.limits, handle_signals=self.handle_signals,
                keepalive_timeout=HEADER_TIMEOUT_S,
            )  # fmt: skip
            await self._runner.setup()
            self._site = web.TCPSite(
                self._runner, self.host, self.port, ssl_context=self.ssl_context
            )
            await self._site.start()
            if port_callback is not None:
                port_callback(self.get_port())
            ready = os.environ.get("WSLINK_READY_MSG", "wslink: Starting factory")
            if ready:
                os.write(1, ready.encode())
            self.shutdown_schedule()
            await self.completion

    return GuardedHandler, GuardedServer
