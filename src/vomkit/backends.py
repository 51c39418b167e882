"""The rendering backends, in one table: each a ray-casting pass and an effects pass.

| name | ray casting | effects (steps 2-6 of ``docs/method.md``) | own terms |
|---|---|---|---|
| ``cpu`` | ``raycaster.cast_cpu`` (numba) | ``effects.effects_numba`` (numba) | ``vom`` |
| ``gl`` | ``gl.cast_gl`` (OpenGL compute shaders) | ``gl.effects_gl`` | ``vom``, ``vom-volume`` |
| ``reference`` | ``raycaster.cast_reference`` (numpy) | ``effects.effects_numpy`` | ``vom`` |

Every backend's effects entry takes one :class:`~vomkit.effects.inputs.EffectsInput`. A
backend computes the terms of its *own* operators inside its effects pass; for every other
operator the pipeline (``vomkit.render.apply_effects``) computes the term on the CPU and hands
the pass its darkening. ``auto`` resolves to ``gl`` on a hardware OpenGL device and to ``cpu``
otherwise. Every other module asks this one: adding a backend is one :class:`Backend` entry
(:func:`register_backend`) plus its test.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from . import jit
from .camera import Camera
from .crop import parse_crop
from .effects import effects_numpy
from .effects.inputs import EffectsInput
from .errors import ParameterError
from .params import LightingParams, RaycastParams
from .raycaster import RayBuffers, cast_cpu, cast_reference
from .transfer import TransferFunction
from .volume import Volume


def _effects_cpu(inp: EffectsInput) -> np.ndarray:
    from .effects.numba_backend import effects_numba

    jit.wait_ahead("vomkit.effects")  # a second process may be compiling these kernels
    image = effects_numba(inp.color, inp.depth, inp.ids, inp.vicinity, inp.halo,
                          inp.background, darkening=inp.darkening)  # fmt: skip
    jit.mark_compiled("vomkit.effects")
    return image


def _effects_reference(inp: EffectsInput) -> np.ndarray:
    return effects_numpy(inp.color, inp.depth, inp.ids, inp.vicinity, inp.halo,
                         inp.background, darkening=inp.darkening)  # fmt: skip


#: A light that changes nothing (ambient 1, no diffuse or specular term): the lit ray caster
#: then writes exactly the flat one's picture (``c * 1 + 0``), only slower.
NEUTRAL_LIGHT = LightingParams(enabled=True, ambient=1.0, diffuse=0.0, specular=0.0)
LIT, FLAT, FLAT_NORMALS = jit.LIT, jit.FLAT, jit.FLAT_NORMALS  # the ray caster's variants


def ray_variant(lighting: LightingParams, normals: bool, preintegrate: bool = False) -> str:
    """The jit marker of the ray-cast variant ``lighting``, ``normals`` and ``preintegrate``
    compile (pre-integrated sampling is a kernel of its own: ``-preintegrated``; so is Phong
    at the samples, ``-samples``)."""
    variant = LIT if lighting.enabled else (FLAT_NORMALS if normals else FLAT)
    if lighting.enabled and not lighting.at_voxels:
        variant += "-samples"
    return variant + "-preintegrated" if preintegrate else variant


def _cast_cpu(volume, tf, camera, size=(512, 512), *, raycast_params=None, lighting=None,
              normals=False, crop=None) -> RayBuffers:  # fmt: skip
    """``cast_cpu``. Where compiling ahead is enabled (``vomkit.precompile.enable_ahead``: the
    command line and the viewer), a flat frame whose variant this machine has not compiled
    yet, where the lit one is, is cast by the lit kernel under ``NEUTRAL_LIGHT`` (the same
    picture, no compile) while a second process compiles the flat variant for later frames."""
    lighting = lighting or LightingParams()
    variant = ray_variant(lighting, normals, raycast_params is not None and
                          raycast_params.preintegrate)  # fmt: skip
    kw = dict(raycast_params=raycast_params, normals=normals, crop=crop)
    if (
        variant in (FLAT, FLAT_NORMALS)
        and not jit.compiled(variant)
        and jit.compiled(LIT)
        and jit.request_ahead(variant)
    ):
        return cast_cpu(volume, tf, camera, size, lighting=NEUTRAL_LIGHT, **kw)
    buffers = cast_cpu(volume, tf, camera, size, lighting=lighting, **kw)
    jit.mark_compiled(variant)
    return buffers


def _cast_gl(*args, **kw) -> RayBuffers:
    from .gl import cast_gl

    return cast_gl(*args, **kw)


def _effects_gl(inp: EffectsInput) -> np.ndarray:
    from .gl import effects_gl

    return effects_gl(inp)


@dataclass(frozen=True)
class Backend:
    """One backend.

    Attributes:
        name: its name on the command line and in the API.
        raycast: ``raycast(volume, tf, camera, size, *, raycast_params, lighting, normals,
            crop) -> RayBuffers`` (step 1).
        effects: ``effects(EffectsInput) -> image`` (H, W, 3) float32 (steps 2-6).
        description: what it runs on, in a few words.
        own_terms: the occlusion operators whose term ``effects`` computes itself when the
            input carries no darkening; for the others, the pipeline computes the term on the
            CPU and passes its darkening.
    """

    name: str
    raycast: Callable[..., RayBuffers]
    effects: Callable[[EffectsInput], np.ndarray]
    description: str
    own_terms: frozenset[str] = frozenset({"vom"})


BACKENDS: dict[str, Backend] = {
    b.name: b
    for b in (
        Backend("cpu", _cast_cpu, _effects_cpu, "numba on the CPU"),
        Backend("gl", _cast_gl, _effects_gl, "OpenGL compute shaders (headless EGL)",
                frozenset({"vom", "vom-volume"})),
        Backend("reference", cast_reference, _effects_reference, "the slow numpy oracle"),
    )
}  # fmt: skip


def register_backend(backend: Backend) -> None:
    """Add ``backend`` to :data:`BACKENDS` (a name already there, or ``auto``, is a
    :class:`ParameterError`): ``--backend``, ``render(backend=...)`` and the viewer take their
    choices from the table."""
    if backend.name in BACKENDS or backend.name == "auto":
        raise ParameterError(f"a backend named {backend.name!r} exists already")
    BACKENDS[backend.name] = backend


def choices() -> tuple[str, ...]:
    """What ``--backend`` offers: ``auto`` and every backend's name."""
    return ("auto", *BACKENDS)


