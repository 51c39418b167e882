"""The recipes of ``docs/extending.md``, run as the page writes them: a toy occlusion operator,
a toy backend and a toy file reader, each registered by importing its module and used end to
end (``vomkit.render``, ``vomkit.io.load``, the command line). The registries are put back as
they were after each test."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import vomkit
from vomkit import backends, io
from vomkit.camera import view_geometry
from vomkit.cli import build_parser, main
from vomkit.effects import selection_mask
from vomkit.errors import LoadError
from vomkit.occlusion import OPERATORS, lookups_per_pixel, occlusion_term

ROOT = Path(__file__).resolve().parents[1]
PAGE = (ROOT / "docs" / "extending.md").read_text()
MODULES = ("two_scale.py", "use_two_scale.py", "my_vomkit.py", "stages_backend.py", "png_folder.py")


def page_modules() -> dict[str, str]:
    """The page's ``{code-block} python`` blocks, by their caption (a file name)."""
    found = re.findall(r"```\{code-block\} python\n:caption: (\S+)\n\n(.*?)```", PAGE, flags=re.S)
    return dict(found)


def page_commands() -> list[list[str]]:
    """The page's ``sh`` lines that run ``my_vomkit.py``."""
    blocks = re.findall(r"```sh\n(.*?)```", PAGE, flags=re.S)
    lines = [line.strip() for block in blocks for line in block.splitlines()]
    return [shlex.split(line) for line in lines if line.startswith("python my_vomkit.py ")]


@pytest.fixture
def recipes(tmp_path, monkeypatch):
    """The page's modules written into a folder on ``sys.path``. Afterwards the operators,
    backends and readers are those of before, and the modules are forgotten."""
    folder = tmp_path / "recipes"
    folder.mkdir()
    for name, code in page_modules().items():
        (folder / name).write_text(code)
    monkeypatch.syspath_prepend(str(folder))
    operators, known_backends, readers = dict(OPERATORS), dict(backends.BACKENDS), list(io.READERS)
    yield folder
    OPERATORS.clear()
    OPERATORS.update(operators)
    backends.BACKENDS.clear()
    backends.BACKENDS.update(known_backends)
    io.READERS[:] = readers
    for name in MODULES:
        sys.modules.pop(Path(name).stem, None)


def run_page_module(folder: Path, name: str) -> dict:
    """Execute one of the page's scripts (not an importable module) and return its names."""
    namespace: dict = {"__name__": Path(name).stem}
    exec(compile((folder / name).read_text(), name, "exec"), namespace)
    return namespace


@pytest.fixture(scope="module")
def phantom() -> vomkit.Volume:
    return vomkit.sample(48)


def test_the_page_holds_every_recipe_as_code(tmp_path):
    modules = page_modules()
    assert set(modules) == set(MODULES)
    for name, code in modules.items():
        compile(code, name, "exec")  # a SyntaxError names the block
        (tmp_path / name).write_text(code)
    # The recipes read as the project's code does: ruff's rules of pyproject.toml, in a
    # project of their own (vomkit a third-party package there).
    ruff = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if ruff is not None:
        rules = ["--isolated", "--line-length", "100", "--target-version", "py310"]
        lint = ["check", *rules, "--select", "E,F,W,I,B,UP,NPY", "."]
        for args in (lint, ["format", "--check", *rules, "."]):
            run = subprocess.run([ruff, *args], cwd=tmp_path, capture_output=True, text=True)
            assert run.returncode == 0, run.stdout + run.stderr
    assert page_commands() == [
        ["python", "my_vomkit.py", "render", "--sample", "phantom", "--occlusion",
         "vom-two-scale", "-o", "two-scale.png"],
    ]  # fmt: skip


# --- the occlusion operator ---------------------------------------------------------------


def test_the_operator_term_matches_its_reference_and_stays_on_the_mask(recipes, phantom):
    import two_scale  # noqa: F401

    assert "vom-two-scale" in OPERATORS and lookups_per_pixel("vom-two-scale") == 16
    frame = vomkit.render(phantom, size=(40, 32), vicinity=vomkit.VicinityParams(enabled=False))
    geometry = view_geometry(phantom, frame.scene.camera, (40, 32))
    for structures in (None, (2, 5)):
        mask = selection_mask(frame.depth, frame.ids, structures)
        for size in (1, 3, 7):
            kw = dict(size_px=size)
            fast = occlusion_term("vom-two-scale", frame.depth, mask, geometry, **kw)
            slow = occlusion_term(
                "vom-two-scale", frame.depth, mask, geometry, reference=True, **kw
            )
            np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
            assert fast.shape == mask.shape and fast.min() >= 0
            assert not fast[~mask].any() and fast[mask].max() > 0.001


