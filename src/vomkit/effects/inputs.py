"""One frame's input to a backend's effects pass (steps 2-6 of ``docs/method.md``).

Every backend's effects entry takes an :class:`EffectsInput` and returns the final image. The
pipeline (``vomkit.render.apply_effects``) builds it: the buffers, the effects' parameters as
the pass applies them (the vicinity window already in pixels), the view geometry, and either
the darkening of vicinity shading computed beforehand (``darkening``, from an occlusion
operator's term) or nothing, when the backend computes the scene operator's term in its own
pass (``Backend.own_terms``: the paper's ``vom`` everywhere, ``vom-volume`` on the GPU).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..camera import ViewGeometry
from ..params import Color, HaloParams, VicinityParams


@dataclass(frozen=True, eq=False)
class EffectsInput:
    """What a backend's effects pass reads.

    Attributes:
        color: (H, W, 4) float32, the ray-cast color (premultiplied RGB and alpha).
        depth: (H, W) float32, the normalized depth ``z`` (0 near, 1 far side of the
            bounding box; background 1.0).
        ids: (H, W) int32 structure ids at the depth sample (0: background or unlabeled).
        vicinity: vicinity shading as the pass applies it: ``size_px`` is the window
            half-size in pixels (``size_mm`` converted at the focal plane, at most 256).
        halo: the halos (eq. 9-10).
        background: (r, g, b) in [0, 1].
        geometry: pixels to millimetres (``camera.view_geometry``).
        radius_mm: the operator's radius in mm.
        normal: (H, W, 3) float32 normal buffer, or None.
        source: the volume and transfer function (``occlusion.volume_field.VolumeSource``),
            or None.
        darkening: (H, W) float, vicinity shading's ``dark`` (eq. 7) computed beforehand
            from the operator's term; None when the backend computes the term itself.
    """

    color: np.ndarray
    depth: np.ndarray
    ids: np.ndarray
    vicinity: VicinityParams
    halo: HaloParams
    background: Color
    geometry: ViewGeometry
    radius_mm: float
    normal: np.ndarray | None = None
    source: Any = None
    darkening: np.ndarray | None = None


__all__ = ["EffectsInput"]
