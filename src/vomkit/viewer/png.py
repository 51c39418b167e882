"""A lossless PNG of an RGB frame, fast: the viewer's full-quality frames.

Every row but the first is stored as its difference from the row above (PNG filter type 2,
"Up"), and the filtered bytes are deflated at level 1 in one part per kernel thread
(``vomkit.pool``; zlib releases the GIL), the parts ending on a sync flush so that they
join into one zlib stream. At 512x512 on two cores this takes about 3 ms, against 12 ms for
PIL's PNG at compression level 1, and the file is as small (benchmarks/README.md).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from ..pool import run_chunks, threads

SIGNATURE = b"\x89PNG\r\n\x1a\n"
LEVEL = 1
#: Below this many bytes the frame is deflated in one part.
MIN_PART_BYTES = 64 * 1024


def _chunk(tag: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(data, zlib.crc32(tag)) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", crc)


def up_filtered(image: np.ndarray) -> np.ndarray:
    """(h, w, 3) uint8 -> the PNG scanlines (h, 1 + 3w): a filter-type byte, then the row
    (the first, type 0) or its byte-wise difference from the row above (type 2)."""
    h, w, _ = image.shape
    rows = image.reshape(h, w * 3)
    out = np.empty((h, w * 3 + 1), np.uint8)
    out[0, 0], out[0, 1:] = 0, rows[0]
    out[1:, 0] = 2
    np.subtract(rows[1:], rows[:-1], out=out[1:, 1:])  # modulo 256, as PNG defines it
    return out


def _deflate(data: memoryview, parts: int) -> bytes:
    """A zlib stream of ``data``, its deflate blocks made in ``parts`` parts at once."""
    n = len(data)
    pieces: list[bytes] = [b""] * parts

    def part(i: int) -> None:
        c = zlib.compressobj(LEVEL, zlib.DEFLATED, -15)
        body = c.compress(data[i * n // parts : (i + 1) * n // parts])
        pieces[i] = body + c.flush(zlib.Z_FINISH if i == parts - 1 else zlib.Z_SYNC_FLUSH)

    run_chunks(part, parts)
    header = b"\x78\x01"  # deflate, 32 KiB window, the fastest level
    return header + b"".join(pieces) + struct.pack(">I", zlib.adler32(data) & 0xFFFFFFFF)


def png_bytes(image: np.ndarray, parts: int | None = None) -> bytes:
    """(h, w, 3) uint8 -> the bytes of an 8-bit RGB PNG file of exactly these pixels,
    deflated in ``parts`` parts at once (default: one per kernel thread, each at least
    :data:`MIN_PART_BYTES`)."""
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"png_bytes needs (h, w, 3) uint8, got {image.shape} {image.dtype}")
    h, w, _ = image.shape
    data = memoryview(up_filtered(np.ascontiguousarray(image)).reshape(-1))
    if parts is None:
        parts = min(threads(), len(data) // MIN_PART_BYTES)
    parts = max(1, min(int(parts), len(data)))
    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)  # 8-bit RGB, no interlace
    return (
        SIGNATURE
        + _chunk(b"IHDR", header)
        + _chunk(b"IDAT", _deflate(data, parts))
        + _chunk(b"IEND", b"")
    )
