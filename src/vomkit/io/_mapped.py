"""Windows of an uncompressed file through a memory map: the store of the random-access formats.

NIfTI, NRRD, MetaImage and raw files (and a contiguous TIFF stack) hold their voxels x
fastest, then y, then z, from some byte offset; a ``.npy`` holds a C-order ``(z, y, x)``
array, the same layout. :class:`MappedStore` maps the file (nothing is read until a window
is: only the pages of the window are) and returns each window ``(z, y, x)``, converted
(scaling, byte order) to the store's dtype.
"""

from __future__ import annotations

import mmap
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

try:  # numpy >= 2
    from numpy.lib.array_utils import byte_bounds
except ImportError:  # numpy 1.x
    byte_bounds = np.byte_bounds  # noqa: NPY201

from ..errors import LoadError
from ..lazy import Box
from ._common import reader_errors
from ._stream import native, native_dtype

#: Bytes of the file a window read touches before its pages are let go.
_RUN_BYTES = 1 << 18


class MappedStore:
    """A :class:`~vomkit.lazy.Store` over ``sizes`` voxels (x first, as headers list them) of
    ``file_dtype`` stored x fastest from byte ``offset`` of ``path``.

    ``axes``: the three of ``sizes`` that make up the volume (the others have length 1);
    ``convert``: applied to each window (e.g. NIfTI's scaling), giving ``dtype``.
    Thread-safe: the map is read-only and each window is a new array.
    """

    chunks = (64, 64, 64)

    def __init__(
        self,
        path: Path,
        file_dtype: np.dtype,
        offset: int,
        sizes: Sequence[int],
        *,
        axes: Sequence[int] = (0, 1, 2),
        convert: Callable[[np.ndarray], np.ndarray] | None = None,
        dtype: np.dtype | None = None,
        format_name: str = "",
    ) -> None:
        self.path, self.file_dtype, self.offset = Path(path), np.dtype(file_dtype), int(offset)
        self.format_name = format_name
        self._c_shape = tuple(int(n) for n in reversed(tuple(sizes)))
        ndim = len(self._c_shape)
        self._c_axes = tuple(ndim - 1 - int(a) for a in reversed(tuple(axes)))  # z, y, x
        self.shape = tuple(self._c_shape[a] for a in self._c_axes)
        # The kept axes come out of the map in file order; this puts them as (z, y, x).
        self._order = tuple(sorted(self._c_axes).index(a) for a in self._c_axes)
        self._convert = convert
        self.dtype = native_dtype(self.file_dtype if dtype is None else dtype)
        self._map: np.ndarray | None = None

    @property
    def nbytes(self) -> int:
        return int(np.prod(self._c_shape)) * self.file_dtype.itemsize

    def check_size(self, *, exact: bool = False) -> None:
        """Refuse a file too short for the header's voxels (``exact``: or longer)."""
        with reader_errors(self.path, self.format_name or "data"):
            size = self.path.stat().st_size
        need = self.offset + self.nbytes
        if size < need or (exact and size != need):
            raise LoadError(
                self.path,
                f"the file has {size:,} bytes but its {self.format_name} header gives "
                f"{self.nbytes:,} bytes of voxels from byte {self.offset:,}"
                + (f" ({need:,} in all)" if exact else ""),
            )

    def _mapped(self) -> np.ndarray:
        if self._map is None:  # two threads may both map the file: either map serves
            with reader_errors(self.path, self.format_name or "data"):
                self._map = np.memmap(
                    self.path, dtype=self.file_dtype, mode="r", offset=self.offset,
                    shape=self._c_shape,
                )  # fmt: skip
        return self._map

    def read(self, box: Box) -> np.ndarray:
        index: list[object] = [0] * len(self._c_shape)
        for axis, part in zip(self._c_axes, box, strict=True):
            index[axis] = part
        mapped = self._mapped()
        view = np.asarray(mapped[tuple(index)])
        window = view.transpose(self._order)
        out = np.empty(window.shape, dtype=self.dtype)
        # A run of the outermost file axis at a time, its pages let go after each: a window
        # touches a page (and the kernel faults in its neighbours) for every row it crosses.
        outer = self._order.index(0) if view.ndim else 0
        rows = max(1, _RUN_BYTES // max(1, view[0].nbytes if view.ndim else 1))
        for r0 in range(0, view.shape[0] if view.ndim else 1, rows):
            run = [slice(None)] * out.ndim
            run[outer] = slice(r0, min(r0 + rows, view.shape[0]))
            part = window[tuple(run)]  # slicing: no copy of the window
            out[tuple(run)] = native(part if self._convert is None else self._convert(part))
            self._release(mapped, view[r0 : r0 + rows])
        return out

    def _release(self, mapped: np.ndarray, view: np.ndarray) -> None:
        """Let the pages the window touched go from this process (they stay in the page
        cache): a pass over a file larger than memory keeps only what the renderer keeps,
        and its resident size stays under the budget."""
        mm = getattr(mapped, "_mmap", None)
        if mm is None or view.size == 0 or not hasattr(mm, "madvise"):
            return
        base = byte_bounds(mapped)[0] - self.offset % mmap.ALLOCATIONGRANULARITY
        low, high = byte_bounds(view)
        start = (low - base) // mmap.PAGESIZE * mmap.PAGESIZE
        try:
            mm.madvise(mmap.MADV_DONTNEED, start, high - base - start)
        except (OSError, ValueError):  # a system without it: the pages stay until evicted
            pass
