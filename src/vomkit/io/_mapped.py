"""Windows of an uncompressed file through a memory map: the store of the random-access formats.

NIfTI, NRRD, MetaImage and raw files (and a contiguous TIFF stack) hold their voxels x
fastest, then y, then z, from some byte offset; a ``.npy`` holds a C-order ``(z, y, x)``
array, the same layout. :class:`MappedStore` maps the file (nothing is read until a window
is: only the pages of the window are) and returns each window ``(z, y, x)``, converted
(scaling, byte order) to the store's dtype.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..errors import LoadError
from ..lazy import Box
from ._common import reader_errors
from ._stream import native, native_dtype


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
        window = np.asarray(self._mapped()[tuple(index)]).transpose(self._order)
        if self._convert is not None:
            window = self._convert(window)
        return np.ascontiguousarray(native(window))
