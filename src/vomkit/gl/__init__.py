"""The OpenGL backend: ray casting and the VOM in compute shaders (moderngl, headless EGL).

Same functions, same signatures and same buffers as the numba backends:

- :func:`raycast_gl` ``(data, labels, lut, rays, params, shading, occupancy, block,
  normals=False)`` -> :class:`~vomkit.raycast.RayBuffers`, like
  ``raycast.numba_backend.raycast_numba``;
- :func:`shade_gl` ``(color, depth, ids, vicinity, halo, background)`` -> image, like
  ``vom.numba_backend.shade_numba``;
- :class:`GlRenderer` keeps textures and buffers on the GPU between re-shades.

Shaders are ``shaders/*.glsl``. ``backend_name`` says in words what a backend runs on.
"""

from __future__ import annotations

import numpy as np

from ..params import Color, HaloParams, RaycastParams, ShadingParams, VicinityParams
from ..raycast.buffers import RayBuffers
from ..raycast.setup import RaySetup
from ..transfer import LookupTable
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
    params: RaycastParams,
    shading: ShadingParams,
    occupancy: np.ndarray | None = None,
    block: int = 8,
    normals: bool = False,
) -> RayBuffers:
    """Cast on the GPU with the CPU's per-pixel rays; the buffers are also kept there.
    ``normals`` also writes ``RayBuffers.normal``."""
    r = default_renderer()
    r.raycast(data, labels, lut, rays, params, shading, occupancy, block, normals=normals)
    return r.read_buffers()


def shade_gl(
    color: np.ndarray,
    depth: np.ndarray,
    ids: np.ndarray,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
) -> np.ndarray:
    """SPEC steps 2-6 on the GPU: the final (H, W, 3) float32 image. Buffers the GPU already
    holds (the last cast's, read back) are not uploaded again."""
    r = default_renderer()
    r.upload_buffers(RayBuffers(color=color, depth=depth, ids=ids))
    return r.shade(vicinity, halo, background)


def resolve_backend(backend: str) -> str:
    """``"auto"`` -> ``"gl"`` on a hardware OpenGL device, else ``"numba"``; ``"cpu"`` ->
    ``"numba"``; other names unchanged."""
    if backend == "auto":
        return "gl" if hardware_gl() else "numba"
    if backend == "cpu":
        return "numba"
    return backend


def backend_name(backend: str) -> str:
    """In words, what ``backend`` runs on, e.g. ``"cpu (numba, 2 threads)"`` or
    ``"gl (NVIDIA H100 80GB HBM3/PCIe/SSE2, OpenGL 4.6.0 NVIDIA 550.54)"``."""
    chosen = resolve_backend(backend)
    if chosen == "gl":
        info = gl_info()
        kind = " software" if is_software(info["GL_RENDERER"]) else ""
        return f"gl{kind} ({info['GL_RENDERER']}, OpenGL {info['GL_VERSION']})"
    if chosen == "numba":
        import numba

        n = numba.get_num_threads()
        return f"cpu (numba, {n} thread{'s' if n != 1 else ''})"
    if chosen == "reference":
        return "reference (numpy)"
    return chosen


__all__ = [
    "GlUnavailableError",
    "backend_name",
    "default_renderer",
    "gl_available",
    "gl_context",
    "gl_info",
    "hardware_gl",
    "raycast_gl",
    "resolve_backend",
    "shade_gl",
]
