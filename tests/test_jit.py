"""The compile notices: one line per kernel group that numba really compiles."""

from __future__ import annotations

import numpy as np
from numba import njit

import vomkit
from vomkit import jit


def test_notice_names_the_group_and_its_time():
    line = jit.notice("vomkit.raycaster")
    assert line.startswith("compiling the ray caster for first use") and "about 6 s" in line


def test_groups_are_found_by_module():
    class Fake:
        def __init__(self, module):
            self.py_func = type("F", (), {"__module__": module})

    assert jit._group(Fake("vomkit.raycaster.numba_backend")) == "vomkit.raycaster"
    assert jit._group(Fake("vomkit.effects.numba_backend")) == "vomkit.effects"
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


def test_a_module_group_wins_over_its_package_and_has_its_own_marker(tmp_path, monkeypatch):
    class Fake:
        def __init__(self, module):
            self.py_func = type("F", (), {"__module__": module})

    group = "vomkit.occlusion.volume_field"
    assert jit._group(Fake(group)) == group
    assert jit._group(Fake("vomkit.occlusion.screen_space")) == "vomkit.occlusion"
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    assert jit.marker_path(group) != jit.marker_path("vomkit.occlusion")
    assert jit.marker_path(group).parent == tmp_path and group in jit.marker_path(group).name


def test_marks_need_a_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(jit, "_MARKED", set())
    monkeypatch.setenv("VOMKIT_CACHE_DIR", "none")
    jit.mark_compiled("vomkit.effects")
    assert jit.marker_path("vomkit.effects") is None and not jit.compiled("vomkit.effects")
    monkeypatch.setattr(jit, "_MARKED", set())
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    assert not jit.compiled("vomkit.effects")
    jit.mark_compiled("vomkit.effects")
    assert jit.compiled("vomkit.effects")


def test_without_a_starter_nothing_compiles_ahead_and_waiting_returns(monkeypatch):
    monkeypatch.setattr(jit, "_STARTER", [])
    assert jit.starter() is None and jit.request_ahead(jit.FLAT) is False
    jit.wait_ahead("vomkit.effects")  # nothing was started: returns at once
    asked, waited = [], []
    jit.set_starter(lambda group: asked.append(group) or True)
    try:
        assert jit.request_ahead(jit.FLAT) is True and asked == [jit.FLAT]
    finally:
        jit.set_starter(None)
    assert jit.request_ahead(jit.FLAT) is False
    jit.add_waiter("g", lambda: waited.append(1))
    jit.wait_ahead("g")
    jit.wait_ahead("g")  # a waiter runs once
    assert waited == [1]


def test_a_pre_integrated_cast_marks_its_own_variant_not_the_point_sampled_one(
    tmp_path, monkeypatch
):
    """The pre-integrated kernels are compiled apart from the point-sampled ones: a cast with
    ``preintegrate`` must not mark the point variants compiled (a later frame would then
    count on a kernel that is not in numba's cache)."""
    from vomkit import backends
    from vomkit.camera import Camera
    from vomkit.params import LightingParams, RaycastParams
    from vomkit.volume import volume_from_array

    monkeypatch.setattr(jit, "_MARKED", set())
    monkeypatch.setenv("VOMKIT_CACHE_DIR", str(tmp_path))
    ball = np.zeros((6, 6, 6), np.int16)
    ball[2:4, 2:4, 2:4] = 100
    tf = vomkit.TransferFunction(color_points=[(0, 1, 1, 1)],
                                 opacity_points=[(0, 0.0), (100, 0.8)])  # fmt: skip
    rp = RaycastParams(preintegrate=True, sample_distance=1.0)
    for lit in (True, False):
        backends._cast_cpu(volume_from_array(ball), tf, Camera(), (4, 4), raycast_params=rp,
                           lighting=LightingParams(enabled=lit))  # fmt: skip
    assert jit.compiled(jit.LIT + "-preintegrated") and jit.compiled(jit.FLAT + "-preintegrated")
    assert not jit.compiled(jit.LIT) and not jit.compiled(jit.FLAT)
    assert backends.ray_variant(LightingParams(), True, False) == jit.LIT
