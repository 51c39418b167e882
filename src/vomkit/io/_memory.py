"""The memory guard: refuse, from the header alone, a volume too large to hold whole here.

The estimate is of the volume *as rendered*: the voxel array in the type it is loaded as,
plus what the numba ray caster derives and keeps beside it, which is three bytes a voxel (the
``uint8`` cell-occupancy grid of empty-space skipping, ``raycaster/skipping.py``, and the
``uint16`` normal codes of Phong at the voxels, ``raycaster/normals.py``); the block grids
on top of it are under 1% and are not counted. A label map loaded later adds its own
bytes and is checked by its own reader. The limit is the memory budget of
:mod:`vomkit.memory` (``memory_limit=``, ``VOMKIT_MEMORY_LIMIT``, else half the available
memory). :func:`vomkit.open` does not refuse: it reads by windows what does not fit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from ..errors import LoadError
from ..memory import (  # noqa: F401  (re-exported: the readers take them from here)
    ENV_VAR,
    available_memory,
    limit_memory,
    mebibytes,
    memory_budget,
    memory_limit,
    parse_size,
)

# Bytes a voxel that the ray caster keeps beside the data (the cell-occupancy grid, the
# normal codes).
RENDER_BYTES_PER_VOXEL = 3


def downsampled_shape(shape: Sequence[int], factor: int) -> tuple[int, ...]:
    """The size of each axis after keeping every ``factor``-th voxel (ceil division)."""
    return tuple(-(-int(n) // factor) for n in shape)


def rendered_bytes(shape: Sequence[int], itemsize: int) -> int:
    """The estimate of the module docstring: voxels x (bytes a voxel + what the renderer keeps)."""
    return math.prod(int(n) for n in shape) * (int(itemsize) + RENDER_BYTES_PER_VOXEL)


def check_memory(
    path: Path | str, shape: Sequence[int], itemsize: int, *, downsample: int = 1
) -> None:
    """Refuse a volume of ``shape`` (any axis order) whose rendered size passes the limit.

    ``downsample``: the factor the reader applies while reading (every ``downsample``-th
    voxel of each axis is kept), so that ``--downsample`` is a way out of this error.
    """
    limit, origin = memory_limit()
    if limit is None:
        return
    kept = downsampled_shape(shape, downsample)
    nbytes = rendered_bytes(kept, itemsize)
    if nbytes <= limit:
        return
    size = " x ".join(str(int(n)) for n in kept)
    factor = max(2, math.ceil((nbytes / limit) ** (1 / 3)) * downsample)
    smaller = rendered_bytes(downsampled_shape(shape, factor), itemsize)
    raise LoadError(
        path,
        f"the volume ({size} voxels) needs about {mebibytes(nbytes)} to render, over the "
        f"memory limit of {mebibytes(limit)} ({origin}); load it with --downsample {factor} "
        f"(downsample={factor}, about {mebibytes(smaller)}), crop it, or raise {ENV_VAR}",
    )
