"""Volumes read front to back: the sources of the formats that cannot be read at random.

A compressed file (``.nii.gz``, a gzip or bzip2 NRRD, a zlib MetaImage) or a DICOM series
yields its voxels one run of z slices after another. A :class:`SlabSource` says the volume's
``shape``, ``dtype`` and ``affine`` from the header alone and yields ``(z0, slab)`` runs from
:meth:`~SlabSource.slabs`, each decoded when it is asked for: memory stays bounded by the slab,
whatever the volume's size. That is what :func:`vomkit.io.open_lazy` converts, streaming, into
an OME-Zarr when a scan does not fit in memory, and what ``vomkit convert`` writes from.

Compressed streams are inflated in bounded chunks (:class:`Inflater`): never more than the
header says the data hold, plus one byte to tell a stream that holds more (a refused file).
"""

from __future__ import annotations

import bz2
import lzma
import zlib
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import LoadError
from ..lazy import Box, LazyVolume, Level, Store, StridedStore
from ..lazy import slabs as store_slabs
from ._common import downsample_affine

# Compressed bytes read from the file at a time.
CHUNK_BYTES = 256 << 10
# Bytes of voxels a slab holds when the caller leaves the thickness to the source.
SLAB_BYTES = 32 << 20


# zlib window bits of each zlib container: gzip header, zlib header, bare deflate.
_WBITS = {"gzip": zlib.MAX_WBITS | 16, "zlib": zlib.MAX_WBITS, "deflate": -zlib.MAX_WBITS}


class Inflater:
    """A decompressed view of ``fh`` (``kind``: ``"gzip"``, ``"zlib"``, ``"deflate"`` (bare,
    as in deflated DICOM), ``"bzip2"`` or ``"lzma"``) that hands out exactly the bytes asked
    for, inflating at most that many at a time.

    ``limit``: the bytes the header says the stream holds; :meth:`read` never inflates past
    ``limit + 1`` bytes, and :meth:`check_end` refuses a stream that holds more.
    """

    def __init__(self, fh: BinaryIO, kind: str, *, path: Path, limit: int) -> None:
        self.fh, self.kind, self.path, self.limit = fh, kind, path, int(limit)
        self.produced = 0
        self._input = b""  # compressed bytes read from the file, not yet inflated
        self._eof = False
        self._new()

    def _new(self) -> None:
        if self.kind == "bzip2":
            self._d = bz2.BZ2Decompressor()
        elif self.kind == "lzma":
            self._d = lzma.LZMADecompressor()
        else:
            self._d = zlib.decompressobj(_WBITS[self.kind])

    def read(self, n: int) -> bytes:
        """The next ``n`` bytes of the stream (fewer only at its end)."""
        n = min(int(n), self.limit + 1 - self.produced)
        parts, want = [], n
        try:
            while want > 0 and not self._eof:
                out = self._inflate(want)
                if out:
                    parts.append(out)
                    want -= len(out)
                    self.produced += len(out)
        except (zlib.error, lzma.LZMAError, OSError, EOFError, ValueError) as exc:
            raise LoadError(self.path, f"the {self.kind} stream is corrupt ({exc})") from None
        return b"".join(parts)

    def _inflate(self, want: int) -> bytes:
        """At most ``want`` bytes more (maybe none, when only input was consumed)."""
        d = self._d
        if d.eof:
            self._input = d.unused_data + self._input
            if self.kind not in ("zlib", "deflate") and (self._input or self._fill()):
                self._new()  # the next member of a multi-member gzip (bzip2, lzma) file
            else:
                self._eof = True
            return b""
        if self.kind in ("bzip2", "lzma"):
            data = b""
            if d.needs_input:
                if not self._input and not self._fill():
                    self._truncated()
                data, self._input = self._input, b""
            return d.decompress(data, max_length=want)
        if not self._input and not self._fill():
            out = d.decompress(b"", want)  # what zlib still holds of the input it took
            if not out and not d.eof:
                self._truncated()
            return out
        out = d.decompress(self._input, want)
        # At the end of a member, the rest of the input is unused_data (unconsumed_tail too).
        self._input = b"" if d.eof else d.unconsumed_tail
        return out

    def _fill(self) -> bool:
        """Read the next compressed chunk; False at the end of the file."""
        self._input = self.fh.read(CHUNK_BYTES)
        return bool(self._input)

    def _truncated(self) -> None:
        raise LoadError(
            self.path,
            f"the {self.kind} stream is truncated: it ends after {self.produced:,} of the "
            f"{self.limit:,} bytes the header gives",
        )

    def check_end(self) -> None:
        """Refuse a stream that expands beyond ``limit`` (reads at most one byte more)."""
        if self.read(1):
            raise LoadError(
                self.path,
                f"the {self.kind} stream expands beyond the {self.limit:,} bytes the header "
                "gives (stopped there); the header does not describe the data",
            )


