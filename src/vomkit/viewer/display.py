"""What the viewport shows: the final image or one of the pipeline's intermediate maps.

Every function takes the kept ray-cast buffers and returns an (H, W, 3) float32 image in
[0, 1]. Depth convention of the buffers: the normalized depth z, 0 at the near side of the bounding
box, 1 at the far side, background exactly 1.0.
"""

from __future__ import annotations

import numpy as np

from ..effects import build_vom, over_background, selection_mask, window_stats
from ..params import Color, HaloParams
from ..raycaster import RayBuffers


def _gray(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Map ``values`` on ``valid`` pixels to [0.15, 1] by their own range; others are black.

    A volume's foreground spans only part of [0, 1] in depth, so a fixed mapping would be
    nearly flat: stretching to the foreground's range shows the relief.
    """
    out = np.zeros(values.shape, dtype=np.float32)
    if valid.any():
        v = values[valid]
        lo, hi = float(v.min()), float(v.max())
        span = hi - lo if hi > lo else 1.0
        out[valid] = 0.15 + 0.85 * (v - lo) / span
    return np.repeat(out[..., None], 3, axis=2)


def color_map(buffers: RayBuffers, background: Color) -> np.ndarray:
    """The ray-cast color (docs/method.md, step 1) over the background, before any VOM effect."""
    return over_background(buffers.color, background).astype(np.float32)


def depth_map(buffers: RayBuffers) -> np.ndarray:
    """Nearness ``1 - z`` of the foreground: near is bright, background black."""
    fg = buffers.depth < 1.0
    return _gray(1.0 - buffers.depth.astype(np.float64), fg)


def vom_average_depth(buffers: RayBuffers, halo: HaloParams) -> np.ndarray:
    """The VOM's window average of nearness (step 3 of docs/method.md, ``avg = sum(d) / N``) for
    the halo selection and halo size: bright where near geometry surrounds the pixel; black where
    the window holds no selected foreground (N = 0, no effect there)."""
    mask = selection_mask(buffers.depth, buffers.ids, halo.structures)
    avg = window_stats(build_vom(buffers.depth, mask), halo.size_px).average
    return _gray(np.nan_to_num(avg, nan=0.0), np.isfinite(avg))


def display_image(
    mode: str,
    buffers: RayBuffers,
    final: np.ndarray,
    halo: HaloParams,
    background: Color,
) -> np.ndarray:
    """The image for display ``mode`` (see :data:`vomkit.viewer.state.DISPLAY_MODES`)."""
    if mode == "final":
        return final
    if mode == "color":
        return color_map(buffers, background)
    if mode == "depth":
        return depth_map(buffers)
    if mode == "vom_average":
        return vom_average_depth(buffers, halo)
    raise ValueError(f"unknown display mode {mode!r}")


def to_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W, 3) float in [0, 1] -> contiguous uint8, rounded as ``write_png`` rounds."""
    return np.ascontiguousarray((np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))
