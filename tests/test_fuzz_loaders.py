"""Property-based: corrupted headers and truncated files give a Volume or a LoadError, never
another exception (each loader's own guards, or reader_errors, must catch what libraries throw);
degenerate data (NaN, inf, constant, thin, odd label ids) load and render, or fail in one line.
"""

from __future__ import annotations

import gzip
import io
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import metaimageio
import nibabel as nib
import nrrd
import numpy as np
import pytest
import tifffile
from _helpers import deflated_ct_dataset
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vomkit.errors import LoadError, VomkitWarning
from vomkit.io import load
from vomkit.volume import Volume

ZYX = (np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6) * 7) % 300
FUZZ = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _nifti(folder: Path) -> tuple[Path, dict[str, bytes]]:
    image = nib.Nifti1Image(ZYX.T, np.diag([1.0, 2.0, 3.0, 1.0]))
    return folder / "a.nii", {"a.nii": image.to_bytes()}


def _nifti_gz(folder: Path) -> tuple[Path, dict[str, bytes]]:
    image = nib.Nifti1Image(ZYX.T, np.eye(4))
    return folder / "a.nii.gz", {"a.nii.gz": gzip.compress(image.to_bytes())}


def _write_with(folder: Path, name: str, write) -> bytes:
    write(folder / name)
    data = (folder / name).read_bytes()
    (folder / name).unlink()
    return data


def _nrrd_attached(folder: Path):
    header = {"space": "left-posterior-superior", "space directions": np.eye(3),
              "encoding": "raw"}  # fmt: skip
    data = _write_with(folder, "a.nrrd", lambda p: nrrd.write(str(p), ZYX.T, header))
    return folder / "a.nrrd", {"a.nrrd": data}


def _nrrd_detached(folder: Path):
    header = {"encoding": "raw"}
    nrrd.write(str(folder / "a.nhdr"), ZYX.T, header, detached_header=True)
    files = {p.name: p.read_bytes() for p in folder.iterdir()}
    for p in folder.iterdir():
        p.unlink()
    return folder / "a.nhdr", files


def _metaimage(folder: Path):
    data = _write_with(folder, "a.mha", lambda p: metaimageio.write(p, ZYX))
    return folder / "a.mha", {"a.mha": data}


def _tiff(folder: Path):
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, ZYX, photometric="minisblack")
    return folder / "a.tif", {"a.tif": buffer.getvalue()}


def _npy(folder: Path):
    buffer = io.BytesIO()
    np.save(buffer, ZYX)
    return folder / "a.npy", {"a.npy": buffer.getvalue()}


def _seg_nrrd(folder: Path):
    header = {"encoding": "raw", "space": "right-anterior-superior",
              "space directions": np.eye(3), "Segment0_Name": "bone",
              "Segment0_Color": "1 0.5 0", "Segment0_LabelValue": "1",
              "Segment0_Layer": "0"}  # fmt: skip
    custom = {k: "string" for k in header if k.startswith("Segment")}
    labels = (ZYX.T > 100).astype(np.uint8)
    data = _write_with(
        folder,
        "a.seg.nrrd",
        lambda p: nrrd.write(str(p), labels, header, custom_field_map=custom),
    )
    return folder / "a.seg.nrrd", {"a.seg.nrrd": data}


FORMATS = {
    "nifti": _nifti,
    "nifti-gz": _nifti_gz,
    "nrrd": _nrrd_attached,
    "nrrd-detached": _nrrd_detached,
    "metaimage": _metaimage,
    "tiff": _tiff,
    "npy": _npy,
    "seg-nrrd": _seg_nrrd,
}


def _load_is_volume_or_load_error(path: Path, **options) -> Volume | None:
    try:
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            volume = load(path, **options)
    except LoadError as exc:
        message = str(exc)
        assert "\n" not in message
        assert message.startswith(str(path)) or "/" in message
        return None
    assert isinstance(volume, Volume)
    for w in record:  # e.g. NaN voxels replaced: a one-line VomkitWarning naming the file
        assert issubclass(w.category, VomkitWarning), w
        assert "\n" not in str(w.message) and str(path) in str(w.message)
    return volume


