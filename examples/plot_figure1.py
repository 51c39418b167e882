"""
Figure 1: ray casting, vicinity shading, halos
==============================================

The paper's Figure 1 on one scan: (a) ray casting alone, (b) with vicinity shading
(eq. 5-7), (c) with vicinity shading and halos (eq. 9-10). The three panels come from one
ray-casting pass: :func:`vomkit.make_figure` re-applies the effects to the kept buffers.

The scan is CThead (Stanford volume archive, North Carolina Memorial Hospital) when
``../shared/data`` is there, else the built-in CT angiography ``cta-aorta``.
"""

import os
from pathlib import Path

import vomkit
import vomkit.data

data = Path(os.environ.get("VOMKIT_DATA", "../../shared/data"))
head = data / "ct-head" / "CThead.nhdr"
if head.exists():
    volume = vomkit.load(head)
    # CThead stores HU + 1024; its slices run from the top of the head down.
    camera = vomkit.Camera(azimuth=150, elevation=-10, roll=180)
    scene = vomkit.Scene(transfer_function="ct-bone", shift=1024, camera=camera)
    caption = "CThead, Stanford volume archive (North Carolina Memorial Hospital)"
else:
    volume = vomkit.data.load("cta-aorta")
    scene = vomkit.data.scene("cta-aorta")
    caption = "cta-aorta, TotalSegmentator test data (Apache-2.0)"

frame = vomkit.render(volume, scene.replace(size=(256, 256)))
figure = vomkit.make_figure(frame, caption=caption)
