"""Small helpers shared by the test modules: images, and the viewer's render results."""

from __future__ import annotations

import threading

import numpy as np


class Collector:
    """A render worker's ``on_result``: keeps the results in order; ``wait(n)`` blocks until
    there are ``n`` of them (failing after ``timeout`` seconds) and returns them all."""

    def __init__(self):
        self.results, self.cond = [], threading.Condition()

    def __call__(self, result):
        with self.cond:
            self.results.append(result)
            self.cond.notify_all()

    def wait(self, n: int, timeout: float = 60.0) -> list:
        with self.cond:
            done = self.cond.wait_for(lambda: len(self.results) >= n, timeout)
            assert done, f"{len(self.results)} of {n} results"
        return self.results


def as_read(volume):
    """``volume`` with the values the ray-cast kernels read (``raycast.voxels``: floats in
    16-bit levels), for the numpy reference: the kernel's oracle on its own input."""
    from vomkit.raycast.voxels import kernel_voxels
    from vomkit.volume import Volume

    vox = kernel_voxels(volume)[0]
    values = vox.values(vox.data.astype(np.float64))
    return Volume(data=values, affine=volume.affine, labels=volume.labels)


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels where two (H, W, 3) images differ."""
    return np.any(a != b, axis=-1)


def within(mask: np.ndarray, s: int) -> np.ndarray:
    """(H, W) bool: pixels whose (2s+1)^2 window holds a pixel of ``mask`` (Chebyshev <= s)."""
    h, w = mask.shape
    pad = np.pad(mask, s)
    out = np.zeros_like(mask)
    for dy in range(2 * s + 1):
        for dx in range(2 * s + 1):
            out |= pad[dy : dy + h, dx : dx + w]
    return out


def record_console_errors(pg) -> None:
    """Collect the page's console errors and uncaught exceptions in ``pg.console_errors``."""
    pg.console_errors = []

    def on_console(m) -> None:
        if m.type == "error":
            pg.console_errors.append(f"{m.text} at {m.location.get('url', '')}")

    pg.on("console", on_console)
    pg.on("pageerror", lambda e: pg.console_errors.append(f"page error: {e}"))


def screenshot_rgb(locator) -> np.ndarray:
    """The element's pixels as an (H, W, 3) int16 array (for differences)."""
    from io import BytesIO

    from PIL import Image

    png = locator.screenshot()
    return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(np.int16)


def stand_in_write_ome_zarr(
    path, source, *, labels=None, structures=(), chunks=(64, 64, 64), levels=None,
    version="0.4", progress=None,
):  # fmt: skip
    """An OME-Zarr level 0 written from ``source.slabs`` with zarr: the layout (a group with
    ``multiscales`` naming array ``"0"``) that vomkit's converted copies are read from, for
    the tests of the code that streams into ``vomkit.io.omezarr.write_ome_zarr`` where that
    writer is not installed. Records each call in ``stand_in_write_ome_zarr.calls``."""
    import zarr

    stand_in_write_ome_zarr.calls.append(str(path))
    group = zarr.open_group(str(path), mode="w", zarr_format=2)
    array = group.create_array("0", shape=source.shape, dtype=source.dtype, chunks=chunks)
    for z0, slab in source.slabs(chunks[0]):
        array[z0 : z0 + len(slab)] = slab
    axes = [{"name": a, "type": "space", "unit": "millimeter"} for a in "zyx"]
    scale = [{"type": "scale", "scale": [1.0, 1.0, 1.0]}]
    datasets = [{"path": "0", "coordinateTransformations": scale}]
    group.attrs["multiscales"] = [{"version": version, "axes": axes, "datasets": datasets}]


stand_in_write_ome_zarr.calls = []


def ome_zarr_writer(monkeypatch):
    """``vomkit.io.omezarr.write_ome_zarr`` where it is installed, else the stand-in above
    (put where vomkit looks for the writer)."""
    import sys
    import types

    try:
        from vomkit.io.omezarr import write_ome_zarr

        return write_ome_zarr
    except ImportError:
        module = types.ModuleType("vomkit.io.omezarr")
        module.write_ome_zarr = stand_in_write_ome_zarr
        monkeypatch.setitem(sys.modules, "vomkit.io.omezarr", module)
        stand_in_write_ome_zarr.calls.clear()
        return stand_in_write_ome_zarr
