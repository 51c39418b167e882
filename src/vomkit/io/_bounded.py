"""Reading no more than a header declares: whole arrays, TIFF strips, DICOM data sets.

A header's sizes pass the memory guard (:mod:`._memory`) before any voxel is read; these
functions keep the read itself to those sizes. Compressed data are inflated by
:class:`._stream.Inflater`, a chunk at a time and never more than the declared bytes plus
one: a stream that expands further is refused there, whatever it would have grown to (a
13 MB gzip stream can hold 3 GB of zeros). Uncompressed data are read the same way, to the
declared size and one byte beyond.

The byte skip of compressed data counts towards the bound: at most as many bytes as the
voxels themselves may precede them in the decompressed stream, so that a small file cannot
ask for an unbounded amount of decompression work either.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import LoadError
from ._stream import CHUNK_BYTES, Inflater, read_exactly

# A text header's line, and the whole header (a LIST of one file per slice included), at most.
MAX_HEADER_LINE = 1 << 16
MAX_HEADER = 16 << 20


def check_compressed_skip(path: Path | str, skip: int, nbytes: int) -> None:
    """Refuse a byte skip into compressed data larger than the data themselves."""
    if skip > nbytes:
        raise LoadError(
            path,
            f"a byte skip of {skip:,} into compressed data of {nbytes:,} bytes: at most as "
            "many bytes as the voxels may precede them",
        )


def decompress_declared(
    path: Path | str, fh: BinaryIO, codec: str, nbytes: int, *, skip: int = 0
) -> np.ndarray:
    """Exactly ``nbytes`` of the decompressed stream of ``fh`` after ``skip`` bytes, as uint8.

    ``codec``: an :class:`~._stream.Inflater` kind (``gzip``, ``zlib``, ``bzip2``, ...).
    ``skip = -1``: the data are the stream's last ``nbytes`` (NRRD's ``byte skip: -1``).
    Raises a LoadError naming ``path`` when the stream ends short of ``skip + nbytes`` or
    holds more than that (``skip = -1``: more than twice ``nbytes``), or when ``skip`` is
    larger than ``nbytes``.
    """
    check_compressed_skip(path, skip, nbytes)
    if skip == -1:
        return _tail(path, fh, codec, nbytes)
    stream = Inflater(fh, codec, path=Path(path), limit=skip + nbytes)
    while stream.produced < skip:
        if not stream.read(min(skip - stream.produced, CHUNK_BYTES)):
            raise LoadError(path, "the compressed stream ends before the byte skip")
    out = read_exactly(stream, nbytes, Path(path))
    stream.check_end()
    return np.frombuffer(out, dtype=np.uint8)


def _tail(path: Path | str, fh: BinaryIO, codec: str, nbytes: int) -> np.ndarray:
    """The last ``nbytes`` of the stream (at most twice that inflated)."""
    stream = Inflater(fh, codec, path=Path(path), limit=2 * nbytes)
    ring = np.empty(2 * nbytes + CHUNK_BYTES, dtype=np.uint8)
    filled = 0
    while part := stream.read(CHUNK_BYTES):
        data = np.frombuffer(part, dtype=np.uint8)
        if filled + len(data) > len(ring):  # keep the last nbytes, make room
            keep = ring[max(filled - nbytes, 0) : filled].copy()
            ring[: len(keep)] = keep
            filled = len(keep)
        ring[filled : filled + len(data)] = data
        filled += len(data)
    if stream.produced > 2 * nbytes:
        raise LoadError(
            path,
            f"the {codec} stream expands beyond twice the {nbytes:,} bytes the header gives "
            "(byte skip -1: at most as many bytes as the voxels may precede them)",
        )
    if stream.produced < nbytes:
        raise LoadError(
            path,
            f"the {codec} stream ends after {stream.produced:,} bytes, before the {nbytes:,} "
            "the header gives",
        )
    return ring[filled - nbytes : filled].copy()


def read_declared(path: Path | str, fh: BinaryIO, nbytes: int) -> np.ndarray:
    """Exactly ``nbytes`` from ``fh`` as a uint8 array; a LoadError when the file holds
    fewer, or more after them (read one byte past, never the rest of the file)."""
    out = np.empty(nbytes, dtype=np.uint8)
    view = memoryview(out)
    got = 0
    while got < nbytes:
        n = fh.readinto(view[got : got + CHUNK_BYTES * 4])
        if not n:
            raise LoadError(
                path,
                f"the data hold {got:,} bytes, fewer than the {nbytes:,} the header declares "
                "(a truncated file?)",
            )
        got += n
    if fh.read(1):
        raise LoadError(path, f"the data hold more than the {nbytes:,} bytes the header declares")
    return out


def header_line(path: Path | str, fh: BinaryIO, read: int, header: str) -> bytes:
    """The next line of a text header (``b""`` at the end of the file), ``read`` bytes of the
    header before it: a LoadError naming ``header`` (``"an NRRD header"``) where the line is
    longer than :data:`MAX_HEADER_LINE` or the header than :data:`MAX_HEADER`."""
    line = fh.readline(MAX_HEADER_LINE)
    if len(line) == MAX_HEADER_LINE and not line.endswith(b"\n"):
        raise LoadError(path, f"{header} line longer than {MAX_HEADER_LINE:,} bytes")
    if read + len(line) > MAX_HEADER:
        raise LoadError(path, f"{header} longer than {MAX_HEADER:,} bytes")
    return line


def skip_lines(fh: BinaryIO, count: int) -> None:
    """Read past ``count`` lines of ``fh`` a chunk at a time (a long line is never held)."""
    for _ in range(count):
        while True:
            line = fh.readline(CHUNK_BYTES)
            if not line or line.endswith(b"\n"):
                break


def inflated_size(path: Path | str, fh: BinaryIO, codec: str, limit: int) -> int:
    """The bytes the stream of ``fh`` inflates to, counted up to ``limit + 1`` (nothing kept)."""
    stream = Inflater(fh, codec, path=Path(path), limit=limit)
    while stream.read(CHUNK_BYTES):
        pass
    return stream.produced


def bounded_decode(codec: str, data: bytes, limit: int) -> bytes:
    """At most ``limit`` bytes of ``data`` decompressed (the rest is never produced); a
    corrupt or truncated stream is a ValueError, as the library decoders raise one."""
    stream = Inflater(io.BytesIO(data), codec, path=Path("strip"), limit=limit)
    try:
        return stream.read(limit)
    except LoadError as e:
        raise ValueError(e.problem) from None


def packbits_decode(data: bytes, limit: int) -> bytes:
    """PackBits (TIFF compression 32773) decoded to at most ``limit`` bytes."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n and len(out) < limit:
        header = data[i]
        i += 1
        if header < 128:  # a literal run of header + 1 bytes
            out += data[i : i + header + 1]
            i += header + 1
        elif header > 128:  # one byte repeated 257 - header times
            if i < n:
                out += data[i : i + 1] * (257 - header)
            i += 1
    del out[limit:]
    return bytes(out)
