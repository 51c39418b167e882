"""Who may hold a connection to ``vomkit view``, and how long it may take to ask.

Checked on every TCP connection before aiohttp parses a byte of it (so before the Host,
Origin and token checks of :mod:`~vomkit.viewer.access`, which need a full request):

- **a header timeout**: a connection must deliver its first request's headers within
  :data:`HEADER_TIMEOUT_S` of connecting, or it is closed; between requests, an idle
  connection is closed after the same time (aiohttp's keep-alive timeout, set by
  :mod:`~vomkit.viewer.transport`). Half-open "slowloris" connections, which trickle a
  header a byte at a time, are held that long at most;
- **a cap per address**: one address (an IPv4 address, or an IPv6 /64 network, which one
  host usually holds whole) may hold at most :data:`MAX_PER_ADDRESS` connections at once;
  a connection beyond it is closed at once;
- **a cap in all** below the process's file-handle limit (``RLIMIT_NOFILE`` less
  :data:`RESERVED_FILES`), so that the server never runs out of handles for its own files
  and for the user's page.

:class:`Guarded` is an asyncio protocol wrapped around aiohttp's: it forwards everything
unchanged once a connection is let in. Pure asyncio: no aiohttp import.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
from collections import Counter
from dataclasses import dataclass, field

#: Seconds a connection has to deliver its first request's headers (and an idle keep-alive
#: connection stays open between requests).
HEADER_TIMEOUT_S = 10.0
#: Connections one address may hold at once (a page holds its WebSocket and up to six
#: HTTP connections; several pages and tabs of one user stay well below).
MAX_PER_ADDRESS = 64
#: File handles kept for the process itself (scans, caches, logs) below the limit.
RESERVED_FILES = 128


def address_group(peer) -> str:
    """The address a connection counts against: its IPv4 address (an IPv4-mapped IPv6 one
    too), the /64 network of an IPv6 address, or ``"?"`` when the peer is unknown."""
    host = peer[0] if isinstance(peer, (tuple, list)) and peer else None
    if not isinstance(host, str):
        return "?"
    try:
        ip = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        return host
    if isinstance(ip, ipaddress.IPv6Address):
        if ip.ipv4_mapped is not None:
            return str(ip.ipv4_mapped)
        return str(ipaddress.ip_network(f"{ip}/64", strict=False))
    return str(ip)


def max_connections() -> int:
    """Connections in all: the soft ``RLIMIT_NOFILE`` less :data:`RESERVED_FILES`, at least
    64 (4096 where the limit is unknown or unlimited)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_NOFILE)[0]
    except (ImportError, OSError, ValueError):
        return 4096
    if soft == resource.RLIM_INFINITY or soft <= 0:
        return 4096
    return max(64, int(soft) - RESERVED_FILES)


@dataclass
class ConnectionLimits:
    """The caps and the header timeout, and the connections open now (per address group)."""

    per_address: int = MAX_PER_ADDRESS
    total: int = field(default_factory=max_connections)
    header_timeout_s: float = HEADER_TIMEOUT_S
    open: Counter = field(default_factory=Counter)
    refused: int = 0
    timed_out: int = 0

    def admit(self, group: str) -> bool:
        """Count a new connection of ``group`` in, if both caps allow it."""
        if self.open[group] >= self.per_address or sum(self.open.values()) >= self.total:
            self.refused += 1
            return False
        self.open[group] += 1
        return True

    def release(self, group: str) -> None:
        self.open[group] -= 1
        if self.open[group] <= 0:
            del self.open[group]


_HEAD_END = b"\r\n\r\n"
log = logging.getLogger("wslink.vomkit")


class Guarded(asyncio.Protocol):
    """One connection: let in by ``limits`` (else closed at once), closed if its first
    request's headers have not arrived within the header timeout; otherwise the protocol
    ``factory()`` makes (aiohttp's request handler) sees every event unchanged."""

    def __init__(self, factory, limits: ConnectionLimits):
        self._factory = factory
        self._limits = limits
        self._inner: asyncio.Protocol | None = None
        self._group: str | None = None
        self._transport: asyncio.Transport | None = None
        self._deadline: asyncio.TimerHandle | None = None
        self._tail = b""

    def connection_made(self, transport) -> None:
        group = address_group(transport.get_extra_info("peername"))
        if not self._limits.admit(group):
            log.warning("refused a connection from %s: %d open", group, self._limits.open[group])
            transport.abort()
            return
        self._group, self._transport = group, transport
        loop = asyncio.get_running_loop()
        self._deadline = loop.call_later(self._limits.header_timeout_s, self._too_slow)
        self._inner = self._factory()
        self._inner.connection_made(transport)

    def _too_slow(self) -> None:
        self._deadline = None
        self._limits.timed_out += 1
        log.warning(
            "closed a connection from %s: no request within the header timeout", self._group
        )
        if self._transport is not None:
            self._transport.abort()

    def data_received(self, data: bytes) -> None:
        if self._inner is None:
            return
        if self._deadline is not None:
            seen = self._tail + data
            if _HEAD_END in seen:
                self._deadline.cancel()
                self._deadline = None
            else:
                self._tail = seen[-3:]
        self._inner.data_received(data)

    def eof_received(self):
        return None if self._inner is None else self._inner.eof_received()

    def pause_writing(self) -> None:
        if self._inner is not None:
            self._inner.pause_writing()

    def resume_writing(self) -> None:
        if self._inner is not None:
            self._inner.resume_writing()

    def connection_lost(self, exc) -> None:
        if self._deadline is not None:
            self._deadline.cancel()
            self._deadline = None
        if self._inner is None:
            return
        inner, self._inner, self._transport = self._inner, None, None
        self._limits.release(self._group)
        inner.connection_lost(exc)


def guarded_factory(factory, limits: ConnectionLimits):
    """A protocol factory for ``loop.create_server``: each connection :class:`Guarded`."""
    return lambda: Guarded(factory, limits)
