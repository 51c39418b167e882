"""The command line with occlusion operators: render, figure and ``vomkit compare``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from vomkit.cli import main
from vomkit.occlusion import operator_names

pytestmark = pytest.mark.usefixtures("one_phantom")  # one phantom Volume: conftest.py

OPERATORS = operator_names()


def png(path) -> np.ndarray:
    with Image.open(path) as im:
        return np.asarray(im.convert("RGB")).astype(int)


def test_cli_render_and_figure_with_occlusion(tmp_path, capsys):
    scene = tmp_path / "s.json"
    render = ["render", "--sample", "phantom", "--size", "32x32", "--occlusion-size-mm", "10"]
    for operator in ("hbao", "vom"):
        out = ["-o", str(tmp_path / f"{operator}.png"), "--save-scene", str(scene), "-q"]
        assert main([*render, "--occlusion", operator, *out]) == 0
        assert json.loads(scene.read_text())["vicinity"]["operator"] == operator
    hbao, vom = png(tmp_path / "hbao.png"), png(tmp_path / "vom.png")
    assert hbao.shape == (32, 32, 3) and np.abs(hbao - vom).max() > 20  # the operator's term
    figure = ["figure", "--sample", "phantom", "--size", "32x32", "-q", "-o"]
    assert main([*figure, str(tmp_path / "plane.png"), "--occlusion", "vom-plane"]) == 0
    assert main([*figure, str(tmp_path / "f.png")]) == 0
    plane, default = png(tmp_path / "plane.png"), png(tmp_path / "f.png")
    assert plane.shape == default.shape and np.abs(plane - default).max() > 20


def test_cli_bad_operator_is_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(
            ["render", "--sample", "phantom", "--occlusion", "nope", "-o", str(tmp_path / "x.png")]
        )
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nope" in err
    code = main(
        ["compare", "--sample", "phantom", "--operators", "vom,nope", "-o", str(tmp_path / "c.png")]
    )
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "unknown occlusion operator" in err
    assert main(["render", "--sample", "phantom", "--occlusion-size-mm", "-3", "-o",
                 str(tmp_path / "x.png")]) == 1  # fmt: skip
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.slow  # two renderers side by side, 15-20 s on 2 cores
def test_cli_compare_end_to_end(tmp_path, capsys):
    out, table, js = tmp_path / "c.png", tmp_path / "c.md", tmp_path / "c.json"
    argv = [
        "compare",
        "--sample",
        "phantom",
        "--size",
        "24x24",
        "--rays",
        "16",
        "--radius-mm",
        "10",
        "--timing-size",
        "24x24",
        "-o",
        str(out),
        "--table",
        str(table),
        "--json",
        str(js),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "Pearson r" in printed and "hbao" in printed
    doc = json.loads(js.read_text())
    assert [s["operator"] for s in doc["scores"]] == list(OPERATORS)
    assert all(-1 <= s["pearson"] <= 1 and s["ms"] >= 0 for s in doc["scores"])
    assert table.read_text().count("\n") == 2 + len(OPERATORS)
    from PIL import Image

    with Image.open(out) as im:
        w, h = im.size
    assert w > 6 * 24 and h > 2 * 24
