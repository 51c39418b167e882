"""DICOM series and enhanced multi-frame DICOM: geometry, rescale, spacing policy, bad input.

Series are written into tmp_path with pydicom (Explicit VR Little Endian, CT Image Storage),
with shuffled file names and InstanceNumbers, so only the positions can order the slices.
"""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest

pydicom = pytest.importorskip("pydicom")

from _helpers import (  # noqa: E402
    expected_affine,
    new_dataset,
    oblique_axes,
    slice_dataset,
    small_volume,
    write_series,
)
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from pydicom.dataset import Dataset, FileDataset  # noqa: E402
from pydicom.sequence import Sequence  # noqa: E402
from pydicom.uid import (  # noqa: E402
    BasicTextSRStorage,
    EnhancedCTImageStorage,
    EnhancedMRImageStorage,
    RLELossless,
    generate_uid,
)

from vomkit.errors import LoadError, VomkitWarning  # noqa: E402
from vomkit.io import load, load_labels, reader_for  # noqa: E402
from vomkit.io.dicom import looks_like_dicom, read_dicom  # noqa: E402
from vomkit.volume import Volume  # noqa: E402

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0, 1.0])


def test_round_trip_oblique_shuffled_with_intercept(tmp_path):
    stored = small_volume()
    r, c = oblique_axes()
    write_series(tmp_path / "s", stored, r=r, c=c, origin=(10.0, -20.0, 30.0))
    volume = read_dicom(tmp_path / "s")
    assert volume.data.dtype == np.int16  # HU: slope 1, whole intercept
    np.testing.assert_array_equal(volume.data, stored.astype(np.int32) - 1024)
    want = expected_affine(r, c, (10.0, -20.0, 30.0), (0.7, 0.8, 1.5))
    np.testing.assert_allclose(volume.affine, want, atol=1e-5)
    np.testing.assert_allclose(volume.spacing, (0.7, 0.8, 1.5), atol=1e-6)


def test_registry_dispatches_folders_and_files(tmp_path):
    paths = write_series(tmp_path / "s", small_volume(), intercept=0)
    assert reader_for(tmp_path / "s").name == "DICOM"
    assert looks_like_dicom(tmp_path / "s") and looks_like_dicom(paths[0])
    renamed = paths[0].with_name("IMAGE0001")  # no suffix: the DICM marker decides
    paths[0].rename(renamed)
    assert reader_for(renamed).name == "DICOM"
    assert load(tmp_path / "s").shape == (5, 7, 6)
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("hello")
    assert not looks_like_dicom(tmp_path / "notes")
    np.save(tmp_path / "v.npy", np.zeros((2, 2, 2)))
    assert reader_for(tmp_path / "v.npy").name == "NumPy"


def test_list_of_files_and_integer_type(tmp_path):
    stored = small_volume()
    paths = write_series(tmp_path, stored, intercept=0)
    volume = read_dicom(list(reversed(paths)))
    assert volume.data.dtype == np.uint16
    np.testing.assert_array_equal(volume.data, stored)


def test_float_slope_gives_float32(tmp_path):
    stored = small_volume()
    write_series(tmp_path, stored, slope=0.5, intercept=-10.5)
    volume = read_dicom(tmp_path)
    assert volume.data.dtype == np.float32
    np.testing.assert_allclose(volume.data, stored * 0.5 - 10.5)


def test_several_series_listed_and_picked(tmp_path):
    a, b = small_volume(seed=1), small_volume(seed=2)
    write_series(tmp_path / "a", a, series_uid="1.2.3.4", series_number=7)
    write_series(tmp_path / "b" / "deep", b, series_uid="1.2.3.5", series_number=8)
    (tmp_path / "README.txt").write_text("not dicom")
    with pytest.raises(LoadError, match="2 series found") as err:
        read_dicom(tmp_path)
    for part in ("1.2.3.4", "1.2.3.5", "#7", "#8", "5 slices", "CT", "--series"):
        assert part in str(err.value)
    np.testing.assert_array_equal(
        read_dicom(tmp_path, series="1.2.3.5").data, b.astype(np.int32) - 1024
    )
    np.testing.assert_array_equal(read_dicom(tmp_path, series="7").data, a.astype(np.int32) - 1024)
    np.testing.assert_array_equal(load(tmp_path, series=8).data, b.astype(np.int32) - 1024)
    with pytest.raises(LoadError, match="no series '9'"):
        read_dicom(tmp_path, series="9")


