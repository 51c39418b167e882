"""vomkit: volume rendering with Vicinity Occlusion Maps.

>>> import vomkit
>>> vol = vomkit.sample()                      # the procedural CT head phantom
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
from .lazy import LazyVolume, from_array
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


def open(path, *, labels=None, memory_limit=None, **options) -> LazyVolume:
    """Open a scan to be read by windows, as a :class:`~vomkit.lazy.LazyVolume`: any format
    of :func:`load`, a local path or a URL. Nothing but headers is read for the formats read
    at random (``.nii``, raw NRRD/MetaImage, raw, ``.npy``, TIFF); a compressed scan or a
    DICOM series is read into memory when it fits ``memory_limit`` (default
    ``VOMKIT_MEMORY_LIMIT``, else half the available memory), else converted once, streaming,
    into an OME-Zarr in vomkit's cache folder. No scan is refused for its size: the limit is
    the budget a renderer sizes its cache of bricks by. ``labels`` and ``options`` as for
    :func:`load` (see :func:`vomkit.io.open_lazy`)."""
    from . import io

    return io.open_lazy(path, labels=labels, memory_limit=memory_limit, **options)


def sample(size: int = 160, *, seed: int = 0) -> Volume:
    """The procedural CT head phantom (:func:`vomkit.phantom.make_phantom`): ``size`` voxels
    along each axis of a 224 mm cube, int16 HU, with labels (1 skin and soft tissue, 2 bone,
    3 brain, 4 ventricles, 5 vessels). It is the built-in scan ``phantom`` (``sample()`` is
    ``vomkit.data.load("phantom")``), made in code at any size: the volume of the examples
    and the tests. The command line's default scan is another one, a real CT angiography:
    ``vomkit.data.load()`` (``cta-aorta``, :mod:`vomkit.data`).

    Built once per size and seed and kept in vomkit's disk cache (``~/.cache/vomkit``;
    ``VOMKIT_CACHE_DIR`` moves it, ``VOMKIT_CACHE_DIR=none`` turns it off): see
    :mod:`vomkit.cache`.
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
    "LazyVolume",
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
    "from_array",
    "load",
    "load_scene",
    "make_figure",
    "open",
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
