"""The Vicinity Occlusion Map and the effects built on it (``docs/method.md``, steps 2-6).

``shade_numba`` (the fused CPU kernel) and ``shade_numpy`` (array at a time, the oracle)
take the same arguments and give the same image to ~1e-6.
"""

from .effects import (
    halo_colors,
    halo_strength,
    halos,
    over_background,
    shade_numpy,
    vicinity_darkening,
    vicinity_shading,
)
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
    "shade_numpy",
    "summed_area_table",
    "vicinity_darkening",
    "vicinity_shading",
    "window_resolution",
    "window_stats",
    "window_sum",
]
