"""Bounds on what one WebSocket client can make the server hold in memory.

wslink reassembles a client's message from chunks whose headers announce the total size,
and allocates that size when the first chunk arrives: up to 4 GiB each for an
authenticated client by default, with no limit on how many unfinished messages it keeps.
The viewer's page only ever sends small messages (state changes, mouse events), so
:func:`bound_messages` caps both: a message announcing more than ``max_bytes``, or a
client with more than ``max_pending`` unfinished messages, is refused and its connection
closed. It replaces the class wslink's protocol builds per connection, in this process
only (``vomkit view`` runs one server per process).
"""

from __future__ import annotations

#: The largest message a page may send (bytes); the viewer's are under a few KiB.
MAX_MESSAGE_BYTES = 256 * 1024
#: Unfinished (chunked) messages one client may have in flight.
MAX_PENDING = 4


def bound_messages(max_bytes: int = MAX_MESSAGE_BYTES, max_pending: int = MAX_PENDING) -> None:
    """Make wslink refuse messages over ``max_bytes`` and more than ``max_pending``
    unfinished messages per client (a ValueError closes that client's connection)."""
    from wslink import chunking, protocol

    class BoundedUnChunker(chunking.UnChunker):
        def __init__(self):
            super().__init__()
            self.max_message_size = min(self.max_message_size, max_bytes)

        def set_max_message_size(self, size):
            super().set_max_message_size(min(int(size), max_bytes))

        def process_chunk(self, chunk: bytes):
            key = chunking._decode_header(chunk[: chunking.HEADER_LENGTH])[0]
            if key not in self.pending_messages and len(self.pending_messages) >= max_pending:
                raise ValueError(f"more than {max_pending} unfinished messages")
            return super().process_chunk(chunk)

    protocol.UnChunker = BoundedUnChunker
