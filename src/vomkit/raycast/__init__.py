"""Ray casting (SPEC step 1): volume + transfer function + camera -> RayBuffers."""

from __future__ import annotations

import weakref

from ..camera import Camera
from ..errors import ParameterError
from ..params import RaycastParams, ShadingParams
from ..transfer import TransferFunction
from ..volume import Volume
from .buffers import RayBuffers
from .setup import RaySetup, setup_rays

BACKENDS = ("numba", "reference")

# Block value ranges per volume, computed once (the data of a Volume never changes).
_BLOCK_RANGES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _block_ranges(volume: Volume):
    from .skipping import block_ranges

    ranges = _BLOCK_RANGES.get(volume)
    if ranges is None:
        ranges = _BLOCK_RANGES[volume] = block_ranges(volume.data)
    return ranges


def raycast(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (512, 512),
    *,
    params: RaycastParams | None = None,
    shading: ShadingParams | None = None,
    backend: str = "numba",
) -> RayBuffers:
    """Cast one ray per pixel of a ``size = (width, height)`` image through ``volume``.

    Returns the color, depth (SPEC's z: 0 near, 1 far side of the bounding box, background
    exactly 1.0) and structure-id buffers.
    """
    params = params or RaycastParams()
    shading = shading or ShadingParams()
    width, height = (int(v) for v in size)
    if not (1 <= width <= 8192 and 1 <= height <= 8192):
        raise ParameterError(f"image size must be between 1x1 and 8192x8192, got {size}")
    rays = setup_rays(volume, camera, width, height, params, shading)
    lo, hi = volume.value_range
    lut = tf.lookup_table(lo, hi, params.sample_distance)
    if backend == "numba":
        from .numba_backend import raycast_numba

        occupancy = None
        if params.skip_empty:
            from .skipping import BLOCK, classify_blocks

            occupancy = classify_blocks(*_block_ranges(volume), lut)
        return (
            raycast_numba(volume.data, volume.labels, lut, rays, params, shading, occupancy, BLOCK)
            if occupancy is not None
            else raycast_numba(volume.data, volume.labels, lut, rays, params, shading)
        )
    if backend == "reference":
        from .reference import raycast_reference

        return raycast_reference(volume.data, volume.labels, lut, rays, params, shading)
    raise ParameterError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")


__all__ = ["RayBuffers", "RaySetup", "raycast", "setup_rays", "BACKENDS"]
