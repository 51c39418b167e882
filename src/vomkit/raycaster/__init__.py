"""Ray casting (``docs/method.md``, step 1): volume + transfer function + camera -> RayBuffers.

``cast_cpu`` runs the numba kernels, ``cast_reference`` the numpy oracle; the GPU backend is
``vomkit.gl`` and the table that names them all is ``vomkit.backends``.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..camera import Camera
from ..crop import Crop, parse_crop
from ..errors import ParameterError
from ..lazy import LazyVolume
from ..params import LightingParams, RaycastParams
from ..transfer import TransferFunction
from ..volume import Volume
from .buffers import RayBuffers
from .rays import RaySetup
from .setup import setup_rays

# Block value ranges per volume, computed once (the data of a Volume never changes).
_BLOCK_RANGES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _block_ranges(volume: Volume):
    from .skipping import block_ranges
    from .voxels import kernel_voxels

    ranges = _BLOCK_RANGES.get(volume)
    if ranges is None:
        ranges = _BLOCK_RANGES[volume] = block_ranges(kernel_voxels(volume)[0])
    return ranges


def _is_integer(volume: Volume) -> bool:
    return bool(np.issubdtype(volume.data.dtype, np.integer))


# Cell occupancy per volume, for the last transfer function's zero-opacity pattern.
_CELLS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cells(volume: Volume, lut):
    """The per-cell occupancy of ``volume`` under ``lut``, its bricks
    (``skipping.cell_levels``) and its full blocks (``skipping.full_blocks``), rebuilt only
    when the set of transparent lookup entries changes (not on a camera move or an opacity
    scaling)."""
    from .skipping import cell_levels, full_blocks
    from .voxels import kernel_voxels

    key = (lut.lo, lut.inv_step, (lut.table[:, 3] > 0).tobytes())
    cached = _CELLS.get(volume)
    if cached is None or cached[0] != key:
        cells, bricks = cell_levels(kernel_voxels(volume)[0], lut)
        cached = _CELLS[volume] = (key, cells, bricks, full_blocks(cells))
    return cached[1:]


# Pre-integration's grids per volume, for the last transfer function and reach.
_SEGMENT_CELLS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _segment_cells(volume: Volume, lut, reach: int, cells):
    """``skipping.segment_grids`` of ``volume``'s cells under ``lut``, made once per set of
    transparent entries and reach."""
    from .skipping import segment_grids

    key = (lut.lo, lut.inv_step, (lut.table[:, 3] > 0).tobytes(), reach)
    cached = _SEGMENT_CELLS.get(volume)
    if cached is None or cached[0] != key:
        cached = _SEGMENT_CELLS[volume] = (key, *segment_grids(cells, reach))
    return cached[1:]


def in_memory_level(volume, camera: Camera, size, raycast_params: RaycastParams):
    """For the backends that cast a volume in memory (``reference``, ``gl``): a volume read by
    windows as its level for this view (``streamed.choose_level``) read whole, a volume of its
    own (framed by its own box, its opacities per voxel of that level); a
    :class:`~vomkit.volume.Volume` as it is."""
    if not isinstance(volume, LazyVolume):
        return volume, raycast_params
    from ..lazy import level_volume
    from .streamed import choose_level

    level = choose_level(volume, camera, size, raycast_params.level)
    return level_volume(volume, level), raycast_params


def check_size(size) -> tuple[int, int]:
    """``size = (width, height)`` as ints, each in [1, 8192] (else :class:`ParameterError`)."""
    width, height = (int(v) for v in size)
    if not (1 <= width <= 8192 and 1 <= height <= 8192):
        raise ParameterError(f"image size must be between 1x1 and 8192x8192, got {size}")
    return width, height


def lookup_table(volume: Volume, tf: TransferFunction, raycast_params: RaycastParams):
    """The transfer function tabulated over ``volume``'s value range for this step size."""
    lo, hi = volume.value_range
    return tf.lookup_table(lo, hi, raycast_params.sample_distance, integers=_is_integer(volume),
                           segments=raycast_params.preintegrate)  # fmt: skip


