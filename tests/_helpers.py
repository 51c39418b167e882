"""Small image helpers shared by the test modules."""

from __future__ import annotations

import numpy as np


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels where two (H, W, 3) images differ."""
    return np.any(a != b, axis=-1)


def within(mask: np.ndarray, s: int) -> np.ndarray:
    """(H, W) bool: pixels whose (2s+1)^2 window holds a pixel of ``mask`` (Chebyshev <= s)."""
    h, w = mask.shape
    pad = np.pad(mask, s)
    out = np.zeros_like(mask)
    for dy in range(2 * s + 1):
        for dx in range(2 * s + 1):
            out |= pad[dy : dy + h, dx : dx + w]
    return out
