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
import shutil
import tempfile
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
