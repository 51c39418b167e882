"""The rendering backends, in one table: each a ray-casting pass and an effects pass.

| name | ray casting | effects (steps 2-6 of ``docs/method.md``) |
|---|---|---|
| ``cpu`` | ``raycast.cast_cpu`` (numba) | ``vom.shade_numba`` (numba) |
| ``gl`` | ``gl.cast_gl`` (OpenGL compute shaders) | ``gl.shade_gl`` |
| ``reference`` | ``raycast.cast_reference`` (numpy) | ``vom.shade_numpy`` (numpy) |

The ``gl`` backend also computes ``vom-volume``'s term itself (``Backend.own_terms``:
``gl.shade_volume_gl``); the other operators' terms come from the CPU, and every backend
applies them.

``auto`` resolves to ``gl`` on a hardware OpenGL device and to ``cpu`` otherwise;
``numba`` and ``numpy`` are older names of ``cpu`` and ``reference``. Every other module asks
this one: adding a backend is one :class:`Backend` entry in :data:`BACKENDS` plus its test.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .camera import Camera
from .crop import parse_crop
from .errors import ParameterError, rename_keywords
from .params import Color, HaloParams, LightingParams, RaycastParams, VicinityParams
from .raycast import RayBuffers, cast_cpu, cast_reference
from .transfer import TransferFunction
from .volume import Volume
from .vom import shade_numpy


def _shade_cpu(color, depth, ids, vicinity, halo, background, *, vicinity_term=None):
    from . import jit
    from .vom.numba_backend import shade_numba

    jit.wait_ahead("vomkit.vom")  # a second process may be compiling these kernels
    image = shade_numba(color, depth, ids, vicinity, halo, background, vicinity_term=vicinity_term)
    jit.mark_compiled("vomkit.vom")
    return image


#: A light that changes nothing (ambient 1, no diffuse or specular term): the shaded ray
#: caster then writes exactly the flat one's picture (``c * 1 + 0``), only slower.
NEUTRAL_LIGHT = LightingParams(enabled=True, ambient=1.0, diffuse=0.0, specular=0.0)
SHADED = "vomkit.raycast:shaded"  # jit markers of the ray caster's compiled variants


def ray_variant(lighting: LightingParams, normals: bool) -> str:
    """The jit marker of the ray-cast variant ``lighting`` and ``normals`` compile."""
    if lighting.enabled:
        return SHADED
    return "vomkit.raycast:flat-normals" if normals else "vomkit.raycast:flat"


def _cast_cpu(volume, tf, camera, size=(512, 512), *, raycast_params=None, lighting=None,
              normals=False, crop=None) -> RayBuffers:  # fmt: skip
    """``cast_cpu``; a flat frame whose variant this machine has not compiled yet, where the
    shaded one is, is cast by the shaded kernel under ``NEUTRAL_LIGHT`` (the same picture,
    no compile) while a second process compiles the flat variant for later frames."""
    from . import jit

    lighting = lighting or LightingParams()
    variant = ray_variant(lighting, normals)
    kw = dict(raycast_params=raycast_params, normals=normals, crop=crop)
    if variant != SHADED and not jit.compiled(variant) and jit.compiled(SHADED):
        jit.compile_ahead(variant)
        return cast_cpu(volume, tf, camera, size, lighting=NEUTRAL_LIGHT, **kw)
    buffers = cast_cpu(volume, tf, camera, size, lighting=lighting, **kw)
    jit.mark_compiled(variant)
    return buffers


def compile_ray_variant(variant: str) -> None:
    """Compile (or load from numba's cache) the ray-cast ``variant`` (``ray_variant``) on a
    tiny volume, and mark it compiled: what ``jit.compile_ahead`` runs in a second process."""
    from . import jit
    from .volume import volume_from_array

    z, y, x = np.mgrid[:6, :6, :6]
    ball = ((x - 2.5) ** 2 + (y - 2.5) ** 2 + (z - 2.5) ** 2 < 5).astype(np.int16) * 100
    volume = volume_from_array(ball, labels=(ball > 0).astype(np.uint8), source="warm-up")
    tf = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.0), (100, 0.8)])
    lighting = LightingParams(enabled=variant == SHADED)
    cast_cpu(volume, tf, Camera(), (4, 4), lighting=lighting, normals=variant.endswith("normals"))
    jit.mark_compiled(variant)


def _cast_gl(*args, **kw) -> RayBuffers:
    from .gl import cast_gl

    return cast_gl(*args, **kw)


def _shade_gl(color, depth, ids, vicinity, halo, background, *, vicinity_term=None):
    from .gl import shade_gl

    return shade_gl(color, depth, ids, vicinity, halo, background, vicinity_term=vicinity_term)


def _shade_volume_gl(*args):
    from .gl import shade_volume_gl

    return shade_volume_gl(*args)


@dataclass(frozen=True)
class Backend:
    """One backend.

    Attributes:
        name: its name on the command line and in the API.
        raycast: ``raycast(volume, tf, camera, size, *, raycast_params, lighting, normals,
            crop) -> RayBuffers``.
        shade: ``shade(color, depth, ids, vicinity, halo, background) -> image`` (H, W, 3).
        takes_term: whether ``shade`` also takes ``vicinity_term=`` (an occlusion operator's
            darkening); a backend without it has such frames shaded on the CPU.
        description: what it runs on, in a few words.
        own_terms: occlusion operator name -> ``shade(buffers, vicinity, halo, background,
            geometry, source, radius_mm) -> image or None``: the frame shaded with that
            operator's term computed by the backend itself (None: what it needs is missing,
            and the term comes from the CPU as for every other operator).
    """

    name: str
    raycast: Callable[..., RayBuffers]
    shade: Callable[..., np.ndarray]
    takes_term: bool
    description: str
    own_terms: Mapping[str, Callable[..., np.ndarray | None]] = field(default_factory=dict)


BACKENDS: dict[str, Backend] = {
    b.name: b
    for b in (
        Backend("cpu", _cast_cpu, _shade_cpu, True, "numba on the CPU"),
        Backend(
            "gl",
            _cast_gl,
            _shade_gl,
            True,
            "OpenGL compute shaders (headless EGL)",
            {"vom-volume": _shade_volume_gl},
        ),  # fmt: skip
        Backend("reference", cast_reference, shade_numpy, True, "the slow numpy oracle"),
    )
}
#: Older names, still accepted.
ALIASES = {"numba": "cpu", "numpy": "reference"}
#: What ``--backend`` offers.
CHOICES: tuple[str, ...] = ("auto", *BACKENDS)


def resolve_backend(name: str) -> Backend:
    """The :class:`Backend` called ``name`` (``auto``: ``gl`` on a hardware OpenGL device,
    else ``cpu``); a :class:`ParameterError` lists the choices."""
    if name == "auto":
        from .gl import hardware_gl

        name = "gl" if hardware_gl() else "cpu"
    name = ALIASES.get(name, name)
    try:
        return BACKENDS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown backend {name!r}; choose one of {', '.join(CHOICES)}"
        ) from None


def backend_name(name: str) -> str:
    """In words, what backend ``name`` runs on, e.g. ``"cpu (numba, 2 threads)"`` or
    ``"gl (NVIDIA H100 80GB HBM3/PCIe/SSE2, OpenGL 4.6.0 NVIDIA 550.54)"``."""
    backend = resolve_backend(name)
    if backend.name == "gl":
        from .gl import gl_info, is_software

        info = gl_info()
        kind = " software" if is_software(info["GL_RENDERER"]) else ""
        return f"gl{kind} ({info['GL_RENDERER']}, OpenGL {info['GL_VERSION']})"
    if backend.name == "cpu":
        import numba

        n = numba.get_num_threads()
        return f"cpu (numba, {n} thread{'s' if n != 1 else ''})"
    return f"{backend.name} ({backend.description})"


def raycast(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (512, 512),
    *,
    raycast_params: RaycastParams | None = None,
    lighting: LightingParams | None = None,
    backend: str = "cpu",
    normals: bool = False,
    crop: Sequence[float] | None = None,
    **deprecated,
) -> RayBuffers:
    """Cast one ray per pixel of a ``size = (width, height)`` image through ``volume``.

    Parameters
    ----------
    volume, tf, camera, size
        The scan, its transfer function, the camera and the image size in pixels.
    raycast_params, lighting : RaycastParams, LightingParams
        Sampling and Phong lighting (defaults when None).
    backend : str
        A name of :data:`CHOICES` (``cpu``, ``gl``, ``reference`` or ``auto``).
    normals : bool
        Also write ``RayBuffers.normal`` (for the object-space occlusion operators).
    crop : (x0, x1, y0, y1, z0, z1), optional
        A box in world mm (``vomkit.crop``): only its inside is sampled; outside it, space is
        empty (checked: a :class:`ParameterError` for a malformed box). None: no crop.

    Returns
    -------
    RayBuffers
        The color, the normalized depth ``z`` (0 near, 1 far side of the bounding box,
        background exactly 1.0) and the structure ids (``docs/method.md``, step 1).
    """
    rename_keywords(deprecated, {"params": "raycast_params", "shading": "lighting"}, "raycast")
    raycast_params = deprecated.pop("raycast_params", raycast_params)
    lighting = deprecated.pop("lighting", lighting)
    if deprecated:
        raise TypeError(f"raycast() got unexpected keyword arguments {sorted(deprecated)}")
    return resolve_backend(backend).raycast(
        volume, tf, camera, size, raycast_params=raycast_params, lighting=lighting,
        normals=normals, crop=parse_crop(crop),
    )  # fmt: skip


def shade(
    backend: str,
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    *,
    vicinity_term: np.ndarray | None = None,
) -> np.ndarray:
    """The effects pass of ``backend`` on ``buffers``: the final (H, W, 3) float32 image.

    ``vicinity_term`` (an occlusion operator's darkening) goes to the CPU when the backend's
    own pass does not take one. A ``gl`` backend re-uses the buffers its last cast left on the
    GPU instead of uploading them again.
    """
    chosen = resolve_backend(backend)
    if vicinity_term is not None and not chosen.takes_term:
        chosen = BACKENDS["cpu"]
    args = (buffers.color, buffers.depth, buffers.ids, vicinity, halo, background)
    if chosen.takes_term:
        return chosen.shade(*args, vicinity_term=vicinity_term)
    return chosen.shade(*args)


def shade_own_term(
    backend: str,
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    geometry,
    source,
    radius_mm: float,
) -> np.ndarray | None:
    """The frame shaded with ``vicinity.operator``'s term computed by ``backend`` itself (the
    whole effects pass on its device, ``Backend.own_terms``), or None when the backend does
    not compute that term."""
    own = resolve_backend(backend).own_terms.get(vicinity.operator)
    if own is None:
        return None
    return own(buffers, vicinity, halo, background, geometry, source, float(radius_mm))


__all__ = [
    "ALIASES",
    "BACKENDS",
    "Backend",
    "CHOICES",
    "backend_name",
    "raycast",
    "resolve_backend",
    "shade",
    "shade_own_term",
]
