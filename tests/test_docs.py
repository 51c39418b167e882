"""The documentation site builds with warnings as errors, and every gallery example made its
picture. The site is built from a copy of ``docs/``, ``examples/`` and the files its pages
include (the README, CONTRIBUTING.md, benchmarks/README.md) in a temporary folder, so the
build never writes into the repository."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The repository's files that the pages include (``{include}``).
INCLUDED = ("README.md", "CONTRIBUTING.md", "benchmarks/README.md")

pytestmark = pytest.mark.docs  # a Sphinx build

for _module in ("sphinx", "sphinx_gallery", "myst_parser", "furo"):
    pytest.importorskip(_module, reason="pip install -e '.[docs]'")


@pytest.fixture(scope="module")
def site(tmp_path_factory, shared_data_optional) -> Path:
    work = tmp_path_factory.mktemp("docs")
    ignore = shutil.ignore_patterns("_build", "auto_examples", "__pycache__")
    shutil.copytree(ROOT / "docs", work / "docs", ignore=ignore)
    shutil.copytree(ROOT / "examples", work / "examples", ignore=ignore)
    for name in INCLUDED:
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, work / name)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    if shared_data_optional is not None:
        env["VOMKIT_DATA"] = str(shared_data_optional)
    else:
        env["VOMKIT_DATA"] = str(work / "no-data")  # the examples' fallbacks
    out = work / "html"
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q"]
    cmd += ["-d", str(work / "doctrees"), str(work / "docs"), str(out)]
    run = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, (run.stdout + run.stderr)[-6000:]
    return out


def test_every_gallery_example_made_its_picture(site):
    examples = sorted(p.stem for p in (ROOT / "examples").glob("plot_*.py"))
    assert len(examples) >= 5
    for name in examples:
        page = (site / "auto_examples" / f"{name}.html").read_text()
        images = re.findall(rf'src="[^"]*sphx_glr_{name}_\d+\.png"', page)
        assert images, f"{name}: no picture on its page"
        assert (site / "_images" / f"sphx_glr_{name}_001.png").stat().st_size > 1000
        assert 'alt="vomkit frame' in page or "Figure 1" in page or "turntable" in page


def test_the_cli_page_has_every_command_and_option(site):
    from vomkit.cli.parser import build_parser

    page = (site / "cli.html").read_text()
    parser = build_parser()
    commands = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, sub in commands.choices.items():
        assert f'id="vomkit-{name}"' in page, name
        for action in sub._actions:
            for option in action.option_strings:
                if option.startswith("--") and option != "--help":
                    assert option in page, (name, option)


def test_the_pages_hold_the_method_and_the_api(site):
    method = (site / "method.html").read_text()
    assert "eq. 5" in method and "SAT_d" in method
    api = (site / "api.html").read_text()
    for name in (
        "vomkit.render",
        "vomkit.reapply_effects",
        "vomkit.make_figure",
        "vomkit.effects.build_vom",
    ):
        assert f'id="{name}"' in api, name
    start = re.sub(r"<[^>]+>", "", (site / "getting-started.html").read_text())
    assert "pip install -q -e" in start and "vomkit render -o vomkit.png" in start


def test_the_pages_moved_out_of_the_readme_are_in_the_site(site):
    """Every page of the toctree is built and linked from the index; the performance page
    holds the benchmarks' current figures, the method page its glossary, and the contributing
    page the project's conventions."""
    index = (site / "index.html").read_text()
    for page in (
        "formats", "omezarr", "rendering", "occlusion", "viewer", "batch", "gpu", "cli", "api",
        "method", "performance", "extending", "contributing",
    ):  # fmt: skip
        assert (site / f"{page}.html").stat().st_size > 1000, page
        assert f'href="{page}.html"' in index, page
    text = {p: re.sub(r"<[^>]+>", "", (site / f"{p}.html").read_text()) for p in
            ("performance", "method", "contributing", "extending")}  # fmt: skip
    assert "Table 1" in text["performance"] and "bench_startup.py" in text["performance"]
    assert "Glossary" in text["method"] and "darkening" in text["method"]
    assert "lint-imports" in text["contributing"]
    assert "register_operator" in text["extending"] and "register_backend" in text["extending"]
