"""Small helpers shared by the test modules: images, test volumes and series, the viewer's
render results, and raw sockets to a running viewer."""

from __future__ import annotations

import base64
import os
import random
import socket
import threading
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from vomkit.camera import Camera
from vomkit.crop import crop_bounds
from vomkit.transfer import TransferFunction
from vomkit.volume import Volume


def viewer_stack_missing() -> str | None:
    """Why the viewer's server cannot run here (a package not installed), or None."""
    from importlib.util import find_spec

    from vomkit.viewer import VIEWER_PACKAGES

    for mod, pip in VIEWER_PACKAGES.items():
        if find_spec(mod) is None:
            return f"{pip} is not installed"
    return None


def browser_missing() -> str | None:
    """Why the browser tier cannot run here (no Playwright, no Chromium), or None."""
    from importlib.util import find_spec

    from vomkit.viewer.headless import CHROMIUM

    if find_spec("playwright") is None:
        return "playwright is not installed"
    return None if Path(CHROMIUM).is_file() else f"chromium not found at {CHROMIUM}"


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


def ws_frame(payload: bytes, opcode: int = 2) -> bytes:
    """A masked WebSocket frame from a client (``opcode`` 2: binary, 1: text)."""
    n = len(payload)
    head = bytes([0x80 | opcode])
    if n < 126:
        head += bytes([0x80 | n])
    elif n < 65536:
        head += bytes([0x80 | 126]) + n.to_bytes(2, "big")
    else:
        head += bytes([0x80 | 127]) + n.to_bytes(8, "big")
    mask = os.urandom(4)
    data = np.frombuffer(payload, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)
    return head + mask + data.tobytes()


def wslink_chunks(method: str, *args, rpcid: str | None = None) -> list[bytes]:
    """A wslink call as the chunks (WebSocket payloads) a client sends."""
    import msgpack
    from wslink.chunking import generate_chunks

    system = method == "wslink.hello"
    rpc = {"wslink": "1.0", "id": rpcid or ("system:c0:0" if system else "rpc:c0:1"),
           "method": method, "args": list(args), "kwargs": {}}  # fmt: skip
    return list(generate_chunks(msgpack.packb(rpc), 4 * 1024 * 1024))


def raw_websocket(url: str, *, rcvbuf: int | None = None, source: str | None = None,
                  hello: bool = True, timeout: float = 10.0) -> socket.socket:  # fmt: skip
    """A WebSocket to the viewer at ``url`` on a plain socket, upgraded and (``hello``)
    past wslink's hello, whose replies are never read: a client that stops reading.
    ``rcvbuf``: its receive buffer (bytes); ``source``: the address it connects from."""
    parts = urlsplit(url)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    if source:
        sock.bind((source, 0))
    sock.settimeout(timeout)
    sock.connect((parts.hostname, parts.port))
    key = base64.b64encode(os.urandom(16)).decode()
    query = f"?{parts.query}" if parts.query else ""
    sock.sendall(
        f"GET /ws{query} HTTP/1.1\r\nHost: {parts.netloc}\r\nOrigin: http://{parts.netloc}\r\n"
        f"Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
        "Sec-WebSocket-Version: 13\r\n\r\n".encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        part = sock.recv(1)
        if not part:
            raise ConnectionError(f"no upgrade: {head!r}")
        head += part
    if b" 101 " not in head.split(b"\r\n", 1)[0]:
        raise ConnectionError(f"no upgrade: {head!r}")
    if hello:
        for chunk in wslink_chunks("wslink.hello", {"secret": "wslink-secret"}):
            sock.sendall(ws_frame(chunk))
    return sock


def dropped(sock: socket.socket, within_s: float = 5.0) -> bool:
    """Whether the server has closed or reset ``sock``: reads what it sent (for up to
    ``within_s`` seconds) until the end of the stream or a reset."""
    import time

    end = time.monotonic() + within_s
    sock.settimeout(0.5)
    while time.monotonic() < end:
        try:
            if not sock.recv(1 << 20):
                return True
        except TimeoutError:
            continue
        except (ConnectionResetError, BrokenPipeError):
            return True
    return False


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


# -- scenes ------------------------------------------------------------------------------


def full_scene():
    """A Scene with every parameter away from its default, the transfer function's too."""
    from vomkit.params import HaloParams, LightingParams, RaycastParams, VicinityParams
    from vomkit.scene import Scene

    tf = TransferFunction(
        name="mine",
        description="a test ramp",
        color_points=[(0, 0.1, 0.2, 0.3), (300, 0.9, 0.8, 0.7)],
        opacity_points=[(0, 0.0), (300, 0.6)],
        shift=-20.0,
    )
    return Scene(
        volume="scan.nii.gz",
        labels="labels.nii.gz",
        transfer_function=tf,
        shift=150.0,
        size=(96, 64),
        camera=Camera(
            azimuth=30,
            elevation=-20,
            roll=5,
            zoom=1.5,
            pan=(3.0, -4.0),
            projection="orthographic",
            view_angle=40,
        ),
        raycast_params=RaycastParams(
            sample_distance=0.75,
            opacity_threshold=0.8,
            termination=0.9,
            id_search=1.0,
            jitter=False,
            skip_empty=False,
            preintegrate=True,
            refine_depth=True,
            level=2,
        ),
        lighting=LightingParams(
            enabled=False,
            ambient=0.3,
            diffuse=0.5,
            specular=0.7,
            shininess=20,
            light_azimuth=10,
            light_elevation=15,
            shade_at="samples",
        ),
        vicinity=VicinityParams(
            enabled=False,
            size_px=7,
            factor=2.5,
            power=1.5,
            color=(0.5, 0.6, 0.7),
            structures=(3, 2),
            operator="vom-plane",
            size_mm=12.0,
        ),
        halo=HaloParams(
            enabled=False,
            size_px=9,
            weight=1.25,
            color=(0.1, 0.2, 0.3),
            mode="additive",
            structures=(5,),
            structure_colors={5: (1.0, 0.0, 0.0), 2: (0.0, 1.0, 0.0)},
        ),
        background=(0.25, 0.5, 0.75),
        crop=(-12.5, 40.0, -80.0, 0.0, 3.0, 3.5),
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


def deflated_ct_dataset(rows: int, columns: int, pixel_data: bytes):
    """A CT data set (16 bits stored, MONOCHROME2, fresh UIDs) in the Deflated Explicit VR
    Little Endian transfer syntax, holding ``pixel_data``."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, DeflatedExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.TransferSyntaxUID = DeflatedExplicitVRLittleEndian
    meta.MediaStorageSOPClassUID = CTImageStorage
    meta.MediaStorageSOPInstanceUID = generate_uid()
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
    ds.Rows, ds.Columns = rows, columns
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.PixelData = pixel_data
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
