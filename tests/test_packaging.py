"""The package's metadata: one version, written once, in ``vomkit/__init__.py``."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import pytest

import vomkit

ROOT = Path(__file__).resolve().parents[1]


def test_the_version_is_written_once_and_read_by_the_build():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "vomkit.__version__"}
    expand = pytest.importorskip("setuptools.config.expand")
    # what setuptools reads when it builds a wheel (pip install .) or an editable install
    assert expand.read_attr("vomkit.__version__", {"": "src"}, str(ROOT)) == vomkit.__version__
    assert importlib.metadata.version("vomkit") == vomkit.__version__  # the installed one
