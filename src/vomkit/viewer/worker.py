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
- An *interactive* request (a drag, a wheel turn, a slider or a curve point being moved)
  renders at a reduced level of detail, as VTK's and Slicer's interactive rendering does: a
  resolution chosen so that the ray casting fits ``interactive_budget_s``, with the VOM
  window sizes scaled along (a size in mm needs no scaling: the geometry of the smaller
  frame converts it), and :data:`INTERACTIVE_SAMPLING` times the ray step (opacity is
  corrected for the step, so the picture keeps its density). A change that only re-shades
  kept buffers stays at full resolution: it casts no ray.
- The full-quality frame of a view that stopped changing: the app asks for it at once when
  the interaction ends (the button or the slider let go, a typed value); while a button is
  held still, it starts by itself when no newer request has come ``refine_delay_s``
  (:data:`REFINE_DELAY_S`) after a reduced frame (a *refinement*). Either is the frame
  ``vomkit render`` makes of the same scene.
- A render a newer request supersedes stops (:func:`vomkit.pool.interruptible`: the ray
  caster asks between pieces of tiles): a reduced frame when the full-quality frame of the
  interaction's end is waiting, a refinement when any newer request is. Its frame is neither
  finished nor sent. A full-quality request for the frame in flight, or for the last frame
  when nothing else is waiting, is not rendered again.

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
from ..lazy import LazyVolume
from ..occlusion import OPERATORS
from ..occlusion.volume_field import VolumeSource
from ..pool import Interrupted, check_interrupt
from ..pool import interruptible as _interruptible
from ..precompile import compile_ahead
from ..raycaster import RayBuffers
from ..raycaster.streamed import reporting
from ..render import Frame, apply_effects, cast_scene
from ..scene import Scene
from ..volume import Volume
from .display import display_image, to_uint8
from .refine import REFINE_DELAY_S
from .state import cast_key, cast_normals

#: Reduced resolutions tried while dragging, largest first.
INTERACTIVE_SCALES = (1.0, 1 / 2, 1 / 3, 1 / 4, 1 / 6, 1 / 8)
#: The ray step of an interactive frame, times the scene's (at most the largest step).
INTERACTIVE_SAMPLING = 2.0
MAX_SAMPLE_DISTANCE = 4.0


#: ``encode(image, reduced)`` -> the bytes pushed to the page and their description.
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


#: The largest VOM window half-size (HaloParams / VicinityParams ``size_px``).
MAX_WINDOW_PX = 256


def scaled_scene(scene: Scene, scale: float) -> Scene:
    """``scene`` at ``scale`` times its resolution, VOM windows scaled to look the same (a
    vicinity ``size_mm`` stays: it is converted at the frame's own pixel size; a window is
    at most :data:`MAX_WINDOW_PX`)."""
    if scale == 1.0:
        return scene
    w, h = scene.size
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    vic, halo = scene.vicinity, scene.halo

    def window(px: int) -> int:
        return min(MAX_WINDOW_PX, max(1, round(px * scale)))

    return scene.replace(
        size=size,
        vicinity=replace(vic, size_px=window(vic.size_px)),
        halo=replace(halo, size_px=window(halo.size_px)),
    )


def coarse_scene(scene: Scene, sampling: float = INTERACTIVE_SAMPLING) -> Scene:
    """``scene`` with ``sampling`` times its ray step (at most :data:`MAX_SAMPLE_DISTANCE`),
    for interactive frames."""
    rc = scene.raycast_params
    step = min(MAX_SAMPLE_DISTANCE, rc.sample_distance * sampling)
    return scene.replace(raycast_params=replace(rc, sample_distance=step))


@dataclass(frozen=True, eq=False)
class RenderRequest:
    """What to render. ``refine``: the worker's own full-quality frame of a view held still;
    ``submitted``: ``time.perf_counter()`` when it was asked for."""

    scene: Scene
    display: str = "final"
    interactive: bool = False
    seq: int = 0
    refine: bool = False
    submitted: float = 0.0

    def same_picture(self, scene: Scene, display: str) -> bool:
        """Whether a full-quality frame of this request is the one of ``scene``, ``display``."""
        return self.display == display and self.scene == scene


