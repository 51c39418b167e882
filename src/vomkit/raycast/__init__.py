"""Ray casting (SPEC step 1): volume + transfer function + camera -> RayBuffers."""

from __future__ import annotations

import weakref

import numpy as np

from ..camera import Camera
from ..errors import ParameterError
from ..params import RaycastParams, ShadingParams
from ..transfer import TransferFunction
from ..volume import Volume
from .buffers import RayBuffers
from .setup import RaySetup, setup_rays

BACKENDS = ("auto", "cpu", "gl", "numba", "reference")

# Block value ranges per volume, computed once (the data of a Volume never changes).
_BLOCK_RANGES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _block_ranges(volume: Volume):
    from .skipping import block_ranges

    ranges = _BLOCK_RANGES.get(volume)
    if ranges is None:
        ranges = _BLOCK_RANGES[volume] = block_ranges(volume.data)
    return ranges


def _is_integer(volume: Volume) -> bool:
    return bool(np.issubdtype(volume.data.dtype, np.integer))


# Cell occupancy per volume, for the last transfer function's zero-opacity pattern.
_CELLS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cells(volume: Volume, lut):
    """The per-cell occupancy of ``volume`` under ``lut``, rebuilt only when the set of
    transparent lookup entries changes (not on a camera move or an opacity scaling)."""
    from .skipping import cell_occupancy

    key = (lut.lo, lut.inv_step, (lut.table[:, 3] > 0).tobytes())
    cached = _CELLS.get(volume)
    if cached is None or cached[0] != key:
        cached = _CELLS[volume] = (key, cell_occupancy(volume.data, lut))
    return cached[1]


def raycast(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (512, 512),
    *,
    params: RaycastParams | None = None,
    shading: ShadingParams | None = None,
    backend: str = "numba",
    normals: bool = False,
) -> RayBuffers:
    """Cast one ray per pixel of a ``size = (width, height)`` image through ``volume``.

    Returns the color, depth (SPEC's z: 0 near, 1 far side of the bounding box, background
    exactly 1.0) and structure-id buffers. ``backend``: ``"numba"`` (alias ``"cpu"``),
    ``"gl"`` (OpenGL compute shaders; the buffers also stay on the GPU for ``shade_buffers``),
    ``"auto"`` (gl on a hardware OpenGL device, else numba) or ``"reference"`` (numpy).
    ``normals`` also writes ``RayBuffers.normal`` (for the object-space occlusion operators).
    """
    if backend in ("auto", "cpu"):
        from ..gl import resolve_backend

        backend = resolve_backend(backend)
    params = params or RaycastParams()
    shading = shading or ShadingParams()
    width, height = (int(v) for v in size)
    if not (1 <= width <= 8192 and 1 <= height <= 8192):
        raise ParameterError(f"image size must be between 1x1 and 8192x8192, got {size}")
    lo, hi = volume.value_range
    if backend == "gl":
        from ..gl import default_renderer
        from .skipping import BLOCK, classify_blocks

        lut = tf.lookup_table(lo, hi, params.sample_distance, integers=_is_integer(volume))
        occupancy = classify_blocks(*_block_ranges(volume), lut) if params.skip_empty else None
        renderer = default_renderer()
        # Rays generated in the shader (the same formulas as setup_rays, in float32).
        renderer.raycast_camera(volume, camera, (width, height), lut, params, shading,
                                occupancy, BLOCK, normals=normals)  # fmt: skip
        return renderer.read_buffers()
    rays = setup_rays(volume, camera, width, height, params, shading)
    lut = tf.lookup_table(lo, hi, params.sample_distance, integers=_is_integer(volume))
    if backend == "numba":
        from .numba_backend import raycast_numba

        if not params.skip_empty:
            return raycast_numba(
                volume.data, volume.labels, lut, rays, params, shading, normals=normals
            )
        from .skipping import BLOCK, classify_blocks

        occupancy = classify_blocks(*_block_ranges(volume), lut)
        cells = _cells(volume, lut)
        return raycast_numba(
            volume.data, volume.labels, lut, rays, params, shading, occupancy, BLOCK, cells,
            normals=normals,
        )  # fmt: skip
    if backend == "reference":
        from .reference import raycast_reference

        return raycast_reference(
            volume.data, volume.labels, lut, rays, params, shading, normals=normals
        )
    raise ParameterError(f"unknown backend {backend!r}; choose one of {', '.join(BACKENDS)}")


__all__ = ["RayBuffers", "RaySetup", "raycast", "setup_rays", "BACKENDS"]
