"""Compiling ahead of use: ``vomkit warmup``, the command line's and the viewer's second
processes, and a library call that starts none."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from vomkit import jit, precompile
from vomkit.cli import main


@pytest.mark.slow
def test_families_compile_in_child_processes_and_report_seconds():
    seconds = precompile.warmup(jobs=2, dtypes=("uint8",))
    assert set(seconds) == {f.name for f in precompile.FAMILIES}
    assert all(s > 0 for s in seconds.values())


def test_an_unknown_family_or_group_is_refused():
    with pytest.raises(ValueError, match="unknown kernel family"):
        precompile.compile_family("everything")
    with pytest.raises(ValueError, match="no kernel group"):
        precompile.compile_ahead("vomkit.everything")
    assert precompile.main(["vomkit.everything"]) == 2


@pytest.mark.slow
def test_cli_warmup_and_its_errors(capsys):
    assert main(["warmup", "--dtypes", "uint8", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "compiling the ray caster" in out and "cached for every later run" in out
    assert main(["warmup", "--dtypes", "int7"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dtypes" in err[0] and "int7" in err[0]
    assert main(["warmup", "--jobs", "0"]) == 1
    assert "--jobs" in capsys.readouterr().err


def _cold_env(tmp_path) -> dict:
    return {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
            "VOMKIT_CACHE_DIR": str(tmp_path)}  # fmt: skip


@pytest.mark.slow
def test_the_cli_says_it_compiles_on_a_cold_cache_and_is_quiet_on_a_warm_one(tmp_path):
    env = _cold_env(tmp_path)
    cmd = [sys.executable, "-c",
           "from vomkit.cli import main; import sys; sys.exit(main(sys.argv[1:]))",
           "render", "--sample", "phantom", "--size", "16x16", "--no-halo", "--no-vicinity",
           "-o", str(tmp_path / "a.png")]  # fmt: skip
    cold = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert cold.returncode == 0, cold.stderr
    assert "compiling the ray caster for first use" in cold.stderr
    # The effects compiled in a second process, beside the ray caster, and are marked so.
    assert "compiling the effects for first use" in cold.stderr
    assert "in a second process" in cold.stderr
    assert list(tmp_path.glob("compiled-vomkit.effects-*"))
    warm = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert warm.returncode == 0 and "compiling" not in warm.stderr
    # The first flat frame: the lit kernel under a neutral light, no compile here, while
    # a second process compiles the flat variant; once marked, the flat kernel gives the
    # same picture.
    flat = [*cmd[:-2], "--no-lighting", "-o"]
    first = subprocess.run([*flat, str(tmp_path / "f1.png")], capture_output=True, text=True,
                           env=env, timeout=600)  # fmt: skip
    assert first.returncode == 0 and "compiling" not in first.stderr, first.stderr
    deadline = time.monotonic() + 300
    while not list(tmp_path.glob("compiled-vomkit.raycaster.flat-[0-9a-f]*")):
        assert time.monotonic() < deadline, "the flat variant was not compiled ahead"
        time.sleep(0.5)
    later = subprocess.run([*flat, str(tmp_path / "f2.png")], capture_output=True, text=True,
                           env=env, timeout=600)  # fmt: skip
    assert later.returncode == 0 and "compiling" not in later.stderr, later.stderr
    assert (tmp_path / "f1.png").read_bytes() == (tmp_path / "f2.png").read_bytes()


# A library call on a fresh cache: every way of starting a process raises. The render
# compiles every kernel it uses in this one process, a flat frame included.
_NO_PROCESS = """
import os, subprocess, multiprocessing
def refuse(*a, **k):
    raise AssertionError("a library call started a process")
subprocess.Popen.__init__ = refuse
os.fork = os.posix_spawn = os.posix_spawnp = refuse
multiprocessing.Process.start = refuse
import vomkit
vol = vomkit.sample(24)
frame = vomkit.render(vol, size=(12, 12))
flat = vomkit.render(vol, size=(12, 12), lighting=vomkit.LightingParams(enabled=False))
vol_term = vomkit.render(vol, size=(12, 12),
                         vicinity=vomkit.VicinityParams(operator="vom-volume", size_mm=5.0))
