"""The OpenGL backend: ray casting and the VOM in compute shaders (moderngl, headless EGL).

Same functions, same signatures and same buffers as the numba backends:

- :func:`raycast_gl` ``(data, labels, lut, rays, raycast_params, lighting, occupancy, block,
  normals=False)`` -> :class:`~vomkit.raycast.RayBuffers`, like
  ``raycast.numba_backend.raycast_numba``;
- :func:`shade_gl` ``(color, depth, ids, vicinity, halo, background)`` -> image, like
  ``vom.numba_backend.shade_numba``;
- :class:`GlRenderer` keeps textures and buffers on the GPU between re-shades.

Shaders are ``shaders/*.glsl``. ``vomkit.backends`` names this backend beside the others.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..params import Color, HaloParams, LightingParams, RaycastParams, VicinityParams
from ..raycast.buffers import RayBuffers
from ..raycast.rays import RaySetup
from ..transfer import LookupTable, TransferFunction
from ..volume import Volume
from .context import (
    GlUnavailableError,
    gl_available,
    gl_context,
    gl_info,
    hardware_gl,
    is_software,
)

_DEFAULT: dict = {}


def default_renderer():
    """The process-wide :class:`GlRenderer` (created on first use)."""
    from .renderer import GlRenderer

    if "r" not in _DEFAULT:
        _DEFAULT["r"] = GlRenderer()
    return _DEFAULT["r"]


def raycast_gl(
    data: np.ndarray,
    labels: np.ndarray | None,
    lut: LookupTable,
    rays: RaySetup,
    raycast_params: RaycastParams,
    lighting: LightingParams,
    occupancy: np.ndarray | None = None,
    block: int = 8,
    normals: bool = False,
) -> RayBuffers:
    """Cast on the GPU with the CPU's per-pixel rays; the buffers are also kept there.
    ``normals`` also writes ``RayBuffers.normal``."""
    r = default_renderer()
    r.raycast(data, labels, lut, rays, raycast_params, lighting, occupancy, block, normals=normals)
    return r.read_buffers()


def shade_gl(
    color: np.ndarray,
    depth: np.ndarray,
    ids: np.ndarray,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    *,
    vicinity_term: np.ndarray | None = None,
) -> np.ndarray:
    """steps 2-6 of docs/method.md on the GPU: the final (H, W, 3) float32 image. Buffers the GPU
    already holds (the last cast's, read back) are not uploaded again. ``vicinity_term``: an
    occlusion operator's darkening (H, W), applied in place of eq. 6-7."""
    r = default_renderer()
    r.upload_buffers(RayBuffers(color=color, depth=depth, ids=ids))
    if vicinity_term is not None:
        return r.shade_given(vicinity, halo, background, vicinity_term)
    return r.shade(vicinity, halo, background)


def shade_volume_gl(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    geometry,
    source,
    radius_mm: float,
) -> np.ndarray | None:
    """steps 2-6 with ``vom-volume``'s term computed on the GPU too
    (``occlusion/volume_field.py``, step 4, in ``shaders/volume_term.comp.glsl``): the final
    (H, W, 3) float32 image; None without the normal buffer, the source or the view geometry
    the term reads (the CPU's term then says what is missing). Buffers the GPU already holds
    are not uploaded again."""
    from ..occlusion.operators import FRACTION_FACTOR_UNIT

    if buffers.normal is None or source is None or geometry.to_world is None:
        return None
    r = default_renderer()
    r.upload_buffers(buffers)
    factor = vicinity.factor / FRACTION_FACTOR_UNIT
    return r.shade_volume(vicinity, halo, background, geometry, source, radius_mm, factor)


def cast_gl(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (512, 512),
    *,
    raycast_params: RaycastParams | None = None,
    lighting: LightingParams | None = None,
    normals: bool = False,
    crop=None,
) -> RayBuffers:
    """``raycast.cast_cpu`` on the GPU: the same arguments, the same buffers.

    Rays are generated in the shader (the formulas of ``raycast.setup``, in float32, the crop
    box's slabs included); the buffers also stay on the GPU, so that :func:`shade_gl` right
    after does not upload them.
    """
    from ..crop import parse_crop
    from ..raycast import block_occupancy, check_size, lookup_table
    from ..raycast.skipping import BLOCK

    crop = parse_crop(crop)
    raycast_params = raycast_params or RaycastParams()
    lighting = lighting or LightingParams()
    width, height = check_size(size)
    lut = lookup_table(volume, tf, raycast_params)
    occupancy = block_occupancy(volume, lut) if raycast_params.skip_empty else None
    renderer = default_renderer()
    renderer.raycast_camera(volume, camera, (width, height), lut, raycast_params, lighting,
                            occupancy, BLOCK, normals=normals, crop=crop)  # fmt: skip
    return renderer.read_buffers()


__all__ = [
    "GlUnavailableError",
    "is_software",
    "cast_gl",
    "default_renderer",
    "gl_available",
    "gl_context",
    "gl_info",
    "hardware_gl",
    "raycast_gl",
    "shade_gl",
    "shade_volume_gl",
]
