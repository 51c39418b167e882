"""The backend table: names, aliases, ``auto``, and each backend's pair of passes."""

from __future__ import annotations

import numpy as np
import pytest

import vomkit
from vomkit import backends
from vomkit.backends import BACKENDS, CHOICES, backend_name, resolve_backend
from vomkit.camera import Camera
from vomkit.errors import ParameterError
from vomkit.params import HaloParams, VicinityParams


@pytest.fixture(scope="module")
def phantom() -> vomkit.Volume:
    return vomkit.sample(48)


def test_table_names_and_aliases():
    assert CHOICES == ("auto", "cpu", "gl", "reference")
    assert resolve_backend("cpu") is BACKENDS["cpu"]
    assert resolve_backend("numba") is BACKENDS["cpu"]  # the older names
    assert resolve_backend("numpy") is BACKENDS["reference"]
    assert resolve_backend("auto").name in ("cpu", "gl")
    with pytest.raises(ParameterError, match="unknown backend 'metal'; choose one of auto, cpu"):
        resolve_backend("metal")


def test_auto_is_cpu_without_hardware_gl(monkeypatch):
    import vomkit.gl

    monkeypatch.setattr(vomkit.gl, "hardware_gl", lambda: False)
    assert resolve_backend("auto").name == "cpu"
    monkeypatch.setattr(vomkit.gl, "hardware_gl", lambda: True)
    assert resolve_backend("auto").name == "gl"


def test_backend_names_in_words():
    assert backend_name("cpu").startswith("cpu (numba, ")
    assert backend_name("reference") == "reference (the slow numpy oracle)"


def test_cpu_and_reference_pairs_agree(phantom):
    tf = vomkit.preset("ct-bone")
    cam = Camera(azimuth=30)
    cpu = vomkit.raycast(phantom, tf, cam, (24, 20), backend="cpu")
    ref = vomkit.raycast(phantom, tf, cam, (24, 20), backend="reference")
    np.testing.assert_allclose(cpu.depth, ref.depth, atol=1e-5)
    vicinity, halo = VicinityParams(size_px=3), HaloParams(size_px=4)
    a = backends.shade("cpu", cpu, vicinity, halo, (1.0, 1.0, 1.0))
    b = backends.shade("reference", cpu, vicinity, halo, (1.0, 1.0, 1.0))
    np.testing.assert_allclose(a, b, atol=2e-6)
    assert a.shape == (20, 24, 3) and a.dtype == np.float32


def test_a_term_goes_to_a_backend_that_takes_it(phantom, monkeypatch):
    """A backend whose effects pass takes no operator term has such frames shaded on the CPU."""
    buffers = vomkit.raycast(phantom, vomkit.preset("ct-bone"), Camera(), (16, 16))
    term = np.full((16, 16), 0.5, dtype=np.float32)
    calls = []

    def no_term(*args):
        calls.append(len(args))
        return np.zeros((16, 16, 3), np.float32)

    fake = backends.Backend("fake", BACKENDS["cpu"].raycast, no_term, False, "test")
    monkeypatch.setitem(BACKENDS, "fake", fake)
    v, h = VicinityParams(), HaloParams(enabled=False)
    with_term = backends.shade("fake", buffers, v, h, (1.0, 1.0, 1.0), vicinity_term=term)
    assert calls == [] and with_term.max() > 0  # ran on the CPU, not the fake
    backends.shade("fake", buffers, v, h, (1.0, 1.0, 1.0))
    assert calls == [6]


def test_old_keyword_names_warn(phantom):
    tf = vomkit.preset("ct-bone")
    with pytest.warns(DeprecationWarning, match="raycast_params"):
        old = vomkit.raycast(phantom, tf, Camera(), (8, 8), params=vomkit.RaycastParams())
    with pytest.warns(DeprecationWarning, match="lighting"):
        vomkit.raycast(phantom, tf, Camera(), (8, 8), shading=vomkit.LightingParams())
    new = vomkit.raycast(phantom, tf, Camera(), (8, 8), raycast_params=vomkit.RaycastParams())
    np.testing.assert_array_equal(old.depth, new.depth)
    with pytest.raises(TypeError, match="unexpected keyword"):
        vomkit.raycast(phantom, tf, Camera(), (8, 8), colour=1)
