"""What reaches the ray-cast kernels: one voxel type, runtime flags for the rest.

numba compiles a kernel once per combination of argument types, and an array's type holds
its dtype, its layout and whether it is writeable or aligned; each ray-cast variant costs
about 5 s to compile on first use. So that every scan shares the compiled kernels, a volume
reaches them as :class:`KernelVoxels`: one read-only, C-contiguous, aligned **int16** array
whose value ``s`` stands for the scan value ``s * step + base``. The kernels never convert
back: the lookup table's ends move instead (:meth:`KernelVoxels.table`), so a sample costs the
same. As VTK's fixed-point mapper does (it casts every scalar type to 16 bits with a shift
and a scale), the conversion is made once per volume (``kernel_voxels``):

=======================  ============================================================
voxel type               what the kernels read
=======================  ============================================================
int16                    the data (a view)
uint16 up to 32767       the data (a view of the same bits)
uint8, int8              the values, widened (exact)
other integers, and      ``value - (min + 32768)`` (exact) when the values span at most
integer-valued floats    65535
other floats (and        the values quantised to 65536 levels over their range:
integers beyond 16 bits) ``step = (max - min) / 65535``, rounding error at most ``step / 2``
=======================  ============================================================

Quantising the floats is the one change of value: the lookup table the kernel reads them
through spans the same range with about 4096 entries (``TransferFunction.lookup_table``), so
a sample's error is at most 1/32 of a table step. On the float scans of the benchmark set
(mr-head, cta-head-avm) the 8-bit images differ from those of float32 voxels by at most a
few levels in a few pixels (benchmarks/LOG.md, start-up). The numpy reference reads the
scan's own values; the tests bound the difference.

Memory: int16 scans and uint16 scans up to 32767 (CT and most MR) are read in place; uint8
scans hold an int16 copy (twice their size), other types one int16 copy (half of float32).

The labels go to one of three fixed types (:class:`KernelLabels`: uint8, uint16 or int32;
label ids are never negative, so a signed type's bits are its values) and the ray caster
tests ``kind`` at the depth sample, so labels or none are the same compiled kernel.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..volume import Volume

#: The one voxel type the kernels read.
VOXEL_DTYPE = np.dtype(np.int16)
LEVELS = 65536  # int16 values: -32768 .. 32767
SLAB_VOXELS = 1 << 22  # voxels converted at a time (bounds the float64 temporaries)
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
    """A volume's voxels as the kernels read them: ``data`` (int16) holds ``s`` for the value
    ``s * step + base``; ``exact`` says every value is represented exactly."""

    data: np.ndarray
    base: float = 0.0
    step: float = 1.0
    exact: bool = True

    def values(self, stored):
        """Scan values of kernel values ``stored`` (scalars or arrays)."""
        return stored * self.step + self.base if (self.base or self.step != 1.0) else stored

    def table(self, lut) -> tuple[float, float]:
        """(lo, inv_step) of ``lut`` over the kernel values: entry ``(s - lo) * inv_step``
        for the kernel value ``s`` is entry ``(value - lut.lo) * lut.inv_step``."""
        return float((lut.lo - self.base) / self.step), float(lut.inv_step * self.step)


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


def _slabs(data: np.ndarray, convert) -> np.ndarray:
    """``convert(slab)`` of every run of z slices into one new int16 array."""
    out = np.empty(data.shape, VOXEL_DTYPE)
    per = max(1, SLAB_VOXELS // max(1, data[0].size))
    for k in range(0, data.shape[0], per):
        out[k : k + per] = convert(data[k : k + per])
    return out


def _integral(data: np.ndarray) -> bool:
    """Whether float ``data`` holds only whole numbers (checked slab by slab)."""
    per = max(1, SLAB_VOXELS // max(1, data[0].size))
    return all(
        bool(np.all(np.rint(data[k : k + per]) == data[k : k + per]))
        for k in range(0, data.shape[0], per)
    )


@dataclass(frozen=True)
class Conversion:
    """How values of one voxel type and range become kernel values (the module's table):
    ``kind`` is ``"view"`` (int16, or uint16 up to 32767: the same bits), ``"widen"``
    (uint8, int8), ``"shift"`` (``value - base``, exact) or ``"levels"`` (65536 levels over the
    range, ``step`` apart). Made once per volume (:func:`conversion_for`), applied to the
    whole array or to each window of it alike (:func:`convert`)."""

    kind: str
    base: float = 0.0
    step: float = 1.0

    @property
    def exact(self) -> bool:
        return self.kind != "levels"

    def table(self, lut) -> tuple[float, float]:
        """(lo, inv_step) of ``lut`` over the kernel values (``KernelVoxels.table``)."""
        return float((lut.lo - self.base) / self.step), float(lut.inv_step * self.step)

    def kernel_voxels(self, data: np.ndarray) -> KernelVoxels:
        """``data`` (any window of the volume) as :class:`KernelVoxels`."""
        return KernelVoxels(fixed(convert(data, self), VOXEL_DTYPE), self.base, self.step,
                            exact=self.exact)  # fmt: skip


def conversion_for(dtype, lo: float, hi: float, whole: bool) -> Conversion:
    """The :class:`Conversion` of voxels of ``dtype`` whose values span ``lo`` .. ``hi``
    (``whole``: a float type holding only whole numbers)."""
    dt = np.dtype(dtype)
    if dt.kind in "iu" and dt.itemsize == 2 and (dt.kind == "i" or hi <= 32767):
        return Conversion("view")
    if dt.kind in "iu" and dt.itemsize == 1:
        return Conversion("widen")
    if (dt.kind in "iu" or whole) and float(hi) - float(lo) < LEVELS:
        return Conversion("shift", float(int(lo) + LEVELS // 2))  # value - base: int16
    lo, hi = float(lo), float(hi)
    step = (hi - lo) / (LEVELS - 1) if hi > lo else 1.0
    base = lo + (LEVELS // 2) * step  # s = -32768 stands for lo, s = 32767 for hi
    return Conversion("levels", base, step)


def convert(data: np.ndarray, conversion: Conversion) -> np.ndarray:
    """``data`` as int16 kernel values under ``conversion`` (a view where the bits are
    already those; one new array otherwise)."""
    data = np.asarray(data)
    if data.dtype.byteorder not in ("=", "|"):
        data = data.astype(data.dtype.newbyteorder("="))
    kind = conversion.kind
    if kind == "view":
        return np.ascontiguousarray(data).view(VOXEL_DTYPE)
    if kind == "widen" or data.size == 0:
        return data.astype(VOXEL_DTYPE)
    if kind == "shift":
        shift = conversion.base
        if data.dtype.kind == "f":
            return _slabs(data, lambda d: d.astype(np.float64) - shift)
        return _slabs(data, lambda d: d.astype(np.int64) - int(shift))
    lo = conversion.base - (LEVELS // 2) * conversion.step
    step = conversion.step
    return _slabs(data, lambda d: np.rint((d.astype(np.float64) - lo) / step) - LEVELS // 2)


def to_kernel_voxels(data: np.ndarray) -> KernelVoxels:
    """``data`` (z, y, x), any real dtype with finite values, as :class:`KernelVoxels` (see
    the module's table)."""
    data = np.asarray(data)
    if data.size == 0:
        return Conversion("widen").kernel_voxels(data)
    lo, hi = data.min(), data.max()
    dt = data.dtype
    whole = dt.kind == "f" and _integral(data)
    return conversion_for(dt, float(lo), float(hi), whole).kernel_voxels(data)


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
    "Conversion",
    "LEVELS",
    "VOXEL_DTYPE",
    "KernelLabels",
    "KernelVoxels",
    "conversion_for",
    "convert",
    "empty",
    "fixed",
    "kernel_voxels",
    "to_kernel_labels",
    "to_kernel_voxels",
]
