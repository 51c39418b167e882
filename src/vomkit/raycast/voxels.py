"""What reaches the ray-cast kernels: one array type per voxel type, runtime flags for the rest.

numba compiles a kernel once per combination of argument types, and an array's type holds
its dtype, its layout and whether it is writeable or aligned. So that scans and options share
compiled kernels, a volume reaches them as :class:`KernelVoxels`: one read-only, C-contiguous,
aligned array of one of five types (uint8, int8, uint16, int16, float32), read as it is (a
view, no copy), with ``offset`` added to every value (the lookup table's lower end moves by
it instead). Other voxel types are converted once per volume (``kernel_voxels``):

=================  =========================================================
voxel type          what the kernels read
=================  =========================================================
uint8, int8,        the data (a view)
uint16, int16,
float32
other integers      ``value - min`` as uint16 (exact) when the range spans at most
                    65535, else float32
float64             float32 (as the GPU backend's texture holds them)
=================  =========================================================

The labels go to one of three fixed types (:class:`KernelLabels`: uint8, uint16 or int32;
label ids are never negative, so a signed type's bits are its values) and the ray caster
tests ``kind`` at the depth sample, so labels or none are the same compiled kernel.

Measured and rejected (benchmarks/README.md, start-up): one kernel for every voxel type,
the type a runtime ``kind`` choosing among three fixed-type arrays, with int16 read as uint16
bits plus an XOR. Inlined per array type at each read it took 11-12.5 s to compile (a single
type 4.5 s); with the reads in one shared function 5.5 s, but frames ran 20-50% slower.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..volume import Volume

#: The voxel types the kernels read as they are (one compiled variant each).
NATIVE = (np.dtype(np.uint8), np.dtype(np.int8), np.dtype(np.uint16), np.dtype(np.int16),
          np.dtype(np.float32))  # fmt: skip
LABELS_NONE = 0
LABELS_U8 = 1
LABELS_U16 = 2
LABELS_I32 = 3


def fixed(array: np.ndarray, dtype) -> np.ndarray:
    """``array`` as a read-only, aligned, C-contiguous array of ``dtype`` (a view when it
    already is one): the one array type each kernel argument is compiled for."""
    out = np.ascontiguousarray(array, dtype=dtype)
    if not out.flags.aligned:
        out = out.copy()
    out = out.view()
    out.flags.writeable = False
    return out


def empty(dtype, ndim: int = 3) -> np.ndarray:
    """A 0-size stand-in of the fixed type for an input that is absent."""
    return fixed(np.zeros((0,) * ndim, dtype=dtype), dtype)


@dataclass(frozen=True, eq=False)
class KernelVoxels:
    """A volume's voxels as the kernels read them: ``data`` (one of ``NATIVE``) holds
    ``value + offset``."""

    data: np.ndarray
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class KernelLabels:
    """Label ids from the array ``kind`` names (LABELS_NONE: all three empty)."""

    u8: np.ndarray
    u16: np.ndarray
    i32: np.ndarray
    kind: int

    @property
    def arrays(self) -> tuple:
        """The ray caster's four label arguments."""
        return self.u8, self.u16, self.i32, self.kind


def to_kernel_voxels(data: np.ndarray) -> KernelVoxels:
    """``data`` (z, y, x), any real dtype, as :class:`KernelVoxels` (see the module's table)."""
    data = np.asarray(data)
    dt = data.dtype.newbyteorder("=") if data.dtype.byteorder not in ("=", "|") else data.dtype
    if dt in NATIVE:
        return KernelVoxels(fixed(data, dt))
    if dt.kind in "iu":
        lo, hi = int(data.min()), int(data.max())
        if hi - lo <= 0xFFFF:
            return KernelVoxels(fixed(data - lo, np.uint16), float(-lo))
    return KernelVoxels(fixed(data, np.float32))


def to_kernel_labels(labels: np.ndarray | None) -> KernelLabels:
    """``labels`` (ids >= 0, below 2**31, as ``Volume`` checks them) or None as
    :class:`KernelLabels`."""
    slots = {LABELS_U8: empty(np.uint8), LABELS_U16: empty(np.uint16), LABELS_I32: empty(np.int32)}
    kind = LABELS_NONE
    if labels is not None:
        labels = np.ascontiguousarray(labels)
        size = labels.dtype.itemsize
        kind = {1: LABELS_U8, 2: LABELS_U16}.get(size, LABELS_I32)
        target = slots[kind].dtype
        native = labels.dtype.byteorder in ("=", "|")
        arr = labels.view(target) if size == target.itemsize and native else labels.astype(target)
        slots[kind] = fixed(arr, target)
    return KernelLabels(slots[LABELS_U8], slots[LABELS_U16], slots[LABELS_I32], kind)


# Built once per volume (the data of a Volume never changes).
_VOXELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def kernel_voxels(volume: Volume) -> tuple[KernelVoxels, KernelLabels]:
    """``volume``'s data and labels as the kernels read them, built on first use."""
    cached = _VOXELS.get(volume)
    if cached is None:
        cached = _VOXELS[volume] = (to_kernel_voxels(volume.data), to_kernel_labels(volume.labels))
    return cached


__all__ = [
    "NATIVE",
    "KernelLabels",
    "KernelVoxels",
    "empty",
    "fixed",
    "kernel_voxels",
    "to_kernel_labels",
    "to_kernel_voxels",
]
