"""Vicinity shading (SPEC step 4), halos (step 5) and composition (step 6).

Every function takes arrays and returns a new image; none re-casts rays. ``rc`` is the ray-cast
color over the background, (H, W, 3) float in [0, 1]. ``mask`` marks the selected foreground
(the VOM's m); ``vom`` was built from the same depth and mask.
"""

from __future__ import annotations

import numpy as np

from ..params import HaloParams, VicinityParams
from .sat import Vom, window_stats


def over_background(color: np.ndarray, background) -> np.ndarray:
    """RC: the premultiplied ray-cast color (H, W, 4) composited over a background color."""
    bg = np.asarray(background, dtype=np.float64)
    rgb = color[..., :3].astype(np.float64)
    alpha = color[..., 3:4].astype(np.float64)
    return np.clip(rgb + (1.0 - alpha) * bg, 0.0, 1.0)


def vicinity_darkening(
    depth: np.ndarray, mask: np.ndarray, vom: Vom, params: VicinityParams
) -> np.ndarray:
    """``dark_v = factor * max(avg - d, 0) ** power`` on the mask, 0 elsewhere (eq. 6-7)."""
    stats = window_stats(vom, params.size_px)
    d = np.where(mask, 1.0 - depth.astype(np.float64), 0.0)
    with np.errstate(invalid="ignore"):
        diff = np.maximum(stats.average - d, 0.0)
    dark = params.factor * diff**params.power
    return np.where(mask & (stats.count > 0), dark, 0.0)


def vicinity_shading(
    rc: np.ndarray, depth: np.ndarray, mask: np.ndarray, vom: Vom, params: VicinityParams
) -> np.ndarray:
    """``F = RC - dark_v * vicinity_color`` on the selected foreground, clamped (eq. 5)."""
    dark = vicinity_darkening(depth, mask, vom, params)
    color = np.asarray(params.color, dtype=np.float64)
    return np.clip(rc - dark[..., None] * color, 0.0, 1.0)


def halo_strength(mask: np.ndarray, vom: Vom, params: HaloParams):
    """``dark_h = avg * weight * N / resolution`` on background pixels (eq. 10 with d = 0).

    Returns ``(dark_h, color)``: the strength (0 on the mask and where N = 0) and the per-pixel
    halo color, (H, W, 3): the nearness-weighted mix of structure colors when the VOM carries
    them, else ``params.color`` everywhere.
    """
    stats = window_stats(vom, params.size_px)
    with np.errstate(invalid="ignore", divide="ignore"):
        avg = stats.average
        dark = avg * params.weight * stats.count / stats.resolution
    dark = np.where(~mask & (stats.count > 0), dark, 0.0)
    base = np.asarray(params.color, dtype=np.float64)
    if stats.sum_c is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            mix = stats.sum_c / stats.sum_d[..., None]
        color = np.where((stats.sum_d > 0)[..., None], mix, base)
    else:
        color = np.broadcast_to(base, mask.shape + (3,))
    return dark, color


def halos(rc: np.ndarray, mask: np.ndarray, vom: Vom, params: HaloParams) -> np.ndarray:
    """Apply halos outside the selected structures (eq. 9, or the blend mode)."""
    dark, color = halo_strength(mask, vom, params)
    if params.mode == "additive":
        out = rc + dark[..., None] * color
    else:
        a = np.clip(dark, 0.0, 1.0)[..., None]
        out = (1.0 - a) * rc + a * color
    return np.clip(out, 0.0, 1.0)
