"""vomkit in napari: its reader and the "Depth cues" dock widget (``vomkit[napari]``).

The plugin follows napari's own conventions: an npe2 manifest (``napari.yaml``, the
``napari.manifest`` entry point) contributes a reader and a widget; nothing else in vomkit
imports napari or this package (the import contracts in ``pyproject.toml`` say so).

- :mod:`vomkit.napari.geometry`: vomkit's voxel-to-world affine (``(i, j, k)`` to
  ``(x, y, z)`` mm) and napari's (``(z, y, x)`` to ``(z, y, x)``), one to the other;
- :mod:`vomkit.napari.camera`: napari's 3-D camera as a :class:`vomkit.Camera` and back;
- :mod:`vomkit.napari.layers`: napari layers as a vomkit volume (a ``Volume``, or a
  ``LazyVolume`` for dask and multiscale data), their structures, and the transfer function
  of an Image layer's contrast limits and colormap;
- :mod:`vomkit.napari.reader`: the formats napari's own readers do not serve;
- :mod:`vomkit.napari.files`: the files a saved scene or a turntable reads;
- :mod:`vomkit.napari.widget`: the "Depth cues" dock widget (Qt).

Only :mod:`~vomkit.napari.widget` imports napari and Qt; the other modules take napari's
objects as they come and are tested without a display.
"""

from __future__ import annotations
