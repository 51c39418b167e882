"""Vicinity shading with another occlusion operator, composed with halos as usual.

``F = RC - dark * vicinity_color`` on the selected foreground, clamped, with ``dark`` from
``operators.darkening``; halos then apply exactly as SPEC step 5 (the halo pass of
``vom.numba_backend`` runs on the darkened image, so both effects keep their order).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..params import Color, HaloParams, VicinityParams
from ..raycast.buffers import RayBuffers
from ..vom import over_background, selection_mask
from .geometry import ViewGeometry, default_geometry
from .operators import darkening, occlusion_term, operator_sizes
from .volume_field import VolumeSource


def operator_darkening(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    geometry: ViewGeometry | None = None,
    source: VolumeSource | None = None,
) -> np.ndarray:
    """``dark`` (H, W) float64 of ``vicinity.operator`` on the vicinity's selection."""
    geometry = geometry or default_geometry(buffers.shape)
    mask = selection_mask(buffers.depth, buffers.ids, vicinity.structures)
    term = occlusion_term(
        vicinity.operator, buffers.depth, mask, geometry,
        size_px=vicinity.size_px, size_mm=vicinity.size_mm,
        normal=buffers.normal, source=source,
    )  # fmt: skip
    return darkening(term, vicinity.operator, vicinity.factor, vicinity.power)


def shade_with_operator(
    buffers: RayBuffers,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    geometry: ViewGeometry | None = None,
    source: VolumeSource | None = None,
) -> np.ndarray:
    """SPEC steps 2-6 with ``vicinity.operator``'s term: the final (H, W, 3) float32 image.
    ``source`` (the volume and transfer function) feeds the object-space operators."""
    from ..vom.numba_backend import shade_numba

    if vicinity.operator == "vom":  # SPEC's vicinity shading, its window converted from mm
        window, _ = operator_sizes(geometry or default_geometry(buffers.shape),
                                   vicinity.size_px, vicinity.size_mm)  # fmt: skip
        vom = replace(vicinity, size_px=min(window, 256), size_mm=None)
        return shade_numba(buffers.color, buffers.depth, buffers.ids, vom, halo, background)
    rc = over_background(buffers.color, background)
    dark = operator_darkening(buffers, vicinity, geometry, source)
    shaded = np.clip(rc - dark[..., None] * np.asarray(vicinity.color), 0.0, 1.0)
    # Hand the halo pass a color buffer whose "RC" is the shaded image: rgb' + (1 - a) bg.
    alpha = buffers.color[..., 3:4].astype(np.float64)
    color = buffers.color.astype(np.float32, copy=True)
    color[..., :3] = shaded - (1.0 - alpha) * np.asarray(background, dtype=np.float64)
    off = replace(vicinity, enabled=False)
    return shade_numba(color, buffers.depth, buffers.ids, off, halo, background)
