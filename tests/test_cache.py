"""The disk cache of the built-in phantom: read back when valid, rebuilt otherwise, never
in the way (off, unwritable, damaged)."""

import numpy as np
import pytest

import vomkit
from vomkit import cache, phantom
from vomkit.errors import ParameterError


@pytest.fixture
def cache_at(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(folder))
    return folder


def _same(a: vomkit.Volume, b: vomkit.Volume) -> bool:
    return (
        np.array_equal(a.data, b.data)
        and a.data.dtype == b.data.dtype
        and np.array_equal(a.labels, b.labels)
        and np.array_equal(a.affine, b.affine)
        and a.structures == b.structures
        and a.source == b.source
    )


def _no_build(*args, **kwargs):
    raise AssertionError("the phantom was built again")


def test_the_phantom_is_built_once_then_read_back(cache_at, monkeypatch):
    built = phantom.make_phantom(24, seed=3)
    first = vomkit.sample(24, seed=3)
    assert _same(first, built)
    entries = list(cache_at.glob("phantom-24-3-*.npz"))
    assert len(entries) == 1
    monkeypatch.setattr(phantom, "make_phantom", _no_build)
    again = vomkit.sample(24, seed=3)
    assert _same(again, built)
    again.data[:] = 0  # the caller's copy: the entry stays as it was
    assert _same(vomkit.sample(24, seed=3), built)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong-shape", "missing-array"])
def test_a_damaged_entry_is_built_again(cache_at, damage):
    built = vomkit.sample(24)
    (entry,) = cache_at.glob("phantom-24-0-*.npz")
    if damage == "garbage":
        entry.write_bytes(b"not an npz file")
    elif damage == "truncated":
        entry.write_bytes(entry.read_bytes()[:1000])
    elif damage == "wrong-shape":
        bad = np.zeros((2, 2, 2), np.int16)
        np.savez(entry, data=bad, labels=built.labels, affine=built.affine)
    else:
        np.savez(entry, data=built.data, affine=built.affine)
    assert _same(vomkit.sample(24), built)
    with np.load(entry) as f:  # and written back whole
        assert np.array_equal(f["data"], built.data)


def test_an_entry_of_other_code_is_replaced(cache_at):
    cache_at.mkdir(parents=True)
    stale = cache_at / "phantom-24-0-0123456789abcdef.npz"
    other_size = cache_at / "phantom-240-0-0123456789abcdef.npz"
    for p in (stale, other_size):
        np.savez(p, data=np.ones((24, 24, 24), np.int16))
    vol = vomkit.sample(24)
    assert _same(vol, phantom.make_phantom(24))
    assert not stale.exists() and other_size.exists()
    assert len(list(cache_at.glob("phantom-24-0-*.npz"))) == 1
    assert not list(cache_at.glob(".*tmp"))  # no temporary file left behind


def test_cache_off_or_unwritable_costs_only_time(tmp_path, monkeypatch):
    want = phantom.make_phantom(24)
    monkeypatch.setenv("VOMKIT_CACHE_DIR", "none")
    assert cache.cache_dir() is None
    monkeypatch.chdir(tmp_path)
    assert _same(vomkit.sample(24), want)
    assert not list(tmp_path.rglob("*"))
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(blocker / "cache"))  # cannot be created
    assert _same(vomkit.sample(24), want)


def test_cache_folder_follows_xdg_then_home(tmp_path, monkeypatch):
    monkeypatch.delenv("VOMKIT_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "vomkit"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "vomkit"


@pytest.mark.parametrize("size, seed", [(8, 0), (24.5, 0), (True, 0), (24, -1), (24, 1.5)])
def test_bad_size_or_seed_is_refused_before_any_file(cache_at, size, seed):
    with pytest.raises(ParameterError, match="phantom"):
        vomkit.sample(size, seed=seed)
    assert not cache_at.exists()


def test_large_grids_are_not_cached(cache_at, monkeypatch):
    monkeypatch.setattr(phantom, "CACHE_MAX_SIZE", 20)
    vol = vomkit.sample(24)
    assert vol.shape == (24, 24, 24)
    assert not cache_at.exists()