def superseded(req: RenderRequest, reduced: bool, pending: RenderRequest | None) -> bool:
    """Whether the ``pending`` request makes the render of ``req`` (``reduced``: at a
    reduced level of detail) useless, so that it stops: any newer request supersedes a
    refinement; a full-quality one (the interaction ended) supersedes a reduced frame. A
    full-quality frame asked for is never stopped: while every frame is a full-quality one
    (level of detail off), some must be finished."""
    if pending is None:
        return False
    return req.refine or (reduced and not pending.interactive)


@dataclass(eq=False)
class RenderResult:
    """A finished frame.

    Attributes:
        request: what was asked for.
        image: (h, w, 3) uint8, what the viewport shows (at ``scale`` times the resolution).
        scale: 1.0, or the reduced scale of an interactive frame.
        reduced: whether the frame is at a reduced level of detail (resolution, ray step);
            a full-quality frame of the same request follows.
        recast: whether rays were cast (False: kept buffers were re-shaded).
        raycast_s, effects_s, encode_s: seconds spent in each step (raycast_s 0 when kept).
        payload, meta: the encoded image and its description, when an encoder was given.
        error: a message instead of a frame when rendering failed.
        frame: the full-quality :class:`~vomkit.render.Frame` (buffers, final image, view
            geometry, scene), as ``vomkit.render`` returns it, for a frame of the ``final``
            display at full quality; None otherwise.
        started, finished: ``time.perf_counter()`` when its rendering began and ended
            (``request.submitted``: when it was asked for).
    """

    request: RenderRequest
    image: np.ndarray | None = None
    scale: float = 1.0
    reduced: bool = False
    recast: bool = False
    raycast_s: float = 0.0
    effects_s: float = 0.0
    encode_s: float = 0.0
    payload: bytes | None = None
    meta: dict | None = None
    error: str | None = None
    frame: Frame | None = None
    started: float = 0.0
    finished: float = field(default_factory=time.perf_counter)


