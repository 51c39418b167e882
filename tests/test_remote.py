"""Scans named by URL: fetched through fsspec once per remote version, errors naming the URL."""

from __future__ import annotations

import json
import sys
import uuid
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vomkit
from vomkit.batch.manifest import file_stamp, glob_cases
from vomkit.cli import main
from vomkit.errors import LoadError
from vomkit.io import remote

fsspec = pytest.importorskip("fsspec")
FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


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


# --- headers served by URL name only the files beside them ----------------------------------


@pytest.fixture
def served(tmp_path, monkeypatch):
    """(folder, base URL): ``folder`` served over HTTP on 127.0.0.1 (a free port) until the
    test ends, and a local "secret" beside it that no served header may read."""
    import functools
    import threading
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    pytest.importorskip("aiohttp")  # fsspec's HTTP file system
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path / "cache"))
    folder = tmp_path / "www"
    folder.mkdir()

    class Quiet(SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    handler = functools.partial(Quiet, directory=str(folder))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05})
    thread.start()
    try:
        yield folder, f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


SHAPE = (4, 3, 2)  # x, y, z of every served header; int16 little endian
BESIDE = np.arange(24, dtype="<i2")  # the data file beside a header
SECRET = np.full(24, 0x5EC, dtype="<i2")  # a local file a header may try to name


def _secret(tmp_path: Path) -> Path:
    path = tmp_path / "secret.raw"
    path.write_bytes(SECRET.tobytes())
    return path


def _nrrd_header(lines: str) -> bytes:
    head = "NRRD0004\ntype: short\ndimension: 3\nsizes: 4 3 2\nendian: little\nencoding: raw\n"
    return (head + lines + "\n").encode()


def test_the_recipe_a_second_data_file_field_cannot_read_a_local_file(served, tmp_path, capsys):
    folder, base = served
    secret = _secret(tmp_path)
    (folder / "beside.raw").write_bytes(BESIDE.tobytes())
    (folder / "tail.nhdr").write_bytes(
        _nrrd_header(f"data file: beside.raw\ndatafile: {secret}\nbyte skip: -1\n")
    )
    out = tmp_path / "out.nrrd"
    assert main(["convert", f"{base}/tail.nhdr", str(out)]) == 1
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"vomkit convert: error: {base}/tail.nhdr:"), line
    assert "twice" in line or "not beside" in line
    assert not out.exists()


# Headers naming the secret (``{secret}``: its absolute path) in every way a reader honours.
HOSTILE = {
    "nrrd data file": ("a.nhdr", "data file: {secret}\n"),
    "nrrd datafile": ("a.nhdr", "datafile: {secret}\n"),
    "nrrd datafile:=": ("a.nhdr", "datafile:= {secret}\n"),
    "nrrd relative": ("a.nhdr", "data file: ../secret.raw\n"),
    "nrrd attached with a data file": ("a.nrrd", "data file: {secret}\n"),
    "nrrd LIST": ("a.nhdr", "data file: LIST\n{secret}\n"),
    "nrrd format": ("a.nhdr", "data file: {secret_format} 1 1 1\n"),
    "nrrd both spellings": ("a.nhdr", "data file: beside.raw\ndatafile: {secret}\n"),
    "mhd": ("a.mhd", "ElementDataFile = {secret}\n"),
    "mha": ("a.mha", "ElementDataFile = {secret}\n"),
    "mhd relative": ("a.mhd", "ElementDataFile = ../secret.raw\n"),
    "mhd second line": ("a.mhd", "ElementDataFile = beside.raw\nElementDataFile = {secret}\n"),
    "mhd LIST": ("a.mhd", "ElementDataFile = LIST\n{secret}\n{secret}\n"),
    "mhd format": ("a.mhd", "ElementDataFile = {secret_format} 1 2 1\n"),
}


def _hostile(folder: Path, name: str, lines: str, secret: Path) -> str:
    fmt = str(secret.parent / "secret%d.raw")
    lines = lines.format(secret=secret, secret_format=fmt)
    for i in (1, 2):  # what a name format would expand to
        (secret.parent / f"secret{i}.raw").write_bytes(SECRET[:12].tobytes())
    (folder / "beside.raw").write_bytes(BESIDE.tobytes())
    if name.endswith((".mhd", ".mha")):
        head = "ObjectType = Image\nNDims = 3\nDimSize = 4 3 2\nElementType = MET_SHORT\n"
        (folder / name).write_bytes((head + lines).encode())
    else:
        (folder / name).write_bytes(_nrrd_header(lines))
    return name