def test_uneven_spacing_is_resampled_with_a_warning(tmp_path):
    k = np.arange(5)
    stored = np.broadcast_to((100 * k)[:, None, None], (5, 4, 3)).astype(np.uint16)
    positions = np.array([0.0, 1.0, 2.2, 3.0, 4.0])  # complete, but one step is off by 20%
    write_series(tmp_path, stored, positions=positions, intercept=0)
    with pytest.warns(VomkitWarning, match="uneven slice spacing"):
        volume = read_dicom(tmp_path)
    assert volume.data.dtype == np.float32 and volume.shape == (5, 4, 3)
    np.testing.assert_allclose(volume.spacing[2], 1.0)
    # Values are linear in position (100 per unit step except around 2.2): check at z=2.0.
    want = np.interp(np.arange(5.0), positions, 100.0 * k)
    np.testing.assert_allclose(volume.data[:, 0, 0], want, rtol=1e-6)


def test_missing_slice_is_refused_or_interpolated(tmp_path):
    stored = small_volume(shape=(5, 4, 3))
    positions = np.array([0.0, 2.0, 4.0, 8.0, 10.0])  # the slice at 6.0 is missing
    paths = write_series(tmp_path, stored, positions=positions)
    with pytest.raises(LoadError, match="missing slices") as err:
        read_dicom(tmp_path)
    assert paths[2].name in str(err.value) and paths[3].name in str(err.value)
    assert "34.00 and 38.00 mm" in str(err.value)  # origin z = 30
    with pytest.warns(VomkitWarning, match="missing slice"):
        volume = read_dicom(tmp_path, allow_gaps=True)
    assert volume.shape == (6, 4, 3)
    np.testing.assert_allclose(volume.data[3], (stored[2] + stored[3]) / 2.0 - 1024, atol=1e-3)


def test_duplicate_positions_refused_but_repeated_files_skipped(tmp_path):
    stored = small_volume(shape=(4, 4, 3))
    write_series(tmp_path / "dup", stored, positions=[0.0, 1.0, 1.0, 2.0])
    with pytest.raises(LoadError, match="position of another"):
        read_dicom(tmp_path / "dup")
    paths = write_series(tmp_path / "copy", stored)
    (tmp_path / "copy" / "again.dcm").write_bytes(paths[1].read_bytes())
    with pytest.warns(VomkitWarning, match="repeat an instance"):
        assert read_dicom(tmp_path / "copy").shape == (4, 4, 3)


def test_mixed_sizes_and_orientations_refused(tmp_path):
    write_series(tmp_path / "a", small_volume(shape=(3, 4, 3)))
    ds = slice_dataset(small_volume(shape=(1, 5, 3))[0], (10.0, -20.0, 34.5))
    ds.save_as(tmp_path / "a" / "odd.dcm", enforce_file_format=True)
    with pytest.raises(
        LoadError, match=r"mixes image sizes.*3 slice\(s\) are 4x3 but odd.dcm 5x3$"
    ):
        read_dicom(tmp_path / "a")
    write_series(tmp_path / "b", small_volume(shape=(3, 4, 3)))
    r, c = oblique_axes(10)
    ds = slice_dataset(small_volume(shape=(1, 4, 3))[0], (10.0, -20.0, 34.5), r=r, c=c)
    ds.save_as(tmp_path / "b" / "odd.dcm", enforce_file_format=True)
    with pytest.raises(LoadError, match="mixes orientations"):
        read_dicom(tmp_path / "b")


def test_single_slice_refused(tmp_path):
    paths = write_series(tmp_path, small_volume(shape=(1, 4, 3)))
    with pytest.raises(LoadError, match="a single slice is not a volume"):
        read_dicom(tmp_path)
    with pytest.raises(LoadError, match="a single slice"):
        load(paths[0])


def structured_report(path: Path) -> None:
    ds = new_dataset(BasicTextSRStorage, "sr")
    ds.SeriesInstanceUID = generate_uid()
    ds.Modality = "SR"
    ds.save_as(path, enforce_file_format=True)


