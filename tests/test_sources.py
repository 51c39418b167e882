"""Scans read by windows: each format's store or slab source against its in-memory reader,
bounded inflation, ``vomkit.open`` (headers only, labels by window, the converted copy) and
``lazy.from_array``."""

from __future__ import annotations

import bz2
import gzip
import io
import json
import os
import subprocess
import sys
import warnings
import zlib
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pytest
import tifffile
from _helpers import ome_zarr_writer, small_volume, write_series

import vomkit
from vomkit import lazy
from vomkit.errors import LoadError, VomkitWarning
from vomkit.io import load, open_lazy, open_source
from vomkit.io._stream import Inflater, SlabSource, read_exactly

RNG = np.random.default_rng(7)
OBLIQUE = np.array(
    [[0.8, 0.1, 0.0, -10.0], [0.0, -0.9, 0.2, 5.0], [0.1, 0.0, 1.5, 3.0], [0, 0, 0, 1.0]]
)


def random_boxes(shape, n=25, seed=0):
    """``n`` random windows inside ``shape`` (z, y, x), the whole grid among them."""
    rng = np.random.default_rng(seed)
    boxes = [tuple(slice(0, s) for s in shape)]
    for _ in range(n):
        box = []
        for s in shape:
            a = int(rng.integers(0, s))
            box.append(slice(a, int(rng.integers(a + 1, s + 1))))
        boxes.append(tuple(box))
    return boxes


def assert_store_matches(store, expected, n=25):
    assert tuple(store.shape) == expected.shape and np.dtype(store.dtype) == expected.dtype
    for box in random_boxes(expected.shape, n):
        window = store.read(box)
        assert window.flags.c_contiguous and window.dtype == expected.dtype
        np.testing.assert_array_equal(window, expected[box])


def gathered(source: SlabSource, thickness: int) -> np.ndarray:
    parts, z = [], 0
    for z0, slab in source.slabs(thickness):
        assert z0 == z and len(slab) <= thickness and slab.flags.c_contiguous
        parts.append(slab)
        z += len(slab)
    return np.concatenate(parts)


def level0(lazy_volume):
    return lazy_volume.levels[0]


# --- random-access formats --------------------------------------------------------------


@pytest.mark.parametrize("slope", [None, (0.5, -1024.0)])
@pytest.mark.parametrize("dtype", ["int16", "uint8", ">i2", "float32"])
def test_nifti_store_matches_the_reader(tmp_path, slope, dtype):
    data = RNG.integers(0, 200, (9, 11, 13)).astype(dtype)  # x, y, z
    img = nib.Nifti1Image(data, OBLIQUE)
    if slope:
        img.header.set_slope_inter(*slope)
    nib.save(img, tmp_path / "a.nii")
    ref = load(tmp_path / "a.nii")
    opened = open_lazy(tmp_path / "a.nii")
    np.testing.assert_allclose(opened.affine, ref.affine)
    assert_store_matches(level0(opened).data, ref.data)
    assert level0(opened).data.dtype.isnative


def test_nifti_singleton_fourth_axis_and_downsample(tmp_path):
    data = RNG.integers(0, 999, (10, 9, 7, 1)).astype(np.int16)
    nib.save(nib.Nifti1Image(data, OBLIQUE), tmp_path / "a.nii")
    for step in (1, 2, 3):
        ref = load(tmp_path / "a.nii", downsample=step)
        opened = open_lazy(tmp_path / "a.nii", downsample=step)
        assert_store_matches(level0(opened).data, ref.data)
        np.testing.assert_allclose(opened.affine, ref.affine)


@pytest.mark.parametrize(
    ("name", "header", "detached"),
    [
        ("a.nrrd", {}, False),
        ("b.nhdr", {}, True),
        ("c.nrrd", {"endian": "big"}, False),
        ("d.nhdr", {"endian": "big"}, True),
    ],
)
def test_nrrd_raw_store_matches_the_reader(tmp_path, name, header, detached):
    data = RNG.integers(-500, 3000, (9, 11, 13)).astype(np.int16)
    fields = {
        "encoding": "raw",
        "space": "left-posterior-superior",
        "space directions": OBLIQUE[:3, :3].T,
        "space origin": [1.0, 2.0, 3.0],
        **header,
    }
    nrrd.write(str(tmp_path / name), data, fields, detached_header=detached)
    ref = load(tmp_path / name)
    opened = open_lazy(tmp_path / name)
    np.testing.assert_allclose(opened.affine, ref.affine)
    assert_store_matches(level0(opened).data, ref.data)


