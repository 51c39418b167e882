"""
Structure selection with per-structure halo colors
==================================================

A label map names the structures; ``HaloParams.structures`` restricts the halos to some of
them and ``structure_colors`` gives each its own color. Selecting structures re-applies the
effects to the kept buffers: the rays are cast once.

The scan is the built-in CT angiography ``cta-aorta`` (TotalSegmentator test data,
Apache-2.0) with its seven labelled structures.
"""

from dataclasses import replace

import vomkit
import vomkit.data

volume = vomkit.data.load("cta-aorta")
names = {s.id: s.name for s in volume.structures}
print(names)

ids = {name: i for i, name in names.items()}
frame = vomkit.render(volume, vomkit.data.scene("cta-aorta").replace(size=(256, 256)))

# %%
# The aorta in red and the T12 vertebra in blue; every other structure has no halo.
picked = (ids["aorta"], ids["vertebrae_T12"])
halo = replace(
    frame.halo,
    structures=picked,
    size_px=14,
    structure_colors={ids["aorta"]: (0.85, 0.1, 0.1), ids["vertebrae_T12"]: (0.1, 0.3, 0.9)},
)
colored = replace(frame, image=vomkit.reapply_effects(frame, halo=halo), halo=halo)
