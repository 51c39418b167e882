"""The viewer on a volume read by windows: a reduced first frame, then the full-quality one
equal to ``vomkit.render``; the bricks it loads said in the page; drags from coarser levels."""

from __future__ import annotations

import time

import numpy as np
import pytest
from _helpers import Collector

import vomkit
import vomkit.memory
from vomkit import lazy
from vomkit.scene import Scene
from vomkit.viewer.display import to_uint8
from vomkit.viewer.worker import RenderWorker


class _Store:
    """An array read by windows (not the in-memory array store)."""

    def __init__(self, array):
        self.array, self.shape, self.dtype, self.chunks = array, array.shape, array.dtype, (32,) * 3

    def read(self, box):
        return np.ascontiguousarray(self.array[box])


def _pyramid(volume, n: int = 3) -> lazy.LazyVolume:
    levels, data, affine = [], volume.data.astype(np.float32), volume.affine
    labels = volume.labels
    first = lazy.Level(_Store(volume.data), volume.affine, _Store(labels))
    for _ in range(1, n):
        z, y, x = (s // 2 * 2 for s in data.shape)
        data = data[:z, :y, :x].reshape(z // 2, 2, y // 2, 2, x // 2, 2).mean(axis=(1, 3, 5))
        labels = labels[:z:2, :y:2, :x:2]
        shift = np.eye(4)
        shift[:3, 3] = 0.5
        affine = affine @ shift @ np.diag([2.0, 2.0, 2.0, 1.0])
        levels.append(lazy.Level(_Store(data.astype(np.int16)), affine.copy(), _Store(labels)))
    return lazy.LazyVolume((first, *levels), structures=volume.structures, source="big")


@pytest.fixture(scope="module")
def big():
    return _pyramid(vomkit.sample(96))


def test_the_worker_renders_a_volume_read_by_windows_and_says_what_it_loads(big):
    got = Collector()
    worker = RenderWorker(big, got)
    seen = []
    worker.on_progress = lambda done, total: seen.append((done, total))
    scene = Scene(size=(96, 96), transfer_function="ct-bone")
    try:
        with vomkit.memory.limit_memory(6_000_000):
            worker.start()
            worker.submit(scene, interactive=True)  # a reduced frame, then the refined one
            results = got.wait(2, timeout=120)
            want = vomkit.render(big, scene)
    finally:
        worker.close()
    first, refined = results[0], results[1]
    assert first.reduced and not refined.reduced
    assert first.image.shape[0] < 96  # fewer rays: a coarser level
    assert np.array_equal(refined.image, to_uint8(want.image))
    assert seen and all(0 < d <= t for d, t in seen)
    finals = [d for d, t in seen if d == t]
    assert len(finals) >= 2  # every frame counted its bricks to the end


def test_the_viewer_starts_on_a_volume_read_by_windows(big):
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    pytest.importorskip("trame_rca", reason="the viewer extra is not installed")
    from vomkit.viewer.app import ViewerApp

    submitted = []
    real = RenderWorker.submit

    def spy(self, *a, **k):
        submitted.append(k)
        return real(self, *a, **k)

    RenderWorker.submit = spy
    try:
        app = ViewerApp(big, Scene(size=(64, 64)))
    finally:
        RenderWorker.submit = real
    try:
        assert submitted[0] == {"interactive": True}  # the first frame: reduced
        hist = app.state.curve_histogram
        assert sum(hist["counts"]) > 0 and hist["hi"] > hist["lo"]
        deadline = time.monotonic() + 120
        while (app.last is None or app.last.reduced) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert app.last is not None and not app.last.reduced
    finally:
        app.close()


def test_the_loading_line_waits_for_a_slow_frame_and_clears(big, monkeypatch):
    pytest.importorskip("trame", reason="the viewer extra is not installed")
    pytest.importorskip("trame_rca", reason="the viewer extra is not installed")
    from vomkit.viewer import app as app_module

    monkeypatch.setattr(app_module, "PROGRESS_AFTER_S", 0.0)
    app = app_module.ViewerApp(big, Scene(size=(64, 64)))
    try:
        app._on_progress(1, 5)
        app._on_progress(2, 5)
        assert app.state.message == "loading the scan: 2 of 5 bricks"
        monkeypatch.setattr(app_module, "PROGRESS_AFTER_S", 60.0)
        app._on_progress(1, 5)
        app._on_progress(3, 5)  # a fast frame says nothing
        assert app.state.message == "loading the scan: 2 of 5 bricks"
    finally:
        app.close()
