"""
The occlusion operators side by side
====================================

Vicinity shading darkens a pixel by an occlusion term. ``vom`` is the paper's,
``max(avg - d, 0)`` from the summed-area tables; ``hbao-smooth`` samples the depth buffer;
``vom-volume`` reads the volume's extinction in a box in front of the surface. Halos are off
here so that only the darkening differs.

The scan is the Stanford CT head of ``../shared/data/ct-head`` (North Carolina Memorial
Hospital) when it is there, else the built-in CT phantom: the orbits and the sinuses are
where the operators differ.
"""

import os
from pathlib import Path

import vomkit
from vomkit.figure import strip

data = Path(os.environ.get("VOMKIT_DATA", "../../shared/data"))
head = data / "ct-head" / "CThead.nhdr"
if head.exists():
    volume = vomkit.load(head)
    camera = vomkit.Camera(azimuth=150, roll=180, elevation=-10)
    scene = vomkit.Scene(transfer_function="ct-bone", shift=1024, camera=camera)
    source = "CThead (Stanford volume archive, North Carolina Memorial Hospital)"
else:
    volume = vomkit.sample(128)
    scene = vomkit.Scene(transfer_function="ct-bone", camera=vomkit.Camera(azimuth=30))
    source = "vomkit's CT phantom"

scene = scene.replace(size=(256, 256), halo=vomkit.HaloParams(enabled=False))
frame = vomkit.render(volume, scene, vicinity=vomkit.VicinityParams(operator="vom-volume"))
operators = ("vom", "hbao-smooth", "vom-volume")
images = [
    vomkit.reapply_effects(frame, vicinity=vomkit.VicinityParams(operator=name, size_mm=20))
    for name in operators
]
side_by_side = strip(
    images,
    operators,
    caption=f"{source}; radius 20 mm",
    alt=f"vicinity shading of {source} with the operators {', '.join(operators)} at 20 mm",
)