def read_exactly(stream: Inflater, n: int, path: Path) -> bytearray:
    """``n`` bytes of ``stream`` in one buffer, or a LoadError when it ends first."""
    out = bytearray(n)
    view, filled = memoryview(out), 0
    while filled < n:
        part = stream.read(min(n - filled, CHUNK_BYTES * 4))
        if not part:
            raise LoadError(
                path,
                f"the {stream.kind} stream ends after {stream.produced:,} bytes, before the "
                f"{stream.limit:,} the header gives",
            )
        view[filled : filled + len(part)] = part
        filled += len(part)
    return out


class SlabSource:
    """A volume read front to back in runs of z slices (the base of the sequential readers).

    Attributes:
        shape: ``(nz, ny, nx)``.
        dtype: the voxel type of the slabs, native byte order.
        affine: voxel ``(i, j, k)`` to RAS+ mm.
        source: the file or folder, for messages.
        geometry_assumed: as :attr:`vomkit.volume.Volume.geometry_assumed`.
    """

    shape: tuple[int, int, int]
    dtype: np.dtype
    affine: np.ndarray
    source: str
    geometry_assumed: str | None = None

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape)) * np.dtype(self.dtype).itemsize

    def default_thickness(self) -> int:
        """Slices a slab of about :data:`SLAB_BYTES` holds."""
        _, ny, nx = self.shape
        return max(1, SLAB_BYTES // max(1, ny * nx * np.dtype(self.dtype).itemsize))

    def slabs(self, thickness: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """``(z0, voxels)``: ``thickness`` z slices at a time (the last run may be thinner),
        front to back, each a new C-contiguous ``(k, ny, nx)`` array of ``dtype``."""
        raise NotImplementedError


@dataclass(eq=False)
class StreamSource(SlabSource):
    """Voxels stored x fastest, then y, then z (NIfTI, NRRD, MetaImage data), in one stream.

    ``open_stream()`` gives a context manager yielding the :class:`Inflater` positioned at
    the first voxel; ``convert(raw)`` turns a ``(k, ny, nx)`` slab of ``file_dtype`` into the
    output (scaling, byte order) of ``dtype``.
    """

    path: Path
    shape: tuple[int, int, int]
    file_dtype: np.dtype
    affine: np.ndarray
    open_stream: Callable[[], AbstractContextManager[Inflater]]
    convert: Callable[[np.ndarray], np.ndarray]
    dtype: np.dtype
    geometry_assumed: str | None = None

    @property
    def source(self) -> str:  # type: ignore[override]
        return str(self.path)

    def slabs(self, thickness: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        nz, ny, nx = self.shape
        k = int(thickness or self.default_thickness())
        slice_bytes = ny * nx * self.file_dtype.itemsize
        with self.open_stream() as stream:
            for z0 in range(0, nz, k):
                n = min(k, nz - z0)
                raw = read_exactly(stream, n * slice_bytes, self.path)
                slab = np.frombuffer(raw, dtype=self.file_dtype).reshape(n, ny, nx)
                yield z0, np.ascontiguousarray(self.convert(slab))
            stream.check_end()


def native(data: np.ndarray) -> np.ndarray:
    """``data`` in native byte order (booleans as uint8), for a slab or a window."""
    if data.dtype == np.bool_:
        return data.view(np.uint8)
    if not data.dtype.isnative:
        return data.astype(data.dtype.newbyteorder("="))
    return data


def native_dtype(dtype: np.dtype) -> np.dtype:
    dtype = np.dtype(dtype)
    return np.dtype(np.uint8) if dtype == np.bool_ else dtype.newbyteorder("=")


@dataclass(eq=False)
class StridedSlabs(SlabSource):
    """Every ``step``-th voxel of ``inner`` along each axis (``downsample``), as slabs."""

    inner: SlabSource
    step: int

    @property
    def shape(self) -> tuple[int, int, int]:  # type: ignore[override]
        return tuple(-(-int(n) // self.step) for n in self.inner.shape)  # type: ignore[return-value]

    @property
    def dtype(self) -> np.dtype:  # type: ignore[override]
        return self.inner.dtype

    @property
    def affine(self) -> np.ndarray:  # type: ignore[override]
        out = np.array(self.inner.affine, dtype=np.float64)
        out[:3, :3] *= self.step
        return out

    @property
    def source(self) -> str:  # type: ignore[override]
        return self.inner.source

    @property
    def geometry_assumed(self) -> str | None:  # type: ignore[override]
        return self.inner.geometry_assumed

    def slabs(self, thickness: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        s = self.step
        k = int(thickness or self.default_thickness())
        kept: list[np.ndarray] = []
        z_out = 0
        for z0, slab in self.inner.slabs(max(1, k * s)):
            first = (-z0) % s  # the first slice of this slab with z % s == 0
            kept.append(slab[first::s, ::s, ::s])
            while sum(len(p) for p in kept) >= k:
                run = np.concatenate(kept) if len(kept) > 1 else kept[0]
                yield z_out, np.ascontiguousarray(run[:k])
                z_out += k
                kept = [run[k:]] if len(run) > k else []
        if kept and sum(len(p) for p in kept):
            yield z_out, np.ascontiguousarray(np.concatenate(kept))


@dataclass(eq=False)
class LevelSource:
    """A random-access level as a source for the OME-Zarr writer: ``shape``, ``dtype``,
    ``affine``, ``read(box)`` and ``slabs(thickness)``."""

    level: Level
    source: str
    geometry_assumed: str | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.level.shape

    @property
    def dtype(self) -> np.dtype:
        return self.level.data.dtype

    @property
    def affine(self) -> np.ndarray:
        return self.level.affine

    @property
    def chunks(self) -> tuple[int, int, int]:
        return self.level.data.chunks

    def read(self, box: Box) -> np.ndarray:
        return self.level.data.read(box)

    def slabs(self, thickness: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        _, ny, nx = self.shape
        k = thickness or max(1, SLAB_BYTES // max(1, ny * nx * np.dtype(self.dtype).itemsize))
        yield from store_slabs(self.level.data, int(k))


def strided(store: Store, step: int) -> Store:
    """``store`` keeping every ``step``-th voxel (the store itself when ``step`` is 1)."""
    return store if step <= 1 else StridedStore(store, step)


def window_volume(path: Path, store: Store, affine: np.ndarray, downsample: int) -> LazyVolume:
    """The one-level volume of a file read by windows: ``store`` on the grid of ``affine``,
    keeping every ``downsample``-th voxel."""
    level = Level(strided(store, downsample), downsample_affine(affine, downsample))
    return LazyVolume((level,), source=str(path))


def stream_source(
    path: Path,
    shape: tuple[int, int, int],
    file_dtype: np.dtype,
    affine: np.ndarray,
    open_stream: Callable[[], AbstractContextManager[Inflater]],
    downsample: int,
    *,
    convert: Callable[[np.ndarray], np.ndarray] = native,
    dtype: np.dtype | None = None,
) -> SlabSource:
    """The :class:`StreamSource` of a file's voxels (``dtype``: default ``file_dtype`` in
    native byte order), keeping every ``downsample``-th voxel (:class:`StridedSlabs`)."""
    source = StreamSource(
        path=path,
        shape=shape,
        file_dtype=file_dtype,
        affine=affine,
        open_stream=open_stream,
        convert=convert,
        dtype=file_dtype.newbyteorder("=") if dtype is None else dtype,
    )
    return StridedSlabs(source, downsample) if downsample > 1 else source
