"""``render`` chains the stages; ``shade`` re-applies the VOM effects to kept buffers."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .camera import Camera
from .errors import ParameterError
from .params import Color, HaloParams, RaycastParams, ShadingParams, VicinityParams, _color
from .raycast import RayBuffers, raycast
from .transfer import TransferFunction, resolve_transfer_function
from .volume import Volume
from .vom import build_vom, halos, over_background, selection_mask, vicinity_shading


@dataclass(eq=False)
class Frame:
    """One rendered frame: the ray-cast buffers, the final image, and how it was made.

    Attributes:
        color: (H, W, 4) float32, composited premultiplied RGB and alpha, before VOM effects.
        depth: (H, W) float32, SPEC's z: 0 near / 1 far side of the bounding box; background 1.0.
        ids: (H, W) int32 structure ids at the depth sample; 0 background or unlabeled.
        image: (H, W, 3) float32 in [0, 1], the final picture.
        vicinity, halo, background: the effect parameters that made ``image``.
        timings: seconds per stage (``raycast``, ``vom``).
        backend: the shading backend that made ``image`` (``shade`` re-uses it).
        geometry: the view geometry (``occlusion.ViewGeometry``: depth extent, pixel size in
            mm) for occlusion operators sized in mm; None if unknown.
        normal: (H, W, 3) float32 normal buffer (``RayBuffers.normal``), or None when the
            frame was cast without it.
        source: the volume and transfer function (``occlusion.volume_field.VolumeSource``)
            for the object-space operators (``vom-volume``); None if unknown.
    """

    color: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    image: np.ndarray
    vicinity: VicinityParams
    halo: HaloParams
    background: Color
    timings: dict[str, float] = field(default_factory=dict)
    backend: str = "numba"
    geometry: Any = None
    normal: np.ndarray | None = None
    source: Any = None

    @property
    def buffers(self) -> RayBuffers:
        return RayBuffers(color=self.color, depth=self.depth, ids=self.ids, normal=self.normal)


def _halo_colors(ids: np.ndarray, halo: HaloParams) -> np.ndarray | None:
    if not halo.structure_colors:
        return None
    top = max(int(ids.max(initial=0)), max(halo.structure_colors))
    table = np.tile(np.asarray(halo.color, dtype=np.float64), (top + 1, 1))
    for sid, c in halo.structure_colors.items():
        table[sid] = c
    return table[np.clip(ids, 0, top)]


SHADE_BACKENDS = ("auto", "cpu", "gl", "numba", "numpy")


def shade_buffers(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color = (1.0, 1.0, 1.0),
    *,
    backend: str = "numba",
    geometry: Any = None,
    source: Any = None,
) -> np.ndarray:
    """SPEC steps 2-6 on kept buffers: the final (H, W, 3) float32 image. No ray is cast.

    ``backend="numba"`` runs the fused kernels of ``vom.numba_backend``; ``"numpy"`` the
    array-at-a-time reference path of ``vom.sat`` / ``vom.effects``. They agree to ~1e-6.
    ``"gl"`` runs compute shaders (``vomkit.gl``); buffers the GPU already holds (those a
    ``gl`` ray cast just returned) are not uploaded again. ``"cpu"`` is ``"numba"``;
    ``"auto"`` is gl on a hardware OpenGL device, else numba.
    A ``vicinity.operator`` other than ``"vom"`` takes its term from ``vomkit.occlusion`` on
    the CPU (``geometry``, an ``occlusion.ViewGeometry``, sizes it in mm; ``source``, an
    ``occlusion.volume_field.VolumeSource``, feeds ``vom-volume`` with ``buffers.normal``).
    """
    if vicinity.enabled and (vicinity.operator != "vom" or vicinity.size_mm is not None):
        from .occlusion.shading import shade_with_operator

        return shade_with_operator(buffers, vicinity, halo, background, geometry, source)
    if backend in ("auto", "cpu"):
        from .gl import resolve_backend

        backend = resolve_backend(backend)
    if backend == "gl":
        from .gl import default_renderer

        renderer = default_renderer()
        renderer.upload_buffers(buffers)
        return renderer.shade(vicinity, halo, background)
    if backend == "numba":
        from .vom.numba_backend import shade_numba

        return shade_numba(buffers.color, buffers.depth, buffers.ids, vicinity, halo, background)
    if backend != "numpy":
        raise ParameterError(
            f"unknown shading backend {backend!r}; choose one of {', '.join(SHADE_BACKENDS)}"
        )
    depth, ids = buffers.depth, buffers.ids
    image = over_background(buffers.color, background)
    vom_v = None
    if vicinity.enabled:
        mask_v = selection_mask(depth, ids, vicinity.structures)
        vom_v = build_vom(depth, mask_v)
        image = vicinity_shading(image, depth, mask_v, vom_v, vicinity)
    if halo.enabled:
        mask_h = selection_mask(depth, ids, halo.structures)
        colors = _halo_colors(ids, halo)
        if vom_v is not None and colors is None and halo.structures == vicinity.structures:
            vom_h = vom_v  # same selection: one VOM serves both effects
        else:
            vom_h = build_vom(depth, mask_h, colors)
        image = halos(image, mask_h, vom_h, halo)
    return image.astype(np.float32)


def shade(
    frame: Frame,
    *,
    vicinity: VicinityParams | None = None,
    halo: HaloParams | None = None,
    background: Color | None = None,
    backend: str | None = None,
) -> np.ndarray:
    """Re-apply the VOM effects to ``frame``'s buffers with new parameters (no re-casting).

    Parameters left as None keep the frame's own (``backend``: the one that made the frame).
    Returns the (H, W, 3) float32 image.
    """
    return shade_buffers(
        frame.buffers,
        vicinity if vicinity is not None else frame.vicinity,
        halo if halo is not None else frame.halo,
        frame.background if background is None else _color(background, "background"),
        backend=frame.backend if backend is None else backend,
        geometry=frame.geometry,
        source=frame.source,
    )


def render(
    volume: Volume,
    *,
    tf: TransferFunction | str | None = "auto",
    camera: Camera | None = None,
    size: tuple[int, int] = (512, 512),
    raycast_params: RaycastParams | None = None,
    shading: ShadingParams | None = None,
    vicinity: VicinityParams | None = None,
    halo: HaloParams | None = None,
    background: Color = (1.0, 1.0, 1.0),
    backend: str = "numba",
) -> Frame:
    """Ray cast ``volume`` and apply vicinity shading and halos: one :class:`Frame`.

    ``tf`` is a TransferFunction, a preset name, or ``"auto"`` (ct-bone for data in HU, a
    percentile ramp otherwise). ``size`` is (width, height) in pixels. ``backend``:
    ``"numba"``/``"cpu"``, ``"gl"``, ``"auto"`` (gl on a hardware OpenGL device, else numba)
    or ``"reference"`` (numpy ray casting, numba shading).
    """
    if backend in ("auto", "cpu"):
        from .gl import resolve_backend

        backend = resolve_backend(backend)
    shade_backend = "gl" if backend == "gl" else "numba"
    transfer = resolve_transfer_function(tf, volume.data)
    camera = camera or Camera()
    vicinity = vicinity or VicinityParams()
    halo = halo or HaloParams()
    background = _color(background, "background")
    from .occlusion.geometry import view_geometry
    from .occlusion.operators import needs_volume
    from .occlusion.volume_field import VolumeSource

    t0 = time.perf_counter()
    buffers = raycast(
        volume, transfer, camera, size, params=raycast_params, shading=shading, backend=backend,
        normals=vicinity.enabled and needs_volume(vicinity.operator),
    )  # fmt: skip
    t1 = time.perf_counter()
    geometry = view_geometry(volume, camera, size)
    source = VolumeSource(volume, transfer)
    image = shade_buffers(
        buffers, vicinity, halo, background, backend=shade_backend, geometry=geometry,
        source=source,
    )  # fmt: skip
    t2 = time.perf_counter()
    return Frame(
        color=buffers.color,
        depth=buffers.depth,
        ids=buffers.ids,
        image=image,
        vicinity=vicinity,
        halo=halo,
        background=background,
        timings={"raycast": t1 - t0, "vom": t2 - t1},
        backend=shade_backend,
        geometry=geometry,
        normal=buffers.normal,
        source=source,
    )