def test_nrrd_byte_skip_at_the_end_and_wrong_size(tmp_path):
    data = RNG.integers(0, 255, (6, 5, 4)).astype(np.uint16)
    (tmp_path / "v.raw").write_bytes(b"junk header" + data.astype("<u2").tobytes())
    (tmp_path / "v.nhdr").write_text(
        "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 4 5 6\nendian: little\n"
        "encoding: raw\nbyte skip: -1\ndata file: v.raw\n"
    )
    ref = load(tmp_path / "v.nhdr")
    assert_store_matches(level0(open_lazy(tmp_path / "v.nhdr")).data, ref.data)
    (tmp_path / "v.nhdr").write_text(
        "NRRD0004\ntype: ushort\ndimension: 3\nsizes: 4 5 7\nendian: little\n"
        "encoding: raw\ndata file: v.raw\n"
    )
    with pytest.raises(LoadError, match="v.raw: the file has .* bytes but its NRRD header"):
        open_lazy(tmp_path / "v.nhdr")


def test_raw_store_with_offset_and_big_endian(tmp_path):
    data = RNG.integers(0, 60000, (6, 20, 30)).astype(np.uint16)  # z, y, x
    path = tmp_path / "v.raw"
    path.write_bytes(b"x" * 17 + data.astype(">u2").tobytes())
    options = dict(shape=(30, 20, 6), dtype="uint16", endian="big", offset=17, spacing=(1, 2, 3))
    ref = load(path, **options)
    opened = open_lazy(path, **options)
    np.testing.assert_array_equal(ref.data, data)
    assert_store_matches(level0(opened).data, ref.data)
    np.testing.assert_allclose(opened.affine, ref.affine)
    with pytest.raises(LoadError, match="after 18 header bytes need 7,218"):
        open_lazy(path, **{**options, "offset": 18})


@pytest.mark.parametrize("fortran", [False, True])
def test_npy_store(tmp_path, fortran):
    data = RNG.normal(size=(7, 8, 9)).astype(np.float32)
    np.save(tmp_path / "a.npy", np.asfortranarray(data) if fortran else data)
    opened = open_lazy(tmp_path / "a.npy", spacing=(0.5, 0.6, 0.7))
    assert_store_matches(level0(opened).data, load(tmp_path / "a.npy").data)
    np.testing.assert_allclose(opened.levels[0].spacing, (0.5, 0.6, 0.7))


@pytest.mark.parametrize(
    "options",
    [{}, {"byteorder": ">"}, {"compression": "zlib"}, {"tile": (16, 16)}],
    ids=["contiguous", "big-endian", "zlib", "tiled"],
)
def test_tiff_file_store(tmp_path, options):
    if options.get("compression") or options.get("tile"):
        pytest.importorskip("zarr")
    data = RNG.integers(0, 60000, (6, 40, 30)).astype(np.uint16)
    tifffile.imwrite(tmp_path / "a.tif", data, **options)
    opened = open_lazy(tmp_path / "a.tif")
    assert_store_matches(level0(opened).data, load(tmp_path / "a.tif").data)


def test_tiff_folder_store_reads_the_pages_of_a_window(tmp_path, monkeypatch):
    data = RNG.integers(0, 255, (6, 20, 30)).astype(np.uint8)
    for k, page in enumerate(data):
        tifffile.imwrite(tmp_path / f"s{k}.tif", page)
    opened = open_lazy(tmp_path)
    assert_store_matches(level0(opened).data, load(tmp_path).data, n=10)
    read = []
    real = tifffile.imread
    monkeypatch.setattr(tifffile, "imread", lambda f, **kw: read.append(Path(f).name) or real(f))
    level0(opened).data.read((slice(2, 4), slice(0, 5), slice(0, 5)))
    assert read == ["s2.tif", "s3.tif"]


