"""Label maps of a volume read by windows: checked in one streaming pass, paired window by window.

:func:`vomkit.io.load_labels` resamples a whole label map onto a whole image; for a
:class:`~vomkit.lazy.LazyVolume` the same rules apply a window at a time. The label map is
itself read by windows (any format :func:`vomkit.io.open_lazy` opens); one pass over it
checks its ids (integers, >= 0, below 2**31) and finds which are present, for the names of
the structures; then each window of the image grid takes, nearest neighbour through the two
affines, the label of the label voxel whose centre is closest (0 outside the label box), or
the label at the same index for files without geometry.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import LoadError
from ..lazy import Box, Store
from ..lazy import slabs as store_slabs

# Bytes of labels a slab of the checking pass holds.
_SLAB_BYTES = 16 << 20


def check_ids(path: object, store: Store) -> tuple[list[int], bool]:
    """``(nonzero ids present ascending, whether float labels need a cast to int32)``.

    Raises LoadError for non-integer values, negative ids or ids of 2**31 and over, as
    :func:`vomkit.io.load_labels` does.
    """
    nz, ny, nx = store.shape
    itemsize = np.dtype(store.dtype).itemsize
    thickness = max(1, _SLAB_BYTES // max(1, ny * nx * itemsize))
    is_float = np.dtype(store.dtype).kind == "f"
    present: set[int] = set()
    top = np.iinfo(np.int32).max
    for _, slab in store_slabs(store, thickness):
        if slab.size == 0:
            continue
        if is_float and not np.array_equal(slab, np.round(slab)):
            raise LoadError(path, f"label volume must hold integer ids, got {slab.dtype} values")
        lo, hi = slab.min(), slab.max()
        if lo < 0:
            raise LoadError(path, f"label ids must be >= 0, found {lo}")
        if hi > top:
            raise LoadError(path, f"label ids must lie in 0 .. 2**31 - 1, found {hi}")
        if hi <= 65535:
            counts = np.bincount(slab.ravel().astype(np.intp, copy=False), minlength=int(hi) + 1)
            present.update(int(i) for i in np.flatnonzero(counts))
        else:
            present.update(int(i) for i in np.unique(slab))
    present.discard(0)
    return sorted(present), is_float


def is_default_affine(affine: np.ndarray) -> bool:
    """A positive diagonal with origin 0: what a file without geometry gets (an NRRD
    without ``space directions``)."""
    diagonal = np.diag(np.diag(affine))
    return bool(np.allclose(affine, diagonal) and (np.diag(affine) > 0).all())


class CastLabels:
    """A label store read as ``dtype`` (float ids as int32, 0/255 masks as 0/1)."""

    def __init__(self, store: Store, dtype: np.dtype, *, nonzero: bool = False) -> None:
        self.store, self.dtype, self.nonzero = store, np.dtype(dtype), nonzero
        self.shape, self.chunks = store.shape, store.chunks

    def read(self, box: Box) -> np.ndarray:
        window = self.store.read(box)
        if self.nonzero:
            return (window != 0).astype(self.dtype)
        return window.astype(self.dtype)


class ResampledLabels:
    """A label store on another grid, read on the image's: nearest neighbour through
    ``index_map`` (image voxel index ``(i, j, k, 1)`` to label voxel index), 0 outside.

    The rounding is :func:`vomkit.io.load_labels`' (``floor(x + 0.5 + 1e-6)``); each
    window reads from the label store only the box its voxels map into.
    """

    def __init__(self, labels: Store, index_map: np.ndarray, image_shape: Sequence[int]):
        self.labels, self.index_map = labels, np.asarray(index_map, dtype=np.float64)
        self.shape = tuple(int(n) for n in image_shape)
        self.dtype = np.dtype(labels.dtype)
        self.chunks = (64, 64, 64)

    def overlaps(self) -> bool:
        """Whether the image box maps into the label box at all (its corners' bounds)."""
        lo, hi = self._bounds(tuple(slice(0, n) for n in self.shape))  # type: ignore[arg-type]
        return bool((hi >= lo).all())

    def _bounds(self, box: Box) -> tuple[np.ndarray, np.ndarray]:
        """The label index box ``(lo, hi)`` (z, y, x, inclusive, clipped) ``box`` maps into."""
        (z0, z1), (y0, y1), (x0, x1) = ((b.start, b.stop - 1) for b in box)
        corners = np.array([[i, j, k, 1.0] for i in (x0, x1) for j in (y0, y1) for k in (z0, z1)]).T
        mapped = np.floor(self.index_map[:3] @ corners + 0.5 + 1e-6)  # (3, 8): i, j, k
        lz, ly, lx = self.labels.shape
        lo = np.maximum(mapped.min(axis=1)[::-1], 0).astype(np.intp)
        hi = np.minimum(mapped.max(axis=1)[::-1], np.array([lz, ly, lx]) - 1).astype(np.intp)
        return lo, hi

    def read(self, box: Box) -> np.ndarray:
        zs, ys, xs = box
        out = np.zeros((zs.stop - zs.start, ys.stop - ys.start, xs.stop - xs.start), self.dtype)
        lo, hi = self._bounds(box)
        if (hi < lo).any():
            return out
        source = self.labels.read(tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True)))
        rotation, offset = self.index_map[:3, :3], self.index_map[:3, 3]
        i = np.arange(xs.start, xs.stop, dtype=np.float64)
        j = np.arange(ys.start, ys.stop, dtype=np.float64)[:, None]
        plane = [rotation[a, 0] * i + rotation[a, 1] * j + offset[a] for a in range(3)]
        lz, ly, lx = self.labels.shape
        for m, k in enumerate(range(zs.start, zs.stop)):
            li, lj, lk = (np.floor(plane[a] + rotation[a, 2] * k + 0.5 + 1e-6) for a in range(3))
            inside = (li >= 0) & (li < lx) & (lj >= 0) & (lj < ly) & (lk >= 0) & (lk < lz)
            if inside.any():
                out[m][inside] = source[
                    lk[inside].astype(np.intp) - lo[0],
                    lj[inside].astype(np.intp) - lo[1],
                    li[inside].astype(np.intp) - lo[2],
                ]
        return out


class MaskStack:
    """Binary masks on the image grid as one label map: mask ``n`` (from 1) gives id ``n``
    where it is nonzero; where masks overlap, the later one wins."""

    def __init__(self, masks: Sequence[Store]) -> None:
        self.masks = list(masks)
        self.shape = tuple(masks[0].shape)
        self.dtype = np.dtype(np.uint8 if len(masks) < 256 else np.uint16)
        self.chunks = (64, 64, 64)

    def read(self, box: Box) -> np.ndarray:
        out = np.zeros([b.stop - b.start for b in box], dtype=self.dtype)
        for sid, mask in enumerate(self.masks, start=1):
            out[mask.read(box) != 0] = sid
        return out
