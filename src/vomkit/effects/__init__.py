"""The Vicinity Occlusion Map and the effects built on it (``docs/method.md``, steps 2-6).

``effects_numba`` (the fused CPU kernel) and ``effects_numpy`` (array at a time, the oracle)
take the same arguments and give the same image to ~1e-6.
"""

from .sat import (
    Vom,
    WindowStats,
    build_vom,
    nearness,
    selection_mask,
    summed_area_table,
    window_resolution,
    window_stats,
    window_sum,
)
from .stages import (
    effects_numpy,
    halo_colors,
    halo_strength,
    halos,
    over_background,
    vicinity_darkening,
    vicinity_shading,
)

__all__ = [
    "Vom",
    "WindowStats",
    "build_vom",
    "halo_colors",
    "halo_strength",
    "halos",
    "nearness",
    "over_background",
    "selection_mask",
    "effects_numpy",
    "summed_area_table",
    "vicinity_darkening",
    "vicinity_shading",
    "window_resolution",
    "window_stats",
    "window_sum",
]