@pytest.mark.parametrize("name", ["a.mha", "b.mhd"])
def test_metaimage_store(tmp_path, name):
    import metaimageio

    data = RNG.normal(size=(7, 9, 11)).astype(np.float32)
    direction = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    metaimageio.write(
        tmp_path / name, data, ElementSpacing=[0.5, 0.7, 1.2], Offset=[1, 2, 3],
        TransformMatrix=direction,
    )  # fmt: skip
    ref = load(tmp_path / name)
    opened = open_lazy(tmp_path / name)
    np.testing.assert_allclose(opened.affine, ref.affine)
    assert_store_matches(level0(opened).data, ref.data)


def test_store_reads_are_thread_safe(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    data = RNG.integers(0, 999, (20, 30, 40)).astype(np.int16)
    nib.save(nib.Nifti1Image(data, OBLIQUE), tmp_path / "a.nii")
    store = level0(open_lazy(tmp_path / "a.nii")).data
    expected = load(tmp_path / "a.nii").data
    boxes = random_boxes(expected.shape, 200, seed=3)
    with ThreadPoolExecutor(4) as pool:
        windows = list(pool.map(store.read, boxes))
    for box, window in zip(boxes, windows, strict=True):
        np.testing.assert_array_equal(window, expected[box])


# --- sequential formats -----------------------------------------------------------------


def test_nii_gz_slabs_match_the_reader_with_scaling(tmp_path):
    data = RNG.integers(-300, 3000, (13, 11, 9)).astype(np.int16)
    img = nib.Nifti1Image(data, OBLIQUE)
    img.header.set_slope_inter(0.25, -1024)
    nib.save(img, tmp_path / "a.nii.gz")
    ref = load(tmp_path / "a.nii.gz")
    source = open_source(tmp_path / "a.nii.gz")
    assert isinstance(source, SlabSource) and source.dtype == ref.data.dtype
    np.testing.assert_allclose(source.affine, ref.affine)
    for thickness in (1, 2, 4, 9, 50):
        np.testing.assert_array_equal(gathered(source, thickness), ref.data)
    strided = open_source(tmp_path / "a.nii.gz", downsample=2)
    np.testing.assert_array_equal(
        gathered(strided, 2), load(tmp_path / "a.nii.gz", downsample=2).data
    )


@pytest.mark.parametrize("encoding", ["gzip", "bzip2"])
@pytest.mark.parametrize("detached", [False, True])
def test_compressed_nrrd_slabs_match_the_reader(tmp_path, encoding, detached):
    data = RNG.integers(-300, 3000, (9, 11, 13)).astype(np.int16)
    name = "a.nhdr" if detached else "a.nrrd"
    fields = {"encoding": encoding, "endian": "big", "space": "right-anterior-superior",
              "space directions": OBLIQUE[:3, :3].T}  # fmt: skip
    nrrd.write(str(tmp_path / name), data, fields, detached_header=detached)
    ref = load(tmp_path / name)
    source = open_source(tmp_path / name)
    assert isinstance(source, SlabSource)
    np.testing.assert_allclose(source.affine, ref.affine)
    np.testing.assert_array_equal(gathered(source, 4), ref.data)


def write_zlib_metaimage(path: Path, data: np.ndarray, extra: bytes = b"") -> None:
    packed = zlib.compress(data.astype("<i2").tobytes() + extra)
    nz, ny, nx = data.shape
    header = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        f"CompressedData = True\nCompressedDataSize = {len(packed)}\n"
        "TransformMatrix = 0 1 0 1 0 0 0 0 1\nOffset = 1 2 3\nElementSpacing = 0.5 0.7 1.2\n"
        f"DimSize = {nx} {ny} {nz}\nElementType = MET_SHORT\nElementDataFile = LOCAL\n"
    )
    path.write_bytes(header.encode() + packed)


def test_zlib_metaimage_slabs_match_the_reader(tmp_path):
    data = RNG.integers(-300, 3000, (7, 9, 11)).astype(np.int16)
    write_zlib_metaimage(tmp_path / "a.mha", data)
    ref = load(tmp_path / "a.mha")
    source = open_source(tmp_path / "a.mha")
    np.testing.assert_array_equal(ref.data, data)
    np.testing.assert_allclose(source.affine, ref.affine)
    np.testing.assert_array_equal(gathered(source, 3), ref.data)


