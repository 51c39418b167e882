"""``benchmarks/bench_quality.py``'s own inputs: the turn of its cameras, its scene names, and
the plots of a turned run (the benchmark itself needs the shared scans and VTK)."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_quality.py"


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH), *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)  # fmt: skip


@pytest.mark.parametrize("turn", ["a,b", "5", "1,2,3", "1,nan", "inf,0"])
def test_a_turn_that_is_not_two_finite_numbers_is_refused(turn, tmp_path):
    done = run("--turn", turn, "--no-vtk", "--json", str(tmp_path / "q.json"), cwd=tmp_path)
    assert done.returncode == 2
    assert "--turn takes two numbers of degrees, AZ,EL" in done.stderr.splitlines()[-1]
    assert "Traceback" not in done.stderr and not (tmp_path / "q.json").exists()


def test_a_scene_that_is_absent_is_named(tmp_path):
    done = run("--scans", "no-such-scene", "--no-vtk", "--json", str(tmp_path / "q.json"),
               cwd=tmp_path)  # fmt: skip
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "no such scene with its scan present: no-such-scene" in done.stderr.splitlines()[-1]
    assert not (tmp_path / "q.json").exists()


def _rows() -> list[dict]:
    """A saved run of one scene, flat and lit, both renderers, three steps."""
    rows = []
    for lit in (False, True):
        for step, ours, vtk in ((1.0, 0.004, 0.006), (0.5, 0.001, 0.002), (0.25, 0.0003, 0.001)):
            for renderer, mode, err, ms in (("vomkit", "point", ours, 100 / step**0.5),
                                            ("vtk", "fixed-point", vtk, 150 / step)):  # fmt: skip
                row = dict(scan="ct-x", lighting=lit, renderer=renderer, mode=mode, step=step)
                rows.append(dict(row, error=err, ms=ms, cpu_ms=1.8 * ms, load=1.0))
    return rows


@pytest.mark.skipif(find_spec("matplotlib") is None, reason="matplotlib is not installed")
@pytest.mark.parametrize(("turn", "name"), [((17, 13), "quality-ct-x-turned-17-13.png"),
                                            ((0, 0), "quality-ct-x.png")])  # fmt: skip
def test_a_turned_runs_plots_are_named_for_its_turn(turn, name, tmp_path):
    saved = tmp_path / "q.json"
    meta = dict(size=64, turn=list(turn))
    saved.write_text(json.dumps(dict(meta=meta, rows=_rows(), summary=[])))
    done = run("--from-json", str(saved), "--plots", str(tmp_path / "plots"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert [p.name for p in (tmp_path / "plots").iterdir()] == [name]