def test_structured_report_without_pixel_data(tmp_path):
    structured_report(tmp_path / "report.dcm")
    with pytest.raises(LoadError, match="Basic Text SR Storage object without pixel data"):
        read_dicom(tmp_path / "report.dcm")
    with pytest.raises(LoadError, match="no DICOM image found.*Basic Text SR"):
        read_dicom(tmp_path)
    write_series(tmp_path, small_volume())  # an SR beside a series is ignored
    assert read_dicom(tmp_path).shape == (5, 7, 6)


def test_truncated_and_random_files(tmp_path):
    paths = write_series(tmp_path / "s", small_volume())
    data = paths[2].read_bytes()
    paths[2].write_bytes(data[: len(data) - 20])  # inside the pixel data
    with pytest.raises(LoadError, match=paths[2].name):
        read_dicom(tmp_path / "s")
    paths[2].write_bytes(data[:300])  # inside the header
    with pytest.raises(LoadError, match=paths[2].name):
        read_dicom(tmp_path / "s")
    junk = tmp_path / "junk.dcm"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(LoadError, match="junk.dcm"):
        read_dicom(junk)
    with pytest.raises(LoadError, match="junk.dcm"):
        load(junk)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "a.txt").write_text("x")
    with pytest.raises(LoadError, match="no DICOM image"):
        read_dicom(empty)
    paths[2].write_bytes(data)  # restored: a junk .dcm in the folder is skipped
    (tmp_path / "s" / "junk.dcm").write_bytes(junk.read_bytes())
    assert read_dicom(tmp_path / "s").shape == (5, 7, 6)


def test_memory_refused_before_decoding(tmp_path, monkeypatch):
    write_series(tmp_path, small_volume())
    monkeypatch.setattr("vomkit.memory.available_memory", lambda: 100)
    with pytest.raises(LoadError, match="over the memory limit.*--downsample"):
        read_dicom(tmp_path)


def test_missing_decoder_names_the_package(tmp_path, monkeypatch):
    stored = small_volume()
    paths = write_series(tmp_path, stored, intercept=0)
    for p in paths:
        ds = pydicom.dcmread(p)
        ds.compress(RLELossless)
        ds.save_as(p, enforce_file_format=True)
    np.testing.assert_array_equal(read_dicom(tmp_path).data, stored)  # decoded, lossless

    class Unavailable:
        is_available = False

    monkeypatch.setattr("pydicom.pixels.get_decoder", lambda uid: Unavailable())
    with pytest.raises(LoadError, match=r"no decoder for RLE Lossless.*vomkit\[dicom\]"):
        read_dicom(tmp_path)


@pytest.mark.slow  # three pools of spawned workers: 5-9 s on 2 cores
def test_compressed_round_trip_in_worker_processes(tmp_path, monkeypatch):
    stored = small_volume()
    paths = write_series(tmp_path, stored)
    for p in paths:
        ds = pydicom.dcmread(p)
        ds.compress(RLELossless)
        ds.save_as(p, enforce_file_format=True)
    want = stored.astype(np.int32) - 1024
    np.testing.assert_array_equal(read_dicom(tmp_path, workers=2).data, want)
    np.testing.assert_array_equal(read_dicom(tmp_path, workers=1).data, want)
    # Long compressed series go to worker processes by default.
    import vomkit.io.dicom as dicom

    monkeypatch.setattr(dicom, "PARALLEL_MIN_FILES", 3)
    assert dicom._worker_count(None, paths, [type("S", (), {"transfer_syntax": RLELossless})])
    np.testing.assert_array_equal(read_dicom(tmp_path).data, want)
    # A corrupt file decoded in a worker is still a one-line LoadError naming it.
    data = paths[2].read_bytes()
    paths[2].write_bytes(data[: len(data) - 40])
    with pytest.raises(LoadError) as err:
        read_dicom(tmp_path, workers=2)
    assert paths[2].name in str(err.value)


