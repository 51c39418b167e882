"""The test suite's own rules: test modules share code only through ``conftest.py`` and the
helper modules (``_helpers.py``, ``_viewer_page.py``, ``_viewer_load.py``), never by importing
one another; and the fast tier (``conftest.FAST``, ``--fast``) leaves out every heavy tier."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import FAST, HEAVY_TIERS

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


def imported_test_modules(path: Path) -> list[str]:
    """The test modules (``test_*``, or anything under ``tests.``) that ``path`` imports, by
    ``import``, ``from ... import`` (relative ones too) or ``importlib.import_module``."""
    tree = ast.parse(path.read_text(), str(path))
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                names.append(node.module or "")
            else:  # from . import test_x / from .test_x import y
                names += [node.module] if node.module else [a.name for a in node.names]
        elif isinstance(node, ast.Call) and ast.unparse(node.func).endswith("import_module"):
            first = node.args[0] if node.args else None
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                names.append(first.value)
    return sorted(
        n for n in names if n.split(".")[0].startswith("test_") or n.split(".")[0] == "tests"
    )


def test_no_test_module_imports_another():
    modules = sorted(TESTS.glob("*.py"))
    assert len(modules) > 40 and TESTS / "conftest.py" in modules
    found = {p.name: imported_test_modules(p) for p in modules}
    assert {name: names for name, names in found.items() if names} == {}


def test_the_import_finder_finds_each_way_of_importing_a_test_module(tmp_path):
    source = tmp_path / "test_example.py"
    source.write_text(
        "import os, test_cli\n"
        "import tests.test_io as io\n"
        "from test_render import frame\n"
        "from . import test_gl\n"
        "from .test_batch import scans\n"
        "from _helpers import within\n"
        "import importlib\n"
        "importlib.import_module('test_data')\n"
        "importlib.import_module('vomkit.render')\n"
    )
    assert imported_test_modules(source) == [
        "test_batch", "test_cli", "test_data", "test_gl", "test_render", "tests.test_io",
    ]  # fmt: skip


def test_the_fast_tier_leaves_out_every_registered_tier_but_data():
    try:
        import tomllib
    except ImportError:  # Python 3.10: pytest's own dependency
        import tomli as tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    markers = config["tool"]["pytest"]["ini_options"]["markers"]
    registered = {line.split(":")[0].strip() for line in markers}
    assert registered - {"data"} == set(HEAVY_TIERS)  # a new marker: a heavy tier, or not?
    assert FAST == "not slow and not browser and not gl and not cluster and not docs and not napari"
    # the command written in CONTRIBUTING.md and at the top of conftest.py is this expression
    for doc in (ROOT / "CONTRIBUTING.md", TESTS / "conftest.py"):
        assert f'pytest -m "{FAST}"' in doc.read_text(), doc.name


def _collected(*args: str) -> list[str]:
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    return [line for line in run.stdout.splitlines() if "::" in line]


@pytest.mark.slow  # five runs of pytest
def test_fast_is_the_mark_expression_and_narrows_another():
    files = ["tests/test_precompile.py", "tests/test_batch.py", "tests/test_info_convert.py"]
    every = _collected(*files)
    fast = _collected("--fast", *files)
    assert fast == _collected("-m", FAST, *files)
    assert 0 < len(fast) < len(every)
    left_out = set(every) - set(fast)
    assert any("test_precompile" in n for n in left_out)  # its slow tests
    assert any("test_batch" in n for n in left_out)  # the tests on a LocalCluster
    data = set(_collected("-m", "data", *files))
    assert _collected("--fast", "-m", "data", *files) == [n for n in fast if n in data]
