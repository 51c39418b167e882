"""The render thread: one request slot (latest request wins), kept buffers, refinement.

The GUI submits a :class:`~vomkit.scene.Scene` whenever anything changes; the worker renders
the newest one and hands a :class:`RenderResult` to ``on_result`` *on the worker thread* (the
app moves it onto its event loop). Nothing queues up: a request submitted while a frame is
being rendered replaces any request still waiting.

- A scene whose ray-casting inputs (:func:`~vomkit.viewer.state.cast_key`) match kept
  buffers is only re-shaded (steps 2-6 of docs/method.md): no ray is cast for a VOM parameter
  change.
- Re-shading passes the frame's view geometry (``camera.view_geometry`` of the volume,
  camera and frame size, as :func:`~vomkit.render.render` does), so an occlusion operator
  and a size in mm shade exactly as ``vomkit render`` shades them.
- An *interactive* request (a drag, a wheel turn) renders at a reduced resolution chosen so
  that the ray casting fits ``interactive_budget_s``, with the VOM window sizes scaled along
  (a size in mm needs no scaling: the geometry of the smaller frame converts it).
  When no newer request has come ``refine_delay_s`` later, the same view is rendered again
  at full resolution.

The kernels release the GIL (``nogil``), so the server's event loop stays responsive.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..camera import view_geometry
from ..occlusion.volume_field import VolumeSource
from ..raycast import RayBuffers
from ..render import apply_effects, cast_scene
from ..scene import Scene
from ..volume import Volume
from .display import display_image, to_uint8
from .state import cast_key, cast_normals

#: Reduced resolutions tried while dragging, largest first.
INTERACTIVE_SCALES = (1.0, 1 / 2, 1 / 3, 1 / 4, 1 / 6, 1 / 8)

Encoder = Callable[[np.ndarray, bool], tuple[bytes, dict]]


def interactive_scale(
    seconds_per_ray: float, size: tuple[int, int], budget_s: float, min_edge: int = 32
) -> float:
    """The largest of :data:`INTERACTIVE_SCALES` whose ray casting of ``size`` (w, h) is
    expected to take at most ``budget_s``, without going under ``min_edge`` pixels."""
    w, h = size
    chosen = 1.0
    for s in INTERACTIVE_SCALES:
        if min(w, h) * s < min_edge:
            break
        chosen = s
        if seconds_per_ray * (w * s) * (h * s) <= budget_s:
            break
    return chosen


def scaled_scene(scene: Scene, scale: float) -> Scene:
    """``scene`` at ``scale`` times its resolution, VOM windows scaled to look the same (a
    vicinity ``size_mm`` stays: it is converted at the frame's own pixel size)."""
    if scale == 1.0:
        return scene
    w, h = scene.size
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    vic, halo = scene.vicinity, scene.halo
    return scene.replace(
        size=size,
        vicinity=replace(vic, size_px=max(1, round(vic.size_px * scale))),
        halo=replace(halo, size_px=max(1, round(halo.size_px * scale))),
    )


@dataclass(frozen=True, eq=False)
class RenderRequest:
    scene: Scene
    display: str = "final"
    interactive: bool = False
    seq: int = 0


@dataclass(eq=False)
class RenderResult:
    """A finished frame.

    Attributes:
        request: what was asked for.
        image: (h, w, 3) uint8, what the viewport shows (at ``scale`` times the resolution).
        scale: 1.0, or the reduced scale of an interactive frame.
        recast: whether rays were cast (False: kept buffers were re-shaded).
        raycast_s, vom_s, encode_s: seconds spent in each step (raycast_s 0 when kept).
        payload, meta: the encoded image and its description, when an encoder was given.
        error: a message instead of a frame when rendering failed.
    """

    request: RenderRequest
    image: np.ndarray | None = None
    scale: float = 1.0
    recast: bool = False
    raycast_s: float = 0.0
    vom_s: float = 0.0
    encode_s: float = 0.0
    payload: bytes | None = None
    meta: dict | None = None
    error: str | None = None
    finished: float = field(default_factory=time.perf_counter)


class RenderWorker:
    """Renders the newest submitted scene of one volume on a background thread."""

    def __init__(
        self,
        volume: Volume,
        on_result: Callable[[RenderResult], None],
        *,
        encode: Encoder | None = None,
        backend: str = "numba",
        refine_delay_s: float = 0.15,
        interactive_budget_s: float = 0.07,
        keep: int = 3,
    ):
        self.volume = volume
        self.on_result = on_result
        self.encode = encode
        self.backend = backend
        self.refine_delay_s = refine_delay_s
        self.interactive_budget_s = interactive_budget_s
        self._keep = keep
        self._cache: OrderedDict[tuple, RayBuffers] = OrderedDict()
        self._render_lock = threading.Lock()
        self._cond = threading.Condition()
        self._pending: RenderRequest | None = None
        self._refine: RenderRequest | None = None
        self._refine_at = 0.0
        self._busy = False
        self._closing = False
        self._seq = 0
        self.seconds_per_ray = 2e-6  # updated from every ray casting
        self.frames = 0
        self.casts = 0
        self._thread = threading.Thread(target=self._run, name="vomkit-render", daemon=True)

    # -- public API (any thread) ------------------------------------------------------------

    def start(self) -> RenderWorker:
        self._thread.start()
        return self

    def submit(self, scene: Scene, display: str = "final", *, interactive: bool = False) -> int:
        """Ask for a frame; replaces any request still waiting. Returns its sequence number."""
        with self._cond:
            self._seq += 1
            self._pending = RenderRequest(scene, display, interactive, self._seq)
            self._refine = None
            self._cond.notify()
            return self._seq

    def close(self, timeout: float = 5.0) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def idle(self) -> bool:
        """No request waiting, none being rendered, no refinement due."""
        with self._cond:
            return self._pending is None and self._refine is None and not self._busy

    def queued(self) -> int:
        """Requests waiting to be rendered: 0 or 1 (a new request replaces a waiting one)."""
        with self._cond:
            return int(self._pending is not None)

    def render_now(self, scene: Scene, display: str = "final") -> RenderResult:
        """Render ``scene`` at full resolution on the calling thread (kept buffers reused)."""
        return self._render(RenderRequest(scene, display, False, 0), encode=False)

    # -- the thread -------------------------------------------------------------------------

    def _next(self) -> RenderRequest | None:
        with self._cond:
            while not self._closing:
                if self._pending is not None:
                    req, self._pending = self._pending, None
                    self._busy = True
                    return req
                if self._refine is not None:
                    left = self._refine_at - time.perf_counter()
                    if left <= 0:
                        req, self._refine = self._refine, None
                        self._busy = True
                        return req
                    self._cond.wait(left)
                else:
                    self._cond.wait()
            return None

    def _run(self) -> None:
        while (req := self._next()) is not None:
            result = self._render(req, encode=True)
            with self._cond:
                self._busy = False
                if req.interactive and self._pending is None and result.error is None:
                    self._refine = replace(req, interactive=False)
                    self._refine_at = time.perf_counter() + self.refine_delay_s
            try:
                self.on_result(result)
            except Exception:  # noqa: BLE001 - a failing consumer must not kill the thread
                import traceback

                traceback.print_exc()

    def _buffers(self, scene: Scene) -> tuple[RayBuffers, VolumeSource, float]:
        key = cast_key(scene)
        kept = self._cache.get(key)
        if kept is not None:
            self._cache.move_to_end(key)
            return kept[0], kept[1], 0.0
        t0 = time.perf_counter()
        buffers, source = cast_scene(
            self.volume, scene, backend=self.backend, normals=cast_normals(scene)
        )
        dt = time.perf_counter() - t0
        self.casts += 1
        rays = scene.size[0] * scene.size[1]
        self.seconds_per_ray = 0.5 * self.seconds_per_ray + 0.5 * dt / max(rays, 1)
        self._cache[key] = (buffers, source)
        while len(self._cache) > self._keep:
            self._cache.popitem(last=False)
        return buffers, source, dt

    def _render(self, req: RenderRequest, *, encode: bool) -> RenderResult:
        scale = 1.0
        if req.interactive:
            scale = interactive_scale(
                self.seconds_per_ray, req.scene.size, self.interactive_budget_s
            )
        scene = scaled_scene(req.scene, scale)
        try:
            with self._render_lock:
                buffers, source, raycast_s = self._buffers(scene)
                t1 = time.perf_counter()
                final = None
                if req.display == "final":
                    final = apply_effects(
                        buffers, scene.vicinity, scene.halo, scene.background,
                        backend=self.backend,
                        geometry=view_geometry(self.volume, scene.camera, scene.size),
                        source=source,
                    )  # fmt: skip
                shown = display_image(req.display, buffers, final, scene.halo, scene.background)
                image = to_uint8(shown)
                vom_s = time.perf_counter() - t1
        except Exception as e:  # noqa: BLE001 - reported in the UI, the viewer goes on
            return RenderResult(request=req, error=f"{e.__class__.__name__}: {e}")
        payload = meta = None
        encode_s = 0.0
        if encode and self.encode is not None:
            t2 = time.perf_counter()
            payload, meta = self.encode(image, req.interactive)
            encode_s = time.perf_counter() - t2
        self.frames += 1
        return RenderResult(
            request=req,
            image=image,
            scale=scale,
            recast=raycast_s > 0,
            raycast_s=raycast_s,
            vom_s=vom_s,
            encode_s=encode_s,
            payload=payload,
            meta=meta,
        )
