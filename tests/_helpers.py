"""Small helpers shared by the test modules: images, and the viewer's render results."""

from __future__ import annotations

import random
import threading
from pathlib import Path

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


# DICOM series written with pydicom (Explicit VR Little Endian, CT Image Storage), with
# shuffled file names and InstanceNumbers, so only the positions can order the slices.

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


def oblique_axes(angle_deg: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Row and column cosines of a plane rotated about x then z."""
    a = np.radians(angle_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rot = rz @ rx
    return rot[:, 0], rot[:, 1]


def expected_affine(r, c, origin, spacing) -> np.ndarray:
    """RAS affine of voxel (i=column, j=row, k=slice), by the DICOM definition."""
    dx, dy, dz = spacing
    lps = np.eye(4)
    lps[:3, 0], lps[:3, 1], lps[:3, 2] = r * dx, c * dy, np.cross(r, c) * dz
    lps[:3, 3] = origin
    return LPS_TO_RAS @ lps


def new_dataset(sop_class: str, name: str):
    """An empty Explicit VR Little Endian dataset of ``sop_class`` with a fresh instance UID."""
    from pydicom.dataset import FileDataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset(name, {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    return ds


def slice_dataset(
    pixels: np.ndarray,
    position,
    *,
    r=(1.0, 0.0, 0.0),
    c=(0.0, 1.0, 0.0),
    pixel_spacing=(0.8, 0.7),
    intercept: float = -1024.0,
    slope: float = 1.0,
    series_uid: str = "1.2.826.0.1.3680043.8.498.1",
    series_number: int = 3,
    instance: int = 1,
):
    """One CT slice (12 bits stored in 16) at ``position`` (LPS mm)."""
    from pydicom.uid import CTImageStorage

    ds = new_dataset(CTImageStorage, "slice")
    ds.StudyInstanceUID = "1.2.826.0.1.3680043.8.498.100"
    ds.SeriesInstanceUID = series_uid
    ds.SeriesNumber = series_number
    ds.SeriesDescription = f"test series {series_number}"
    ds.Modality = "CT"
    ds.InstanceNumber = instance
    ds.ImageOrientationPatient = [round(float(v), 8) for v in (*r, *c)]
    ds.ImagePositionPatient = [round(float(v), 6) for v in position]
    ds.PixelSpacing = list(pixel_spacing)
    ds.RescaleIntercept = intercept
    ds.RescaleSlope = slope
    ds.Rows, ds.Columns = pixels.shape
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit = 16, 12, 11  # 12-bit, like most CT
    ds.PixelRepresentation = 0
    ds.PixelData = pixels.astype("<u2").tobytes()
    return ds


def write_series(
    folder: Path,
    stored: np.ndarray,
    *,
    r=(1.0, 0.0, 0.0),
    c=(0.0, 1.0, 0.0),
    origin=(10.0, -20.0, 30.0),
    positions=None,
    seed: int = 0,
    **kwargs,
) -> list[Path]:
    """Write ``stored`` (k, rows, cols) as one file per slice, names and numbers shuffled."""
    folder.mkdir(parents=True, exist_ok=True)
    r, c = np.asarray(r, float), np.asarray(c, float)
    n = np.cross(r, c)
    if positions is None:
        positions = np.arange(len(stored)) * 1.5
    rng = random.Random(seed)
    labels = list(range(len(stored)))
    rng.shuffle(labels)
    paths = []
    for k, (plane, along) in enumerate(zip(stored, positions, strict=True)):
        ds = slice_dataset(
            plane, np.asarray(origin) + along * n, r=r, c=c, instance=labels[k] + 1, **kwargs
        )
        path = folder / f"IM{labels[k]:04d}.dcm"
        ds.save_as(path, enforce_file_format=True)
        paths.append(path)
    return paths


def small_volume(shape=(5, 7, 6), seed: int = 1) -> np.ndarray:
    """Stored values (uint16) of a (k, rows, cols) volume."""
    return np.random.default_rng(seed).integers(0, 3000, size=shape).astype(np.uint16)
