"""The Vicinity Occlusion Map and the effects built on it (SPEC steps 2-6)."""

from .effects import (
    halo_strength,
    halos,
    over_background,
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
    "halo_strength",
    "halos",
    "nearness",
    "over_background",
    "selection_mask",
    "summed_area_table",
    "vicinity_darkening",
    "vicinity_shading",
    "window_resolution",
    "window_stats",
    "window_sum",
]