@pytest.mark.parametrize("fmt", sorted(FORMATS))
@FUZZ
@given(data=st.data())
def test_corrupt_or_truncated_file(tmp_path_factory, fmt, data):
    folder = tmp_path_factory.mktemp(fmt)
    path, files = FORMATS[fmt](folder)
    # Corrupt the file the loader opens first, or (detached NRRD) its data file.
    target = data.draw(st.sampled_from(sorted(files)), label="file")
    content = bytearray(files[target])
    if data.draw(st.booleans(), label="truncate"):
        content = content[: data.draw(st.integers(0, len(content) - 1), label="length")]
    else:
        header_end = min(len(content), 400)
        for _ in range(data.draw(st.integers(1, 8), label="flips")):
            at = data.draw(st.integers(0, header_end - 1), label="offset")
            content[at] = data.draw(st.integers(0, 255), label="byte")
    for name, blob in files.items():
        (folder / name).write_bytes(bytes(content) if name == target else blob)
    _load_is_volume_or_load_error(path)


@FUZZ
@given(
    size=st.integers(0, 300),
    shape=st.tuples(st.integers(1, 9), st.integers(1, 9), st.integers(1, 9)),
    dtype=st.sampled_from(["uint8", "int16", "uint16", "float32", "float64", "complex64"]),
    offset=st.integers(0, 40),
)
def test_raw_with_random_options(tmp_path_factory, size, shape, dtype, offset):
    path = tmp_path_factory.mktemp("raw") / "a.raw"
    path.write_bytes(np.random.default_rng(size).bytes(size))
    _load_is_volume_or_load_error(path, shape=shape, dtype=dtype, offset=offset)


@FUZZ
@given(fields=st.dictionaries(
    st.sampled_from(["sizes", "type", "dimension", "space directions", "space origin",
                     "encoding", "kinds", "spacings", "endian", "space"]),
    st.text(alphabet="0123456789 .-(),abcnoe", max_size=30),
    min_size=1,
))  # fmt: skip
def test_nrrd_with_random_header_fields(tmp_path_factory, fields):
    lines = ["NRRD0004"] + [f"{k}: {v}" for k, v in fields.items()]
    path = tmp_path_factory.mktemp("nrrdf") / "a.nrrd"
    path.write_bytes(("\n".join(lines) + "\n\n").encode() + bytes(64))
    _load_is_volume_or_load_error(path)


@FUZZ
@given(fields=st.dictionaries(
    st.sampled_from(["NDims", "DimSize", "ElementType", "ElementSpacing", "Offset",
                     "TransformMatrix", "CompressedData", "CompressedDataSize",
                     "ElementNumberOfChannels", "HeaderSize", "BinaryDataByteOrderMSB"]),
    st.text(alphabet="0123456789 .-METUCHARSOFLAT_Tru", max_size=30),
    min_size=1,
))  # fmt: skip
def test_metaimage_with_random_header_fields(tmp_path_factory, fields):
    lines = [f"{k} = {v}" for k, v in fields.items()] + ["ElementDataFile = LOCAL"]
    path = tmp_path_factory.mktemp("mhaf") / "a.mha"
    path.write_bytes(("\n".join(lines) + "\n").encode() + bytes(64))
    _load_is_volume_or_load_error(path)


_SPECIAL = [np.nan, np.inf, -np.inf, 0.0, 1.0, -1e30, 1e30, 3e38]


@st.composite
def degenerate_arrays(draw) -> np.ndarray:
    """Small (z, y, x) arrays: constant or random, with NaN/inf voxels, axes of 1 voxel."""
    shape = draw(st.tuples(st.integers(1, 4), st.integers(1, 4), st.integers(1, 4)))
    dtype = draw(st.sampled_from(["float32", "float64", "int16", "uint8"]))
    if draw(st.booleans()):
        array = np.full(shape, draw(st.integers(0, 200)), dtype=dtype)
    else:
        array = np.random.default_rng(draw(st.integers(0, 99))).integers(0, 200, shape)
        array = array.astype(dtype)
    if array.dtype.kind == "f":
        for _ in range(draw(st.integers(0, 3))):
            index = tuple(draw(st.integers(0, n - 1)) for n in shape)
            array[index] = draw(st.sampled_from(_SPECIAL))
    return array


