"""
A turntable
===========

``vomkit.batch.render_turntable`` renders a scan turning about its up axis and writes a
movie (MP4, WebM, GIF, WebP) or a folder of frames; ``vomkit turntable`` is the same on the
command line, on Dask workers. Here eight frames of the built-in CT angiography, the aorta
in its red halo, are written as a GIF and shown as a strip (``cta-aorta``, TotalSegmentator
test data, Apache-2.0).
"""

import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

import vomkit.data
from vomkit.batch import render_turntable
from vomkit.figure import strip

scene = vomkit.data.scene("cta-aorta").replace(size=(160, 160))
out = Path(tempfile.mkdtemp()) / "spin.gif"
result = render_turntable("vomkit:cta-aorta", scene, out, frames=8)
print(out.name, out.stat().st_size, "bytes")

# %%
# The frames of the GIF, every 45 degrees from the scene's azimuth.
with Image.open(out) as gif:
    frames = []
    for i in range(gif.n_frames):
        gif.seek(i)
        frames.append(np.asarray(gif.convert("RGB")))
turntable = strip(frames, [f"+{i * 45}°" for i in range(len(frames))], alt="turntable: 8 frames")
