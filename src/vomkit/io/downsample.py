"""A pyramid of levels built in one pass over level 0: 2x2x2 means of the data, 2x2x2 modes
of the labels, each level half the size of the one above (rounded up).

Level ``l + 1``'s voxel ``(k, j, i)`` is the block ``[2k : 2k + 2, 2j : 2j + 2, 2i : 2i + 2]``
of level ``l``; along an axis of odd size the last block is partial and averages what it has.
Its scale is level 0's times ``2 ** l`` and its translation moves to the centre of the
``2 ** l`` block (NGFF's convention): see :func:`level_geometry`.

:class:`PyramidBuilder` takes level 0 in z slabs, front to back, and hands each level's
voxels on in slabs as soon as they are complete, holding no more than one slab per level
(plus the odd plane waiting for its partner): its memory does not grow with the volume.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..errors import ParameterError

# Levels are built down to one whose longest axis is at most this many voxels.
COARSEST_AXIS = 64
Slab = tuple[np.ndarray, np.ndarray | None]


def half_shape(shape: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(-(-int(n) // 2) for n in shape)


def pyramid_shapes(
    shape: tuple[int, int, int], levels: int | None = None
) -> list[tuple[int, int, int]]:
    """The shape of every level, level 0 first: down to a longest axis of at most
    :data:`COARSEST_AXIS` voxels (``levels=None``), or ``levels`` levels.

    A level is never made thinner than 2 voxels on an axis (a renderable grid): without
    ``levels`` the pyramid stops before one would be; with ``levels`` that is an error.
    """
    shapes = [tuple(int(n) for n in shape)]
    if levels is not None:
        if isinstance(levels, bool) or not isinstance(levels, int | np.integer) or levels < 1:
            raise ParameterError(f"levels must be a whole number >= 1, got {levels!r}")
    while (len(shapes) < levels) if levels is not None else max(shapes[-1]) > COARSEST_AXIS:
        smaller = half_shape(shapes[-1])
        if min(smaller) < 2:
            if levels is None:
                break
            raise ParameterError(
                f"levels={levels}: level {len(shapes)} of a {shape} (z, y, x) grid would be "
                f"{smaller}, thinner than 2 voxels"
            )
        shapes.append(smaller)  # type: ignore[arg-type]
    return shapes  # type: ignore[return-value]


def level_geometry(
    scale: np.ndarray, translation: np.ndarray, level: int
) -> tuple[np.ndarray, np.ndarray]:
    """Level ``level``'s scale and translation from level 0's (any axis order)."""
    factor = 2.0**level
    scale = np.asarray(scale, dtype=np.float64)
    return scale * factor, np.asarray(translation, dtype=np.float64) + scale * (factor - 1) / 2


def _pair_sums(a: np.ndarray, axis: int, dtype) -> np.ndarray:
    """Sums of neighbouring pairs along ``axis`` (the last one alone for an odd length).
    Slices added, not ``np.add.reduceat``: that measured 5x slower on 16-bit slabs."""
    n = a.shape[axis]
    even: list = [slice(None)] * a.ndim
    odd: list = [slice(None)] * a.ndim
    even[axis], odd[axis] = slice(0, n - 1, 2), slice(1, n, 2)  # n // 2 planes each
    out = np.add(a[tuple(even)], a[tuple(odd)], dtype=dtype)
    index = even
    if n % 2:
        index[axis] = slice(n - 1, n)
        out = np.concatenate([out, a[tuple(index)].astype(dtype)], axis=axis)
    return out


def _block_sums(a: np.ndarray, dtype) -> np.ndarray:
    for axis in range(3):
        a = _pair_sums(a, axis, dtype)
    return a


# Planes of a slab reduced at a time: the float sums of 8 planes, not of the whole slab.
_PLANES = 8


def mean_2x2x2(block: np.ndarray) -> np.ndarray:
    """The 2x2x2 means of a ``(z, y, x)`` block, in its dtype (integers rounded); partial
    blocks at the far ends average what they have, and NaN voxels are left out of a mean
    (NaN only where a whole block is NaN)."""
    block = np.asarray(block)
    if block.shape[0] <= _PLANES:
        return _mean(block)
    out = np.empty(half_shape(block.shape), dtype=block.dtype)
    for z in range(0, block.shape[0], _PLANES):
        part = _mean(block[z : z + _PLANES])
        out[z // 2 : z // 2 + part.shape[0]] = part
    return out


def _mean(block: np.ndarray) -> np.ndarray:
    small = block.dtype.itemsize <= 2 and block.dtype.kind in "biu"
    acc = np.float32 if small else np.float64  # float32 sums of 8 16-bit values are exact
    if block.dtype.kind == "f":
        valid = ~np.isnan(block)
        if not valid.all():
            sums = _block_sums(np.where(valid, block, 0), np.float64)
            counts = _block_sums(valid.view(np.uint8), np.float64)
            with np.errstate(invalid="ignore", divide="ignore"):
                return (sums / counts).astype(block.dtype)
    counts = np.ones((), dtype=acc)
    for axis in range(3):
        n = block.shape[axis]
        per = np.minimum(2, n - np.arange(0, n, 2)).astype(acc)
        counts = counts * per.reshape([-1 if a == axis else 1 for a in range(3)])
    means = _block_sums(block, acc) / counts
    if block.dtype.kind == "f":
        return means.astype(block.dtype)
    info = np.iinfo(block.dtype) if block.dtype.kind in "iu" else None
    means = np.rint(means)
    if info is not None:
        means = np.clip(means, info.min, info.max)
    return means.astype(block.dtype)


def mode_2x2x2(labels: np.ndarray) -> np.ndarray:
    """The most frequent id of each 2x2x2 block of a ``(z, y, x)`` label block (ties to the
    larger id; partial blocks vote with what they have), in its dtype."""
    labels = np.asarray(labels)
    out_shape = half_shape(labels.shape)
    out = np.empty(out_shape, dtype=labels.dtype)
    for k in range(out_shape[0]):  # two planes at a time: int64 votes of 2 planes only
        pair = labels[2 * k : 2 * k + 2].astype(np.int64)
        pad = [(0, 2 - pair.shape[0])] + [(0, n % 2) for n in pair.shape[1:]]
        pair = np.pad(pair, pad, constant_values=-1)
        _, ny, nx = pair.shape
        votes = pair.reshape(2, ny // 2, 2, nx // 2, 2).transpose(1, 3, 0, 2, 4)
        votes = votes.reshape(ny // 2, nx // 2, 8)
        counts = (votes[..., :, None] == votes[..., None, :]).sum(axis=-1)
        score = np.where(votes >= 0, counts * (2**40) + votes, -1)
        out[k] = np.take_along_axis(votes, score.argmax(axis=-1)[..., None], axis=-1)[..., 0]
    return out


class PyramidBuilder:
    """Levels ``1 .. len(shapes) - 1`` from level 0's z slabs, in one pass.

    Args:
        shapes: every level's shape (:func:`pyramid_shapes`), level 0 first.
        emit: ``emit(level, z0, data, labels)`` for each run of planes of a level (level 0's
            slabs included, as given), in order of z within each level.

    ``push(data, labels)`` takes level 0's next slab (``labels`` None, or the label slab of
    the same planes); ``finish()`` after the last slab flushes the partial blocks.
    """

    def __init__(
        self,
        shapes: list[tuple[int, int, int]],
        emit: Callable[[int, int, np.ndarray, np.ndarray | None], None],
    ) -> None:
        self.shapes = list(shapes)
        self.emit = emit
        self._next_z = [0] * len(self.shapes)
        self._odd: list[Slab | None] = [None] * len(self.shapes)

    def push(self, data: np.ndarray, labels: np.ndarray | None = None) -> None:
        self._take(0, data, labels)

    def _take(self, level: int, data: np.ndarray, labels: np.ndarray | None) -> None:
        if data.shape[0] == 0:
            return
        self.emit(level, self._next_z[level], data, labels)
        self._next_z[level] += data.shape[0]
        if level + 1 >= len(self.shapes):
            return
        odd = self._odd[level]
        if odd is not None:
            data = np.concatenate([odd[0], data])
            labels = None if labels is None else np.concatenate([odd[1], labels])  # type: ignore[list-item]
            self._odd[level] = None
        even = data.shape[0] - data.shape[0] % 2
        if even < data.shape[0]:
            self._odd[level] = (data[even:], None if labels is None else labels[even:])
        if even:
            self._reduce(level, data[:even], None if labels is None else labels[:even])

    def _reduce(self, level: int, data: np.ndarray, labels: np.ndarray | None) -> None:
        self._take(level + 1, mean_2x2x2(data), None if labels is None else mode_2x2x2(labels))

    def finish(self) -> None:
        for level in range(len(self.shapes) - 1):
            odd = self._odd[level]
            if odd is not None:
                self._odd[level] = None
                self._reduce(level, *odd)
        for level, shape in enumerate(self.shapes):
            if self._next_z[level] != shape[0]:
                raise RuntimeError(
                    f"level {level} got {self._next_z[level]} of its {shape[0]} planes"
                )