def test_a_stream_that_expands_beyond_the_header_is_stopped(tmp_path):
    data = RNG.integers(0, 255, (4, 5, 6)).astype(np.uint8)
    (tmp_path / "v.raw.gz").write_bytes(gzip.compress(data.tobytes() + bytes(10_000_000)))
    (tmp_path / "v.nhdr").write_text(
        "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 6 5 4\nencoding: gzip\ndata file: v.raw.gz\n"
    )
    source = open_source(tmp_path / "v.nhdr")
    with pytest.raises(LoadError, match="v.nhdr: the gzip stream expands beyond the 120 bytes"):
        gathered(source, 2)
    write_zlib_metaimage(tmp_path / "b.mha", data.astype(np.int16), extra=b"\0" * 99)
    with pytest.raises(LoadError, match="b.mha: the zlib stream expands beyond the 240 bytes"):
        gathered(open_source(tmp_path / "b.mha"), 4)


@pytest.mark.parametrize("kind", ["gzip", "zlib", "bzip2"])
def test_inflater_inflates_no_more_than_the_limit_plus_one(kind):
    payload = bytes(5_000_000)
    packed = {"gzip": gzip.compress, "zlib": zlib.compress, "bzip2": bz2.compress}[kind](payload)
    stream = Inflater(io.BytesIO(packed), kind, path=Path("x"), limit=1000)
    assert len(read_exactly(stream, 1000, Path("x"))) == 1000
    with pytest.raises(LoadError, match="expands beyond the 1,000 bytes"):
        stream.check_end()
    assert stream.produced == 1001
    truncated = Inflater(io.BytesIO(packed[: len(packed) // 2]), kind, path=Path("x"), limit=5e6)
    with pytest.raises(LoadError, match="x: the .* stream (is truncated|ends after)"):
        read_exactly(truncated, 5_000_000, Path("x"))


def test_multi_member_gzip_reads_whole():
    payload = RNG.integers(0, 255, 300_000).astype(np.uint8).tobytes()
    packed = gzip.compress(payload[:1000]) + gzip.compress(payload[1000:])
    stream = Inflater(io.BytesIO(packed), "gzip", path=Path("x"), limit=len(payload))
    assert bytes(read_exactly(stream, len(payload), Path("x"))) == payload
    stream.check_end()


@pytest.mark.filterwarnings("ignore::vomkit.errors.VomkitWarning")
@pytest.mark.parametrize(
    ("positions", "options"),
    [
        (None, {}),
        (None, {"downsample": 2}),
        ([0.0, 1.0, 2.3, 3.0, 4.1, 5.0], {}),  # uneven: resampled
        ([0.0, 1.0, 2.3, 3.0, 4.1, 5.0], {"downsample": 2}),
        ([0.0, 2.0, 4.0, 8.0, 10.0, 12.0], {"allow_gaps": True}),  # a gap, allowed
    ],
)
def test_dicom_slabs_match_the_reader(tmp_path, positions, options):
    from vomkit.io.dicom import read_dicom

    stored = small_volume(shape=(6, 7, 5))
    kwargs = {} if positions is None else {"positions": np.array(positions)}
    write_series(tmp_path, stored, slope=0.5, intercept=-3.5, **kwargs)
    ref = read_dicom(tmp_path, **options)
    source = open_source(tmp_path, **options)
    assert source.shape == ref.shape and source.dtype == ref.data.dtype
    np.testing.assert_allclose(source.affine, ref.affine)
    np.testing.assert_array_equal(gathered(source, 2), ref.data)
    np.testing.assert_array_equal(gathered(source, 4), ref.data)  # again: decoded anew


def test_dicom_source_warns_and_refuses_as_the_reader(tmp_path):
    stored = small_volume(shape=(5, 4, 3))
    write_series(tmp_path / "uneven", stored, positions=np.array([0, 1.0, 2.2, 3, 4]))
    with pytest.warns(VomkitWarning, match="uneven slice spacing"):
        open_source(tmp_path / "uneven")
    write_series(tmp_path / "gap", stored, positions=np.array([0.0, 2, 4, 8, 10]))
    with pytest.raises(LoadError, match="missing slices: a gap of 4.00 mm"):
        open_source(tmp_path / "gap")


# --- vomkit.open ------------------------------------------------------------------------


def test_open_reads_only_headers(tmp_path):
    """Opening a 32 MiB scan of each random-access format reads a few KiB (``rchar`` of
    ``/proc/self/io``, what read calls returned) and maps no voxel in (resident memory)."""
    if not Path("/proc/self/io").exists():
        pytest.skip("needs /proc/self/io")
    data = np.zeros((64, 512, 512), dtype=np.uint16) + 7
    nib.save(nib.Nifti1Image(data.T, OBLIQUE), tmp_path / "a.nii")
    nrrd.write(str(tmp_path / "a.nrrd"), data.T, {"encoding": "raw"})
    np.save(tmp_path / "a.npy", data)
    data.tofile(tmp_path / "a.raw")
    tifffile.imwrite(tmp_path / "a.tif", data)
    script = """
import json, os, sys, resource
import vomkit

def rchar():
    with open("/proc/self/io") as fh:
        return int(next(l for l in fh if l.startswith("rchar")).split()[1])

def rss():
    with open("/proc/self/status") as fh:
        return int(next(l for l in fh if l.startswith("VmRSS")).split()[1]) * 1024

out = {}
for name in sys.argv[1:]:
    options = {"shape": (512, 512, 64), "dtype": "uint16"} if name.endswith(".raw") else {}
    vomkit.open(name, **options)  # imports each library once
    before, mem = rchar(), rss()
    volume = vomkit.open(name, **options)
    out[name] = [rchar() - before, rss() - mem, volume.levels[0].nbytes]
print(json.dumps(out))
"""
    names = [str(tmp_path / n) for n in ("a.nii", "a.nrrd", "a.npy", "a.raw", "a.tif")]
    done = subprocess.run(
        [sys.executable, "-c", script, *names], capture_output=True, text=True, timeout=120,
        env={**os.environ, "VOMKIT_MEMORY_LIMIT": "1MB"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    for name, (read, resident, nbytes) in json.loads(done.stdout).items():
        assert nbytes == 32 << 20
        assert read < 256 << 10, f"{name}: opening read {read:,} bytes"
        assert resident < 4 << 20, f"{name}: opening mapped {resident:,} bytes in"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["nii.gz", "dicom"])
def test_peak_memory_of_a_scan_larger_than_the_limit(tmp_path, kind):
    """Open (converting into the cache) and read back every window of a scan five times the
    memory limit: the peak of Python-tracked memory (numpy's arrays included; the libraries
    imported before counting) stays under it."""
    pytest.importorskip("zarr")
    if kind == "nii.gz":
        data = RNG.integers(0, 4000, (512, 256, 96)).astype(np.int16)  # 24 MiB
        nib.save(nib.Nifti1Image(data, OBLIQUE), tmp_path / "a.nii.gz")
        path = tmp_path / "a.nii.gz"
    else:
        pytest.importorskip("pydicom")
        write_series(tmp_path / "s", small_volume(shape=(48, 256, 1024)), intercept=0)
        path = tmp_path / "s"
    script = f"""
import sys, tracemalloc, types
sys.path.insert(0, {str(Path(__file__).parent)!r})
import nibabel, numpy as np, pydicom, pydicom.pixels, vomkit, vomkit.io, zarr
try:
    import vomkit.io.omezarr
except ImportError:
    from _helpers import stand_in_write_ome_zarr
    module = types.ModuleType("vomkit.io.omezarr")
    module.write_ome_zarr = stand_in_write_ome_zarr
    sys.modules["vomkit.io.omezarr"] = module
tracemalloc.start()
volume = vomkit.open({str(path)!r})
store = volume.levels[0].data
nz, ny, nx = volume.shape
total = 0
for z in range(0, nz, 32):
    for y in range(0, ny, 64):
        for x in range(0, nx, 64):
            total += int(store.read((slice(z, z + 32), slice(y, y + 64), slice(x, x + 64))).sum())
print(tracemalloc.get_traced_memory()[1], volume.levels[0].nbytes, total)
"""
    cache = tmp_path / "cache"
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
        env={**os.environ, "VOMKIT_MEMORY_LIMIT": "5MB", "VOMKIT_CACHE_DIR": str(cache)},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    peak, nbytes, total = (int(v) for v in done.stdout.split())
    assert nbytes == 24 << 20
    assert peak < 5_000_000, f"peak {peak:,} bytes"
    assert total == int(load(path).data.astype(np.int64).sum())
    assert len(list((cache / "converted").iterdir())) == 1


def test_open_converts_once_into_the_cache(tmp_path, monkeypatch):
    pytest.importorskip("zarr")
    writer = ome_zarr_writer(monkeypatch)
    data = RNG.normal(size=(20, 18, 16)).astype(np.float32)
    data[3, 4, 5], data[6, 7, 8] = np.nan, -np.inf
    nib.save(nib.Nifti1Image(data, OBLIQUE), tmp_path / "a.nii.gz")
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path / "cache"))
    with pytest.warns(VomkitWarning, match="NaN or infinite"):
        ref = load(tmp_path / "a.nii.gz")
    with pytest.warns(VomkitWarning, match="2 NaN or infinite voxel"):
        opened = vomkit.open(tmp_path / "a.nii.gz", memory_limit="10kB")
        assert_store_matches(level0(opened).data, ref.data)
    np.testing.assert_allclose(opened.affine, ref.affine)
    entries = list((tmp_path / "cache" / "converted").iterdir())
    assert len(entries) == 1 and opened.memory_limit == 10_000
    calls = len(getattr(writer, "calls", [None]))
    again = vomkit.open(tmp_path / "a.nii.gz", memory_limit="10kB")  # the copy, not a write
    assert again.key == opened.key and len(getattr(writer, "calls", [None])) == calls
    assert list((tmp_path / "cache" / "converted").iterdir()) == entries
    with pytest.warns(VomkitWarning, match="2 NaN or infinite voxel"):
        fits = vomkit.open(tmp_path / "a.nii.gz", memory_limit="1GB")  # read into memory
    assert isinstance(level0(fits).data, lazy.ArrayStore) and fits.key == opened.key
    os.utime(tmp_path / "a.nii.gz", ns=(0, 12345))
    with pytest.warns(VomkitWarning, match="2 NaN or infinite voxel"):
        assert vomkit.open(tmp_path / "a.nii.gz").key != opened.key


def test_open_without_the_writer_says_what_is_needed(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "vomkit.io.omezarr", None)  # not importable
    nib.save(nib.Nifti1Image(np.zeros((8, 8, 8), np.int16), OBLIQUE), tmp_path / "a.nii.gz")
    with pytest.raises(LoadError, match="a.nii.gz: the volume needs about .* OME-Zarr writer"):
        vomkit.open(tmp_path / "a.nii.gz", memory_limit=100)


def test_open_does_not_refuse_a_scan_over_the_limit(tmp_path):
    nib.save(nib.Nifti1Image(np.zeros((30, 30, 30), np.int16), OBLIQUE), tmp_path / "a.nii")
    with pytest.raises(LoadError, match="over the memory limit"):
        load(tmp_path / "a.nii", memory_limit=1000)
    opened = vomkit.open(tmp_path / "a.nii", memory_limit=1000)
    assert opened.shape == (30, 30, 30) and opened.memory_limit == 1000
    assert vomkit.memory.memory_budget(opened.memory_limit) == 1000


@pytest.mark.filterwarnings("ignore::vomkit.errors.VomkitWarning")
def test_open_labels_on_another_grid_match_load_labels(tmp_path):
    image = RNG.integers(0, 999, (13, 11, 9)).astype(np.int16)
    nib.save(nib.Nifti1Image(image, OBLIQUE), tmp_path / "ct.nii")
    labels = (RNG.integers(0, 4, (7, 6, 5))).astype(np.uint8)
    # Another grid: coarser, shifted and rotated against the image.
    theta = np.radians(15)
    turn = np.array([[np.cos(theta), -np.sin(theta), 0, 0], [np.sin(theta), np.cos(theta), 0, 0],
                     [0, 0, 1, 0], [0, 0, 0, 1.0]])  # fmt: skip
    label_affine = turn @ OBLIQUE @ np.diag([2.0, 2.0, 2.0, 1.0])
    label_affine[:3, 3] += (0.7, -0.4, 0.3)
    nib.save(nib.Nifti1Image(labels, label_affine), tmp_path / "seg.nii.gz")
    flipped = nib.Nifti1Image(image[::-1].astype(np.uint8) % 2, OBLIQUE @ np.diag([-1, 1, 1, 1]))
    flipped.affine[:3, 3] += OBLIQUE[:3, 0] * 8
    nib.save(flipped, tmp_path / "mask.nii")
    for name in ("seg.nii.gz", "mask.nii"):
        ref = load(tmp_path / "ct.nii", labels=tmp_path / name)
        opened = vomkit.open(tmp_path / "ct.nii", labels=tmp_path / name)
        assert opened.structures == ref.structures
        assert_store_matches(level0(opened).labels, ref.labels)


def test_open_a_mask_folder_and_a_url(tmp_path):
    image = RNG.integers(0, 999, (6, 7, 8)).astype(np.int16)
    np.save(tmp_path / "ct.npy", image)
    (tmp_path / "masks").mkdir()
    np.save(tmp_path / "masks" / "liver.npy", (image > 500).astype(np.uint8) * 255)
    np.save(tmp_path / "masks" / "bone.npy", (image > 900).astype(np.uint8))
    ref = load(tmp_path / "ct.npy", labels=tmp_path / "masks")
    url = (tmp_path / "ct.npy").as_uri()
    pytest.importorskip("fsspec")
    opened = vomkit.open(url, labels=tmp_path / "masks")
    assert opened.source == url and opened.structures == ref.structures
    assert_store_matches(level0(opened).labels, ref.labels)
    assert opened.key and opened.key != vomkit.open(tmp_path / "ct.npy").key


def test_open_errors_are_one_line(tmp_path):
    with pytest.raises(LoadError, match="nope.nii: no such file"):
        vomkit.open(tmp_path / "nope.nii")
    np.save(tmp_path / "thin.npy", np.zeros((1, 5, 5)))
    with pytest.raises(LoadError, match="thin.npy: .* too thin"):
        vomkit.open(tmp_path / "thin.npy")
    nib.save(nib.Nifti1Image(np.zeros((4, 4, 4), np.int16), OBLIQUE), tmp_path / "a.nii")
    blob = (tmp_path / "a.nii").read_bytes()
    (tmp_path / "short.nii").write_bytes(blob[:-10])
    with pytest.raises(LoadError, match="short.nii: the file has .* bytes but its NIfTI header"):
        vomkit.open(tmp_path / "short.nii")
    with pytest.raises(LoadError, match="option series does not apply"):
        vomkit.open(tmp_path / "a.nii", series=3)


def test_float_store_replaces_non_finite_voxels_window_by_window(tmp_path):
    data = RNG.normal(size=(6, 7, 8)).astype(np.float32)
    data[1, 2, 3], data[4, 5, 6], data[0, 0, 0] = np.nan, np.inf, -np.inf
    np.save(tmp_path / "a.npy", data)
    with pytest.warns(VomkitWarning):
        ref = load(tmp_path / "a.npy")
    store = level0(vomkit.open(tmp_path / "a.npy")).data
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clean = store.read((slice(2, 4), slice(0, 7), slice(0, 8)))  # no NaN here: no pass
    np.testing.assert_array_equal(clean, ref.data[2:4])
    with pytest.warns(VomkitWarning, match="3 NaN or infinite voxel.* of 336 replaced"):
        assert_store_matches(store, ref.data)
    np.save(tmp_path / "nan.npy", np.full((3, 3, 3), np.nan, np.float32))
    with pytest.raises(LoadError, match="nan.npy: all 27 voxels are NaN"):
        level0(vomkit.open(tmp_path / "nan.npy")).data.read((slice(0, 1),) * 3)


# --- from_array -------------------------------------------------------------------------


def test_from_array_numpy_dask_and_zarr():
    data = RNG.integers(0, 999, (20, 24, 28)).astype(np.int16)
    labels = (data > 500).astype(np.uint8)
    affine = np.diag([0.5, 0.6, 0.7, 1.0])
    volume = lazy.from_array(data, affine=affine, labels=labels)
    assert_store_matches(level0(volume).data, data)
    assert_store_matches(level0(volume).labels, labels)
    np.testing.assert_allclose(volume.affine, affine)

    da = pytest.importorskip("dask.array")
    computed = []

    class Counting:
        def __init__(self, array):
            self.array, self.shape, self.dtype = array, array.shape, array.dtype
            self.ndim = array.ndim
            self.chunks, self.dask = array.chunks, array.dask

        def __getitem__(self, box):
            window = self.array[box]
            computed.append(window.shape)
            return window

    dask_volume = lazy.from_array(Counting(da.from_array(data, chunks=(8, 8, 8))))
    assert level0(dask_volume).data.chunks == (8, 8, 8)
    box = (slice(2, 5), slice(3, 9), slice(0, 4))
    np.testing.assert_array_equal(level0(dask_volume).data.read(box), data[box])
    assert computed == [(3, 6, 4)]  # the window alone was computed
    assert_store_matches(level0(dask_volume).data, data, n=5)

    zarr = pytest.importorskip("zarr")
    z = zarr.create_array(store={}, shape=data.shape, dtype=data.dtype, chunks=(10, 12, 14))
    z[:] = data
    zarr_volume = lazy.from_array(z, labels=labels)
    assert level0(zarr_volume).data.chunks == (10, 12, 14)
    assert_store_matches(level0(zarr_volume).data, data)


def test_from_array_refuses_what_is_not_a_volume():
    with pytest.raises(vomkit.VomkitError, match="3-D"):
        lazy.from_array(np.zeros((4, 4)))
    with pytest.raises(vomkit.VomkitError, match="unsupported voxel type complex"):
        lazy.from_array(np.zeros((4, 4, 4), np.complex64))
    with pytest.raises(vomkit.VomkitError, match="labels must hold integer ids"):
        lazy.from_array(np.zeros((4, 4, 4)), labels=np.zeros((4, 4, 4)))
    with pytest.raises(vomkit.VomkitError, match="do not share the level's grid"):
        lazy.from_array(np.zeros((4, 4, 4)), labels=np.zeros((4, 4, 5), np.uint8))


# --- vomkit convert ---------------------------------------------------------------------


@pytest.mark.filterwarnings("ignore::vomkit.errors.VomkitWarning")
def test_convert_streams_into_ome_zarr(tmp_path, monkeypatch):
    zarr = pytest.importorskip("zarr")
    ome_zarr_writer(monkeypatch)
    from vomkit.cli import main

    write_series(tmp_path / "s", small_volume(shape=(6, 7, 5)), intercept=0)
    from vomkit.io.dicom import DicomSource

    seen = []
    real = DicomSource.slabs

    def spy(self, thickness=None):
        for z0, slab in real(self, thickness):
            seen.append(len(slab))
            yield z0, slab

    monkeypatch.setattr("vomkit.io.dicom.DicomSource.slabs", spy)
    out = tmp_path / "out.ome.zarr"
    assert main(["convert", str(tmp_path / "s"), str(out), "-q"]) == 0
    group = zarr.open_group(str(out), mode="r")
    attrs = dict(group.attrs)
    path = attrs.get("ome", attrs)["multiscales"][0]["datasets"][0]["path"]
    np.testing.assert_array_equal(group[path][:], load(tmp_path / "s").data)
    assert seen and sum(seen) == 6  # read slab by slab, never as one volume
    seen.clear()
    assert main(["convert", str(tmp_path / "s"), str(out), "-q"]) == 0  # replaced whole
    assert sum(seen) == 6 and group[path].shape == (6, 7, 5)


def test_open_labels_from_a_slicer_segmentation(tmp_path):
    from vomkit.io.writers import write_volume
    from vomkit.volume import Structure

    image = RNG.integers(0, 999, (8, 9, 10)).astype(np.int16)
    nib.save(nib.Nifti1Image(image.T, OBLIQUE), tmp_path / "ct.nii")
    labels = RNG.integers(0, 3, (8, 9, 10)).astype(np.uint8)
    structures = (Structure(id=1, name="liver", color=(0.8, 0.2, 0.2)),
                  Structure(id=2, name="aorta", color=(0.9, 0.1, 0.1)))  # fmt: skip
    write_volume(tmp_path / "seg.seg.nrrd", labels, OBLIQUE, structures)
    ref = load(tmp_path / "ct.nii", labels=tmp_path / "seg.seg.nrrd")
    opened = vomkit.open(tmp_path / "ct.nii", labels=tmp_path / "seg.seg.nrrd")
    assert [s.name for s in opened.structures] == ["liver", "aorta"]
    assert opened.structures == ref.structures
    assert_store_matches(level0(opened).labels, ref.labels)
