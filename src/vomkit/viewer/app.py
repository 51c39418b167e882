"""The trame layer of ``vomkit view``: widgets, state sync, and the remote-controlled area.

trame-rca pitfalls with a CPU renderer, and what this module does about each:

- its scheduler calls the window's render *on the server's event loop*: here the RCA window
  only hands over the last finished frame; :class:`~vomkit.viewer.worker.RenderWorker`
  renders on its own thread and the encoded frame is pushed back on the loop with
  ``call_soon_threadsafe``; the latest request wins, nothing queues up;
- it forwards page-wide key events to the view and renders after every event: the adapter is
  told not to render on interaction, key events are ignored, and renders are requested
  explicitly when the camera or a parameter changes;
- its default event throttle (25 ms) and target fps (30) cap the frame rate: the scheduler is
  replaced by :class:`_Bridge` (no fps cap) and the client's throttle is set to 10 ms;
- the first frame is 300x300 until the resize event: frames are rendered at the chosen
  viewport size, whatever size the area last reported, and the area is sized to it.

Access: every HTTP request and the WebSocket upgrade pass :mod:`~vomkit.viewer.access`
(Host, Origin, token) first; "save PNG" / "save scene" write only plain file names into
the output folder fixed at launch (:mod:`~vomkit.viewer.saving`); every UI value is checked
by :func:`~vomkit.viewer.state.scene_from_ui` before a scene reaches the worker.

Downloads use trame's client helper ``utils.download(name, content, type)``: the button calls
a server trigger that returns the PNG bytes or the scene JSON, and the browser saves them.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import sys
import time
import webbrowser
from typing import Any

import numpy as np

from ..errors import VomkitError
from ..jit import compile_notices
from ..outputs import png_bytes, write_png
from ..scene import Scene, save_scene, scene_json
from ..volume import Volume
from .access import TOKEN_PARAM, exposure_warning, is_loopback, make_policy, mount
from .interaction import CameraController, check_event
from .layout import AREA_NAME, DOWNLOAD_PNG, DOWNLOAD_SCENE, build_layout
from .messages import bound_messages
from .saving import OutputFolder
from .state import (
    DISPLAY_MODES,
    OPERATOR_TITLES,
    VIEWPORT_SIZES,
    check_display,
    scene_from_ui,
    structure_items,
    tf_items,
    ui_from_scene,
)
from .worker import RenderResult, RenderWorker

JPEG_QUALITY = {True: 75, False: 95}  # interactive, still


def encode_jpeg(image: np.ndarray, interactive: bool) -> tuple[bytes, dict]:
    """(h, w, 3) uint8 -> JPEG bytes and the meta trame-rca's image display expects."""
    from PIL import Image

    quality = JPEG_QUALITY[bool(interactive)]
    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=quality)
    h, w = image.shape[:2]
    meta = {
        "type": "image/jpeg",
        "codec": "",
        "w": w,
        "h": h,
        "st": int(time.time() * 1000),
        "key": "key",
        "quality": quality,
    }
    return buf.getvalue(), meta


class _Area:
    """The window trame-rca's adapter talks to (``RemoteControlledAreaProtocol``)."""

    def __init__(self, app: ViewerApp):
        self._app = app

    @property
    def img_cols_rows(self):
        img = self._app.last_image
        if img is None:
            img = np.zeros((1, 1, 3), np.uint8)
        return img, img.shape[1], img.shape[0]

    def process_resize_event(self, width: int, height: int) -> None:
        try:  # only reported: frames are rendered at the chosen viewport size
            self._app.area_size = (int(width), int(height))
        except (TypeError, ValueError, OverflowError):
            pass

    def process_interaction_event(self, event: dict) -> None:
        self._app.on_interaction(event)


class _Bridge:
    """Stands in for trame-rca's image scheduler: no render on the loop, no fps cap.

    ``schedule_render`` (called by the adapter after a resize, i.e. when a client connects
    or the area changes size) re-sends the last frame, or asks for one.
    """

    def __init__(self, area: _Area, app: ViewerApp):
        self.rca = area
        self._app = app
        self.push = None
        self.target_fps = 0.0

    def set_push_callback(self, callback) -> None:
        self.push = callback

    def schedule_render(self) -> None:
        self._app.on_client_size()

    def update_quality(self, interactive=None, still=None) -> None:
        pass

    def reset(self) -> None:
        pass

    async def close(self) -> None:
        pass


def _valid(ui: dict[str, Any], app: ViewerApp) -> bool:
    """Whether ``ui`` makes a valid scene for ``app``."""
    try:
        scene_from_ui(ui, app.base, app.structures)
    except VomkitError:
        return False
    return True


def _backend_label(backend: str) -> str:
    """What the frames are rendered on, for the toolbar (never fails the viewer)."""
    try:
        from ..backends import backend_name

        return backend_name(backend)
    except Exception as e:  # noqa: BLE001 - a label, not a reason to stop
        return f"{backend} ({e.__class__.__name__})"


