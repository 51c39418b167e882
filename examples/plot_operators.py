"""
The occlusion operators side by side
====================================

Vicinity shading darkens a pixel by an occlusion term. ``vom`` is the paper's,
``max(avg - d, 0)`` from the summed-area tables; ``hbao-smooth`` samples the depth buffer;
``vom-volume`` reads the volume's extinction in a box in front of the surface. Halos are off
here so that only the darkening differs.

The scan is the foot of ``../shared/data/ct-foot`` (volvis.org, Philips Research Hamburg)
when it is there, else the built-in CT phantom.
"""

import os
from pathlib import Path

import vomkit
from vomkit.figure import strip

data = Path(os.environ.get("VOMKIT_DATA", "../../shared/data"))
foot = data / "ct-foot" / "foot.nhdr"
if foot.exists():
    volume = vomkit.load(foot)
    scene = vomkit.Scene(transfer_function="auto", camera=vomkit.Camera(azimuth=30, elevation=20))
    source = "ct-foot (volvis.org, Philips Research Hamburg)"
else:
    volume = vomkit.sample(128)
    scene = vomkit.Scene(transfer_function="ct-bone", camera=vomkit.Camera(azimuth=30))
    source = "vomkit's CT phantom"

scene = scene.replace(size=(256, 256), halo=vomkit.HaloParams(enabled=False))
frame = vomkit.render(volume, scene, vicinity=vomkit.VicinityParams(operator="vom-volume"))
operators = ("vom", "hbao-smooth", "vom-volume")
images = [
    vomkit.reshade(frame, vicinity=vomkit.VicinityParams(operator=name, size_mm=20))
    for name in operators
]
side_by_side = strip(
    images,
    operators,
    caption=f"{source}; radius 20 mm",
    alt=f"vicinity shading of {source} with the operators {', '.join(operators)} at 20 mm",
)
