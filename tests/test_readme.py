"""The examples of the README and of the documentation pages run, so they cannot rot.

Every ``vomkit ...`` line of a ``bash`` block (README.md, ``docs/*.md``) is run, with
``../shared/data/...`` paths mapped to the shared data folder (skipped where it is absent);
``sh`` blocks hold the lines that must not run here (``vomkit view``, a cluster)."""

import json
import os
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

import vomkit
from vomkit.cli import main
from vomkit.transfer import TransferFunction

pytestmark = pytest.mark.usefixtures("one_phantom")  # one phantom Volume: conftest.py

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
PAGES = {p.name: p.read_text() for p in sorted((ROOT / "docs").glob("*.md"))}


def blocks(lang: str, text: str = README) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", text, flags=re.S)


def vomkit_commands(text: str = README) -> list[str]:
    return [
        line.strip()
        for block in blocks("bash", text)
        for line in block.splitlines()
        if line.strip().startswith("vomkit ")
    ]


def page_commands() -> list[tuple[str, str]]:
    """(page, line) for every ``vomkit ...`` line of the pages' bash blocks that the README
    does not run already."""
    readme = set(vomkit_commands())
    return [
        (name, line)
        for name, text in PAGES.items()
        for line in vomkit_commands(text)
        if line not in readme
    ]


def tiers(command: str) -> list[pytest.MarkDecorator]:
    """The markers of an example: the real scans, the gl backend, a real scan written
    through gzip (6 s: test_info_convert converts every real scan, test_convert_round_trip
    writes .nii.gz). A compare runs its ground truth and timings at test sizes: fast."""
    marks = []
    if "../shared/data/" in command:
        marks.append(pytest.mark.data)
    if "--backend gl" in command:
        marks.append(pytest.mark.gl)
    if command.startswith("vomkit convert ../shared/data/") and ".nii.gz" in command:
        marks.append(pytest.mark.slow)
    return marks


def test_readme_has_the_two_setup_commands_and_ci_runs_the_test_one():
    setup = [b.strip() for b in blocks("bash") if "pip install" in b]
    assert len(setup) == 2
    assert "vomkit render" in setup[0] and "pytest" in setup[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert setup[1] in ci


def run_example(command: str, tmp_path: Path, monkeypatch, shared_data_optional) -> None:
    args = shlex.split(command)[1:]
    for i, a in enumerate(args):
        if a.startswith("../shared/data/"):
            if shared_data_optional is None:
                pytest.skip("../shared/data is not present")
            args[i] = str(shared_data_optional / a.removeprefix("../shared/data/"))
    monkeypatch.chdir(tmp_path)
    if "-o" not in args:  # info, convert: no image to size; convert writes into tmp_path
        assert main(args) == 0
        return
    out = args.index("-o") + 1
    args[out] = str(tmp_path / Path(args[out]).name)
    small = ["--size", "48x48", "-q"]
    if args[0] == "compare":  # its ground truth and its timings at test sizes too
        small += ["--rays", "16", *([] if "--timing-size" in args else ["--timing-size", "24x24"])]
    assert main(args + small) == 0
    assert Path(args[out]).stat().st_size > 0


@pytest.mark.parametrize("command", [pytest.param(c, marks=tiers(c)) for c in vomkit_commands()])
def test_readme_cli_example(command, tmp_path, monkeypatch, shared_data_optional):
    run_example(command, tmp_path, monkeypatch, shared_data_optional)


@pytest.mark.parametrize(
    ("page", "command"), [pytest.param(p, c, marks=tiers(c)) for p, c in page_commands()]
)
def test_docs_cli_example(page, command, tmp_path, monkeypatch, shared_data_optional):
    run_example(command, tmp_path, monkeypatch, shared_data_optional)


def test_readme_python_example():
    (code,) = blocks("python")
    names = {"vomkit": vomkit}
    exec(compile(code, "README.md", "exec"), names)
    frames = [v for v in names.values() if isinstance(v, vomkit.Frame)]
    shaded = [v for v in names.values() if isinstance(v, np.ndarray) and v.ndim == 3]
    images = [f.image for f in frames] + shaded
    assert frames and shaded
    for image in images:
        assert image.dtype == np.float32 and 0.0 <= image.min() and image.max() <= 1.0
    for i, image in enumerate(images):  # each call of the example changes the picture
        assert not any(np.array_equal(image, other) for other in images[i + 1 :]), i


def test_docs_transfer_function_json_is_valid():
    (text,) = blocks("json", PAGES["rendering.md"])
    tf = TransferFunction.from_dict(json.loads(text))
    assert tf.name == "mine" and len(tf.opacity_points) == 2


def test_the_readme_is_a_front_door():
    """What vomkit is, the set-up, the fast test command, a few examples and the links: the
    rest lives on the documentation site, and every page it links to exists."""
    assert len(README.splitlines()) <= 200
    tiers = " and not ".join(("slow", "browser", "gl", "cluster", "docs", "napari"))
    assert any(f'pytest -m "not {tiers}"' in b for b in blocks("bash"))
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


def test_default_main_job_renders_without_arguments(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["render", "-o", "vomkit.png", "--size", "48x48", "-q"]) == 0
    assert (tmp_path / "vomkit.png").exists()
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "vomkit.png").stat().st_mode & 0o777 == 0o666 & ~umask