def _renders(volume: Volume) -> None:
    import vomkit

    image = vomkit.render(volume, size=(16, 16)).image
    assert image.shape == (16, 16, 3) and np.isfinite(image).all()


@FUZZ
@given(array=degenerate_arrays(), suffix=st.sampled_from([".npy", ".nii"]))
def test_degenerate_data_renders_or_fails_in_one_line(tmp_path_factory, array, suffix):
    path = tmp_path_factory.mktemp("degenerate") / f"v{suffix}"
    if suffix == ".npy":
        np.save(path, array)
    else:
        nib.save(nib.Nifti1Image(array.T, np.eye(4)), path)
    volume = _load_is_volume_or_load_error(path)
    if volume is not None:
        assert np.isfinite(volume.data).all()
        _renders(volume)


@FUZZ
@given(
    ids=st.lists(
        st.sampled_from([0, 1, 7, -1, -(2**40), 2**31 - 1, 2**31, 2**32, 2**62]), min_size=1
    ),
    dtype=st.sampled_from(["int64", "float64", "int32"]),
)
def test_label_ids_of_any_size_load_or_fail_in_one_line(tmp_path_factory, ids, dtype):
    from vomkit.io import load_labels
    from vomkit.volume import volume_from_array

    image = volume_from_array(ZYX.astype(np.float32), source="image")
    labels = np.zeros(ZYX.shape, dtype=np.int64)
    labels.flat[: len(ids)] = ids
    if dtype == "int32":
        labels = np.clip(labels, -(2**31), 2**31 - 1)
    path = tmp_path_factory.mktemp("ids") / "labels.npy"
    np.save(path, labels.astype(dtype))
    try:
        paired = load_labels(path, image)
    except LoadError as exc:
        assert str(exc).startswith(f"{path}: label ids must") and "\n" not in str(exc)
        assert labels.min() < 0 or labels.max() > 2**31 - 1
        return
    assert 0 <= labels.min() and labels.max() <= 2**31 - 1
    _renders(paired)


# --- ratio bombs: compressed data that expand far past what the header declares --------------

# Every bomb's header declares 64 x 64 x 93 voxels (the ct-head-quarter recipe, 0.4 to 0.8 MB);
# its data expand to BOMB bytes (bzip2, PackBits: less, to keep them quick to make).
BOMB = 256 << 20
BOMB_SHAPE = (64, 64, 93)  # x, y, z
# What loading one may add to the peak memory of a process that imported the readers.
BOMB_MEMORY_MIB = 64

# One process imports the readers once (1.3 s, most of a measurement's time); each path it
# reads on stdin is loaded in a child forked for it, whose peak memory starts at the process's
# size at the fork. (A fresh process per load started at the import's own peak, higher than
# the size it settles to: there every load measured 0 MiB; here 1 to 7 MiB.)
_MEASURE = """
import json, os, resource, sys, warnings
import metaimageio, nibabel, nrrd, pydicom, pydicom.pixels, tifffile  # the readers' libraries
import vomkit.io
from vomkit.errors import VomkitError

warnings.simplefilter("ignore")
for line in sys.stdin:
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(read)
        before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        try:
            vomkit.io.load(line.rstrip("\\n"))
            outcome = "loaded"
        except VomkitError as e:
            outcome = str(e)
        grew = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
        os.write(write, json.dumps({"grew_mib": grew, "outcome": outcome}).encode())
        os._exit(0)
    os.close(write)
    with os.fdopen(read) as fh:
        found = fh.read()
    _, status = os.waitpid(pid, 0)
    print(found if status == 0 else json.dumps({"status": status}), flush=True)
"""


@pytest.fixture(scope="module")
def measure():
    """``measure(path)``: what loading ``path`` added to the peak memory of a process that
    imported the readers (MiB), and the outcome; the process is stopped after the module."""
    import selectors

    env = {**os.environ, "VOMKIT_MEMORY_LIMIT": "64MB", "NUMBA_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-c", _MEASURE], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    answers = selectors.DefaultSelector()
    answers.register(proc.stdout, selectors.EVENT_READ)

    def load(path: Path) -> dict:
        proc.stdin.write(f"{path}\n")
        proc.stdin.flush()
        assert answers.select(timeout=120), "no measurement within 120 s"
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
        return json.loads(line)

    try:
        yield load
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        answers.close()
        proc.stdout.close()
        proc.stderr.close()