@pytest.mark.parametrize("hostile", sorted(HOSTILE))
def test_a_served_header_naming_a_local_file_is_refused(served, tmp_path, hostile):
    folder, base = served
    name = _hostile(folder, *HOSTILE[hostile], _secret(tmp_path))
    with pytest.raises(LoadError) as err:
        vomkit.load(f"{base}/{name}")
    message = str(err.value)
    assert message.startswith(f"{base}/{name}:") and "\n" not in message
    assert str(tmp_path / "cache") not in message


def test_a_served_header_with_its_data_beside_it_loads(served):
    folder, base = served
    (folder / "beside.raw").write_bytes(BESIDE.tobytes())
    (folder / "ok.nhdr").write_bytes(_nrrd_header("datafile: beside.raw\n"))
    (folder / "ok.mhd").write_bytes(
        b"NDims = 3\nDimSize = 4 3 2\nElementType = MET_SHORT\nElementDataFile = beside.raw\n"
    )
    for name in ("ok.nhdr", "ok.mhd"):
        volume = vomkit.load(f"{base}/{name}")
        np.testing.assert_array_equal(volume.data.ravel(), BESIDE)


def test_a_header_in_a_served_folder_is_held_to_its_folder_too(memfs, tmp_path):
    """A folder URL is fetched whole, unparsed: the reader checks each data file it opens."""
    fs, data = memfs
    secret = _secret(tmp_path)
    fs.pipe("/vk/masks/evil.nhdr", _nrrd_header(f"data file: {secret}\n"))
    with pytest.raises(LoadError, match="not beside the header"):
        vomkit.load("memory://vk/scan.nii.gz", labels="memory://vk/masks")


def test_info_reads_a_url_as_render_does(served, capsys):
    folder, base = served
    (folder / "s.nii.gz").write_bytes(nifti_bytes(folder, np.ones((6, 5, 4), np.int16), "x.nii.gz"))
    assert main(["info", f"{base}/s.nii.gz", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["source"] == f"{base}/s.nii.gz" and info["format"] == "NIfTI"
    assert info["dimensions"] == [6, 5, 4]


_FIELD_NAMES = ["data file", "datafile", "Data File", "data  file", "datafile:"]
_VALUES = ["beside.raw", "{secret}", "../secret.raw", "LIST", "./beside.raw", "sub/beside.raw",
           "{secret_format} 1 1 1", "beside%d.raw 1 1 1", ""]  # fmt: skip


@FUZZ
@given(
    fields=st.lists(
        st.tuples(st.sampled_from(_FIELD_NAMES), st.sampled_from([":", ":="]),
                  st.sampled_from(_VALUES)),
        min_size=1, max_size=3,
    ),
    listed=st.lists(st.sampled_from(["beside.raw", "{secret}", "../secret.raw"]), max_size=2),
    skip=st.sampled_from(["", "byte skip: -1\n", "byteskip: 0\n", "line skip: 0\n"]),
)  # fmt: skip
def test_remote_headers_with_any_data_file_spelling_never_read_the_secret(
    memfs, tmp_path_factory, fields, listed, skip
):
    fs, _ = memfs
    secret = _secret(tmp_path_factory.mktemp("local"))
    fmt = str(secret.parent / "secret%d.raw")
    (secret.parent / "secret1.raw").write_bytes(SECRET.tobytes())
    lines = "".join(f"{k}{sep} {v}\n" for k, sep, v in fields) + "".join(f"{n}\n" for n in listed)
    lines = skip + lines.format(secret=secret, secret_format=fmt)
    folder = f"/vk/{uuid.uuid4().hex}"  # a new URL each time: no copy fetched before
    fs.pipe(f"{folder}/beside.raw", BESIDE.tobytes())
    fs.pipe(f"{folder}/beside1.raw", BESIDE.tobytes())
    fs.pipe(f"{folder}/a.nhdr", _nrrd_header(lines))
    url = f"memory:/{folder}/a.nhdr"
    try:
        volume = vomkit.load(url)
    except LoadError as e:
        assert "\n" not in str(e) and str(e).startswith(f"{url}:")
        return
    # beside.raw's bytes, or the header's own (attached, byte skip -1): never the secret's
    assert not np.isin(volume.data.ravel(), SECRET).any()


@pytest.mark.parametrize("hostile", sorted(HOSTILE))
def test_vomkit_open_holds_a_served_header_to_the_same_rule(served, tmp_path, hostile):
    """``vomkit.open`` reads by windows: its sources take the same parsers and rule."""
    folder, base = served
    name = _hostile(folder, *HOSTILE[hostile], _secret(tmp_path))
    with pytest.raises(LoadError) as err:
        vomkit.open(f"{base}/{name}")
    assert str(err.value).startswith(f"{base}/{name}:") and "\n" not in str(err.value)