def test_the_operator_renders_and_reapplies_as_the_page_says(recipes):
    names = run_page_module(recipes, "use_two_scale.py")
    frame, paper = names["frame"], names["paper"]
    assert frame.vicinity.operator == "vom-two-scale" and frame.image.shape == (64, 64, 3)
    assert np.abs(frame.image - paper).max() > 0.01  # another term, another picture
    again = vomkit.reapply_effects(frame, vicinity=frame.vicinity)
    np.testing.assert_allclose(again, frame.image, atol=1e-6)
    oracle = vomkit.render(
        names["volume"], frame.scene, backend="reference"
    )  # the numpy ray caster and effects, the operator's term from the CPU
    np.testing.assert_allclose(frame.image, oracle.image, atol=2e-4)
    scene = vomkit.Scene.from_dict(frame.scene.to_dict())  # a scene file keeps the name
    assert scene.vicinity.operator == "vom-two-scale"


@pytest.mark.slow  # a process of its own: imports and kernels loaded again
def test_the_page_command_line_runs_as_written(recipes):
    (command,) = page_commands()
    run = subprocess.run(
        [sys.executable, *command[1:], "--size", "48x48", "-q"],
        cwd=recipes, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    import two_scale  # noqa: F401

    out = recipes / "in-process.png"
    assert main(["render", "--sample", "phantom", "--occlusion", "vom-two-scale",
                 "--size", "48x48", "-q", "-o", str(out)]) == 0  # fmt: skip
    written = np.asarray(Image.open(recipes / "two-scale.png"))
    assert np.array_equal(written, np.asarray(Image.open(out)))


def test_the_operator_on_the_command_line(recipes, tmp_path):
    import two_scale  # noqa: F401  (the parser lists it once imported)

    out = tmp_path / "two-scale.png"
    assert main(["render", "--sample", "phantom", "--occlusion", "vom-two-scale",
                 "--size", "48x48", "-q", "-o", str(out)]) == 0  # fmt: skip
    assert main(["render", "--sample", "phantom", "--size", "48x48", "-q",
                 "-o", str(tmp_path / "vom.png")]) == 0  # fmt: skip
    two, vom = (np.asarray(Image.open(p)) for p in (out, tmp_path / "vom.png"))
    assert two.shape == (48, 48, 3) and not np.array_equal(two, vom)
    commands = next(
        a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction"
    )
    assert "vom-two-scale" in commands.choices["render"].format_help()  # --occlusion's help


def test_without_the_module_the_operator_is_unknown(tmp_path, capsys):
    assert "vom-two-scale" not in OPERATORS
    with pytest.raises(SystemExit) as exit_:
        main(["render", "--sample", "phantom", "--occlusion", "vom-two-scale",
              "-o", str(tmp_path / "x.png")])  # fmt: skip
    assert exit_.value.code == 2 and "vom-two-scale" in capsys.readouterr().err
    with pytest.raises(vomkit.ParameterError, match="vicinity operator must be one of"):
        vomkit.VicinityParams(operator="vom-two-scale")


# --- the backend --------------------------------------------------------------------------


def test_the_backend_renders_what_cpu_renders(recipes, phantom):
    import stages_backend  # noqa: F401

    assert "stages" in backends.choices()
    assert backends.backend_name("stages") == (
        "stages (numba ray casting, effects array at a time)"
    )
    scenes = {
        "defaults": {},
        "selections and colors": dict(
            vicinity=vomkit.VicinityParams(structures=(2, 5), power=2.0),
            halo=vomkit.HaloParams(structures=(5,), structure_colors={5: (0.9, 0.1, 0.1)}),
        ),
        "additive halos, no vicinity": dict(
            vicinity=vomkit.VicinityParams(enabled=False),
            halo=vomkit.HaloParams(mode="additive", color=(1.0, 0.8, 0.0)),
        ),
        "a term from the CPU (ssao)": dict(vicinity=vomkit.VicinityParams(operator="ssao")),
    }
    for label, changes in scenes.items():
        ours = vomkit.render(phantom, size=(40, 32), backend="stages", **changes)
        cpu = vomkit.render(phantom, size=(40, 32), backend="cpu", **changes)
        assert ours.backend == "stages", label
        for buffer in ("color", "depth", "ids"):
            assert np.array_equal(getattr(ours, buffer), getattr(cpu, buffer)), (label, buffer)
        np.testing.assert_allclose(ours.image, cpu.image, atol=1e-5, err_msg=label)
        assert ours.image.dtype == np.float32


def test_the_backend_on_the_command_line(recipes, tmp_path):
    import stages_backend  # noqa: F401

    out = tmp_path / "stages.png"
    assert main(["render", "--sample", "phantom", "--backend", "stages",
                 "--size", "48x40", "-q", "-o", str(out)]) == 0  # fmt: skip
    assert np.asarray(Image.open(out)).shape == (40, 48, 3)


# --- the file reader ----------------------------------------------------------------------


def write_slices(folder: Path, shape=(6, 16, 20)) -> np.ndarray:
    """A uint16 ball in ``shape`` (z, y, x), one 16-bit PNG a slice."""
    z, y, x = np.indices(shape)
    centre = [(n - 1) / 2 for n in shape]
    r = np.sqrt(sum((a - c) ** 2 for a, c in zip((z, y, x), centre, strict=True)))
    data = np.where(r < min(shape) / 2, 1200, 40).astype(np.uint16)
    folder.mkdir()
    for k, plane in enumerate(data):
        Image.fromarray(plane).save(folder / f"slice-{k:03d}.png")
    return data


def test_the_reader_loads_a_folder_of_png_slices(recipes, tmp_path):
    import png_folder  # noqa: F401

    data = write_slices(tmp_path / "slices")
    assert io.reader_for(tmp_path / "slices").name == "PNG folder"
    volume = vomkit.load(tmp_path / "slices", spacing=(0.5, 0.5, 1.0))
    assert volume.data.dtype == np.uint16 and np.array_equal(volume.data, data)
    np.testing.assert_allclose(volume.spacing, (0.5, 0.5, 1.0))
    half = vomkit.load(tmp_path / "slices", spacing=(0.5, 0.5, 1.0), downsample=2)
    assert np.array_equal(half.data, data[::2, ::2, ::2])
    np.testing.assert_allclose(half.spacing, (1.0, 1.0, 2.0))
    lazy = vomkit.open(tmp_path / "slices")
    assert lazy.levels[0].shape == data.shape
    labelled = vomkit.load(tmp_path / "slices", labels=tmp_path / "slices")
    assert labelled.labels is not None and labelled.labels.shape == data.shape
    with pytest.raises(LoadError, match="option series does not apply to PNG folder"):
        vomkit.load(tmp_path / "slices", series="1")


def test_the_reader_refuses_bad_slices_in_one_line(recipes, tmp_path):
    import png_folder  # noqa: F401

    write_slices(tmp_path / "slices")
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(tmp_path / "slices" / "slice-999.png")
    with pytest.raises(LoadError, match=r"slice-999\.png: a 10x10 L slice among 20x16 I;16"):
        vomkit.load(tmp_path / "slices")
    write_slices(tmp_path / "color")
    Image.new("RGB", (20, 16)).save(tmp_path / "color" / "slice-000.png")
    with pytest.raises(LoadError, match="expected a grayscale slice .* got mode RGB"):
        vomkit.load(tmp_path / "color")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "slice.png").write_bytes(b"\x89PNG not really")
    with pytest.raises(LoadError, match=r"slice\.png: not a readable PNG slice"):
        vomkit.load(tmp_path / "broken")


def test_the_reader_on_the_command_line(recipes, tmp_path, capsys):
    import png_folder  # noqa: F401

    write_slices(tmp_path / "slices")
    out = tmp_path / "slices.png"
    assert main(["render", str(tmp_path / "slices"), "--spacing", "0.5,0.5,1",
                 "--size", "32x32", "-q", "-o", str(out)]) == 0  # fmt: skip
    picture = np.asarray(Image.open(out))
    assert picture.shape == (32, 32, 3) and picture.min() < 200  # the ball, not empty space
    capsys.readouterr()
    assert main(["info", str(tmp_path / "slices"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "PNG folder"