def _repeated_stream(wbits: int, nbytes: int) -> bytes:
    """A deflate stream (zlib, gzip or raw by ``wbits``) of ``nbytes`` zeros, made in a few
    milliseconds: after a full flush each MiB of zeros compresses to the same block."""
    import zlib

    chunk = bytes(1 << 20)
    c = zlib.compressobj(9, zlib.DEFLATED, wbits)
    first = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    return first + block * (nbytes // len(chunk) - 2) + c.compress(chunk) + c.flush()


def _nrrd_header(encoding: str, extra: str = "") -> bytes:
    x, y, z = BOMB_SHAPE
    return (
        f"NRRD0004\ntype: ushort\ndimension: 3\nsizes: {x} {y} {z}\nendian: little\n"
        f"encoding: {encoding}\n{extra}\n"
    ).encode()


def _bomb_nrrd_gzip_detached(folder: Path) -> Path:
    (folder / "bomb.raw.gz").write_bytes(_repeated_stream(31, BOMB))
    (folder / "bomb.nhdr").write_bytes(_nrrd_header("gzip", "data file: bomb.raw.gz\n"))
    return folder / "bomb.nhdr"


def _bomb_nrrd_gzip_attached(folder: Path) -> Path:
    (folder / "bomb.nrrd").write_bytes(_nrrd_header("gzip") + _repeated_stream(31, BOMB))
    return folder / "bomb.nrrd"


def _bomb_nrrd_bzip2(folder: Path) -> Path:
    import bz2

    c = bz2.BZ2Compressor(9)
    stream = b"".join(c.compress(bytes(1 << 20)) for _ in range(BOMB >> 21)) + c.flush()
    (folder / "bomb.nrrd").write_bytes(_nrrd_header("bzip2") + stream)
    return folder / "bomb.nrrd"


def _bomb_nrrd_raw_oversized(folder: Path) -> Path:
    """Not compressed: a data file far larger than declared (sparse: no disk used)."""
    with open(folder / "bomb.raw", "wb") as fh:
        fh.truncate(BOMB)
    (folder / "bomb.nhdr").write_bytes(_nrrd_header("raw", "data file: bomb.raw\n"))
    return folder / "bomb.nhdr"


def _bomb_metaimage_zlib(folder: Path) -> Path:
    stream = _repeated_stream(15, BOMB)
    x, y, z = BOMB_SHAPE
    header = (
        f"ObjectType = Image\nNDims = 3\nCompressedData = True\nCompressedDataSize = "
        f"{len(stream)}\nBinaryData = True\nBinaryDataByteOrderMSB = False\nDimSize = {x} {y} "
        f"{z}\nElementType = MET_USHORT\nElementDataFile = LOCAL\n"
    )
    (folder / "bomb.mha").write_bytes(header.encode() + stream)
    return folder / "bomb.mha"


def _tiff_pages(strip: bytes, compression: int, pages: int = 2, size: int = 64) -> bytes:
    """A little-endian TIFF of ``pages`` uint8 pages of size x size, every page one strip
    pointing at the same ``strip`` bytes, compressed with ``compression``."""
    import struct

    tags = lambda offset, nbytes: [  # noqa: E731 - (tag, type, value): 3 SHORT, 4 LONG
        (256, 4, size), (257, 4, size), (258, 3, 8), (259, 3, compression), (262, 3, 1),
        (273, 4, offset), (277, 3, 1), (278, 4, size), (279, 4, nbytes),
    ]  # fmt: skip
    ifd_size = 2 + 9 * 12 + 4
    strip_at = 8 + pages * ifd_size
    out = bytearray(b"II*\x00" + struct.pack("<I", 8))
    for page in range(pages):
        entries = tags(strip_at, len(strip))
        out += struct.pack("<H", len(entries))
        for tag, kind, value in entries:
            out += struct.pack("<HHI", tag, kind, 1) + struct.pack("<I", value)
        last = page == pages - 1
        out += struct.pack("<I", 0 if last else 8 + (page + 1) * ifd_size)
    return bytes(out) + strip


def _bomb_tiff_deflate(folder: Path) -> Path:
    (folder / "bomb.tif").write_bytes(_tiff_pages(_repeated_stream(15, BOMB), 8))
    return folder / "bomb.tif"


def _bomb_tiff_lzma(folder: Path) -> Path:
    import lzma

    one = lzma.compress(bytes(1 << 20))  # lzma.decompress reads concatenated streams
    (folder / "bomb.tif").write_bytes(_tiff_pages(one * (BOMB >> 20), 34925))
    return folder / "bomb.tif"


def _bomb_tiff_packbits(folder: Path) -> Path:
    strip = b"\x81\x00" * ((32 << 20) // 128)  # each pair: 128 zeros; 32 MiB in all
    (folder / "bomb.tif").write_bytes(_tiff_pages(strip, 32773))
    return folder / "bomb.tif"


def _bomb_dicom_deflate(folder: Path) -> Path:
    """A deflated DICOM slice whose data set ends in a private element of BOMB zeros."""
    import struct
    import zlib

    ds = deflated_ct_dataset(16, 16, bytes(16 * 16 * 2))
    ds.save_as(folder / "small.dcm", enforce_file_format=True)
    small = (folder / "small.dcm").read_bytes()
    (folder / "small.dcm").unlink()
    # After the preamble and DICM (132 bytes), (0002,0000) UL gives the meta group's length.
    (group_length,) = struct.unpack("<I", small[140:144])
    start = 144 + group_length
    inflater = zlib.decompressobj(-15)
    inflated = inflater.decompress(small[start:]) + inflater.flush()
    element = struct.pack("<HH2sHI", 0x7FE1, 0x1010, b"OB", 0, BOMB)  # private, after pixels
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(inflated + element) + c.flush(zlib.Z_FULL_FLUSH)
    (folder / "bomb.dcm").write_bytes(small[:start] + head + _repeated_stream(-15, BOMB))
    return folder / "bomb.dcm"


def _bomb_nifti_gz(folder: Path) -> Path:
    """nibabel reads the declared bytes from the stream: kept bounded."""
    import struct

    image = nib.Nifti1Image(np.zeros(BOMB_SHAPE, np.uint16), np.eye(4))
    header = image.header.binaryblock + struct.pack("<I", 0)  # 348 bytes, extension flag
    import zlib

    c = zlib.compressobj(9, zlib.DEFLATED, 31)
    head = c.compress(header) + c.flush(zlib.Z_FULL_FLUSH)
    rest = _repeated_stream(-15, BOMB)  # raw deflate blocks continue the gzip member
    (folder / "bomb.nii.gz").write_bytes(head + rest)
    return folder / "bomb.nii.gz"


BOMBS = {
    "nrrd-gzip-detached": (_bomb_nrrd_gzip_detached, "stream expands beyond"),
    "nrrd-gzip-attached": (_bomb_nrrd_gzip_attached, "stream expands beyond"),
    "nrrd-bzip2": (_bomb_nrrd_bzip2, "stream expands beyond"),
    "nrrd-raw-oversized": (_bomb_nrrd_raw_oversized, "hold more than"),
    "metaimage-zlib": (_bomb_metaimage_zlib, "stream expands beyond"),
    "tiff-deflate": (_bomb_tiff_deflate, None),  # tifffile keeps a strip's declared bytes
    "tiff-lzma": (_bomb_tiff_lzma, None),
    "tiff-packbits": (_bomb_tiff_packbits, None),
    "dicom-deflate": (_bomb_dicom_deflate, "inflate to more than the memory limit"),
    "nifti-gz": (_bomb_nifti_gz, None),
}


@pytest.mark.parametrize("bomb", sorted(BOMBS))
def test_a_ratio_bomb_is_stopped_at_the_declared_size(tmp_path, bomb, measure):
    make, problem = BOMBS[bomb]
    path = make(tmp_path)
    assert path.stat().st_size < BOMB // 100 or bomb == "nrrd-raw-oversized"
    found = measure(path)
    assert found["grew_mib"] < BOMB_MEMORY_MIB, found
    if problem is not None:
        assert problem in found["outcome"] and found["outcome"].startswith(str(path)), found
    else:  # loaded (the extra bytes unread) or refused in one line
        assert found["outcome"] == "loaded" or str(path) in found["outcome"], found
