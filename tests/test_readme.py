"""The README's examples run, so they cannot rot."""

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


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def vomkit_commands() -> list[str]:
    return [
        line.strip()
        for block in blocks("bash")
        for line in block.splitlines()
        if line.strip().startswith("vomkit ")
    ]


def test_readme_has_the_two_setup_commands_and_ci_runs_the_test_one():
    setup = [b.strip() for b in blocks("bash") if "pip install" in b]
    assert len(setup) == 2
    assert "vomkit render" in setup[0] and "pytest" in setup[1]
    ci = (ROOT / ".ci" / "run").read_text()
    assert setup[1] in ci


def tiers(command: str) -> list:
    """The tiers of a README command: scans from ../shared/data, the gl backend."""
    marks = [pytest.mark.data] if "../shared/data/" in command else []
    return marks + ([pytest.mark.gl] if "--backend gl" in command else [])


@pytest.mark.parametrize("command", [pytest.param(c, marks=tiers(c)) for c in vomkit_commands()])
def test_readme_cli_example(command, tmp_path, monkeypatch, shared_data_optional):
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


def test_readme_transfer_function_json_is_valid():
    (text,) = blocks("json")
    tf = TransferFunction.from_dict(json.loads(text))
    assert tf.name == "mine" and len(tf.opacity_points) == 2


def test_default_main_job_renders_without_arguments(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["render", "-o", "vomkit.png", "--size", "48x48", "-q"]) == 0
    assert (tmp_path / "vomkit.png").exists()
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "vomkit.png").stat().st_mode & 0o777 == 0o666 & ~umask
