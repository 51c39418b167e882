"""The last occlusion term, kept for re-shades that do not change it.

An operator's term (eq. 6's place in ``docs/method.md``) depends on the buffers, the view
geometry, the volume source, the operator, its radius and the selected structures; vicinity
shading's factor, power and color (eq. 5 and 7) and every halo parameter act after it. So a
re-shade that moves only those sliders can apply the term it computed last instead of
computing it again (10 to 20 ms at 512x512 for ``vom-volume`` and the screen-space
operators, against about 2 ms for the effects).

The buffers are recognised by identity (kept buffers are not modified, by the same contract
as the GPU's resident buffers), the geometry by value (the viewer builds it anew for every
frame), the source by its volume, transfer function and crop box.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable

import numpy as np

from ..camera import ViewGeometry

_lock = threading.Lock()
_last: list = []  # at most one entry: (key, refs, geometry, term)


def _ref(obj):
    return None if obj is None else weakref.ref(obj)


def _alive(refs: tuple, objs: tuple) -> bool:
    return all(
        (r is None and o is None) or (r is not None and r() is o)
        for r, o in zip(refs, objs, strict=True)
    )


def same_geometry(a: ViewGeometry, b: ViewGeometry) -> bool:
    """Whether two view geometries map pixels to the same millimetres."""
    if a is b:
        return True
    scalars = ("extent_mm", "z_offset_mm", "focal_mm", "perspective")
    if any(getattr(a, s) != getattr(b, s) for s in scalars):
        return False
    if (a.to_world is None) != (b.to_world is None):
        return False
    arrays = [(a.xs, b.xs), (a.ys, b.ys)]
    if a.to_world is not None:
        arrays.append((a.to_world, b.to_world))
    return all(x.shape == y.shape and np.array_equal(x, y) for x, y in arrays)


def memoized_term(
    compute: Callable[[], np.ndarray],
    name: str,
    depth: np.ndarray,
    ids: np.ndarray,
    normal: np.ndarray | None,
    geometry: ViewGeometry,
    source,
    size: tuple,
    structures: tuple[int, ...] | None,
) -> np.ndarray:
    """``compute()``'s term, or the one kept from the last call with the same inputs
    (``size``: the operator's size as it reads it, e.g. ``("mm", 20.0)``). The term returned
    is read-only: the kept one is shared."""
    source_key = None
    objs: tuple = (depth, ids, normal)
    if source is not None:
        source_key = (source.crop,)
        objs += (source.identity, source.tf)
    else:
        objs += (None, None)
    key = (name, size, structures, source_key)
    with _lock:
        if _last:
            k, refs, geo, term = _last[0]
            if k == key and _alive(refs, objs) and same_geometry(geo, geometry):
                return term
    term = compute()
    term.setflags(write=False)
    try:
        refs = tuple(_ref(o) for o in objs)
    except TypeError:  # an object that takes no weak reference: keep nothing
        return term
    with _lock:
        _last[:] = [(key, refs, geometry, term)]
    return term


def forget() -> None:
    """Drop the kept term (tests; memory)."""
    with _lock:
        _last.clear()
