"""Fixtures shared by the test modules."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

# The tests keep vomkit's disk cache (the built phantom) out of the user's home folder: one
# folder for the session, shared by the CLI's subprocesses through the environment.
_TEST_CACHE = None
if "VOMKIT_CACHE_DIR" not in os.environ:
    _TEST_CACHE = tempfile.mkdtemp(prefix="vomkit-test-cache-")
    os.environ["VOMKIT_CACHE_DIR"] = _TEST_CACHE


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