class ViewerApp:
    """One viewer: a volume, a starting scene, a trame server and a render worker."""

    def __init__(
        self,
        volume: Volume,
        scene: Scene | None = None,
        *,
        server=None,
        backend: str = "numba",
        output_dir: str = ".",
        png_name: str = "vomkit-view.png",
        scene_name: str = "vomkit-view.json",
    ):
        from trame.app import get_server
        from trame_rca.view_adapter import RcaViewAdapter

        self.volume = volume
        self.output = OutputFolder(output_dir)
        self.base = scene or Scene()
        self.structures = structure_items(volume)
        self.camera = self.base.camera
        self.home_camera = self.base.camera
        self.controller = CameraController(volume.bounds_world())
        self.server = server or get_server(f"vomkit-view-{id(self)}", client_type="vue3")
        self.state, self.ctrl = self.server.state, self.server.controller
        self.loop: asyncio.AbstractEventLoop | None = None
        self.last: RenderResult | None = None
        self.area_size: tuple[int, int] | None = None
        self._last_push = 0.0
        self._fps = 0.0
        self.pushed = 0

        self.worker = RenderWorker(
            volume, self._on_result_thread, encode=encode_jpeg, backend=backend
        )
        self._area = _Area(self)
        self._bridge = _Bridge(self._area, self)
        self.adapter = RcaViewAdapter(
            self._area, AREA_NAME, scheduler=self._bridge, do_schedule_render_on_interaction=False
        )

        ui = ui_from_scene(self.base, self.structures)
        self.ui_keys = tuple(ui)
        self.state.update(ui)
        self.state.update(
            {
                "trame__title": "vomkit view",
                "backend_name": _backend_label(backend),
                "tf_items": tf_items(self.base),
                "display_items": [{"title": t, "value": k} for k, t in DISPLAY_MODES.items()],
                "operator_items": [{"title": t, "value": k} for k, t in OPERATOR_TITLES.items()],
                "viewport_items": list(VIEWPORT_SIZES),
                "png_path": png_name,
                "scene_path": scene_name,
                "output_dir": str(self.output.path),
                "queued": 0,
                "message": "",
                "error": "",
                "stats": "",
                "camera_text": self._camera_text(),
                "frames": 0,
                "settled": False,
                "source": volume.source,
            }
        )
        self._good_ui = dict(ui)  # the last UI state that made a valid scene
        self._keep_error = False
        self.state.change(*self.ui_keys)(self._on_ui_change)
        self.ctrl.on_server_ready.add(self._on_ready)
        build_layout(self)
        # numba compiling on first use says so in the page (one line per kernel group).
        self._compiling = ""
        self._notices = contextlib.ExitStack()
        self._notices.enter_context(compile_notices(self._on_compile))
        self.worker.start()
        self.request()  # the first frame (and the JIT warm-up) while the page loads

    # -- scene -------------------------------------------------------------------------------

    def ui(self) -> dict[str, Any]:
        return {k: self.state[k] for k in self.ui_keys}

    def current_scene(self) -> Scene:
        return scene_from_ui(self.ui(), self.base, self.structures, camera=self.camera)

    def request(self, *, interactive: bool = False) -> None:
        ui = self.ui()
        try:
            scene = scene_from_ui(ui, self.base, self.structures, camera=self.camera)
            display = check_display(self.state.display)
        except VomkitError as e:
            self.state.error = str(e)
            self._revert(ui)
            return
        self._good_ui = ui
        if self._keep_error:
            self._keep_error = False  # the render after a revert keeps its message
        elif self.state.error:
            self.state.error = ""
        self.worker.submit(scene, display, interactive=interactive)
        self.state.queued = self.worker.queued()

    def _revert(self, ui: dict[str, Any]) -> None:
        """Put back the last good value of each key whose new value is refused (all changed
        keys when none is refused alone), so one bad value never leaves the viewer stuck."""
        good = self._good_ui
        changed = [k for k in ui if k in good and ui[k] != good[k]]
        bad = [k for k in changed if not _valid({**good, k: ui[k]}, self)]
        restore = {k: good[k] for k in (bad or changed)}
        if restore:
            self._keep_error = True
            self.state.update(restore)

    def _on_ui_change(self, **_):
        self.request()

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
        self.camera = camera
        self.request(interactive=phase == "move")
        with self.state:
            self.state.camera_text = self._camera_text()

    def reset_camera(self) -> None:
        self.camera = self.home_camera
        self.state.camera_text = self._camera_text()
        self.request()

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
        if self._compiling:  # the kernels are ready: the compile notice is done
            if self.state.message == self._compiling:
                self.state.message = ""
            self._compiling = ""
        now = time.perf_counter()
        dt = now - self._last_push
        self._last_push = now
        if dt < 1.0:
            self._fps = 1.0 / dt if self._fps == 0 else 0.7 * self._fps + 0.3 / dt
        h, w = result.image.shape[:2]
        cast = f"{result.raycast_s * 1000:.0f} ms" if result.recast else "kept"
        with self.state:
            self.state.stats = (
                f"ray casting {cast} · VOM {result.vom_s * 1000:.1f} ms · "
                f"{self._fps:.1f} fps · {w}x{h}"
            )
            self.state.frames = self.pushed
            self.state.settled = result.scale == 1.0 and self.worker.idle()
            self.state.queued = self.worker.queued()

    def _push(self, result: RenderResult) -> None:
        if result.payload is None:
            result.payload, result.meta = encode_jpeg(result.image, result.request.interactive)
        if self.adapter.streamer is not None:
            self.adapter.push(result.payload, result.meta)
            self.pushed += 1

    def on_client_size(self) -> None:
        """A client (re)connected or resized: give it the current frame."""
        if self.last is not None and self.worker.idle():
            self._push(self.last)
        else:
            self.request()

    def _on_ready(self, **_):
        self.loop = asyncio.get_event_loop()
        if self.last is not None:
            self._push(self.last)

    # -- saving -------------------------------------------------------------------------------

    def save_png(self) -> None:
        from trame.app import asynchronous

        asynchronous.create_task(self._save_png())

    async def _still_image(self) -> np.ndarray:
        """The current view at full resolution, (h, w, 3) uint8, rendered off the loop (kept
        buffers reused). Raises VomkitError."""
        scene = self.current_scene()
        display = check_display(self.state.display)
        loop = asyncio.get_running_loop()
        result = await loop.run_in_executor(None, self.worker.render_now, scene, display)
        if result.error:
            raise VomkitError(result.error)
        return result.image

    async def _save_png(self) -> None:
        try:
            path = self.output.target(self.state.png_path, ".png")
            image = await self._still_image()
            path = self.output.target(self.state.png_path, ".png")  # as it is now
            await asyncio.get_running_loop().run_in_executor(None, write_png, path, image)
            self.output.wrote(path)
            msg, err = f"wrote {path}", ""
        except (VomkitError, OSError) as e:
            msg, err = "", str(e)
        with self.state:
            self.state.message, self.state.error = msg, err

    def save_scene(self) -> None:
        try:
            path = self.output.target(self.state.scene_path, ".json")
            save_scene(self.current_scene(), path)
            self.output.wrote(path)
            self.state.message, self.state.error = f"wrote {path}", ""
        except (VomkitError, OSError) as e:
            self.state.message, self.state.error = "", str(e)

    async def download_png(self) -> bytes | None:
        """Trigger: the current view as PNG bytes for the browser (None, and the error shown,
        when it cannot be rendered)."""
        try:
            image = await self._still_image()
        except VomkitError as e:
            self.state.message, self.state.error = "", str(e)
            return None
        data = await asyncio.get_running_loop().run_in_executor(None, png_bytes, image)
        h, w = image.shape[:2]
        self.state.message, self.state.error = f"downloading {DOWNLOAD_PNG} ({w}x{h})", ""
        return data

    def download_scene(self) -> str | None:
        """Trigger: the current scene's JSON (what "save scene" writes) for the browser."""
        try:
            text = scene_json(self.current_scene())
        except VomkitError as e:
            self.state.message, self.state.error = "", str(e)
            return None
        self.state.message, self.state.error = f"downloading {DOWNLOAD_SCENE}", ""
        return text


