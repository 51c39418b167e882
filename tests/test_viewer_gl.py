"""The viewer's render worker on the gl backend: what ``vomkit view --backend gl`` renders.

The worker casts and shades on the render thread's behalf (every GL call goes to the thread
that owns the EGL context), at a reduced level of detail while dragging, and its still
frame is ``vomkit.render``'s frame of the same scene with ``backend="gl"``, pixel for pixel:
the same shaders on the same inputs. Runs on whatever EGL device is present (Mesa llvmpipe
here, at tiny sizes) and skips with the reason where none is.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("moderngl", reason="moderngl is not installed (pip install 'vomkit[gl]')")

from _helpers import Collector  # noqa: E402

import vomkit  # noqa: E402
from vomkit.camera import Camera  # noqa: E402
from vomkit.gl import GlUnavailableError, gl_context  # noqa: E402
from vomkit.params import HaloParams, VicinityParams  # noqa: E402
from vomkit.scene import Scene  # noqa: E402
from vomkit.viewer.area import encode_frame  # noqa: E402
from vomkit.viewer.display import to_uint8  # noqa: E402
from vomkit.viewer.worker import RenderWorker  # noqa: E402

try:
    gl_context()
except GlUnavailableError as e:  # pragma: no cover - depends on the machine
    pytest.skip(f"no EGL device: {e}", allow_module_level=True)

pytestmark = pytest.mark.gl

TIMEOUT_S = 60.0


@pytest.fixture(scope="module")
def small():
    return vomkit.sample(32)


@pytest.fixture
def worker(small):
    out = Collector()
    w = RenderWorker(small, out, encode=encode_frame, backend="gl", refine_delay_s=0.05)
    w.start()
    try:
        yield w, out
    finally:
        w.close()


def rendered(volume, scene: Scene) -> np.ndarray:
    return to_uint8(vomkit.render(volume, scene, backend="gl").image)


SCENE = Scene(
    size=(96, 64),
    camera=Camera(azimuth=35, elevation=15),
    vicinity=VicinityParams(size_px=6, factor=3.0),
    halo=HaloParams(size_px=5),
)


def test_a_drag_on_gl_ends_on_renders_frame(small, worker):
    w, out = worker
    w.seconds_per_ray = 1.0  # pretend casting is slow: the smallest reduced scale
    w.submit(SCENE, interactive=True)
    fast, still = out.wait(2)
    assert fast.error is None and still.error is None, (fast.error, still.error)
    assert fast.reduced and fast.scale == 1 / 2 and fast.image.shape == (32, 48, 3)
    assert fast.meta["type"] == "image/jpeg"
    assert not still.reduced and still.recast and still.image.shape == (64, 96, 3)
    assert still.meta["type"] == "image/png"
    assert np.array_equal(still.image, rendered(small, SCENE))


def test_a_reshade_on_gl_casts_nothing_and_is_renders_frame(small, worker):
    w, out = worker
    w.submit(SCENE)
    first = out.wait(1)[0]
    assert first.error is None and first.recast
    changed = SCENE.replace(halo=HaloParams(size_px=9), vicinity=VicinityParams(size_px=3))
    w.submit(changed, interactive=True)  # a slider moved: kept buffers, full resolution
    kept = out.wait(2)[1]
    assert kept.error is None and not kept.recast and not kept.reduced
    assert w.casts == 1
    want = rendered(small, changed)
    assert np.array_equal(kept.image, want)
    assert not np.array_equal(kept.image, first.image)


def test_a_full_quality_request_after_reduced_ones_on_gl_is_renders_frame(small, worker):
    """Reduced frames superseded by the frame of the interaction's end (stopped between
    the cast and the effects, or finished before it came): the last frame is the still one."""
    w, out = worker
    w.seconds_per_ray = 1.0
    for azimuth in (10, 20, 30):
        w.submit(SCENE.replace(camera=Camera(azimuth=azimuth)), interactive=True)
    end = SCENE.replace(camera=Camera(azimuth=40))
    seq = w.submit(end)
    with out.cond:
        assert out.cond.wait_for(
            lambda: any(r.request.seq == seq and not r.reduced for r in out.results), TIMEOUT_S
        )
    last = next(r for r in out.results if r.request.seq == seq and not r.reduced)
    assert last.error is None and last.image.shape == (64, 96, 3)
    assert np.array_equal(last.image, rendered(small, end))


def test_the_jitter_texture_of_a_former_frame_size_is_released():
    """A drag switches the frame size (reduced, then full quality) at every release; GL frees
    nothing by itself (moderngl's default), so the texture of the former size must be."""
    from vomkit.gl.context import on_gl_thread
    from vomkit.gl.raycast import RaycastPass

    def sizes():
        rays = RaycastPass(gl_context())
        first = rays.jitter_texture(40, 30)
        again = rays.jitter_texture(40, 30)
        other = rays.jitter_texture(20, 15)
        states = first is again, type(first.mglo).__name__, type(other.mglo).__name__
        other.release()
        return states

    kept, first, other = on_gl_thread(sizes)
    assert kept  # the same size: the same texture
    assert first == "InvalidObject" and other != "InvalidObject"


def test_vom_volume_in_the_viewer_on_gl_is_renders_frame_with_the_gpus_term(
    small, worker, monkeypatch
):
    from vomkit.occlusion import volume_field

    w, out = worker
    w.submit(SCENE)
    assert out.wait(1)[0].error is None
    # choosing vom-volume casts once more (for the normal buffer), and its term comes from
    # the GPU: the CPU's term kernel never runs
    calls = []
    monkeypatch.setattr(volume_field, "_term_kernel", lambda *a: calls.append(a))
    volume = SCENE.replace(vicinity=VicinityParams(operator="vom-volume", size_mm=6.0))
    w.submit(volume)  # a full frame: interactive, the new cast would be a reduced one
    got = out.wait(2)[1]
    assert got.error is None and got.recast and w.casts == 2
    assert calls == []
    monkeypatch.undo()
    want = rendered(small, volume)
    assert np.array_equal(got.image, want)
    cpu = to_uint8(vomkit.render(small, volume, backend="cpu").image)
    assert np.abs(got.image.astype(int) - cpu).max() <= 2
    assert not np.array_equal(got.image, out.results[0].image)