class RenderWorker:
    """Renders the newest submitted scene of one volume (in memory, or read by windows) on a
    background thread."""

    def __init__(
        self,
        volume: Volume | LazyVolume,
        on_result: Callable[[RenderResult], None],
        *,
        encode: Encoder | None = None,
        backend: str = "cpu",
        refine_delay_s: float = REFINE_DELAY_S,
        interactive_budget_s: float = 0.04,
        keep: int = 3,
    ):
        self.volume = volume
        self.on_result = on_result
        #: ``on_progress(done, total)``: the bricks cast so far of a frame of a volume read by
        #: windows (None: not reported).
        self.on_progress: Callable[[int, int], None] | None = None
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
        self._current: RenderRequest | None = None  # the request being rendered
        self._shown: RenderResult | None = None  # the last frame handed to on_result
        self._closing = False
        self._seq = 0
        #: Seconds per ray at a step of one voxel (a ray's cost goes as 1 / step), updated
        #: from every ray casting.
        # A volume read by windows: its first frames read bricks (a pessimistic start, so the
        # first frame is a reduced one, quick, from a coarse level).
        self.seconds_per_ray = 1e-4 if isinstance(volume, LazyVolume) else 1e-6
        self.frames = 0
        self.casts = 0
        #: Renders stopped because a newer request superseded them; requests not rendered
        #: because their frame was in flight or already shown.
        self.interrupted = 0
        self.skipped = 0
        self._thread = threading.Thread(target=self._run, name="vomkit-render", daemon=True)

    # -- public API (any thread) ------------------------------------------------------------

    def start(self) -> RenderWorker:
        self._thread.start()
        return self

    def submit(self, scene: Scene, display: str = "final", *, interactive: bool = False) -> int:
        """Ask for a frame; replaces any request still waiting. Returns its sequence number
        (a full-quality request for the frame being rendered at full quality, or for the
        last frame when nothing is rendered or waiting, returns that frame's number and
        leaves it be)."""
        with self._cond:
            if not interactive:
                same = self._same_as_current(scene, display)
                if same is not None:
                    self._pending = None
                    self._refine = None
                    self.skipped += 1
                    return same
            self._seq += 1
            self._pending = RenderRequest(
                scene, display, interactive, self._seq, submitted=time.perf_counter()
            )
            self._refine = None
            self._cond.notify()
            return self._seq

    def _same_as_current(self, scene: Scene, display: str) -> int | None:
        """The number of the full-quality frame of ``scene`` in flight (or, with nothing in
        flight or waiting, the last one shown), if there is one. Called holding the lock."""
        cur = self._current
        if self._busy and cur is not None:
            full = not cur.interactive or self._kept_key(cur.scene) is not None
            if full and cur.same_picture(scene, display):
                return cur.seq
            return None
        shown = self._shown
        if self._pending is None and shown is not None and not shown.reduced:
            if shown.request.same_picture(scene, display):
                return shown.request.seq
        return None

    def close(self, timeout: float = 5.0) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
        # closed from its own thread (a result callback whose window is gone): it ends on its
        # own after this result, as _closing says
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def idle(self) -> bool:
        """No request waiting, none being rendered, no refinement due."""
        with self._cond:
            return self._pending is None and self._refine is None and not self._busy

    def queued(self) -> int:
        """Requests waiting to be rendered: 0 or 1 (a new request replaces a waiting one)."""
        with self._cond:
            return int(self._pending is not None)

    def render_now(
        self, scene: Scene, display: str = "final", *, keep: bool = True
    ) -> RenderResult:
        """Render ``scene`` at full quality on the calling thread (kept buffers reused;
        ``keep=False``: a one-off frame, e.g. a large snapshot, whose buffers are not kept)."""
        return self._render(RenderRequest(scene, display, False, 0), encode=False, keep=keep)

    # -- the thread -------------------------------------------------------------------------

    def _next(self) -> RenderRequest | None:
        with self._cond:
            while not self._closing:
                if self._pending is not None:
                    req, self._pending = self._pending, None
                    self._busy, self._current = True, req
                    return req
                if self._refine is not None:
                    left = self._refine_at - time.perf_counter()
                    if left <= 0:
                        req, self._refine = self._refine, None
                        req = replace(req, submitted=time.perf_counter())
                        self._busy, self._current = True, req
                        return req
                    self._cond.wait(left)
                else:
                    self._cond.wait()
            return None

    def _superseded(self, req: RenderRequest, reduced: bool) -> bool:
        # one read of the slot, without the lock: it is replaced, never changed in place
        return superseded(req, reduced, self._pending)

    def _run(self) -> None:
        while (req := self._next()) is not None:
            result = self._render(req, encode=True, interruptible=True)
            with self._cond:
                self._busy, self._current = False, None
                if result is None:  # superseded: the newer request is waiting
                    self.interrupted += 1
                    continue
                if result.error is None:
                    self._shown = result
                if result.reduced and self._pending is None:
                    self._refine = replace(req, interactive=False, refine=True)
                    self._refine_at = time.perf_counter() + self.refine_delay_s
            try:
                self.on_result(result)
            except Exception:  # noqa: BLE001 - a failing consumer must not kill the thread
                import traceback

                traceback.print_exc()

    def _kept_key(self, scene: Scene) -> tuple | None:
        """The key of kept buffers that serve ``scene``: its own, or where it needs no normal
        buffer, those of the same cast with one. Called holding the lock or on the render
        thread."""
        key = cast_key(scene)
        if key in self._cache:
            return key
        with_normals = (True, *key[1:])
        return with_normals if not key[0] and with_normals in self._cache else None

    def _buffers(self, scene: Scene, keep: bool = True) -> tuple[RayBuffers, VolumeSource, float]:
        found = self._kept_key(scene)
        if found is not None:
            kept = self._cache[found]
            self._cache.move_to_end(found)
            return kept[0], kept[1], 0.0
        key = cast_key(scene)
        t0 = time.perf_counter()
        ahead = OPERATORS[scene.vicinity.operator].ahead if scene.vicinity.enabled else None
        if self.backend == "cpu" and ahead is not None:
            compile_ahead(ahead)  # on first use, the operator's kernels compile beside the cast
        with reporting(self.on_progress):  # bricks read for a volume read by windows
            buffers, source = cast_scene(
                self.volume, scene, backend=self.backend, normals=cast_normals(scene)
            )
        dt = time.perf_counter() - t0
        self.casts += 1
        if not keep:
            return buffers, source, dt
        rays = scene.size[0] * scene.size[1]
        per_ray = dt / max(rays, 1) * scene.raycast_params.sample_distance  # at a 1-voxel step
        self.seconds_per_ray = 0.5 * self.seconds_per_ray + 0.5 * per_ray
        self._cache[key] = (buffers, source)
        while len(self._cache) > self._keep:
            self._cache.popitem(last=False)
        return buffers, source, dt

    def _detail(self, req: RenderRequest) -> tuple[Scene, float]:
        """The scene to render for ``req`` and its scale: the request's own, or for an
        interactive request whose rays are not kept, the reduced level of detail."""
        if not req.interactive or self._kept_key(req.scene) is not None:
            return req.scene, 1.0
        coarse = coarse_scene(req.scene)
        per_ray = self.seconds_per_ray / coarse.raycast_params.sample_distance
        scale = interactive_scale(per_ray, req.scene.size, self.interactive_budget_s)
        return scaled_scene(coarse, scale), scale

    def _render(
        self, req: RenderRequest, *, encode: bool, keep: bool = True, interruptible: bool = False
    ) -> RenderResult | None:
        """The frame of ``req``; None when ``interruptible`` and a newer request superseded
        it (:meth:`_superseded`) before it was sent."""
        started = time.perf_counter()
        try:
            with self._render_lock:
                scene, scale = self._detail(req)
                reduced = scene is not req.scene
                if interruptible and (req.refine or reduced):
                    with _interruptible(lambda: self._superseded(req, reduced)):
                        result = self._frame(req, scene, scale, started, keep)
                else:
                    result = self._frame(req, scene, scale, started, keep)
        except Interrupted:
            return None
        except Exception as e:  # noqa: BLE001 - reported in the UI, the viewer goes on
            return RenderResult(request=req, error=f"{e.__class__.__name__}: {e}", started=started)
        if interruptible and (req.refine or reduced) and self._superseded(req, reduced):
            return None
        self.frames += 1
        if encode and self.encode is not None:
            t2 = time.perf_counter()
            result.payload, result.meta = self.encode(result.image, reduced)
            result.encode_s = time.perf_counter() - t2
        result.finished = time.perf_counter()
        return result

    def _frame(
        self, req: RenderRequest, scene: Scene, scale: float, started: float, keep: bool
    ) -> RenderResult:
        """Ray casting (or kept buffers), effects and display of ``scene`` for ``req``."""
        buffers, source, raycast_s = self._buffers(scene, keep)
        check_interrupt()
        t1 = time.perf_counter()
        final = frame = None
        if req.display == "final":
            geometry = view_geometry(self.volume, scene.camera, scene.size)
            final = apply_effects(
                buffers, scene.vicinity, scene.halo, scene.background,
                backend=self.backend, geometry=geometry, source=source,
            )  # fmt: skip
        shown = display_image(req.display, buffers, final, scene.halo, scene.background)
        image = to_uint8(shown)
        effects_s = time.perf_counter() - t1
        if final is not None and scene is req.scene:
            frame = Frame(
                color=buffers.color, depth=buffers.depth, ids=buffers.ids, image=final,
                vicinity=scene.vicinity, halo=scene.halo, background=scene.background,
                timings={"raycast": raycast_s, "effects": effects_s}, backend=self.backend,
                geometry=geometry, normal=buffers.normal, source=source, scene=scene,
            )  # fmt: skip
        return RenderResult(
            request=req,
            image=image,
            scale=scale,
            reduced=scene is not req.scene,
            recast=raycast_s > 0,
            raycast_s=raycast_s,
            effects_s=effects_s,
            frame=frame,
            started=started,
        )
