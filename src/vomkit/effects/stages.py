"""Vicinity shading (docs/method.md, step 4), halos (step 5) and composition (step 6).

Every function takes arrays and returns a new image; none re-casts rays. ``rc`` is the ray-cast
color over the background, (H, W, 3) float in [0, 1]. ``mask`` marks the selected foreground
(the VOM's m); ``vom`` was built from the same depth and mask.
"""

from __future__ import annotations

import numpy as np

from ..params import Color, HaloParams, VicinityParams
from .sat import Vom, build_vom, selection_mask, window_stats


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
    """Vicinity shading: ``F = RC - dark_v * vicinity_color`` on the selected foreground.

    Parameters
    ----------
    rc : (H, W, 3) float array
        The ray-cast color over the background, in [0, 1].
    depth : (H, W) float array
        The normalized depth ``z`` (0 near, 1 far; background 1.0).
    mask : (H, W) bool array
        The selected foreground (the VOM's ``m``).
    vom : Vom
        The tables built from the same depth and mask.
    params : VicinityParams
        ``size_px`` (s), ``factor``, ``power`` and ``color``.

    Returns
    -------
    (H, W, 3) float64 array
        The shaded image, clamped to [0, 1]; unchanged off the mask.

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, eq. 5-7.
    """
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
    """Halos around the selected structures, on background pixels.

    Parameters
    ----------
    rc : (H, W, 3) float array
        The image so far (after vicinity shading), in [0, 1].
    mask : (H, W) bool array
        The structures that get halos (the VOM's ``m``).
    vom : Vom
        The tables built from the depth and ``mask`` (with ``sat_c`` for per-structure
        colors).
    params : HaloParams
        ``size_px``, ``weight``, ``color`` and ``mode``: ``additive`` is eq. 9,
        ``F = RC + dark_h * color``; ``blend`` is ``F = (1 - a) RC + a color`` with
        ``a = clamp(dark_h, 0, 1)``.

    Returns
    -------
    (H, W, 3) float64 array
        The image with halos, clamped to [0, 1]; unchanged on the mask.

    References
    ----------
    Díaz, Yela and Vázquez, *Vicinity Occlusion Maps*, eq. 9-10.
    """
    dark, color = halo_strength(mask, vom, params)
    if params.mode == "additive":
        out = rc + dark[..., None] * color
    else:
        a = np.clip(dark, 0.0, 1.0)[..., None]
        out = (1.0 - a) * rc + a * color
    return np.clip(out, 0.0, 1.0)


def halo_colors(ids: np.ndarray, halo: HaloParams) -> np.ndarray | None:
    """(H, W, 3) per-pixel structure colors for the halo VOM (None without per-structure
    colors): each pixel takes its structure's color, others the halo color."""
    if not halo.structure_colors:
        return None
    top = max(int(ids.max(initial=0)), max(halo.structure_colors))
    table = np.tile(np.asarray(halo.color, dtype=np.float64), (top + 1, 1))
    for sid, c in halo.structure_colors.items():
        table[sid] = c
    return table[np.clip(ids, 0, top)]


def effects_numpy(
    color: np.ndarray,
    depth: np.ndarray,
    ids: np.ndarray,
    vicinity: VicinityParams,
    halo: HaloParams,
    background: Color,
    *,
    darkening: np.ndarray | None = None,
) -> np.ndarray:
    """Steps 2-6 of ``docs/method.md`` array at a time: the numpy oracle of ``effects_numba``.

    Parameters
    ----------
    color : (H, W, 4) float array
        The ray-cast color, premultiplied RGB and alpha.
    depth : (H, W) float array
        The normalized depth ``z`` (0 near, 1 far; background 1.0).
    ids : (H, W) int array
        Structure ids at the depth sample (0: background or unlabeled).
    vicinity, halo : VicinityParams, HaloParams
        The effects (eq. 5-7 and 9-10).
    background : (r, g, b)
        The background color.
    darkening : (H, W) float array, optional
        A darkening ``dark`` computed elsewhere (an occlusion operator's, already times its
        factor): vicinity shading is then ``F = RC - dark * vicinity.color`` (eq. 5) instead
        of the VOM's own eq. 6-7; ``vicinity.enabled`` is ignored.

    Returns
    -------
    (H, W, 3) float32 array
        The final image in [0, 1].
    """
    image = over_background(color, background)
    vom_v = None
    if darkening is not None:
        dark = np.asarray(darkening, dtype=np.float64)
        image = np.clip(image - dark[..., None] * np.asarray(vicinity.color), 0.0, 1.0)
    elif vicinity.enabled:
        mask_v = selection_mask(depth, ids, vicinity.structures)
        vom_v = build_vom(depth, mask_v)
        image = vicinity_shading(image, depth, mask_v, vom_v, vicinity)
    if halo.enabled:
        mask_h = selection_mask(depth, ids, halo.structures)
        colors = halo_colors(ids, halo)
        if vom_v is not None and colors is None and halo.structures == vicinity.structures:
            vom_h = vom_v  # same selection: one VOM serves both effects
        else:
            vom_h = build_vom(depth, mask_h, colors)
        image = halos(image, mask_h, vom_h, halo)
    return image.astype(np.float32)