def run_viewer(
    volume: Volume,
    scene: Scene | None = None,
    *,
    host: str = "127.0.0.1",
    port: int = 8080,
    open_browser: bool = True,
    backend: str = "numba",
    token: str | None = None,
    allow_origin: tuple[str, ...] = (),
    output_dir: str = ".",
) -> int:
    """Serve the viewer on ``http://host:port/`` until interrupted. Blocks.

    Requests pass :mod:`~vomkit.viewer.access`: Host and Origin must be an address of this
    viewer (the loopback names, the bound host, ``allow_origin``), and beyond loopback a
    token (``token``, or a random one printed in the URL) is required. Saved files go into
    ``output_dir``. Raises VomkitError on a bad option."""
    if port == 0:
        from .headless import free_port

        port = free_port()
    policy = make_policy(host, port, allow_origin, token)
    bound_messages()
    app = ViewerApp(volume, scene, backend=backend, output_dir=output_dir)
    shown = "127.0.0.1" if host in ("", "0.0.0.0", "::") else host
    shown = f"[{shown}]" if ":" in shown else shown
    query = f"?{TOKEN_PARAM}={policy.token}" if policy.token else ""
    url = f"http://{shown}:{port}/{query}"
    if not is_loopback(host):
        print(exposure_warning(host, str(app.output.path)), file=sys.stderr, flush=True)

    def announce(**_):
        print(f"vomkit view: serving {volume.source} at {url} (Ctrl+C to stop)", flush=True)
        if open_browser:
            webbrowser.open(url)

    app.ctrl.on_server_bind.add(lambda web_server, **_: mount(web_server, policy))
    app.ctrl.on_server_ready.add(announce)
    argv = sys.argv
    sys.argv = argv[:1]  # trame parses sys.argv for its own options: give it none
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


__all__ = ["DOWNLOAD_PNG", "DOWNLOAD_SCENE", "ViewerApp", "encode_jpeg", "run_viewer"]
