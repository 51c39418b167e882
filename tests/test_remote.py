"""Scans named by URL: fetched through fsspec once per remote version, errors naming the URL."""

from __future__ import annotations

import sys
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest

import vomkit
from vomkit.batch.manifest import file_stamp, glob_cases
from vomkit.errors import LoadError
from vomkit.io import remote

fsspec = pytest.importorskip("fsspec")


def nifti_bytes(tmp_path: Path, data: np.ndarray, name: str) -> bytes:
    path = tmp_path / name
    nib.save(nib.Nifti1Image(data, np.diag([2.0, 2.0, 2.0, 1.0])), path)
    return path.read_bytes()


@pytest.fixture
def memfs(tmp_path, monkeypatch):
    """An in-memory file system with a scan, a detached NRRD and a folder of masks."""
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path / "cache"))
    fs = fsspec.filesystem("memory")
    data = np.zeros((12, 10, 8), np.int16)
    data[3:9, 2:8, 2:6] = 900
    mask = (data > 0).astype(np.uint8)
    fs.pipe("/vk/scan.nii.gz", nifti_bytes(tmp_path, data, "scan.nii.gz"))
    fs.pipe("/vk/masks/organ.nii.gz", nifti_bytes(tmp_path, mask, "organ.nii.gz"))
    raw = np.ascontiguousarray(data.transpose(2, 1, 0)).astype("<i2")
    header = (
        "NRRD0004\ntype: short\ndimension: 3\nsizes: 12 10 8\nspacings: 2 2 2\n"
        "endian: little\nencoding: raw\ndata file: scan.raw\n\n"
    )
    fs.pipe("/vk/scan.nhdr", header.encode())
    fs.pipe("/vk/scan.raw", raw.tobytes())
    yield fs, data
    fs.rm("/vk", recursive=True)


def test_a_url_reads_as_the_file_and_is_fetched_once(memfs, tmp_path):
    fs, data = memfs
    volume = vomkit.load("memory://vk/scan.nii.gz")
    assert volume.source == "memory://vk/scan.nii.gz"
    np.testing.assert_array_equal(volume.data, data.transpose(2, 1, 0))
    copies = list((tmp_path / "cache" / "remote").iterdir())
    assert len(copies) == 1
    vomkit.load("memory://vk/scan.nii.gz")  # the same version: the same copy
    assert list((tmp_path / "cache" / "remote").iterdir()) == copies
    fs.pipe("/vk/scan.nii.gz", nifti_bytes(tmp_path, data[::2], "half.nii.gz"))
    assert vomkit.load("memory://vk/scan.nii.gz").data.shape[2] == data.shape[0] // 2
    assert len(list((tmp_path / "cache" / "remote").iterdir())) == 2


def test_a_detached_header_brings_its_data_file(memfs):
    _, data = memfs
    volume = vomkit.load("memory://vk/scan.nhdr")
    np.testing.assert_array_equal(volume.data, data.transpose(2, 1, 0))


def test_labels_by_url_a_folder_of_masks(memfs):
    volume = vomkit.load("memory://vk/scan.nii.gz", labels="memory://vk/masks")
    assert [s.name for s in volume.structures] == ["organ"]
    assert volume.labels.sum() == (volume.data > 0).sum()


def test_file_urls_read_in_place(tmp_path, monkeypatch):
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path / "cache"))
    (tmp_path / "s.nii.gz").write_bytes(
        nifti_bytes(tmp_path, np.ones((4, 4, 4), np.uint8), "x.nii.gz")
    )
    url = (tmp_path / "s.nii.gz").as_uri()
    assert remote.fetch(url) == tmp_path / "s.nii.gz"
    assert vomkit.load(url).source == url
    assert not (tmp_path / "cache" / "remote").exists()


def test_without_the_cache_a_url_still_reads(memfs, monkeypatch):
    monkeypatch.setenv("VOMKIT_CACHE_DIR", "none")
    assert vomkit.load("memory://vk/scan.nii.gz").data.shape == (8, 10, 12)


@pytest.mark.parametrize(
    ("url", "words"),
    [
        ("memory://vk/none.nii.gz", "no such file"),
        ("nosuchprotocol://bucket/x.nii.gz", "Protocol not known"),
    ],
)
def test_bad_urls_are_one_line_naming_the_url(memfs, url, words):
    with pytest.raises(LoadError) as err:
        vomkit.load(url)
    assert str(err.value).startswith(url + ":") and words in str(err.value)
    assert "\n" not in str(err.value)


def test_a_corrupt_remote_file_names_the_url_not_the_cache(memfs, tmp_path):
    fs, _ = memfs
    fs.pipe("/vk/bad.nii.gz", b"not a scan")
    with pytest.raises(LoadError) as err:
        vomkit.load("memory://vk/bad.nii.gz")
    assert str(err.value).startswith("memory://vk/bad.nii.gz:")
    assert str(tmp_path / "cache") not in str(err.value)


def test_a_missing_driver_or_fsspec_says_what_to_install(monkeypatch):
    if "s3fs" not in sys.modules:
        try:
            import s3fs  # noqa: F401
        except ImportError:
            with pytest.raises(LoadError, match="s3fs"):
                vomkit.load("s3://bucket/scan.nii.gz")
    monkeypatch.setitem(sys.modules, "fsspec", None)
    with pytest.raises(LoadError, match=r"vomkit\[remote\]"):
        vomkit.load("memory://vk/scan.nii.gz")


def test_a_header_naming_a_file_elsewhere_is_refused(memfs):
    fs, _ = memfs
    fs.pipe("/vk/evil.nhdr", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 1 1 1\n"
            b"encoding: raw\ndata file: ../../etc/passwd\n\n")  # fmt: skip
    with pytest.raises(LoadError, match="not beside the header"):
        vomkit.load("memory://vk/evil.nhdr")


def test_batches_glob_and_stamp_urls(memfs, tmp_path):
    fs, data = memfs
    fs.pipe("/vk/two.nii.gz", fs.cat("/vk/scan.nii.gz"))
    cases = glob_cases("memory://vk/*.nii.gz")
    assert [c.name for c in cases] == ["scan", "two"]
    assert all(c.scan.startswith("memory://") for c in cases)
    np.testing.assert_array_equal(vomkit.load(cases[1].scan).data, data.transpose(2, 1, 0))
    before = file_stamp("memory://vk/two.nii.gz")
    fs.pipe("/vk/two.nii.gz", nifti_bytes(tmp_path, data[::2], "half.nii.gz"))
    assert file_stamp("memory://vk/two.nii.gz") != before  # --resume renders it again
    assert file_stamp("memory://vk/gone.nii.gz") == "missing"
    folder = file_stamp("memory://vk/masks")
    fs.pipe("/vk/masks/more.nii.gz", b"x")
    assert file_stamp("memory://vk/masks") != folder