def enhanced_dataset(stored: np.ndarray, r, c, origin, step: float, order) -> FileDataset:
    """An Enhanced CT image whose frames are stored in the shuffled ``order`` of slices."""
    ds = new_dataset(EnhancedCTImageStorage, "mf")
    ds.SeriesInstanceUID = generate_uid()
    ds.Modality = "CT"
    ds.NumberOfFrames = len(stored)
    ds.Rows, ds.Columns = stored.shape[1:]
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    measures, orient, value = Dataset(), Dataset(), Dataset()
    measures.PixelSpacing, measures.SliceThickness = [0.8, 0.7], step
    orient.ImageOrientationPatient = [float(v) for v in (*r, *c)]
    value.RescaleIntercept, value.RescaleSlope, value.RescaleType = -1024, 1, "HU"
    shared = Dataset()
    shared.PixelMeasuresSequence = Sequence([measures])
    shared.PlaneOrientationSequence = Sequence([orient])
    shared.PixelValueTransformationSequence = Sequence([value])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    n = np.cross(r, c)
    frames = []
    for k in order:
        plane, group = Dataset(), Dataset()
        plane.ImagePositionPatient = [float(v) for v in np.asarray(origin) + k * step * n]
        group.PlanePositionSequence = Sequence([plane])
        frames.append(group)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    ds.PixelData = np.ascontiguousarray(stored[list(order)]).astype("<u2").tobytes()
    return ds


def test_enhanced_multiframe_round_trip(tmp_path):
    stored = small_volume()
    r, c = oblique_axes(35)
    order = [3, 0, 4, 1, 2]
    ds = enhanced_dataset(stored, r, c, (1.0, 2.0, 3.0), 2.5, order)
    ds.save_as(tmp_path / "enhanced.dcm", enforce_file_format=True)
    volume = load(tmp_path / "enhanced.dcm")
    np.testing.assert_array_equal(volume.data, stored.astype(np.int32) - 1024)
    want = expected_affine(r, c, (1.0, 2.0, 3.0), (0.7, 0.8, 2.5))
    np.testing.assert_allclose(volume.affine, want, atol=1e-6)


# --- property-based: corrupt headers and truncated files -------------------------------------

_BASE: dict[str, bytes] = {}


def _base_files() -> dict[str, bytes]:
    """A clean 3-slice series, as bytes, made once."""
    if not _BASE:
        with tempfile.TemporaryDirectory() as tmp:
            for p in write_series(Path(tmp), small_volume(shape=(3, 4, 5))):
                _BASE[p.name] = p.read_bytes()
    return _BASE


