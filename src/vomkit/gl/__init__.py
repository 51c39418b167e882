"""The OpenGL backend: ray casting and the effects in compute shaders (moderngl, headless EGL).

Same functions, same signatures and same buffers as the numba backends:

- :func:`raycast_gl` ``(data, labels, lut, rays, raycast_params, lighting, occupancy, block,
  normals=False)`` -> :class:`~vomkit.raycaster.RayBuffers`, like
  ``raycaster.numba_backend.raycast_numba``;
- :func:`effects_gl` ``(EffectsInput)`` -> image, the effects entry of every backend
  (``vomkit.backends``);
- :class:`GlRenderer` keeps textures and buffers on the GPU between effects passes.

Shaders are ``shaders/*.glsl``. ``vomkit.backends`` names this backend beside the others.
"""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..effects.inputs import EffectsInput
from ..params import LightingParams, RaycastParams
from ..raycaster.buffers import RayBuffers
from ..raycaster.rays import RaySetup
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


def effects_gl(inp: EffectsInput) -> np.ndarray:
    """Steps 2-6 of docs/method.md on the GPU: the final (H, W, 3) float32 image. Buffers the
    GPU already holds (the last cast's, read back) are not uploaded again.

    With ``inp.darkening`` (an occlusion operator's, (H, W)), vicinity shading applies it in
    place of eq. 6-7. Without it, the pass computes the term of ``inp.vicinity.operator``
    itself: the paper's ``vom`` from the summed-area tables, or ``vom-volume``'s in
    ``shaders/volume_term.comp.glsl`` (``occlusion/volume_field.py``, step 4), nothing
    through the CPU but the final image (:data:`OWN_TERMS`).
    """
    from ..occlusion.operators import FRACTION_FACTOR_UNIT

    r = default_renderer()
    vicinity, halo, background = inp.vicinity, inp.halo, inp.background
    own_volume = inp.darkening is None and vicinity.enabled and vicinity.operator == "vom-volume"
    normal = inp.normal if own_volume else None  # only the volume's term reads it
    r.upload_buffers(RayBuffers(color=inp.color, depth=inp.depth, ids=inp.ids, normal=normal))
    if inp.darkening is not None:
        return r.effects_given(vicinity, halo, background, inp.darkening)
    if own_volume:
        factor = vicinity.factor / FRACTION_FACTOR_UNIT
        return r.effects_volume(vicinity, halo, background, inp.geometry, inp.source,
                                inp.radius_mm, factor)  # fmt: skip
    return r.effects(vicinity, halo, background)


#: The occlusion operators whose term :func:`effects_gl` computes on the GPU.
OWN_TERMS = frozenset({"vom", "vom-volume"})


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
    """``raycaster.cast_cpu`` on the GPU: the same arguments, the same buffers.

    Rays are generated in the shader (the formulas of ``raycaster.setup``, in float32, the crop
    box's slabs included); the buffers also stay on the GPU, so that :func:`effects_gl` right
    after does not upload them.
    """
    from ..crop import parse_crop
    from ..raycaster import block_occupancy, check_size, in_memory_level, lookup_table
    from ..raycaster.skipping import BLOCK

    crop = parse_crop(crop)
    raycast_params = raycast_params or RaycastParams()
    volume, raycast_params = in_memory_level(volume, camera, size, raycast_params)
    lighting = lighting or LightingParams()
    width, height = check_size(size)
    lut = lookup_table(volume, tf, raycast_params)
    occupancy = block_occupancy(volume, lut, raycast_params) if raycast_params.skip_empty else None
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
    "effects_gl",
    "OWN_TERMS",
]