def resolve_backend(name: str) -> Backend:
    """The :class:`Backend` called ``name`` (``auto``: ``gl`` on a hardware OpenGL device,
    else ``cpu``); a :class:`ParameterError` lists the choices."""
    if name == "auto":
        from .gl import hardware_gl

        name = "gl" if hardware_gl() else "cpu"
    try:
        return BACKENDS[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown backend {name!r}; choose one of {', '.join(choices())}"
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
) -> RayBuffers:
    """Cast one ray per pixel of a ``size = (width, height)`` image through ``volume``.

    Parameters
    ----------
    volume, tf, camera, size
        The scan, its transfer function, the camera and the image size in pixels.
    raycast_params, lighting : RaycastParams, LightingParams
        Sampling and Phong lighting (defaults when None).
    backend : str
        A name of :func:`choices` (``cpu``, ``gl``, ``reference`` or ``auto``).
    normals : bool
        Also write ``RayBuffers.normal`` (for the occlusion operators that read it).
    crop : (x0, x1, y0, y1, z0, z1), optional
        A box in world mm (``vomkit.crop``): only its inside is sampled; outside it, space is
        empty (checked: a :class:`ParameterError` for a malformed box). None: no crop.

    Returns
    -------
    RayBuffers
        The color, the normalized depth ``z`` (0 near, 1 far side of the bounding box,
        background exactly 1.0) and the structure ids (``docs/method.md``, step 1).
    """
    return resolve_backend(backend).raycast(
        volume, tf, camera, size, raycast_params=raycast_params, lighting=lighting,
        normals=normals, crop=parse_crop(crop),
    )  # fmt: skip


__all__ = [
    "BACKENDS",
    "Backend",
    "backend_name",
    "choices",
    "raycast",
    "register_backend",
    "resolve_backend",
]
