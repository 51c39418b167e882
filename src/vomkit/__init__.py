"""vomkit: volume rendering with Vicinity Occlusion Maps.

>>> import vomkit
>>> vol = vomkit.sample()                      # the built-in CT phantom
>>> frame = vomkit.render(vol, size=(256, 256))
>>> frame.image.shape
(256, 256, 3)
>>> img = vomkit.reapply_effects(frame, halo=vomkit.HaloParams(size_px=20))  # no re-casting
"""

from __future__ import annotations

from .backends import raycast
from .camera import Camera
from .errors import LoadError, ParameterError, VomkitError
from .figure import Figure, make_figure
from .params import HaloParams, LightingParams, RaycastParams, VicinityParams, parse_color
from .raycaster import RayBuffers
from .render import Frame, apply_effects, reapply_effects, render
from .scene import Scene, load_scene, save_scene
from .transfer import TransferFunction, preset, preset_names
from .volume import Structure, Volume, volume_from_array

__version__ = "0.1.0"


def load(path, *, labels=None, **options) -> Volume:
    """Read a scan into a :class:`Volume`: NIfTI, NRRD / detached .nhdr, a DICOM series
    folder, MetaImage, TIFF stacks, raw, .npy (``vomkit.io.supported_formats()``).

    ``labels``: optional label volume (paired with the scan through world coordinates).
    ``options`` go to the format's reader: ``series``, ``allow_gaps`` (DICOM), ``spacing``
    (.npy, TIFF, raw), ``shape``, ``dtype``, ``endian``, ``offset`` (raw).
    """
    from . import io

    return io.load(path, labels=labels, **options)


def sample(size: int = 160, *, seed: int = 0) -> Volume:
    """The built-in default scan: a procedural CT head phantom (HU) with labels.

    Built once and kept in vomkit's disk cache (``~/.cache/vomkit``; ``VOMKIT_CACHE_DIR``
    moves it, ``VOMKIT_CACHE_DIR=none`` turns it off): see :mod:`vomkit.cache`.
    """
    from .phantom import cached_phantom

    return cached_phantom(size, seed=seed)


def show(volume_or_path, scene=None, **options):
    """The interactive viewer in a Jupyter notebook's output cell; ``viewer.scene`` is the
    scene it shows, readable and settable (:func:`vomkit.viewer.notebook.show`). Needs
    ``pip install 'vomkit[notebook]'``; elsewhere it shows the still picture and says why."""
    from .viewer.notebook import show as _show

    return _show(volume_or_path, scene, **options)


__all__ = [
    "Camera",
    "Figure",
    "Frame",
    "HaloParams",
    "LoadError",
    "ParameterError",
    "RayBuffers",
    "LightingParams",
    "RaycastParams",
    "Scene",
    "Structure",
    "TransferFunction",
    "VicinityParams",
    "Volume",
    "VomkitError",
    "apply_effects",
    "load",
    "load_scene",
    "make_figure",
    "parse_color",
    "preset",
    "preset_names",
    "raycast",
    "render",
    "reapply_effects",
    "sample",
    "save_scene",
    "show",
    "volume_from_array",
]
