"""Reading and decompressing no more than a header declares.

A header's sizes pass the memory guard (:mod:`._memory`) before any voxel is read; these
functions keep the read itself to those sizes. Compressed data are decompressed in chunks
of at most :data:`CHUNK` bytes into an array of the declared size, and stop one byte past
it: a stream that expands further is refused there, whatever it would have grown to (a
13 MB gzip stream can hold 3 GB of zeros). Uncompressed data are read the same way, to the
declared size and one byte beyond.

The byte skip of compressed data counts towards the bound: at most as many bytes as the
voxels themselves may precede them in the decompressed stream, so that a small file cannot
ask for an unbounded amount of decompression work either.
"""

from __future__ import annotations

import bz2
import lzma
import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import LoadError

# Bytes read from the file, and produced by a decompressor, per step.
CHUNK = 1 << 20
# zlib window bits of each container: gzip header, zlib header, bare deflate.
WBITS = {"gzip": zlib.MAX_WBITS | 16, "zlib": zlib.MAX_WBITS, "deflate": -zlib.MAX_WBITS}


def _decompressor(codec: str):
    if codec == "bzip2":
        return bz2.BZ2Decompressor()
    if codec == "lzma":
        return lzma.LZMADecompressor()
    return zlib.decompressobj(WBITS[codec])


def _pending(decompressor) -> bytes:
    """Input a zlib decompressor holds back when its output was capped (bz2/lzma keep it)."""
    return getattr(decompressor, "unconsumed_tail", b"")


def _needs_input(decompressor) -> bool:
    if hasattr(decompressor, "needs_input"):  # bz2, lzma
        return decompressor.needs_input
    return not decompressor.unconsumed_tail


def iter_decompressed(fh: BinaryIO, codec: str, limit: int, compressed_bytes: int | None = None):
    """The decompressed stream of ``fh`` in chunks, stopping once ``limit`` bytes came out.

    ``codec``: ``gzip``, ``zlib``, ``deflate`` (raw), ``bzip2`` or ``lzma``.
    ``compressed_bytes``: read at most this many bytes of ``fh`` (None: to its end). The
    stream's end, or the file's, ends the iteration early; corrupt data raise the codec's
    error (``zlib.error``, ``OSError``, ``lzma.LZMAError``). At most ``limit`` bytes are
    produced in all, so memory and work stay bounded whatever the input.
    """
    decompressor = _decompressor(codec)
    left = limit
    remaining = compressed_bytes
    exhausted = False
    while left > 0 and not decompressor.eof:
        if not _needs_input(decompressor):
            data = _pending(decompressor)
        elif exhausted:
            data = b""  # the input is all in: what the decompressor still holds back
        else:
            size = CHUNK if remaining is None else min(CHUNK, remaining)
            data = fh.read(size) if size > 0 else b""
            exhausted = not data
            if remaining is not None:
                remaining -= len(data)
        out = decompressor.decompress(data, min(left, CHUNK))
        left -= len(out)
        if out:
            yield out
        elif exhausted:
            return


def decompress_declared(
    path: Path | str,
    fh: BinaryIO,
    codec: str,
    nbytes: int,
    *,
    skip: int = 0,
    compressed_bytes: int | None = None,
    what: str = "the data",
) -> np.ndarray:
    """Exactly ``nbytes`` of decompressed data after ``skip`` bytes, as a uint8 array.

    ``skip = -1``: the data are the stream's last ``nbytes`` (NRRD's ``byte skip: -1``).
    Raises a LoadError naming ``path`` when the stream ends short of ``skip + nbytes`` or
    holds more than that (``skip = -1``: more than twice ``nbytes``), or when ``skip`` is
    larger than ``nbytes``.
    """
    if skip > nbytes:
        raise LoadError(
            path,
            f"a byte skip of {skip:,} into compressed data of {nbytes:,} bytes: at most as "
            "many bytes as the voxels may precede them",
        )
    out = np.empty(nbytes, dtype=np.uint8)
    if skip == -1:
        return _tail(path, fh, codec, out, compressed_bytes, what)
    total = skip + nbytes
    got = 0  # decompressed bytes so far, the skipped ones included
    for chunk in iter_decompressed(fh, codec, total + 1, compressed_bytes):
        view = memoryview(chunk)
        start = max(skip - got, 0)
        end = min(len(chunk), total - got)
        if end > start:
            at = got + start - skip
            out[at : at + end - start] = np.frombuffer(view[start:end], dtype=np.uint8)
        got += len(chunk)
    if got > total:
        raise LoadError(
            path, f"{what} decompress to more than the {total:,} bytes the header declares"
        )
    if got < total:
        raise LoadError(
            path,
            f"{what} decompress to {got:,} bytes, fewer than the {total:,} the header "
            "declares (a truncated file?)",
        )
    return out


def _tail(path, fh, codec, out: np.ndarray, compressed_bytes, what: str) -> np.ndarray:
    """The last ``len(out)`` bytes of the stream (at most twice that decompressed)."""
    nbytes = len(out)
    ring = np.empty(2 * nbytes + CHUNK, dtype=np.uint8)
    filled = 0
    got = 0
    for chunk in iter_decompressed(fh, codec, 2 * nbytes + 1, compressed_bytes):
        data = np.frombuffer(chunk, dtype=np.uint8)
        if filled + len(data) > len(ring):  # keep the last nbytes, make room
            keep = ring[max(filled - nbytes, 0) : filled].copy()
            ring[: len(keep)] = keep
            filled = len(keep)
        ring[filled : filled + len(data)] = data
        filled += len(data)
        got += len(data)
    if got > 2 * nbytes:
        raise LoadError(
            path,
            f"{what} decompress to more than twice the {nbytes:,} bytes the header "
            "declares (byte skip -1: at most as many bytes as the voxels may precede them)",
        )
    if got < nbytes:
        raise LoadError(
            path,
            f"{what} decompress to {got:,} bytes, fewer than the {nbytes:,} the header "
            "declares (a truncated file?)",
        )
    out[:] = ring[filled - nbytes : filled]
    return out


def read_declared(
    path: Path | str, fh: BinaryIO, nbytes: int, *, what: str = "the data"
) -> np.ndarray:
    """Exactly ``nbytes`` from ``fh`` as a uint8 array; a LoadError when the file holds
    fewer, or more after them (read one byte past, never the rest of the file)."""
    out = np.empty(nbytes, dtype=np.uint8)
    view = memoryview(out)
    got = 0
    while got < nbytes:
        n = fh.readinto(view[got : got + CHUNK])
        if not n:
            raise LoadError(
                path,
                f"{what} hold {got:,} bytes, fewer than the {nbytes:,} the header declares "
                "(a truncated file?)",
            )
        got += n
    if fh.read(1):
        raise LoadError(path, f"{what} hold more than the {nbytes:,} bytes the header declares")
    return out


def skip_lines(fh: BinaryIO, count: int) -> None:
    """Read past ``count`` lines of ``fh`` a chunk at a time (a long line is never held)."""
    for _ in range(count):
        while True:
            line = fh.readline(CHUNK)
            if not line or line.endswith(b"\n"):
                break


def bounded_decode(codec: str, data: bytes, limit: int) -> bytes:
    """At most ``limit`` bytes of ``data`` decompressed (the rest is never produced)."""
    import io

    return b"".join(iter_decompressed(io.BytesIO(data), codec, limit))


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
