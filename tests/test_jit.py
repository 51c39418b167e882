"""The compile notices: one line per kernel group that numba really compiles."""

from __future__ import annotations

import subprocess
import sys

from numba import njit

from vomkit import jit


def test_notice_names_the_group_and_its_time():
    line = jit.notice("vomkit.raycast")
    assert line.startswith("compiling the ray caster for first use") and "about 6 s" in line


def test_groups_are_found_by_module():
    class Fake:
        def __init__(self, module):
            self.py_func = type("F", (), {"__module__": module})

    assert jit._group(Fake("vomkit.raycast.numba_backend")) == "vomkit.raycast"
    assert jit._group(Fake("vomkit.vom.numba_backend")) == "vomkit.vom"
    assert jit._group(Fake("vomkit.vomx")) is None
    assert jit._group(Fake("numpy")) is None and jit._group(None) is None


def test_a_compile_is_announced_once_and_a_foreign_one_not(monkeypatch):
    said = []

    def fresh(x):
        return x + 1

    kernel = njit(fresh)
    monkeypatch.setitem(jit.GROUPS, "tests", ("a test kernel", 1))
    monkeypatch.setattr(fresh, "__module__", "tests.test_jit")
    with jit.compile_notices(said.append) as announced:
        assert kernel(1) == 2
        assert kernel(1.5) == 2.5  # a second compile of the same group: no second line
    assert said == ["compiling a test kernel for first use (once per machine): "
                    "about 1 s"] and announced == {"tests"}  # fmt: skip
    other = njit(lambda x: x * 2)
    with jit.compile_notices(said.append):
        assert other(3) == 6
    assert len(said) == 1
    kernel(2)  # outside the block: no listener left behind
    assert len(said) == 1


def test_the_cli_says_it_compiles_on_a_cold_cache_and_is_quiet_on_a_warm_one(tmp_path):
    env_cold = {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "VOMKIT_CACHE_DIR": str(tmp_path)}
    cmd = [sys.executable, "-c",
           "from vomkit.cli import main; import sys; sys.exit(main(sys.argv[1:]))",
           "render", "--sample", "phantom", "--size", "16x16", "--no-halo", "--no-vicinity",
           "-o", str(tmp_path / "a.png")]  # fmt: skip
    import os

    env = {**os.environ, **env_cold}
    cold = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert cold.returncode == 0, cold.stderr
    assert "compiling the ray caster for first use" in cold.stderr
    # The effects compiled in a second process, beside the ray caster, and are marked so.
    assert "compiling the VOM effects for first use" in cold.stderr
    assert "in a second process" in cold.stderr
    assert list(tmp_path.glob("compiled-vomkit.vom-*"))
    warm = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert warm.returncode == 0 and "compiling" not in warm.stderr
    # The first flat frame: the shaded kernel under a neutral light, no compile here, while
    # a second process compiles the flat variant; once marked, the flat kernel gives the
    # same picture.
    flat = [*cmd[:-2], "--no-lighting", "-o"]
    first = subprocess.run([*flat, str(tmp_path / "f1.png")], capture_output=True, text=True,
                           env=env, timeout=600)  # fmt: skip
    assert first.returncode == 0 and "compiling" not in first.stderr, first.stderr
    import time

    deadline = time.monotonic() + 300
    while not list(tmp_path.glob("compiled-vomkit.raycast.flat-[0-9a-f]*")):
        assert time.monotonic() < deadline, "the flat variant was not compiled ahead"
        time.sleep(0.5)
    later = subprocess.run([*flat, str(tmp_path / "f2.png")], capture_output=True, text=True,
                           env=env, timeout=600)  # fmt: skip
    assert later.returncode == 0 and "compiling" not in later.stderr, later.stderr
    assert (tmp_path / "f1.png").read_bytes() == (tmp_path / "f2.png").read_bytes()


def test_ahead_of_time_compile_is_skipped_without_a_cache_folder_or_when_marked(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("VOMKIT_CACHE_DIR", "none")
    assert jit.compile_ahead("vomkit.vom") is False and "vomkit.vom" not in jit._AHEAD
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(jit, "_MARKED", set())
    assert not jit.compiled("vomkit.vom")
    jit.mark_compiled("vomkit.vom")
    assert jit.compiled("vomkit.vom") and jit.compile_ahead("vomkit.vom") is False
    jit.wait_ahead("vomkit.vom")  # nothing running: returns at once


def test_a_module_group_wins_over_its_package_and_has_its_own_marker(tmp_path, monkeypatch):
    class Fake:
        def __init__(self, module):
            self.py_func = type("F", (), {"__module__": module})

    group = "vomkit.occlusion.volume_field"
    assert jit._group(Fake(group)) == group
    assert jit._group(Fake("vomkit.occlusion.screen_space")) == "vomkit.occlusion"
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    assert jit._marker(group) != jit._marker("vomkit.occlusion")
    assert jit._marker(group).parent == tmp_path and group in jit._marker(group).name


def test_an_ahead_compile_is_said_once_in_the_open_notices(tmp_path, monkeypatch):
    group = "vomkit.occlusion.volume_field"
    started = []

    class Proc:
        def __init__(self, cmd, **kw):
            started.append(cmd)

        def wait(self, timeout=None):
            return 0

    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(jit, "_MARKED", set())
    monkeypatch.setattr(jit.subprocess, "Popen", Proc)
    said = []
    with jit.compile_notices(said.append) as announced:
        assert jit.compile_ahead(group) is True and jit.compile_ahead(group) is False
    jit.wait_ahead(group)
    assert group not in jit._AHEAD
    assert said == [jit.notice(group) + ", in a second process"] and group in announced
    assert len(started) == 1 and "volume_field import compile_now" in started[0][-1]


def test_the_cli_starts_vom_volumes_compile_only_for_that_operator(tmp_path, monkeypatch):
    from vomkit.cli import main

    asked = []
    monkeypatch.setattr(jit, "compile_ahead", lambda group, say=None: asked.append(group))
    args = ["render", "--sample", "phantom", "--size", "16x16", "-q"]
    assert main([*args, "--occlusion", "vom-volume", "-o", str(tmp_path / "a.png")]) == 0
    assert asked[:2] == ["vomkit.vom", "vomkit.occlusion.volume_field"]  # before the load
    assert set(asked) == {"vomkit.vom", "vomkit.occlusion.volume_field"}
    asked.clear()
    assert main([*args, "--occlusion", "hbao", "-o", str(tmp_path / "b.png")]) == 0
    assert asked == ["vomkit.vom"]


def test_the_api_and_the_viewer_start_vom_volumes_compile_at_the_cast(monkeypatch):
    # render() and the viewer's worker both cast through cast_scene, which asks for the
    # term kernel's ahead compile before the rays are cast, for vom-volume only.
    import vomkit
    from vomkit.params import VicinityParams

    asked = []
    monkeypatch.setattr(jit, "compile_ahead", lambda group, say=None: asked.append(group))
    vol = vomkit.sample(32)
    vomkit.render(vol, size=(16, 16), vicinity=VicinityParams(operator="vom-volume"))
    assert asked == ["vomkit.occlusion.volume_field"]
    asked.clear()
    vomkit.render(vol, size=(16, 16), vicinity=VicinityParams(operator="hbao"))
    vomkit.render(vol, size=(16, 16),
                  vicinity=VicinityParams(operator="vom-volume", enabled=False))  # fmt: skip
    vomkit.render(vol, size=(16, 16), vicinity=VicinityParams(operator="vom-volume"),
                  backend="reference")  # fmt: skip
    assert asked == []
