"""Small helpers shared by the test modules: images, and the viewer's render results."""

from __future__ import annotations

import threading

import numpy as np

from vomkit.camera import Camera
from vomkit.crop import crop_bounds
from vomkit.transfer import TransferFunction
from vomkit.volume import Volume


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
    from vomkit.raycaster.voxels import kernel_voxels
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


# -- small test volumes -----------------------------------------------------------------

STEP_TF = TransferFunction(
    color_points=[(-1, 0.9, 0.8, 0.7), (1, 0.9, 0.8, 0.7)],
    opacity_points=[(-1e-3, 0.0), (0.0, 1.0)],
)


def sphere_volume(radius_mm=10.0, spacing=(1.0, 1.0, 1.0), extent_mm=31.0):
    sx, sy, sz = spacing
    nx, ny, nz = (int(round(extent_mm / s)) + 1 for s in spacing)
    k, j, i = np.mgrid[:nz, :ny, :nx].astype(np.float64)
    x, y, z = i * sx, j * sy, k * sz
    c = np.array([x.max(), y.max(), z.max()]) / 2
    dist = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
    data = (radius_mm - dist).astype(np.float32)  # signed distance, > 0 inside
    labels = (dist <= radius_mm).astype(np.uint8) * 3
    vol = Volume(data=data, affine=np.diag([sx, sy, sz, 1.0]), labels=labels)
    return vol, c, radius_mm


def blob_volume():
    rng = np.random.default_rng(3)
    shape = (14, 17, 19)
    k, j, i = np.mgrid[: shape[0], : shape[1], : shape[2]].astype(np.float64)
    data = np.zeros(shape)
    for _ in range(5):
        c = rng.uniform(3, 12, 3)
        data += 100 * np.exp(-((i - c[0]) ** 2 + (j - c[1]) ** 2 + (k - c[2]) ** 2) / 9.0)
    labels = (data > 40).astype(np.int32) + (data > 80)
    theta = np.radians(20)
    rot = np.array(
        [[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]]
    )
    affine = np.eye(4)
    affine[:3, :3] = rot @ np.diag([1.0, 1.3, 2.0])
    affine[:3, 3] = (-5, 7, 11)
    return Volume(data=data.astype(np.float32), affine=affine, labels=labels)


BLOB_TF = TransferFunction(
    color_points=[(0, 0.2, 0.4, 0.9), (50, 0.9, 0.6, 0.3), (120, 1, 1, 1)],
    opacity_points=[(0, 0.0), (20, 0.0), (60, 0.3), (120, 0.9)],
)


#: Cameras from four sides, one orthographic (the crop tests).
CROP_CAMERAS = [
    Camera(azimuth=0.0),
    Camera(azimuth=90.0, elevation=10.0),
    Camera(azimuth=270.0, elevation=-10.0),
    Camera(azimuth=35.0, elevation=40.0, projection="orthographic"),
]


def half_crop(volume: Volume) -> tuple[tuple[float, ...], float]:
    """A crop keeping the half x <= the volume's middle (the box reaches past the volume on
    every other side), and that middle."""
    b = crop_bounds(volume)
    middle = 0.5 * (b[0] + b[1])
    return (b[0] - 5, middle, b[2] - 5, b[3] + 5, b[4] - 5, b[5] + 5), middle


def beyond_only(volume: Volume, middle: float) -> Volume:
    """``volume`` with everything up to 1.5 voxels past x = ``middle`` made air: what is left
    lies where the crop of :func:`half_crop` removes it, farther than any interpolation reads."""
    x = volume.affine[0, 0] * np.arange(volume.shape[2]) + volume.affine[0, 3]
    data = volume.data.copy()
    data[:, :, x <= middle + 1.5 * volume.spacing[0]] = volume.data.min()
    return Volume(data=data, affine=volume.affine, labels=volume.labels)
