"""The trame layer of ``vomkit view``: the controller between the page and the render worker.

:class:`ViewerApp` holds the state the page shows, turns every change into a
:class:`~vomkit.scene.Scene` (:func:`~vomkit.viewer.state.scene_from_ui`) for the
:class:`~vomkit.viewer.worker.RenderWorker`, and pushes the finished frames to the page's
remote-controlled area (:mod:`~vomkit.viewer.area`, where trame-rca's pitfalls are listed).

- The picture fills its area: the page reports the area's size and ``devicePixelRatio``,
  and with ``viewport`` :data:`~vomkit.viewer.state.FIT` frames are rendered at that size
  times the ratio (capped by ``pixel_ratio_cap``), so the camera's aspect is the area's.
- While the camera is dragged, a slider's thumb or a curve point is moved (state
  ``dragging``), frames are requested at a reduced level of detail; the full-quality frame
  is asked for as soon as the interaction ends (the button released, the thumb or point let
  go: the page says so), and follows by itself when the view is held still
  (``refine_delay_s``). "level of detail" off renders every frame at full quality.
- Each full-quality frame's timing is in state ``frame_timing`` (JSON, shown hidden in
  ``.vk-timing`` for scripts and benchmarks/bench_viewer.py): what asked for it (``end``:
  the interaction's end; ``refine``: the view held still; ``move``: a move that only
  re-shades kept buffers; ``change``: any other change), when (wall-clock ms) it was asked
  for, started and pushed, and its ray casting, effects, encoding and push in ms.
- The orientation letters (:mod:`~vomkit.viewer.orientation`) follow every camera change.
- The crop box: three range sliders (:mod:`~vomkit.viewer.cropping`) over the volume's
  extent, starting from the scene's crop; "reset crop" crops nothing.

Access: every connection passes :mod:`~vomkit.viewer.connections` (a header timeout, caps
per address and in all), every HTTP request and the WebSocket upgrade
:mod:`~vomkit.viewer.access` (Host, Origin, token; headers that keep other sites from
framing the page); every message a client sends passes the page's
:class:`~vomkit.viewer.gate.Gate` (its calls, its state keys and their types,
:mod:`~vomkit.viewer.keys`), and each client has a bounded outbox of its own
(:mod:`~vomkit.viewer.transport`). "save" writes only plain file names into the output
folder fixed at launch (:mod:`~vomkit.viewer.saving`, :mod:`~vomkit.viewer.exports`);
every UI value is checked by :func:`~vomkit.viewer.state.scene_from_ui` (and
:mod:`~vomkit.viewer.values`) before a scene reaches the worker.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import sys
import time
import webbrowser
from typing import Any

import numpy as np

from ..crop import crop_bounds
from ..errors import ParameterError, VomkitError
from ..jit import compile_notices
from ..lazy import LazyVolume
from ..precompile import ahead_enabled
from ..render import tf_data
from ..scene import Scene
from ..transfer import looks_like_hu
from ..volume import Volume
from .access import TOKEN_PARAM, exposure_warning, is_loopback, make_policy, mount
from .area import encode_frame, make_adapter
from .cropping import crop_sliders
from .curve import histogram
from .exports import DOWNLOAD_PNG, DOWNLOAD_SCENE, DOWNLOAD_SNAPSHOT, Exports
from .gate import Gate
from .interaction import CameraController, check_event
from .keys import writable_kinds
from .layout import AREA_NAME, build_layout
from .logs import bound_logs, loop_errors
from .orientation import AXIS_VIEWS, axis_view, edge_letters
from .refine import REFINE_DELAY_S
from .saving import OutputFolder
from .state import (
    DISPLAY_MODES,
    FIT,
    OPERATOR_TITLES,
    PIXEL_RATIO_CAPS,
    check_display,
    check_pixel_ratio_cap,
    fit_size,
    resolved_transfer_functions,
    scene_from_ui,
    shift_unit,
    slider_ranges,
    structure_items,
    tf_items,
    ui_from_scene,
    viewport_items,
)
from .transport import guard, install
from .values import flag
from .worker import RenderResult, RenderWorker

#: What trame's server is started with in place of the command line (it parses
#: ``sys.argv``): no permessage-deflate on the websocket, whose frames are PNG and JPEG
#: already (deflating each again cost the server's loop and the page 3 to 4 ms a 512x512
#: still frame, benchmarks/LOG.md).
TRAME_ARGS = ("--no-ws-compress",)
#: Seconds between two updates of the page's error line by refused client changes.
REFUSAL_INTERVAL_S = 0.5
#: A frame of a volume read by windows says it is loading once it has taken this long.
PROGRESS_AFTER_S = 0.3


def _backend_label(backend: str) -> str:
    """What the frames are rendered on, for the toolbar (never fails the viewer)."""
    try:
        from ..backends import backend_name

        return backend_name(backend)
    except Exception as e:  # noqa: BLE001 - a label, not a reason to stop
        return f"{backend} ({e.__class__.__name__})"


def _points(tf) -> list[list[float]]:
    return [list(p) for p in tf.opacity_points]


class ViewerApp(Exports):
    """One viewer: a volume, a starting scene, a trame server and a render worker.

    ``fit``: frames fill the page's picture area (``vomkit view`` without ``--size``);
    otherwise they have the scene's size.
    """

    def __init__(
        self,
        volume: Volume,
        scene: Scene | None = None,
        *,
        server=None,
        backend: str = "cpu",
        output_dir: str = ".",
        png_name: str = "vomkit-view.png",
        scene_name: str = "vomkit-view.json",
        snapshot_name: str = "vomkit-snapshot.png",
        fit: bool = False,
        refine_delay_s: float = REFINE_DELAY_S,
    ):
        from trame.app import get_server

        self.volume = volume
        self.output = OutputFolder(output_dir)
        self.base = scene or Scene()
        self.structures = structure_items(volume)
        self.camera = self.base.camera
        self.home_camera = self.base.camera
        self.corners = volume.bounds_world()
        self.controller = CameraController(self.corners)
        self.server = server or get_server(f"vomkit-view-{id(self)}", client_type="vue3")
        self.state, self.ctrl = self.server.state, self.server.controller
        self.loop: asyncio.AbstractEventLoop | None = None
        self.last: RenderResult | None = None
        #: The picture area as the page last reported it: CSS width, height, pixel ratio.
        self.area: tuple[float, float, float] | None = None
        self._last_push = 0.0
        self._fps = 0.0
        self.pushed = 0
        #: What asked for each recent request (its sequence number -> "end" or "change").
        self._causes: dict[int, str] = {}
        self._epoch = time.time() - time.perf_counter()  # perf_counter -> wall clock

        self.worker = RenderWorker(
            volume, self._on_result_thread, encode=encode_frame, backend=backend,
            refine_delay_s=refine_delay_s,
        )  # fmt: skip
        self.adapter = make_adapter(self, AREA_NAME)
        sample = tf_data(volume)  # a volume read by windows: its coarsest level, or slices of it
        self.transfer_functions = resolved_transfer_functions(self.base, sample)
        self.ranges = slider_ranges(self.base)
        self.shift_unit = shift_unit(looks_like_hu(sample))
        self.crop_sliders = crop_sliders(crop_bounds(volume), self.base.crop)

        ui = ui_from_scene(
            self.base, self.structures, fit=fit, transfer_functions=self.transfer_functions,
            crop=self.crop_sliders,
        )  # fmt: skip
        self.ui_keys = tuple(ui)
        self._preset = ui["preset"]
        self.state.update(ui)
        self.state.update(
            {
                "trame__title": "vomkit view",
                "backend_name": _backend_label(backend),
                "tf_items": tf_items(self.base),
                "display_items": [{"title": t, "value": k} for k, t in DISPLAY_MODES.items()],
                "operator_items": [{"title": t, "value": k} for k, t in OPERATOR_TITLES.items()],
                "viewport_items": viewport_items(self.base),
                "pixel_ratio_items": list(PIXEL_RATIO_CAPS),
                "png_path": png_name,
                "scene_path": scene_name,
                "snapshot_path": snapshot_name,
                "snapshot_edge": 2048,
                "output_dir": str(self.output.path),
                "queued": 0,
                "message": "",
                "error": "",
                "stats": "",
                "camera_text": self._camera_text(),
                "orient": edge_letters(self.camera, self.corners),
                "frame_size": list(self.base.size),
                "frames": 0,
                "settled": False,
                "frame_timing": "",
                "dragging": False,
                "source": volume.source,
                "tf_shift": self.transfer_functions[self._preset].shift,
                "curve_histogram": histogram(volume),
                "curve_edited": False,
                "crop_ranges": self.crop_sliders.state(),
                "level_of_detail": True,
            }
        )
        self._good_ui = dict(ui)  # the last UI state that made a valid scene
        self._good_view = {"display": self.state.display, "level_of_detail": True}
        self._keep_error = False
        self._refusal, self._refusal_shown, self._refusal_timer = "", -math.inf, None
        self.state.change(*self.ui_keys)(self._on_ui_change)
        self.state.change("dragging")(self._on_dragging)
        self.ctrl.on_server_ready.add(self._on_ready)
        build_layout(self)
        #: What a client may send: the page's calls, state keys and their kinds.
        self.gate = Gate(
            kinds=writable_kinds(self.ui_keys, self.structures),
            area=AREA_NAME,
            has_trigger=lambda name: self.ctrl.trigger_fn(name) is not None,
        )
        guard(self.server, self.gate, self._on_refused)
        # numba compiling on first use says so in the page (one line per kernel group).
        self._compiling = ""
        self._notices = contextlib.ExitStack()
        self._notices.enter_context(compile_notices(self._on_compile))
        self._notices.enter_context(ahead_enabled())  # kernels compile beside the first frames
        self.worker.on_progress = self._on_progress
        self.worker.start()
        # The first frame (and the JIT warm-up) while the page loads; of a volume read by
        # windows, a reduced one first (a coarse level, few bricks), refined when it is shown.
        self.request(interactive=isinstance(volume, LazyVolume))

    # -- scene -------------------------------------------------------------------------------

    def ui(self) -> dict[str, Any]:
        return {k: self.state[k] for k in self.ui_keys}

    def fitted_size(self) -> tuple[int, int] | None:
        """The frame size that fills the picture area (None until the page reports it)."""
        if self.area is None:
            return None
        w, h, ratio = self.area
        try:
            cap = check_pixel_ratio_cap(self.state.pixel_ratio_cap)
        except ParameterError:
            cap = 1.0
        return fit_size(w, h, ratio, cap)

    def scene_for(self, ui: dict[str, Any]) -> Scene:
        """The scene ``ui`` shows with the current camera and area; ParameterError."""
        return scene_from_ui(
            ui, self.base, self.structures, camera=self.camera, fitted=self.fitted_size(),
            transfer_functions=self.transfer_functions, crop=self.crop_sliders,
        )  # fmt: skip

    def current_scene(self) -> Scene:
        return self.scene_for(self.ui())

    def dragging(self) -> bool:
        """Whether the page says a slider thumb or a curve point is being moved."""
        return self.state.dragging is True

    def level_of_detail(self) -> bool:
        """Whether frames are reduced while moving (the page's switch, a boolean)."""
        return flag({"level_of_detail": self.state.level_of_detail}, "level_of_detail")

    def request(self, *, interactive: bool = False, cause: str = "change") -> None:
        """Ask the worker for the frame of the current UI state (``cause``: ``"end"`` when
        an interaction ended, for ``frame_timing``)."""
        ui = self.ui()
        try:
            scene = self.scene_for(ui)
            display = check_display(self.state.display)
            lod = self.level_of_detail()
        except VomkitError as e:
            self.state.error = str(e)
            self._revert(ui)
            return
        interactive = interactive and lod
        self._good_ui = ui
        self._good_view = {"display": display, "level_of_detail": lod}
        if self._keep_error:
            self._keep_error = False  # the render after a revert keeps its message
        elif self.state.error:
            self.state.error = ""
        shown = self.transfer_functions.get(ui["preset"])
        self.state.curve_edited = shown is not None and ui["opacity_points"] != _points(shown)
        self.state.frame_size = list(scene.size)
        seq = self.worker.submit(scene, display, interactive=interactive)
        if seq not in self._causes:  # a request for the frame in flight keeps its cause
            self._causes[seq] = cause
            while len(self._causes) > 16:
                del self._causes[next(iter(self._causes))]
        self.state.queued = self.worker.queued()

    def _valid(self, ui: dict[str, Any]) -> bool:
        try:
            self.scene_for(ui)
        except VomkitError:
            return False
        return True

    def _revert(self, ui: dict[str, Any]) -> None:
        """Put back the last good value of each key whose new value is refused (all changed
        keys when none is refused alone), so one bad value never leaves the viewer stuck."""
        good = self._good_ui
        changed = [k for k in ui if k in good and ui[k] != good[k]]
        bad = [k for k in changed if not self._valid({**good, k: ui[k]})]
        restore = {k: good[k] for k in (bad or changed)}
        # the display and the level-of-detail switch are not scene values: checked apart
        view = self._good_view
        if self.state.level_of_detail is not True and self.state.level_of_detail is not False:
            restore["level_of_detail"] = view["level_of_detail"]
        try:
            check_display(self.state.display)
        except VomkitError:
            restore["display"] = view["display"]
        if restore:
            self._keep_error = True
            self.state.update(restore)

    def _on_refused(self, lines: list[str]) -> None:
        """A client's state changes were refused (and put back on its page): say so, at
        most every :data:`REFUSAL_INTERVAL_S` (the latest refusal), so that a client
        sending junk cannot make every page redraw its message line without pause."""
        more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
        self._refusal = lines[0] + more
        if self._refusal_timer is not None:
            return
        wait = self._refusal_shown + REFUSAL_INTERVAL_S - time.monotonic()
        if wait <= 0 or self.loop is None:
            self._show_refusal()
        else:
            self._refusal_timer = self.loop.call_later(wait, self._show_refusal)

    def _show_refusal(self) -> None:
        self._refusal_timer = None
        self._refusal_shown = time.monotonic()
        with self.state:
            self.state.error = self._refusal

    def _on_ui_change(self, **_):
        preset = self.state.preset
        known = isinstance(preset, str) and preset in self.transfer_functions
        if known and preset != self._preset:
            # Another transfer function: the curve editor shows its own points.
            self._preset = preset
            tf = self.transfer_functions[preset]
            self.state.opacity_points = _points(tf)
            self.state.tf_shift = tf.shift
        self.request(interactive=self.dragging())

    def _on_dragging(self, **_):
        if not self.dragging():
            self.request(cause="end")  # let go: the full-quality frame now

    def reset_curve(self) -> None:
        """Put back the opacity points of the chosen transfer function."""
        tf = self.transfer_functions.get(self.state.preset)
        if tf is not None:
            self.state.opacity_points = _points(tf)

    def reset_crop(self) -> None:
        """Crop nothing: each crop slider back to its two ends."""
        self.state.update(self.crop_sliders.full())

    # -- the picture area --------------------------------------------------------------------

    def on_area_size(self, width: float, height: float, ratio: float) -> None:
        """The page reported the picture area (checked by ``area.check_area_size``): CSS
        pixels and ``devicePixelRatio``. A fitted frame of another size is rendered (at a
        reduced level of detail first while the window is being resized)."""
        before = self.fitted_size()
        self.area = (width, height, ratio)
        if self.state.viewport == FIT and self.fitted_size() != before:
            with self.state:
                self.request(interactive=before is not None)
        else:
            self.on_client_size()

    # -- interaction -------------------------------------------------------------------------

    def on_interaction(self, event: dict) -> None:
        try:
            camera, phase = self.controller.handle(check_event(event), self.camera)
        except VomkitError as e:
            with self.state:
                self.state.error = str(e)
            return
        if phase is None:
            return  # key events, presses, moves without a button: no render
        with self.state:
            self._set_camera(camera, interactive=phase == "move", cause=phase)

    def _set_camera(self, camera, *, interactive: bool = False, cause: str = "change") -> None:
        self.camera = camera
        self.request(interactive=interactive, cause=cause)
        self.state.camera_text = self._camera_text()
        self.state.orient = edge_letters(camera, self.corners)

    def reset_camera(self) -> None:
        self._set_camera(self.home_camera)

    def view_from(self, side: str) -> None:
        """Look from one of the six sides of :data:`~vomkit.viewer.orientation.AXIS_VIEWS`."""
        if not isinstance(side, str) or side not in AXIS_VIEWS:
            self.state.error = f"no axis view {str(side)[:40]!r}"
            return
        self._set_camera(axis_view(self.camera, side))

    def _camera_text(self) -> str:
        c = self.camera
        return (
            f"azimuth {c.azimuth:.1f}°, elevation {c.elevation:.1f}°, zoom {c.zoom:.2f}, "
            f"pan {c.pan[0]:.1f}, {c.pan[1]:.1f} mm"
        )

    # -- frames: worker thread -> event loop -> browser -------------------------------------

    @property
    def last_image(self) -> np.ndarray | None:
        return None if self.last is None else self.last.image

    def close(self) -> None:
        """Stop the render worker and the compile notices."""
        self.worker.close()
        self._notices.close()

    def _on_compile(self, line: str) -> None:
        """A kernel group started compiling (on the worker's thread): show it in the page."""
        self._compiling = line
        loop = self.loop
        if loop is None or loop.is_closed():
            self.state.message = line  # before the server runs: shown on the first load
            return
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(self._show_message, line)

    def _on_progress(self, done: int, total: int) -> None:
        """A frame of a volume read by windows cast ``done`` of its ``total`` bricks (on the
        worker's thread): said in the page while a frame takes long."""
        now = time.perf_counter()
        if done == 1:
            self._cast_started = now
        if now - getattr(self, "_cast_started", now) < PROGRESS_AFTER_S or done == total:
            return
        line = f"loading the scan: {done} of {total} bricks"
        self._loading = line
        loop = self.loop
        if loop is None or loop.is_closed():
            self.state.message = line
            return
        with contextlib.suppress(RuntimeError):
            loop.call_soon_threadsafe(self._show_message, line)

    def _show_message(self, line: str) -> None:
        with self.state:
            self.state.message = line

    def _on_result_thread(self, result: RenderResult) -> None:
        loop = self.loop
        if loop is None or loop.is_closed():
            if result.error is None:
                self.last = result  # pushed when a client connects
            return
        with contextlib.suppress(RuntimeError):  # loop closed while shutting down
            loop.call_soon_threadsafe(self._deliver, result)

    def _deliver(self, result: RenderResult) -> None:
        if result.error is not None:
            with self.state:
                self.state.error = result.error
            return
        self.last = result
        self._push(result)
        if not result.reduced:
            self.state.frame_timing = json.dumps(self.frame_timing(result, time.perf_counter()))
        if self._compiling:  # the kernels are ready: the compile notice is done
            if self.state.message == self._compiling:
                self.state.message = ""
            self._compiling = ""
        loading = getattr(self, "_loading", "")
        if loading and self.state.message == loading:  # the frame is in: loading is done
            self.state.message = ""
        now = time.perf_counter()
        dt = now - self._last_push
        self._last_push = now
        if dt < 1.0:
            self._fps = 1.0 / dt if self._fps == 0 else 0.7 * self._fps + 0.3 / dt
        h, w = result.image.shape[:2]
        cast = f"{result.raycast_s * 1000:.0f} ms" if result.recast else "kept"
        detail = " (reduced)" if result.reduced else ""
        with self.state:
            self.state.stats = (
                f"ray casting {cast} · effects {result.effects_s * 1000:.1f} ms · "
                f"{self._fps:.1f} fps · {w}x{h}{detail}"
            )
            self.state.frames = self.pushed
            self.state.settled = not result.reduced and self.worker.idle()
            self.state.queued = self.worker.queued()

    def frame_timing(self, result: RenderResult, pushed: float) -> dict[str, Any]:
        """When a frame was asked for, started and pushed (wall-clock ms, comparable with a
        browser's ``performance.timeOrigin + performance.now()`` on the same machine), what
        asked for it, and the ms of each step."""
        req = result.request
        cause = "refine" if req.refine else self._causes.get(req.seq, "change")

        def wall_ms(t: float) -> float:
            return round((t + self._epoch) * 1000.0, 2)

        return {
            "seq": req.seq,
            "cause": cause,
            "asked": wall_ms(req.submitted),
            "started": wall_ms(result.started),
            "pushed": wall_ms(pushed),
            "wait_ms": round((result.started - req.submitted) * 1000.0, 2),
            "raycast_ms": round(result.raycast_s * 1000.0, 2),
            "effects_ms": round(result.effects_s * 1000.0, 2),
            "encode_ms": round(result.encode_s * 1000.0, 2),
            "push_ms": round((pushed - result.finished) * 1000.0, 2),
            "bytes": len(result.payload or b""),
            "frames": self.pushed,
            "interrupted": self.worker.interrupted,
        }

    def _push(self, result: RenderResult) -> None:
        if result.payload is None:
            result.payload, result.meta = encode_frame(result.image, result.reduced)
        if self.adapter.streamer is not None:
            self.adapter.push(result.payload, result.meta)
            self.pushed += 1

    def on_client_size(self) -> None:
        """A client (re)connected: give it the current frame."""
        if self.last is not None and self.worker.idle():
            self._push(self.last)
        else:
            self.request()

    def _on_ready(self, **_):
        self.loop = asyncio.get_event_loop()
        self.loop.set_exception_handler(loop_errors(bound_logs()))
        if self.last is not None:
            self._push(self.last)


def run_viewer(
    volume: Volume,
    scene: Scene | None = None,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    open_browser: bool = True,
    backend: str = "cpu",
    token: str | None = None,
    allow_origin: tuple[str, ...] = (),
    output_dir: str = ".",
    fit: bool = True,
    refine_delay_s: float = REFINE_DELAY_S,
) -> int:
    """Serve the viewer on ``http://host:port/`` until interrupted. Blocks.

    Requests pass :mod:`~vomkit.viewer.access`: Host and Origin must be an address of this
    viewer (the loopback names, the bound host, ``allow_origin``), and beyond loopback a
    token (``token``, or a random one printed in the URL) is required. Saved files go into
    ``output_dir``. ``fit``: frames fill the page's picture area (else the scene's size).
    ``refine_delay_s``: how long a view held still (button down) waits for its full-quality
    frame. Raises VomkitError on a bad option."""
    if port == 0:
        from .headless import free_port

        port = free_port()
    policy = make_policy(host, port, allow_origin, token)
    install()
    bound_logs()
    app = ViewerApp(
        volume, scene, backend=backend, output_dir=output_dir, fit=fit,
        refine_delay_s=refine_delay_s,
    )  # fmt: skip
    shown = "127.0.0.1" if host in ("", "0.0.0.0", "::") else host
    shown = f"[{shown}]" if ":" in shown else shown
    query = f"?{TOKEN_PARAM}={policy.token}" if policy.token else ""
    url = f"http://{shown}:{port}/{query}"
    if not is_loopback(host):
        print(exposure_warning(host, str(app.output.path)), file=sys.stderr, flush=True)

    announced = []

    def announce(**_):
        if announced:  # once: the server starts once
            return
        announced.append(url)
        print(f"vomkit view: serving {volume.source} at {url} (Ctrl+C to stop)", flush=True)
        if open_browser:
            webbrowser.open(url)

    app.ctrl.on_server_bind.add(lambda web_server, **_: mount(web_server, policy))
    app.ctrl.on_server_ready.add(announce)
    argv = sys.argv
    sys.argv = [*argv[:1], *TRAME_ARGS]  # trame parses sys.argv for its own options
    try:
        app.server.start(
            port=port,
            host=host,
            open_browser=False,
            show_connection_info=False,
            timeout=0,
            disable_logging=True,
            backend="aiohttp",
        )
    finally:
        sys.argv = argv
        app.close()
    return 0


__all__ = [
    "DOWNLOAD_PNG",
    "DOWNLOAD_SCENE",
    "DOWNLOAD_SNAPSHOT",
    "ViewerApp",
    "encode_frame",
    "run_viewer",
]