def block_occupancy(volume: Volume, lut, raycast_params: RaycastParams | None = None):
    """Which blocks of ``BLOCK``^3 voxels hold a visible value under ``lut`` (the block value
    ranges are computed once per volume): the empty-space skipping grid every backend reads.
    With pre-integration (``raycast_params.preintegrate``), the blocks a segment ending in
    them may see (the grid dilated by the blocks within a segment's reach)."""
    from .skipping import BLOCK, classify_blocks, dilate, segment_reach

    blocks = classify_blocks(*_block_ranges(volume), lut)
    if raycast_params is not None and raycast_params.preintegrate:
        reach = segment_reach(volume.affine, volume.spacing, raycast_params.sample_distance)
        blocks = dilate(blocks, -(-reach // BLOCK))
    return blocks


def _rays_and_table(volume, tf, camera, size, raycast_params, lighting, crop):
    width, height = check_size(size)
    crop = parse_crop(crop)
    rays = setup_rays(volume, camera, width, height, raycast_params, lighting, crop=crop)
    return rays, lookup_table(volume, tf, raycast_params)


def cast_cpu(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (512, 512),
    *,
    raycast_params: RaycastParams | None = None,
    lighting: LightingParams | None = None,
    normals: bool = False,
    crop: Crop | None = None,
) -> RayBuffers:
    """The ray-casting pass (``docs/method.md``, step 1) on the CPU with numba.

    Parameters
    ----------
    volume : Volume
        The scan (and its labels), indexed ``(z, y, x)`` with its voxel-to-world affine.
    tf : TransferFunction
        Maps data values to color and opacity.
    camera : Camera
        The orbit camera.
    size : (int, int)
        ``(width, height)`` of the image in pixels, each in [1, 8192].
    raycast_params, lighting : RaycastParams, LightingParams
        Sampling and early termination; Phong lighting (defaults when None).
    normals : bool
        Also write ``RayBuffers.normal`` (for the object-space occlusion operators).
    crop : (x0, x1, y0, y1, z0, z1), optional
        A box in world mm (``vomkit.crop``): the rays sample only inside it; outside it,
        space is empty. None: the whole volume.

    Returns
    -------
    RayBuffers
        ``color`` (H, W, 4) premultiplied, ``depth`` (H, W) the normalized depth ``z`` (0 near,
        1 far side of the bounding box, background exactly 1.0), ``ids`` (H, W) the structure
        id at the depth sample.

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, section 3 (the color, depth and
    structure-id maps); ``docs/method.md``.
    """
    from .numba_backend import raycast_numba
    from .voxels import kernel_voxels

    raycast_params = raycast_params or RaycastParams()
    lighting = lighting or LightingParams()
    if isinstance(volume, LazyVolume):  # read by windows: its level, brick by brick
        from .streamed import cast_level

        check_size(size)
        return cast_level(volume, tf, camera, size, raycast_params=raycast_params,
                          lighting=lighting, normals=normals, crop=parse_crop(crop))  # fmt: skip
    rays, lut = _rays_and_table(volume, tf, camera, size, raycast_params, lighting, crop)
    voxels, labels = kernel_voxels(volume)  # one array type per input, built once
    if not raycast_params.skip_empty:
        return raycast_numba(voxels, labels, lut, rays, raycast_params, lighting, normals=normals)
    from .hull import first_distances
    from .skipping import BLOCK, segment_reach

    height, width = rays.t_enter.shape
    cells, bricks, full = _cells(volume, lut)
    if raycast_params.preintegrate:
        reach = segment_reach(volume.affine, volume.spacing, raycast_params.sample_distance)
        occupancy, cells, bricks, full = _segment_cells(volume, lut, reach, cells)
    else:
        occupancy = block_occupancy(volume, lut)
    t_first = first_distances(occupancy, BLOCK, volume.shape, rays.screen, (width, height))
    return raycast_numba(
        voxels, labels, lut, rays, raycast_params, lighting, occupancy, BLOCK, cells,
        normals=normals, bricks=bricks, t_first=t_first, full=full,
    )  # fmt: skip


def cast_reference(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (512, 512),
    *,
    raycast_params: RaycastParams | None = None,
    lighting: LightingParams | None = None,
    normals: bool = False,
    crop: Crop | None = None,
) -> RayBuffers:
    """:func:`cast_cpu` in plain numpy, sample by sample: the slow, obvious test oracle. A
    volume read by windows is cast from its level (:func:`in_memory_level`) read whole."""
    from .reference import raycast_reference

    raycast_params = raycast_params or RaycastParams()
    lighting = lighting or LightingParams()
    volume, raycast_params = in_memory_level(volume, camera, size, raycast_params)
    rays, lut = _rays_and_table(volume, tf, camera, size, raycast_params, lighting, crop)
    return raycast_reference(
        volume.data, volume.labels, lut, rays, raycast_params, lighting, normals=normals
    )


__all__ = [
    "LazyVolume",
    "RayBuffers",
    "RaySetup",
    "block_occupancy",
    "cast_cpu",
    "cast_reference",
    "check_size",
    "in_memory_level",
    "lookup_table",
    "setup_rays",
]