def _load_outcome(files: dict[str, bytes]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for name, data in files.items():
            (Path(tmp) / name).write_bytes(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", VomkitWarning)  # corrupt positions may be uneven
            try:
                volume = read_dicom(tmp)
            except LoadError:
                return
        assert isinstance(volume, Volume)
        assert volume.data.ndim == 3 and np.isfinite(volume.affine).all()


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_corrupt_header_bytes_load_or_raise_load_error(data):
    files = dict(_base_files())
    name = data.draw(st.sampled_from(sorted(files)))
    blob = bytearray(files[name])
    header_end = len(blob) - 4 * 5 * 2  # the pixel data are the last 40 bytes
    for _ in range(data.draw(st.integers(1, 8))):
        offset = data.draw(st.integers(0, header_end - 1))
        blob[offset] = data.draw(st.integers(0, 255))
    files[name] = bytes(blob)
    _load_outcome(files)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_truncated_files_load_or_raise_load_error(data):
    files = dict(_base_files())
    name = data.draw(st.sampled_from(sorted(files)))
    files[name] = files[name][: data.draw(st.integers(0, len(files[name]) - 1))]
    _load_outcome(files)


@pytest.mark.parametrize(
    ("keyword", "value"),
    [
        ("Rows", 0),
        ("Rows", 9),
        ("BitsAllocated", 12),
        ("PixelSpacing", [0, 0]),
        ("ImageOrientationPatient", [0, 0, 0, 0, 0, 0]),
        ("ImagePositionPatient", [1, 2]),
        ("RescaleSlope", 0),
        ("SamplesPerPixel", 3),
        ("NumberOfFrames", 2),
    ],
)
def test_bad_header_values(tmp_path, keyword, value):
    paths = write_series(tmp_path, small_volume(shape=(3, 4, 5)))
    ds = pydicom.dcmread(paths[1])
    setattr(ds, keyword, value)
    ds.save_as(paths[1], enforce_file_format=True)
    with pytest.raises(LoadError, match=paths[1].name):
        read_dicom(tmp_path)


# --- real data ---------------------------------------------------------------------------------


def test_real_mr_head_series(shared_data):
    volume = load(shared_data / "mr-head-dicom")
    assert volume.shape == (120, 512, 512) and volume.data.dtype == np.uint16
    np.testing.assert_allclose(volume.spacing, (0.41015625, 0.41015625, 1.5), atol=1e-4)
    # Axial, columns run to the patient's left (-x in RAS), rows to posterior, k to superior.
    np.testing.assert_allclose(
        volume.affine[:3, :3], np.diag([-0.41015625, -0.41015625, 1.5]), atol=1e-6
    )
    np.testing.assert_allclose(volume.affine[:3, 3], (106.3268, 123.0744, -92.0007), atol=1e-3)


def test_real_ct_abdomen_jpeg2000_pairs_with_labels(shared_data):
    nib = pytest.importorskip("nibabel")
    folder = shared_data / "ct-abdomen-dicom"
    volume = load(folder / "series")
    assert volume.shape == (20, 512, 512) and volume.data.dtype == np.int16
    assert volume.data.min() == -1024
    assert np.mean((volume.data >= -1024) & (volume.data <= 2000)) > 0.999
    np.testing.assert_allclose(volume.spacing, (0.9765625, 0.9765625, 2.0), atol=1e-5)
    # labels.nii.gz (dcm2niix-style) stores rows flipped: same grid, j -> 511 - j.
    flip_rows = np.eye(4)
    flip_rows[1, 1], flip_rows[1, 3] = -1, 511
    labels_affine = nib.load(folder / "labels.nii.gz").affine
    np.testing.assert_allclose(volume.affine @ flip_rows, labels_affine, atol=1e-3)
    paired = load_labels(folder / "labels.nii.gz", volume)
    assert paired.labels.shape == volume.shape and len(paired.label_ids()) == 31


def test_cli_prints_warnings_as_one_line_and_allow_gaps_reaches_the_reader(tmp_path, capsys):
    from vomkit.cli import main

    stored = small_volume(shape=(5, 4, 3))
    write_series(tmp_path / "s", stored, positions=np.array([0.0, 2.0, 4.0, 8.0, 10.0]))
    assert main(["info", str(tmp_path / "s")]) != 0  # refused: a slice is missing
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "missing slices" in err[0]
    assert main(["info", str(tmp_path / "s"), "--allow-gaps"]) == 0
    out = capsys.readouterr()
    warned = [line for line in out.err.splitlines() if "warning" in line]
    assert len(warned) == 1 and "missing slice" in warned[0]
    assert "Traceback" not in out.err


# --- images without plane positions, mixed sizes, downsampling, the memory limit --------------


def enhanced_mr_without_geometry(stored: np.ndarray, *, shared: Dataset | None = None, **top):
    """An Enhanced MR image without plane positions: frames, pixels and ``top`` elements."""
    ds = new_dataset(EnhancedMRImageStorage, "mr")
    ds.SeriesInstanceUID = generate_uid()
    ds.Modality = "MR"
    ds.NumberOfFrames = len(stored)
    ds.Rows, ds.Columns = stored.shape[1:]
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    for keyword, value in top.items():
        setattr(ds, keyword, value)
    if shared is not None:
        ds.SharedFunctionalGroupsSequence = Sequence([shared])
    ds.PixelData = np.ascontiguousarray(stored).astype("<u2").tobytes()
    return ds


def one_warning(record) -> str:
    messages = [str(w.message) for w in record if issubclass(w.category, VomkitWarning)]
    assert len(messages) == 1, messages
    assert "\n" not in messages[0]
    return messages[0]


@pytest.mark.parametrize(
    ("top", "shared_measures", "spacing", "said"),
    [
        (
            {"PixelSpacing": [0.8, 0.7], "SpacingBetweenSlices": 3.0, "SliceThickness": 2.0},
            None,
            (0.7, 0.8, 3.0),
            "3 mm slice step from SpacingBetweenSlices, 0.7 x 0.8 mm pixels from PixelSpacing",
        ),
        ({"SliceThickness": 2.0}, None, (1.0, 1.0, 2.0), "from SliceThickness, 1 x 1 mm pixels"),
        ({}, {"PixelSpacing": [0.5, 0.4], "SliceThickness": 4.0}, (0.4, 0.5, 4.0), "0.4 x 0.5"),
        ({}, None, (1.0, 1.0, 1.0), "1 mm slice step 1 mm, no SliceThickness"),
    ],
)
def test_multiframe_without_plane_positions_loads_on_assumed_geometry(
    tmp_path, top, shared_measures, spacing, said
):
    stored = small_volume()
    shared = None
    if shared_measures is not None:
        measures, shared = Dataset(), Dataset()
        for keyword, value in shared_measures.items():
            setattr(measures, keyword, value)
        shared.PixelMeasuresSequence = Sequence([measures])
    path = tmp_path / "mr.dcm"
    enhanced_mr_without_geometry(stored, shared=shared, **top).save_as(
        path, enforce_file_format=True
    )
    with pytest.warns(VomkitWarning) as record:
        volume = load(path)
    message = one_warning(record)
    assert message.startswith(f"{path}: a multi-frame image (5 frames) without per-frame")
    assert said in message and "identity orientation" in message
    assert_frames = np.testing.assert_array_equal
    assert_frames(volume.data, stored)  # frames in file order
    want = LPS_TO_RAS @ np.diag([*spacing, 1.0])
    np.testing.assert_allclose(volume.affine, want + 0.0, atol=1e-9)
    assert said in volume.geometry_assumed


def test_pydicom_emri_small_loads_with_a_warning():
    from pydicom.data import get_testdata_file

    path = get_testdata_file("emri_small.dcm", download=False)
    if path is None:
        pytest.skip("pydicom's emri_small.dcm is not installed (it is downloaded on demand)")
    with pytest.warns(VomkitWarning, match="geometry assumed"):
        volume = load(path)
    assert volume.geometry_assumed and volume.shape[0] == 10


def test_info_reports_the_assumed_geometry(tmp_path, capsys):
    from vomkit.cli import main

    path = tmp_path / "mr.dcm"
    enhanced_mr_without_geometry(small_volume(), SliceThickness=2.5).save_as(
        path, enforce_file_format=True
    )
    assert main(["info", str(path), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "2.5 mm slice step from SliceThickness" in info["geometry_assumed"]
    assert main(["info", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(
        line.startswith("geometry     assumed (frames in file order, 2.5 mm") for line in lines
    )
    # A positioned series says nothing about geometry.
    write_series(tmp_path / "s", small_volume())
    assert main(["info", str(tmp_path / "s"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["geometry_assumed"] is None


def drop_positions(paths: list[Path], **changes) -> None:
    for p in paths:
        ds = pydicom.dcmread(p)
        del ds.ImagePositionPatient
        for keyword, value in changes.items():
            setattr(ds, keyword, value)
        ds.save_as(p, enforce_file_format=True)


def test_slices_without_positions_are_ordered_by_instance_number(tmp_path):
    stored = small_volume()
    paths = write_series(tmp_path, stored, seed=3)
    drop_positions(paths, SliceThickness=2.5)
    numbers = [pydicom.dcmread(p).InstanceNumber for p in paths]  # slice k's number
    assert numbers != sorted(numbers)  # shuffled, so positions and numbers disagree
    with pytest.warns(VomkitWarning) as record:
        volume = read_dicom(tmp_path)
    message = one_warning(record)
    assert "5 of 5 slices have no ImagePositionPatient" in message
    assert "InstanceNumber order, 2.5 mm slice step from SliceThickness" in message
    np.testing.assert_array_equal(volume.data, stored[np.argsort(numbers)].astype(np.int32) - 1024)
    assert_allclose = np.testing.assert_allclose
    assert_allclose(volume.spacing, (0.7, 0.8, 2.5))
    assert "from ImageOrientationPatient orientation" in volume.geometry_assumed


def test_slices_without_positions_or_with_repeated_numbers_are_refused(tmp_path):
    paths = write_series(tmp_path / "a", small_volume(shape=(3, 4, 3)))
    drop_positions(paths)
    ds = pydicom.dcmread(paths[1])
    del ds.InstanceNumber
    ds.save_as(paths[1], enforce_file_format=True)
    with pytest.raises(LoadError, match=f"{paths[1].name} has neither ImagePositionPatient"):
        read_dicom(tmp_path / "a")
    paths = write_series(tmp_path / "b", small_volume(shape=(3, 4, 3)))
    drop_positions(paths, InstanceNumber=7)
    with pytest.raises(LoadError, match="share InstanceNumber 7"):
        read_dicom(tmp_path / "b")


def test_mixed_sizes_name_a_few_odd_slices_and_their_sizes(tmp_path):
    folder = tmp_path / "s"
    write_series(folder, small_volume(shape=(6, 4, 3)))
    for k, rows in enumerate((5, 6, 5, 5, 2)):
        ds = slice_dataset(small_volume(shape=(1, rows, 3))[0], (10.0, -20.0, 40.0 + k))
        ds.save_as(folder / f"odd{k}.dcm", enforce_file_format=True)
    with pytest.raises(LoadError) as info:
        read_dicom(folder)
    message = str(info.value)
    assert "6 slice(s) are 4x3 but odd0.dcm 5x3, odd1.dcm 6x3, odd2.dcm 5x3 and 2 more" in message
    assert "odd4.dcm" not in message and "\n" not in message


def test_downsample_skips_slices_before_decoding(tmp_path):
    stored = small_volume(shape=(5, 7, 6))
    paths = write_series(tmp_path, stored, intercept=0)
    full = read_dicom(tmp_path)
    # Slice 1 (by position) is never decoded with downsample=2: its broken pixels go unseen.
    ds = pydicom.dcmread(paths[1])
    ds.PixelData = ds.PixelData[:10]
    ds.save_as(paths[1], enforce_file_format=True)
    with pytest.raises(LoadError, match=paths[1].name):
        read_dicom(tmp_path)
    half = load(tmp_path, downsample=2)
    np.testing.assert_array_equal(half.data, full.data[::2, ::2, ::2])
    assert half.shape == (3, 4, 3)
    np.testing.assert_allclose(half.affine[:3, :3], full.affine[:3, :3] * 2)
    np.testing.assert_allclose(half.affine[:3, 3], full.affine[:3, 3])


def test_downsample_of_a_resampled_series_and_of_a_multiframe(tmp_path):
    stored = small_volume(shape=(5, 7, 6))
    write_series(tmp_path / "u", stored, positions=np.array([0.0, 1.0, 2.1, 3.0, 4.0]))
    with pytest.warns(VomkitWarning, match="uneven"):
        full = read_dicom(tmp_path / "u")
    with pytest.warns(VomkitWarning, match="uneven"):
        half = read_dicom(tmp_path / "u", downsample=2)
    np.testing.assert_allclose(half.data, full.data[::2, ::2, ::2])
    np.testing.assert_allclose(half.affine[:3, :3], full.affine[:3, :3] * 2)
    r, c = oblique_axes(35)
    enhanced_dataset(stored, r, c, (1.0, 2.0, 3.0), 2.5, [3, 0, 4, 1, 2]).save_as(
        tmp_path / "e.dcm", enforce_file_format=True
    )
    full, third = load(tmp_path / "e.dcm"), load(tmp_path / "e.dcm", downsample=3)
    np.testing.assert_array_equal(third.data, full.data[::3, ::3, ::3])
    np.testing.assert_allclose(third.affine[:3, :3], full.affine[:3, :3] * 3)


def test_memory_limit_keyword_and_environment_variable(tmp_path, monkeypatch):
    write_series(tmp_path, small_volume(shape=(8, 16, 16)))  # 2048 voxels, int16 + 1 byte
    with pytest.raises(LoadError) as info:
        load(tmp_path, memory_limit="2KB")
    message = str(info.value)
    assert "over the memory limit of 0 MiB (memory_limit)" in message
    assert "--downsample 2 (downsample=2" in message and "crop it" in message
    assert load(tmp_path, memory_limit="2KB", downsample=2).shape == (4, 8, 8)
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", "4kb")
    with pytest.raises(LoadError, match=r"\(VOMKIT_MEMORY_LIMIT\)"):
        load(tmp_path)
    assert load(tmp_path, memory_limit="1MB").shape == (8, 16, 16)  # the keyword wins


def test_real_mr_head_series_downsampled(shared_data):
    folder = shared_data / "mr-head-dicom"
    full = read_dicom(folder)
    quarter = load(folder, downsample=4)
    assert quarter.shape == (30, 128, 128)
    np.testing.assert_array_equal(quarter.data, full.data[::4, ::4, ::4])
    np.testing.assert_allclose(quarter.spacing, np.array(full.spacing) * 4)
    np.testing.assert_allclose(quarter.affine @ [1, 1, 1, 1], full.affine @ [4, 4, 4, 1])
