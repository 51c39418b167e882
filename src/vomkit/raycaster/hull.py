"""Where each ray may first meet an occupied block: the blocks' projection onto the image.

Empty-space skipping (``skipping``) walks every ray through the empty boxes in front of the
visible content, one box exit at a time; a ray that passes beside the content walks the whole
box. Projecting the occupied blocks onto the image instead gives, for each tile of
``2**HULL_SHIFT`` pixels a side, a distance ``t`` (mm along the ray, as ``RaySetup`` measures
it) before which none of its rays is in an occupied block, or ``inf`` where none of them
meets one: the ray caster starts a ray a sample before the one at that distance, or not at
all. The samples it leaves out are samples in empty blocks, which the skipping would have
passed over, so the picture is bit-identical.

Only blocks that could be the first occupied block along a ray are projected: an occupied
block all of whose 26 neighbours are occupied lies behind one of them along every ray from
outside the volume's box (a ray passes from block to neighbouring block). That holds with a
crop box too, whose rays start inside the volume: the blocks in front of a ray's first
sample bound it whether or not the ray samples them. The screen map (``rays.screen_map``)
takes a voxel index position to the pixel it projects to and a lower bound on its distance
along that pixel's ray; where part of the box lies at or behind the camera's plane, a ray
may start inside the box, and no bound is given.
"""

from __future__ import annotations

import numpy as np

from .rays import box_footprints, project_boxes
from .skipping import dilate, pool

#: Tiles of 2**HULL_SHIFT pixels a side share one distance: 8, the ray caster's tiles
#: (tiles of 4 pixels took 2.3 ms a frame, these 1.5 ms: ct-head at 512^2).
HULL_SHIFT = 3


#: Updates of the tiles' distances at most before the blocks are taken two by two per axis:
#: a view where each block covers many tiles needs no finer blocks.
MOST_UPDATES = 1 << 22


def candidates(blocks: np.ndarray) -> np.ndarray:
    """bool, ``blocks``' shape: the occupied blocks that may be the first occupied block along
    a ray from outside the volume, those with an unoccupied neighbour among their 26 or on
    the grid's edge."""
    occupied = np.asarray(blocks) != 0
    outside = np.pad(~occupied, 1, constant_values=True)  # beyond the grid's edge: empty
    near_empty = dilate(outside, 1)[1:-1, 1:-1, 1:-1] != 0  # an empty block among the 26
    return occupied & near_empty


def _tile_updates(blocks, block, hi, screen, size):
    """For each candidate block, the tiles its footprint (``rays.box_footprints``) covers and
    its least distance: the flat indices of the tiles and the distances of every update, and
    their number."""
    width, height = size
    k, j, i = np.nonzero(blocks)
    lo = np.stack([i, j, k], axis=1).astype(np.float64) * block  # (N, 3) x, y, z
    projected = project_boxes(lo, np.minimum(lo + block, hi), screen)
    rects = box_footprints(projected, size)
    seen = (rects[:, 1] > rects[:, 0]) & (rects[:, 3] > rects[:, 2])
    t = projected[..., 2].min(axis=0)[seen]
    row0, col0 = rects[seen, 0] >> HULL_SHIFT, rects[seen, 2] >> HULL_SHIFT
    nrow = ((rects[seen, 1] - 1) >> HULL_SHIFT) - row0 + 1
    ncol = ((rects[seen, 3] - 1) >> HULL_SHIFT) - col0 + 1
    across = -(-width // (1 << HULL_SHIFT))
    index, dist = [], []
    for dr in range(int(nrow.max(initial=0))):  # the rectangles row by row of tiles
        on = nrow > dr
        start = (row0[on] + dr) * across + col0[on]
        span = ncol[on]
        owner = np.repeat(np.arange(span.size), span)
        index.append(np.repeat(start, span) + (np.arange(owner.size)
                     - np.repeat(np.cumsum(span) - span, span)))  # fmt: skip
        dist.append(t[on][owner])
    if not index:
        return np.zeros(0, np.int64), np.zeros(0), 0
    index = np.concatenate(index)
    return index, np.concatenate(dist), int(index.size)


def first_distances(
    blocks: np.ndarray,
    block: int,
    shape: tuple[int, int, int],
    screen: np.ndarray | None,
    size: tuple[int, int],
) -> np.ndarray | None:
    """(ceil(H / 2**HULL_SHIFT), ceil(W / 2**HULL_SHIFT)) float64: per tile of pixels, a
    distance in mm along its rays before which none of them is in an occupied block of
    ``blocks`` (``block`` voxels a side, of a volume of ``shape`` (z, y, x)); ``inf`` where
    none meets one. ``screen`` is the frame's ``rays.screen_map``, ``size`` ``(width,
    height)``. None where the map gives no bound (no map, or part of the volume at or behind
    the camera's plane, where a ray may start inside it)."""
    if screen is None:
        return None
    screen = np.asarray(screen, np.float64)
    width, height = (int(v) for v in size)
    nz, ny, nx = shape
    hi = np.array([nx - 1, ny - 1, nz - 1], np.float64)
    projected = project_boxes(np.zeros((1, 3)), hi[None], screen)[:, 0]  # the box's corners
    if np.any(projected[:, 3] <= 0.0) or np.any(projected[:, 2] <= 0.0):
        return None
    tiles = (-(-height // (1 << HULL_SHIFT)), -(-width // (1 << HULL_SHIFT)))
    t_first = np.full(tiles, np.inf)
    grid = candidates(blocks)
    while True:
        index, t, n = _tile_updates(grid, block, hi, screen, (width, height))
        if n <= MOST_UPDATES or max(grid.shape) == 1:
            break
        grid, block = pool(grid, 2) != 0, 2 * block  # pooled: the same space, fewer blocks
    np.minimum.at(t_first.ravel(), index, t)
    return t_first
