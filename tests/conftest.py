"""Fixtures shared by the test modules."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real volumes in ``../shared/data`` (or ``$VOMKIT_DATA``); skips the test if absent."""
    env = os.environ.get("VOMKIT_DATA")
    path = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "data"
    if not path.is_dir():
        pytest.skip(f"real data not found at {path} (set VOMKIT_DATA to its folder)")
    return path