print("ok", frame.image.shape, flat.image.shape, vol_term.image.shape)
"""


@pytest.mark.slow
def test_a_library_render_starts_no_process_on_a_fresh_cache(tmp_path):
    run = subprocess.run([sys.executable, "-c", _NO_PROCESS], capture_output=True, text=True,
                         env=_cold_env(tmp_path), timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.startswith("ok (12, 12, 3) (12, 12, 3) (12, 12, 3)")
    # ...and it compiled the flat variant itself: marked, with nothing started beside it.
    assert list(tmp_path.glob("compiled-vomkit.raycaster.flat-[0-9a-f]*"))


def test_compile_ahead_is_skipped_without_a_cache_folder_or_when_marked(tmp_path, monkeypatch):
    monkeypatch.setattr(precompile, "_STARTED", set())
    monkeypatch.setattr(jit, "_MARKED", set())
    monkeypatch.setattr(precompile.subprocess, "Popen", _refuse)
    monkeypatch.setenv("VOMKIT_CACHE_DIR", "none")
    assert precompile.compile_ahead("vomkit.effects") is False
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    jit.mark_compiled("vomkit.effects")
    assert precompile.compile_ahead("vomkit.effects") is False


def _refuse(*a, **k):
    raise AssertionError("no process should start")


def test_an_ahead_compile_is_said_once_in_the_open_notices(tmp_path, monkeypatch):
    group = "vomkit.occlusion.volume_field"
    started = []

    class Proc:
        def __init__(self, cmd, **kw):
            started.append(cmd)

        def wait(self, timeout=None):
            started.append("waited")
            return 0

    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(jit, "_MARKED", set())
    monkeypatch.setattr(precompile, "_STARTED", set())
    monkeypatch.setattr(precompile.subprocess, "Popen", Proc)
    said = []
    with jit.compile_notices(said.append) as announced:
        assert precompile.compile_ahead(group) is True
        assert precompile.compile_ahead(group) is False
    jit.wait_ahead(group)
    jit.wait_ahead(group)  # waited for once
    assert said == [jit.notice(group) + ", in a second process"] and group in announced
    assert started == [[sys.executable, "-m", "vomkit.precompile", group], "waited"]


def test_the_ahead_starter_is_installed_only_inside_its_block(monkeypatch):
    monkeypatch.setattr(jit, "_STARTER", [])
    started = []
    monkeypatch.setattr(precompile, "compile_ahead", lambda g, say=None: started.append(g))
    monkeypatch.setattr(precompile, "_STARTED", {jit.FLAT})
    assert jit.request_ahead(jit.FLAT) is False
    with precompile.ahead_enabled():
        assert jit.request_ahead(jit.FLAT) is True  # started (here: before)
        assert jit.request_ahead("vomkit.effects") is False  # only flat variants unawaited
    assert jit.request_ahead(jit.FLAT) is False and jit.starter() is None
    assert started == [jit.FLAT]


def test_the_cli_starts_vom_volumes_compile_only_for_that_operator(tmp_path, monkeypatch):
    asked = []
    monkeypatch.setattr(precompile, "compile_ahead", lambda group, say=None: asked.append(group))
    args = ["render", "--sample", "phantom", "--size", "16x16", "-q"]
    assert main([*args, "--occlusion", "vom-volume", "-o", str(tmp_path / "a.png")]) == 0
    assert asked[:2] == ["vomkit.effects", "vomkit.occlusion.volume_field"]  # before the load
    asked.clear()
    assert main([*args, "--occlusion", "hbao", "-o", str(tmp_path / "b.png")]) == 0
    assert asked == ["vomkit.effects"]


def test_the_viewer_starts_vom_volumes_compile_at_the_cast_and_the_api_does_not(monkeypatch):
    import vomkit
    from vomkit.params import VicinityParams
    from vomkit.viewer import worker

    asked = []
    monkeypatch.setattr(precompile, "compile_ahead", lambda group, say=None: asked.append(group))
    monkeypatch.setattr(worker, "compile_ahead", lambda group, say=None: asked.append(group))
    vol = vomkit.sample(32)
    vomkit.render(vol, size=(16, 16), vicinity=VicinityParams(operator="vom-volume"))
    assert asked == []  # a library call asks for nothing
    w = worker.RenderWorker(vol, lambda result: None)
    scene = vomkit.Scene(size=(16, 16), vicinity=VicinityParams(operator="vom-volume"))
    w._buffers(scene)
    assert asked == ["vomkit.occlusion.volume_field"]
    asked.clear()
    w._buffers(vomkit.Scene(size=(16, 16), vicinity=VicinityParams(operator="hbao")))
    assert asked == []
