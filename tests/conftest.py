# The edit-test loop (CONTRIBUTING.md), every tier but the heavy ones:
#
#   .venv/bin/python -m pytest -m "not slow and not browser and not gl and not cluster and not docs and not napari"  # noqa: E501
#
# or its alias `.venv/bin/python -m pytest --fast` (an -m given beside it narrows it further).
# A plain `.venv/bin/python -m pytest`, the README's command that CI runs, runs every tier.
"""Fixtures shared by the test modules, and the test tiers.

The tiers are markers (registered in pyproject.toml): ``slow`` (a cold numba compile in a
subprocess, or more than about 5 s on 2 cores, where no other tier below applies),
``browser`` (Chromium through Playwright), ``gl`` (moderngl on EGL), ``cluster`` (a Dask
LocalCluster, scheduler or workers), ``docs`` (Sphinx, nbclient, JupyterLab), ``napari`` and
``data`` (the scans of ../shared/data). A test that uses the ``browser`` fixture is marked
``browser``, one that uses ``shared_data`` is marked ``data``: here, at collection.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
from importlib.util import find_spec
from pathlib import Path

import pytest

#: The tiers the fast command leaves out.
HEAVY_TIERS = ("slow", "browser", "gl", "cluster", "docs", "napari")
#: The fast command's mark expression.
FAST = " and ".join(f"not {tier}" for tier in HEAVY_TIERS)
#: Shared fixtures that put a test in a tier.
FIXTURE_TIERS = {"browser": "browser", "shared_data": "data"}

# The tests keep vomkit's disk cache (the built phantom) out of the user's home folder: one
# folder for the session, shared by the CLI's subprocesses through the environment.
_TEST_CACHE = None
if "VOMKIT_CACHE_DIR" not in os.environ:
    _TEST_CACHE = tempfile.mkdtemp(prefix="vomkit-test-cache-")
    os.environ["VOMKIT_CACHE_DIR"] = _TEST_CACHE


def pytest_addoption(parser):
    parser.addoption(
        "--fast",
        action="store_true",
        help=f'the edit-test loop: the same as -m "{FAST}" (with -m: both apply)',
    )


def pytest_configure(config):
    if config.getoption("fast"):
        given = config.option.markexpr
        config.option.markexpr = f"({given}) and ({FAST})" if given else FAST
    _load_napari_plugin(config)  # after --fast, which leaves the napari tier out


@pytest.hookimpl(tryfirst=True)  # before the mark plugin deselects by -m
def pytest_collection_modifyitems(config, items):
    for item in items:
        for fixture, tier in FIXTURE_TIERS.items():
            if fixture in item.fixturenames and item.get_closest_marker(tier) is None:
                item.add_marker(tier)


def pytest_unconfigure(config):
    if _TEST_CACHE is not None:
        shutil.rmtree(_TEST_CACHE, ignore_errors=True)


def _data_dir() -> Path:
    env = os.environ.get("VOMKIT_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data_optional() -> Path | None:
    """The real-data folder, or None where it is absent (for tests that skip only in part)."""
    path = _data_dir()
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real volumes in ``../shared/data`` (or ``$VOMKIT_DATA``); skips the test if absent."""
    path = _data_dir()
    if not path.is_dir():
        pytest.skip(f"real data not found at {path} (set VOMKIT_DATA to its folder)")
    return path


