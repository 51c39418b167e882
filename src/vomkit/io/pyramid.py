"""The pyramid cache: coarser levels for a one-level volume, built once, with brick ranges.

A ray caster with level of detail needs coarser levels; a scan that comes as one grid (a
NIfTI, a TIFF stack) has none. :func:`ensure_pyramid` builds them once into vomkit's cache
folder (``cache_dir()/pyramids/<key>/``, an OME-Zarr written by
:func:`~vomkit.io.omezarr_write.write_pyramid`), and computes the brick ranges of every level
(:mod:`vomkit.bricks`) in the same pass. Level 0 is not copied when its store reads windows
cheaply (a memory map, a Zarr array): the returned volume's level 0 is the original store,
its levels 1.. are read from the cache. A store that must decompress a stream to reach a
window (``random_access = False``) is copied as level 0 too.

The OME-Zarr appears in the cache folder whole or not at all (it is written beside and
renamed), so an interrupted build is never used; the next call builds it again.
"""

from __future__ import annotations

import atexit
import os
import re
import shutil
import tempfile
from pathlib import Path

from ..bricks import DEFAULT_BRICK, RangeAccumulator, remember
from ..cache import cache_dir, source_digest
from ..lazy import LazyVolume
from .downsample import pyramid_shapes
from .omezarr import open_ome_zarr
from .omezarr_write import write_pyramid

# A volume with more voxels than this along some axis gets a pyramid.
MIN_AXIS = 256
NAME = "pyramid.ome.zarr"
# Part of the cache folder's name: a change of what is built makes new folders.
_FORMAT = "pyramid-1"
_SCRATCH: list[str] = []


def _scratch() -> Path:
    """A folder of this process, removed at exit (volumes without a content key)."""
    folder = Path(tempfile.mkdtemp(prefix="vomkit-pyramid-"))
    _SCRATCH.append(str(folder))
    if len(_SCRATCH) == 1:
        atexit.register(lambda: [shutil.rmtree(p, ignore_errors=True) for p in _SCRATCH])
    return folder


def _folder(volume: LazyVolume, chunks: tuple[int, int, int]) -> Path:
    root = cache_dir()
    if not volume.key or root is None:
        return _scratch()
    folder = root / "pyramids" / source_digest(_FORMAT, volume.key, str(chunks))
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # the cache is best-effort: build where this process can
        return _scratch()
    return folder


def _remove_abandoned(folder: Path) -> None:
    """Remove partial builds whose process is gone (killed before it could clean up)."""
    pattern = re.compile(rf"^\.{re.escape(NAME)}\.part-(\d+)-")
    for entry in folder.iterdir():
        match = pattern.match(entry.name)
        if match is None or int(match[1]) == os.getpid():
            continue
        try:
            os.kill(int(match[1]), 0)
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except OSError:
            pass


def needs_pyramid(volume: LazyVolume) -> bool:
    """One level, and more than :data:`MIN_AXIS` voxels along some axis."""
    return len(volume.levels) == 1 and max(volume.shape) > MIN_AXIS


def ensure_pyramid(
    volume: LazyVolume,
    *,
    progress: bool | None = None,
    brick: int = DEFAULT_BRICK,
    chunks: tuple[int, int, int] = (64, 64, 64),
) -> LazyVolume:
    """``volume`` with a pyramid: itself when it has levels already or is small
    (:func:`needs_pyramid`), else with levels 1.. from the pyramid cache, built once per
    content key (``volume.key``; ``""`` builds into a temporary folder removed at exit).

    Args:
        progress: a tqdm bar while building (None: where someone watches).
        brick: the brick size whose ranges (:func:`vomkit.bricks.brick_ranges`) are
            computed for every level in the same pass (multiples of it derive from them).
        chunks: the chunk shape of the cached levels.

    Raises:
        VomkitError: the pyramid cannot be written (the folder, the disk).
    """
    if not needs_pyramid(volume) or len(pyramid_shapes(volume.shape)) < 2:
        return volume
    level0 = volume.levels[0]
    stores = [level0.data] + ([level0.labels] if level0.labels is not None else [])
    copy0 = not all(getattr(s, "random_access", True) for s in stores)
    folder = _folder(volume, tuple(chunks))  # type: ignore[arg-type]
    target = folder / NAME
    ranges = None
    if not target.is_dir():
        _remove_abandoned(folder)
        shapes = pyramid_shapes(volume.shape)
        accumulators = [RangeAccumulator(shape, brick) for shape in shapes]
        write_pyramid(
            target, volume, chunks=chunks, progress=progress, first_level=0 if copy0 else 1,
            on_slab=lambda level, z0, data: accumulators[level].add(z0, 0, data),
            replace=False, description=f"building the pyramid of {Path(volume.source).name}",
        )  # fmt: skip
        ranges = [a.result(volume.source) for a in accumulators]
    cached = open_ome_zarr(target)
    levels = cached.levels if copy0 else (level0, *cached.levels)
    out = LazyVolume(
        tuple(levels), structures=volume.structures, source=volume.source, key=volume.key,
        world=volume.world, geometry_assumed=volume.geometry_assumed,
    )  # fmt: skip
    if ranges is not None and len(ranges) == len(levels):
        for n, r in enumerate(ranges):
            remember(out, n, r)
    return out


__all__ = ["MIN_AXIS", "ensure_pyramid", "needs_pyramid"]
