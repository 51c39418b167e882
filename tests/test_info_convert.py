"""``vomkit info`` and ``vomkit convert``: what a scan holds, and writing it with its geometry."""

from __future__ import annotations

import json
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from vomkit.cli import main
from vomkit.io import load
from vomkit.io.summary import orientation_codes

# LPS-like axes in RAS terms (x and y flipped), anisotropic, with an origin.
AFFINE = np.array(
    [[-0.5, 0.0, 0.0, 12.0], [0.0, -0.75, 0.0, 30.0], [0.0, 0.0, 2.0, -40.0], [0, 0, 0, 1.0]]
)
XYZ = np.arange(5 * 6 * 7, dtype=np.int16).reshape(5, 6, 7) - 100


@pytest.fixture
def scan(tmp_path) -> Path:
    path = tmp_path / "scan.nii.gz"
    nib.save(nib.Nifti1Image(XYZ, AFFINE), path)
    return path


@pytest.fixture
def mask(tmp_path) -> Path:
    path = tmp_path / "aorta.nii.gz"
    nib.save(nib.Nifti1Image((XYZ > 0).astype(np.uint8), AFFINE), path)
    return path


def test_info_text(scan, mask, capsys):
    assert main(["info", str(scan), "--labels", str(mask)]) == 0
    out = capsys.readouterr().out
    assert "format       NIfTI" in out
    assert "dimensions   5 x 6 x 7 (x, y, z)" in out
    assert "spacing      0.5 x 0.75 x 2 mm" in out
    assert "orientation  LPS" in out
    assert "value range  -100 .. 109" in out
    assert "aorta" in out and f"{int((XYZ > 0).sum()):,} voxels" in out


def test_info_json(scan, mask, capsys):
    assert main(["info", str(scan), "--labels", str(mask), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dimensions"] == [5, 6, 7]
    assert info["spacing"] == [0.5, 0.75, 2.0]
    assert info["orientation"] == "LPS"
    assert info["dtype"] == "int16"
    assert info["value_range"] == [-100, 109]
    assert info["labels"]["structures"] == [
        {"id": 1, "name": "aorta", "color": None, "voxels": int((XYZ > 0).sum())}
    ]


def test_info_on_a_bad_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.nii"
    bad.write_bytes(b"\x00" * 10)
    assert main(["info", str(bad)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err


@pytest.mark.parametrize("first,second", [(".nii.gz", ".nrrd"), (".nrrd", ".nii")])
def test_convert_round_trip_keeps_data_and_affine(tmp_path, scan, first, second):
    a, b = tmp_path / f"a{first}", tmp_path / f"b{second}"
    assert main(["convert", str(scan), str(a), "-q"]) == 0
    assert main(["convert", str(a), str(b), "-q"]) == 0
    for path in (a, b):
        volume = load(path)
        assert_array_equal(volume.data, XYZ.T)
        assert volume.data.dtype == np.int16
        assert_allclose(volume.affine, AFFINE, atol=1e-6)


def test_convert_writes_nrrd_in_lps(tmp_path, scan):
    out = tmp_path / "out.nrrd"
    assert main(["convert", str(scan), str(out), "-q"]) == 0
    header = nrrd.read_header(str(out))
    assert header["space"] == "left-posterior-superior"
    assert_allclose(header["space directions"], np.diag([0.5, 0.75, 2.0]))  # LPS: positive
    assert_allclose(header["space origin"], [-12.0, -30.0, -40.0])


def test_convert_labels_to_seg_nrrd_keeps_names(tmp_path, scan, mask):
    out, seg = tmp_path / "out.nii", tmp_path / "labels.seg.nrrd"
    args = ["convert", str(scan), str(out), "--labels", str(mask), "--write-labels", str(seg)]
    assert main([*args, "-q"]) == 0
    labels = load(seg)
    assert [s.name for s in labels.structures] == ["aorta"]
    assert_array_equal(labels.labels, (XYZ > 0).T)
    assert_allclose(labels.affine, AFFINE, atol=1e-6)


def test_convert_never_writes_its_input(tmp_path, scan, capsys):
    before = scan.read_bytes()
    assert main(["convert", str(scan), str(scan)]) != 0
    assert "is an input file" in capsys.readouterr().err
    assert scan.read_bytes() == before


def test_convert_bad_input_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: short\nsizes: 9 9 9\n")
    out = tmp_path / "out.nii.gz"
    assert main(["convert", str(bad), str(out)]) == 1
    assert capsys.readouterr().err.count("\n") == 1
    assert list(tmp_path.iterdir()) == [bad]


def test_convert_refuses_other_output_types(tmp_path, scan, capsys):
    assert main(["convert", str(scan), str(tmp_path / "out.png")]) == 1
    assert "must end in .nii, .nii.gz, .nrrd or .ome.zarr" in capsys.readouterr().err


# Every dataset in ../shared/data: (path, (x, y, z) dimensions, spacing) from its README. The
# DICOM series are slow to decode: test_dicom.py reads them in the fast tier.
SLOW = pytest.mark.slow


def dataset(name, dims, spacing, *marks):
    return pytest.param(name, dims, spacing, id=name, marks=marks)


DATASETS = [
    dataset("ct-head/CThead.nhdr", (256, 256, 113), (1, 1, 2)),
    dataset("ct-head-quarter/headsq.nhdr", (64, 64, 93), (3.2, 3.2, 1.5)),
    dataset("ct-foot/foot.nhdr", (256, 256, 256), (1, 1, 1)),
    dataset("ct-aneurism/aneurism.nhdr", (256, 256, 256), (1, 1, 1)),
    dataset("cta-aorta/ct.nii.gz", (120, 126, 164), (1.5, 1.5, 1.5)),
    dataset("ct-abdomen-dicom/series", (512, 512, 20), (0.977, 0.977, 2.0), SLOW),
    dataset("ct-abdomen-dicom/labels.nii.gz", (512, 512, 20), (0.977, 0.977, 2.0)),
    dataset("ct-abdomen-small/ct.nii.gz", (122, 101, 30), (3, 3, 3)),
    dataset("mr-head/mr.nii.gz", (160, 232, 160), (1, 0.898, 0.898)),
    dataset("mr-head-dicom", (512, 512, 120), (0.41, 0.41, 1.5), SLOW),
    dataset("cta-head-avm/avm.nii.gz", (337, 319, 154), (0.547, 0.547, 1.0)),
    dataset("ct-engine/engine.nii.gz", (256, 256, 128), (1, 1, 1)),
    dataset("ct-bonsai/bonsai.nii.gz", (256, 256, 256), (1, 1, 1)),
    dataset("ct-tooth/tooth.nhdr", (103, 94, 161), (1, 1, 1)),
]


@pytest.mark.parametrize("name,dims,spacing", DATASETS)
def test_convert_every_shared_dataset(shared_data, tmp_path, name, dims, spacing):
    path = shared_data / name
    if not path.exists():
        pytest.skip(f"{path} is absent")
    volume = load(path)
    assert volume.shape[::-1] == dims
    assert volume.spacing == pytest.approx(spacing, abs=0.01)
    out = tmp_path / "out.nii"
    assert main(["convert", str(path), str(out), "-q"]) == 0
    back = nib.load(out)
    assert back.shape == dims
    assert nib.aff2axcodes(back.affine) == tuple(orientation_codes(volume.affine))
    assert_allclose(back.affine, volume.affine, atol=1e-4)
    assert np.array_equal(np.asanyarray(back.dataobj).T, volume.data)
