"""A Zarr array as a :class:`vomkit.lazy.Store`: windows ``(z, y, x)`` read chunk by chunk,
with a bounded LRU cache of decompressed chunks.

A ray caster reads each brick with an apron of a few voxels around it, so neighbouring
windows share chunks; the cache keeps the chunks read last (up to ``cache_bytes``) so that a
chunk is decompressed once, not once per window that touches it. Windows larger than the
cache are read straight through Zarr (which fetches their chunks concurrently) and not kept.

Non-spatial axes (NGFF's ``t`` and ``c``) are fixed at one index; the three spatial axes may
lie in any order in the array and are handed out ``(z, y, x)``. A chunk that is not stored
reads as the array's fill value when its metadata defines one (every Zarr v3 array; v2
arrays with a ``fill_value``); with ``fill_value: null`` it is a LoadError naming the chunk.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Iterable

import numpy as np

from ..errors import LoadError
from ..lazy import Box
from ._common import one_line

DEFAULT_CACHE_BYTES = 64 * 2**20


def native(dtype: np.dtype) -> np.dtype:
    dtype = np.dtype(dtype)
    if dtype == np.bool_:
        return np.dtype(np.uint8)
    return dtype.newbyteorder("=") if dtype.byteorder not in ("=", "|") else dtype


class ZarrStore:
    """One Zarr array (or a 3-D section of one) read by windows.

    Args:
        array: a ``zarr.Array``.
        spatial: the array axes that are ``z, y, x``, in that order.
        fixed: ``{axis: index}`` for every other axis.
        cache_bytes: the most bytes of decompressed chunks kept (0: none).
        source: what to name in errors (the array's path or URL).

    Thread-safe: the cache is guarded by a lock, and a chunk that one thread is reading is
    waited for, not read again, by the others.
    """

    def __init__(
        self,
        array,
        spatial: tuple[int, int, int] = (0, 1, 2),
        fixed: dict[int, int] | None = None,
        *,
        cache_bytes: int = DEFAULT_CACHE_BYTES,
        source: str = "<zarr>",
    ) -> None:
        self.array = array
        self.spatial = tuple(int(a) for a in spatial)
        self.fixed = dict(fixed or {})
        if sorted(self.spatial + tuple(self.fixed)) != list(range(array.ndim)):
            raise ValueError(f"axes {self.spatial} and {sorted(self.fixed)} do not cover the array")
        self.source = source
        self.shape: tuple[int, int, int] = tuple(int(array.shape[a]) for a in self.spatial)  # type: ignore[assignment]
        self.chunks: tuple[int, int, int] = tuple(int(array.chunks[a]) for a in self.spatial)  # type: ignore[assignment]
        self.dtype = native(array.dtype)
        self.random_access = True
        self.cache_bytes = int(cache_bytes)
        self._cache: OrderedDict[tuple[int, int, int], np.ndarray] = OrderedDict()
        self._cached = 0
        self._pending: dict[tuple[int, int, int], threading.Event] = {}
        self._lock = threading.Lock()
        self.chunk_reads = 0  # chunks decompressed (for tests and benchmarks)
        kept = sorted(self.spatial)
        self._order = tuple(kept.index(a) for a in self.spatial)
        self._check_missing = getattr(array.metadata, "fill_value", 0) is None

    @property
    def nbytes(self) -> int:
        return math.prod(self.shape) * self.dtype.itemsize

    def __repr__(self) -> str:
        return f"ZarrStore({self.source!r}, shape={self.shape}, chunks={self.chunks})"

    # -- reading ----------------------------------------------------------------------

    def read(self, box: Box) -> np.ndarray:
        starts = tuple(int(s.start or 0) for s in box)
        stops = tuple(
            int(n if s.stop is None else s.stop) for s, n in zip(box, self.shape, strict=True)
        )
        if any(s.step not in (None, 1) for s in box) or any(
            not 0 <= a <= b <= n for a, b, n in zip(starts, stops, self.shape, strict=True)
        ):
            raise ValueError(f"window {box} is not a box of steps 1 inside {self.shape}")
        out_shape = tuple(b - a for a, b in zip(starts, stops, strict=True))
        nbytes = math.prod(out_shape) * self.dtype.itemsize
        chunk_bytes = math.prod(self.chunks) * self.dtype.itemsize
        if max(nbytes, chunk_bytes) > self.cache_bytes // 2 or not all(out_shape):
            return self._read_through(starts, stops)
        out = np.empty(out_shape, dtype=self.dtype)
        grid = [
            range(a // c, -(-b // c)) for a, b, c in zip(starts, stops, self.chunks, strict=True)
        ]
        for key, chunk in self._chunks(
            (kz, ky, kx) for kz in grid[0] for ky in grid[1] for kx in grid[2]
        ):
            c0 = tuple(k * c for k, c in zip(key, self.chunks, strict=True))
            lo = tuple(max(a, c) for a, c in zip(starts, c0, strict=True))
            hi = tuple(min(b, c + n) for b, c, n in zip(stops, c0, chunk.shape, strict=True))
            out[
                tuple(slice(lo_ - a, hi_ - a) for lo_, hi_, a in zip(lo, hi, starts, strict=True))
            ] = chunk[
                tuple(slice(lo_ - c, hi_ - c) for lo_, hi_, c in zip(lo, hi, c0, strict=True))
            ]
        return out

    def _chunks(self, keys: Iterable[tuple[int, int, int]]):
        """``(key, chunk)`` for every key, from the cache or read (once across threads)."""
        for key in keys:
            while True:
                with self._lock:
                    chunk = self._cache.get(key)
                    if chunk is not None:
                        self._cache.move_to_end(key)
                        break
                    event = self._pending.get(key)
                    if event is None:
                        event = self._pending[key] = threading.Event()
                        owner = True
                    else:
                        owner = False
                if not owner:
                    event.wait()
                    continue  # read by the other thread: now in the cache (or evicted)
                try:
                    chunk = self._read_chunk(key)
                    with self._lock:
                        self._keep(key, chunk)
                finally:
                    with self._lock:
                        self._pending.pop(key, None)
                    event.set()
                break
            yield key, chunk

    def _keep(self, key, chunk: np.ndarray) -> None:
        if chunk.nbytes > self.cache_bytes:
            return
        self._cache[key] = chunk
        self._cached += chunk.nbytes
        while self._cached > self.cache_bytes:
            _, old = self._cache.popitem(last=False)
            self._cached -= old.nbytes

    def _read_chunk(self, key: tuple[int, int, int]) -> np.ndarray:
        starts = tuple(k * c for k, c in zip(key, self.chunks, strict=True))
        stops = tuple(
            min(n, s + c) for s, c, n in zip(starts, self.chunks, self.shape, strict=True)
        )
        chunk = self._read_through(starts, stops)
        chunk.flags.writeable = False
        return chunk

    def _read_through(self, starts, stops) -> np.ndarray:
        """The window read by Zarr itself (every chunk it touches checked when the array has
        no fill value)."""
        index: list = [0] * self.array.ndim
        for axis, value in self.fixed.items():
            index[axis] = int(value)
        for axis, a, b in zip(self.spatial, starts, stops, strict=True):
            index[axis] = slice(a, b)
        if self._check_missing:
            self._check_chunks(index)
        try:
            with self._lock:
                self.chunk_reads += self._count_chunks(starts, stops)
            data = np.asarray(self.array[tuple(index)])
        except LoadError:
            raise
        except Exception as exc:  # codec and store errors: name the array
            raise LoadError(
                self.source, f"cannot read its chunks ({type(exc).__name__}: {one_line(exc)})"
            ) from None
        data = np.transpose(data, self._order) if self._order != (0, 1, 2) else data
        if data.dtype != self.dtype:
            data = data.astype(self.dtype)
        return np.ascontiguousarray(data)

    def _count_chunks(self, starts, stops) -> int:
        return math.prod(
            -(-b // c) - a // c for a, b, c in zip(starts, stops, self.chunks, strict=True) if b > a
        )

    def _check_chunks(self, index: list) -> None:
        """A LoadError naming the first chunk of the window that is not stored."""
        from zarr.core.sync import sync

        array = self.array
        chunks = array.chunks
        ranges = []
        for axis, sel in enumerate(index):
            if isinstance(sel, slice):
                ranges.append(range(sel.start // chunks[axis], -(-sel.stop // chunks[axis])))
            else:
                ranges.append(range(sel // chunks[axis], sel // chunks[axis] + 1))
        store, base = array.store_path.store, array.store_path.path
        for coords in _product(ranges):
            key = array.metadata.encode_chunk_key(coords)
            full = f"{base}/{key}" if base else key
            if not sync(store.exists(full)):
                raise LoadError(
                    self.source,
                    f"chunk {key} is missing and the array defines no fill value "
                    "(fill_value null) to read in its place",
                )


def _product(ranges: list[range]):
    if not ranges:
        yield ()
        return
    for head in ranges[0]:
        for tail in _product(ranges[1:]):
            yield (head, *tail)
