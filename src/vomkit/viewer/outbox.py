"""What the server has yet to send one WebSocket client: a bounded queue, newest frame only.

Each client of ``vomkit view`` gets its own :class:`Outbox`, drained by a task of its own
(:mod:`~vomkit.viewer.transport`), so that a client that reads slowly, or not at all, holds
up nobody else. The bounds:

- frames (the picture) are kept per area: a new frame replaces the one still waiting, so a
  slow client sees fewer frames, never older ones, and never makes the server hold more
  than one waiting frame per area;
- every other message (state changes, replies to calls) waits in order, at most
  :data:`MAX_MESSAGES` of them and :data:`MAX_BYTES` in all: :meth:`Outbox.put` returns
  False when a message would go beyond either, and the client is dropped (it fell behind
  for good; a reloaded page starts afresh).

Pure asyncio: no wslink, no aiohttp.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Hashable

#: Messages other than frames one client may have waiting (a page gets a few per frame).
MAX_MESSAGES = 1024
#: Bytes one client may have waiting, frames included (a large download is one message).
MAX_BYTES = 64 * 1024 * 1024


class Outbox:
    """The messages waiting for one client, oldest first; frames keyed by ``frame`` (one
    waiting per key, the newest)."""

    def __init__(self, max_messages: int = MAX_MESSAGES, max_bytes: int = MAX_BYTES):
        self.max_messages = max_messages
        self.max_bytes = max_bytes
        self._items: deque[tuple[Hashable | None, bytes]] = deque()
        self._messages = 0
        self._bytes = 0
        self._ready = asyncio.Event()
        self.replaced = 0  # frames replaced by a newer one before they were sent

    def __len__(self) -> int:
        return len(self._items)

    @property
    def waiting_bytes(self) -> int:
        return self._bytes

    def put(self, data: bytes, frame: Hashable | None = None) -> bool:
        """Queue ``data``; a ``frame`` key replaces the waiting frame of that key. False
        (nothing queued) when the outbox would hold more than its bounds."""
        old = None
        if frame is not None:
            old = next((item for item in self._items if item[0] == frame), None)
        messages = self._messages + (frame is None)
        size = self._bytes + len(data) - (len(old[1]) if old is not None else 0)
        if messages > self.max_messages or size > self.max_bytes:
            return False
        if old is not None:
            self._items.remove(old)
            self.replaced += 1
        self._items.append((frame, data))
        self._messages, self._bytes = messages, size
        self._ready.set()
        return True

    async def get(self) -> bytes:
        """The oldest waiting message (waits for one)."""
        while not self._items:
            self._ready.clear()
            await self._ready.wait()
        frame, data = self._items.popleft()
        self._messages -= frame is None
        self._bytes -= len(data)
        return data

    def clear(self) -> None:
        self._items.clear()
        self._messages = self._bytes = 0