@pytest.fixture(scope="module")
def one_phantom():
    """One Volume for every built-in phantom the module's tests ask for (``--sample phantom``,
    ``vomkit.sample``): read from the disk cache, each would be a new Volume, and the ray
    caster and vom-volume would build their per-Volume tables again (cells, extinction
    field: 0.25 s and more a command at 160^3). The phantom is deterministic and the tables
    are functions of it, so this changes no result; its arrays are read-only, so a test that
    wrote into them would fail."""
    import functools

    import vomkit.phantom

    read = functools.lru_cache(maxsize=8)(vomkit.phantom.cached_phantom)

    def shared(*args, **kwargs):
        volume = read(*args, **kwargs)
        volume.data.flags.writeable = volume.labels.flags.writeable = False
        return volume

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(vomkit.phantom, "cached_phantom", shared)
        yield


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium driven by Playwright (the viewer's browser tests; they skip when it
    or playwright is missing)."""
    from playwright.sync_api import sync_playwright

    from vomkit.viewer.headless import CHROMIUM, CHROMIUM_ARGS

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, timeout=30_000)
        try:
            yield b
        finally:
            b.close()


def _napari_tests_may_run(config) -> bool:
    """Whether this run may collect the napari tier: ``-m`` does not deselect it and a path
    given is a folder or ``test_napari.py``, the tests that drive napari."""
    if re.search(r"\bnot\s+napari\b", config.option.markexpr or ""):
        return False
    paths = [Path(str(arg).split("::")[0]) for arg in config.args]
    return any(p.is_dir() or p.stem == "test_napari" for p in paths)


def _load_napari_plugin(config) -> None:
    """napari's pytest plugin (``make_napari_viewer``) is loaded only for runs that may hold
    the napari tests (``-p no:napari`` in ``addopts`` stops its autoload): its autouse
    fixtures import napari's Qt window for every test, seconds a run."""
    if find_spec("napari") is None or not _napari_tests_may_run(config):
        return
    config.pluginmanager.import_plugin("napari.utils._testsupport")


def _restore(saved: dict) -> None:
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def _qt_opens() -> str | None:
    """None when Qt's xcb platform opens the display; else why not. Qt aborts the process
    when the platform cannot load (a missing X library), so it is tried in one of its own."""
    probe = "from qtpy.QtWidgets import QApplication; QApplication([])"
    try:
        run = subprocess.run([sys.executable, "-c", probe], capture_output=True, timeout=60)
    except subprocess.TimeoutExpired:
        return "Qt did not start within 60 s"
    if run.returncode == 0:
        return None
    lines = run.stderr.decode(errors="replace").strip().splitlines()
    return lines[-1] if lines else f"exit status {run.returncode}"


@pytest.fixture(scope="session")
def xvfb_display():
    """An X display for the napari tests: a private Xvfb (unix socket only, no TCP), on a
    free display number it picks, stopped at the end of the session; a display already set
    is used where Xvfb is absent. Skips when there is neither, or Qt cannot open it."""
    saved = {k: os.environ.get(k) for k in ("DISPLAY", "QT_QPA_PLATFORM")}
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        if not os.environ.get("DISPLAY"):
            pytest.skip("no X display: install xvfb (apt-get install xvfb) for the napari tests")
        os.environ["QT_QPA_PLATFORM"] = "xcb"
        why = _qt_opens()
        if why:
            _restore(saved)
            pytest.skip(f"Qt cannot open the display: {why}")
        yield os.environ["DISPLAY"]
        _restore(saved)
        return
    read_end, write_end = os.pipe()
    args = [xvfb, "-displayfd", str(write_end), "-screen", "0", "1600x1200x24",
            "-nolisten", "tcp", "-noreset"]  # fmt: skip
    proc = subprocess.Popen(args, pass_fds=(write_end,), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)  # fmt: skip
    os.close(write_end)
    try:
        ready, _, _ = select.select([read_end], [], [], 30.0)
        number = os.read(read_end, 16).decode().strip() if ready else ""
        if not number.isdigit():
            pytest.skip("Xvfb did not start within 30 s")
        os.environ["DISPLAY"] = f":{number}"
        os.environ["QT_QPA_PLATFORM"] = "xcb"  # offscreen gives vispy no GL context
        why = _qt_opens()
        if why:
            pytest.skip(f"Qt cannot open the Xvfb display: {why}")
        yield os.environ["DISPLAY"]
    finally:
        _restore(saved)
        os.close(read_end)
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
