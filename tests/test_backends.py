"""The backend table: names, ``auto``, and each backend's pair of passes."""

from __future__ import annotations

import numpy as np
import pytest

import vomkit
from vomkit import backends
from vomkit.backends import (
    BACKENDS,
    Backend,
    backend_name,
    choices,
    register_backend,
    resolve_backend,
)
from vomkit.camera import Camera
from vomkit.effects.inputs import EffectsInput
from vomkit.errors import ParameterError
from vomkit.params import HaloParams, VicinityParams
from vomkit.render import apply_effects


@pytest.fixture(scope="module")
def phantom() -> vomkit.Volume:
    return vomkit.sample(48)


def test_table_names_and_choices():
    assert choices() == ("auto", "cpu", "gl", "reference")
    assert resolve_backend("cpu") is BACKENDS["cpu"]
    assert resolve_backend("auto").name in ("cpu", "gl")
    for gone in ("numba", "numpy", "metal"):
        with pytest.raises(ParameterError, match=f"unknown backend '{gone}'; choose one of auto"):
            resolve_backend(gone)
    assert BACKENDS["gl"].own_terms == {"vom", "vom-volume"}
    assert BACKENDS["cpu"].own_terms == BACKENDS["reference"].own_terms == {"vom"}


def test_the_viewer_defaults_to_a_backend_of_the_table_and_offers_its_choices():
    import inspect

    from vomkit.cli import build_parser
    from vomkit.viewer.worker import RenderWorker

    worker_default = inspect.signature(RenderWorker).parameters["backend"].default
    assert worker_default == "cpu" and worker_default in BACKENDS
    view = build_parser().parse_args(["view"])
    assert view.backend == "auto"
    for name in choices():
        assert build_parser().parse_args(["view", "--backend", name]).backend == name
    with pytest.raises(SystemExit):
        build_parser().parse_args(["view", "--backend", "numba"])  # not a backend
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    from vomkit.viewer.app import ViewerApp, run_viewer

    for entry in (ViewerApp, run_viewer):
        assert inspect.signature(entry).parameters["backend"].default == "cpu"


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
    a = apply_effects(cpu, vicinity, halo, backend="cpu")
    b = apply_effects(cpu, vicinity, halo, backend="reference")
    np.testing.assert_allclose(a, b, atol=2e-6)
    assert a.shape == (20, 24, 3) and a.dtype == np.float32


def _recording_backend(own_terms: frozenset[str]):
    """A backend whose effects pass records its input and hands it to the reference."""
    seen = []

    def effects(inp: EffectsInput) -> np.ndarray:
        seen.append(inp)
        return BACKENDS["reference"].effects(inp)

    backend = Backend("recording", BACKENDS["cpu"].raycast, effects, "test", own_terms)
    return backend, seen


@pytest.mark.parametrize("operator", ["vom", "hbao", "vom-clamped"])
def test_an_operator_term_is_the_backends_own_or_comes_as_a_darkening(
    phantom, monkeypatch, operator
):
    """The pipeline names no operator: a backend's own terms reach its effects pass without a
    darkening; every other operator's term arrives as one."""
    buffers = vomkit.raycast(phantom, vomkit.preset("ct-bone"), Camera(), (16, 16))
    v, h = VicinityParams(operator=operator, size_mm=4.0), HaloParams(enabled=False)
    for own in (frozenset({"vom"}), frozenset({"vom", "hbao", "vom-clamped"})):
        backend, seen = _recording_backend(own)
        monkeypatch.setitem(BACKENDS, backend.name, backend)
        image = apply_effects(buffers, v, h, backend=backend.name)
        (inp,) = seen
        assert (inp.darkening is None) == (operator in own)
        assert inp.vicinity.size_mm is None and inp.vicinity.size_px >= 1  # mm -> window
        assert inp.radius_mm == 4.0
        if operator not in own:
            assert np.array_equal(image, apply_effects(buffers, v, h, backend="reference"))


def test_register_backend_refuses_a_taken_name(monkeypatch):
    backend, _ = _recording_backend(frozenset({"vom"}))
    monkeypatch.setattr(backends, "BACKENDS", dict(BACKENDS))
    register_backend(backend)
    assert "recording" in backends.choices()
    with pytest.raises(ParameterError, match="exists already"):
        register_backend(backend)
    with pytest.raises(ParameterError, match="exists already"):
        register_backend(Backend("auto", backend.raycast, backend.effects, "x"))


def test_old_keyword_names_are_refused(phantom):
    tf = vomkit.preset("ct-bone")
    with pytest.raises(TypeError, match="params"):
        vomkit.raycast(phantom, tf, Camera(), (8, 8), params=vomkit.RaycastParams())
    with pytest.raises(TypeError, match="shading"):
        vomkit.raycast(phantom, tf, Camera(), (8, 8), shading=vomkit.LightingParams())
