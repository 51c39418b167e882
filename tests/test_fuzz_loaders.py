"""Property-based: corrupted headers and truncated files give a Volume or a LoadError, never
another exception (each loader's own guards, or reader_errors, must catch what libraries throw);
degenerate data (NaN, inf, constant, thin, odd label ids) load and render, or fail in one line.
"""

from __future__ import annotations

import gzip
import io
import warnings
from pathlib import Path

import metaimageio
import nibabel as nib
import nrrd
import numpy as np
import pytest
import tifffile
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
