"""``vomkit.show``: the viewer of ``vomkit view`` in a notebook's output cell.

:func:`show` builds the same :class:`~vomkit.viewer.app.ViewerApp` as ``vomkit view`` and
serves it from the kernel, on 127.0.0.1 at a free port, on a thread of its own with its own
event loop (so the cell returns at once and the kernel stays free). The output cell holds an
``<iframe>`` of that page. Every request passes the same checks as ``vomkit view`` on
loopback (:mod:`~vomkit.viewer.access`: the ``Host`` and ``Origin`` headers must name this
viewer), so another web page open in the browser cannot drive it; only a notebook served
from this machine may frame the page. The browser must run on the kernel's machine (or
reach its port through an SSH tunnel).

:attr:`Viewer.scene` reads the :class:`~vomkit.scene.Scene` the page shows now and sets it
(every control moves to it). Where the viewer cannot run (its packages are missing, or the
code runs outside a Jupyter kernel) :func:`show` says why in one line and shows the still
picture of the scene; :attr:`Viewer.scene` then re-renders that picture when set.
"""

from __future__ import annotations

import asyncio
import contextlib
import html
import sys
import threading
from concurrent.futures import TimeoutError as FutureTimeout
from importlib.util import find_spec
from pathlib import Path
from typing import Any

from ..errors import VomkitError
from ..progress import in_notebook
from ..render import Frame, render
from ..scene import Scene
from ..volume import Volume
from . import VIEWER_PACKAGES

#: Seconds :func:`show` waits for the server to listen, and a scene change to be applied.
START_TIMEOUT_S = 60.0
CALL_TIMEOUT_S = 10.0
#: The packages the live viewer needs in a notebook (``pip install 'vomkit[notebook]'``).
NOTEBOOK_PACKAGES = {**VIEWER_PACKAGES, "ipykernel": "ipykernel"}


def why_still(*, notebook: bool | None = None) -> str | None:
    """Why the live viewer cannot run here (one line), or None when it can."""
    missing = [pip for mod, pip in NOTEBOOK_PACKAGES.items() if find_spec(mod) is None]
    if missing:
        return f"the viewer needs {', '.join(missing)}: pip install 'vomkit[notebook]'"
    if not (in_notebook() if notebook is None else notebook):
        return "the interactive viewer runs in a Jupyter notebook (this is not one)"
    return None


class Viewer:
    """A viewer in a notebook (see the module). ``url``: the page (None for a still)."""

    def __init__(self, volume: Volume, scene: Scene, *, height: int = 720):
        self.volume = volume
        self.height = int(height)
        self.url: str | None = None
        self.reason: str | None = None
        self.frame: Frame | None = None
        self._scene = scene
        self._app = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None

    # -- the live page -------------------------------------------------------------------------

    @property
    def live(self) -> bool:
        """Whether the interactive page is being served."""
        return self._thread is not None and self._thread.is_alive()

    def start(self, *, backend: str = "auto", output_dir: str = ".") -> Viewer:
        """Serve the page on 127.0.0.1 (a free port); returns once it listens. Raises
        VomkitError when it does not start within :data:`START_TIMEOUT_S`."""
        from .access import NOTEBOOK_FRAME_ANCESTORS, make_policy, mount
        from .app import TRAME_ARGS, ViewerApp
        from .headless import free_port
        from .logs import bound_logs
        from .transport import install

        if self.live:
            return self
        port = free_port()
        policy = make_policy("127.0.0.1", port, frame_ancestors=NOTEBOOK_FRAME_ANCESTORS)
        install()
        bound_logs()
        app = ViewerApp(self.volume, self._scene, backend=_backend(backend), output_dir=output_dir)
        ready, box = threading.Event(), {}
        app.ctrl.on_server_bind.add(lambda web_server, **_: mount(web_server, policy))
        app.ctrl.on_server_ready.add(lambda **_: ready.set())

        def serve() -> None:
            loop = asyncio.new_event_loop()
            asyncio.set_event_loop(loop)
            box["loop"] = loop
            try:
                running = app.server.start(
                    port=port, host="127.0.0.1", open_browser=False, timeout=0,
                    show_connection_info=False, disable_logging=True, backend="aiohttp",
                    exec_mode="coroutine", thread=True,
                )  # fmt: skip
                loop.run_until_complete(running)
            except BaseException as e:  # noqa: BLE001 - reported by start()
                box["error"] = e
            finally:
                ready.set()
                with contextlib.suppress(Exception):
                    loop.run_until_complete(loop.shutdown_asyncgens())
                loop.close()

        argv = sys.argv
        sys.argv = [*argv[:1], *TRAME_ARGS]  # trame parses sys.argv for its own options
        try:
            thread = threading.Thread(target=serve, name=f"vomkit-show-{port}", daemon=True)
            thread.start()
            started = ready.wait(START_TIMEOUT_S)
        finally:
            sys.argv = argv
        if "error" in box or not started:
            app.close()
            why = box.get("error") or f"no answer within {START_TIMEOUT_S:.0f} s"
            raise VomkitError(f"vomkit.show: the viewer did not start: {why}")
        self._app, self._loop, self._thread = app, box["loop"], thread
        self.url = f"http://127.0.0.1:{port}/"
        return self

    def close(self) -> None:
        """Stop serving the page and the render worker (the output cell's iframe goes
        blank). Safe to call twice."""
        app, loop, thread = self._app, self._loop, self._thread
        self._app = self._loop = self._thread = None
        if app is None:
            return
        if loop is not None and thread is not None and thread.is_alive():
            with contextlib.suppress(Exception):
                asyncio.run_coroutine_threadsafe(app.server.stop(), loop).result(CALL_TIMEOUT_S)
            thread.join(CALL_TIMEOUT_S)
        app.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_loop(self, fn):
        """Run ``fn()`` on the server's event loop (trame's state lives there); its result."""

        async def call():
            return fn()

        future = asyncio.run_coroutine_threadsafe(call(), self._loop)
        try:
            return future.result(CALL_TIMEOUT_S)
        except FutureTimeout:
            raise VomkitError(f"the viewer did not answer within {CALL_TIMEOUT_S} s") from None

    # -- the scene -----------------------------------------------------------------------------

    @property
    def scene(self) -> Scene:
        """The scene shown now: every control of the page and its camera."""
        if self._app is None:
            return self._scene
        return self._on_loop(self._app.current_scene)

    @scene.setter
    def scene(self, scene: Scene) -> None:
        if not isinstance(scene, Scene):
            raise VomkitError(f"viewer.scene must be a vomkit.Scene, got {type(scene).__name__}")
        if self._app is None:
            self._scene = scene
            self.frame = render(self.volume, scene)
            return
        self._on_loop(lambda: _set_scene(self._app, scene))

    # -- display -------------------------------------------------------------------------------

    def _repr_mimebundle_(self, include=None, exclude=None):
        if self.url is not None and self.live:
            src = html.escape(self.url, quote=True)
            text = f"vomkit viewer at {self.url} ({self.volume.source})"
            frame = (
                f'<iframe src="{src}" title="{html.escape(text, quote=True)}" '
                f'style="width: 100%; height: {self.height}px; border: none" '
                'class="vomkit-viewer"></iframe>'
            )
            return {"text/html": frame, "text/plain": text}
        if self.frame is None:
            self.frame = render(self.volume, self._scene)
        data, meta = self.frame._repr_mimebundle_()
        if self.reason:
            data = dict(data)
            data["text/plain"] = f"{self.reason}; the still picture: {data['text/plain']}"
        return data, meta


def _set_scene(app, scene: Scene) -> None:
    """Move every control of ``app`` to ``scene`` (on the server's loop) and render it."""
    from .cropping import crop_sliders
    from .state import tf_items, ui_from_scene

    app.crop_sliders = crop_sliders(app.crop_sliders.extent, scene.crop)
    ui = ui_from_scene(scene, app.structures, crop=app.crop_sliders)
    app.base = scene
    app.camera = app.home_camera = scene.camera
    with app.state:
        app.state.tf_items = tf_items(scene)
        app.state.crop_ranges = app.crop_sliders.state()
        app.state.update(ui)
        app.state.camera_text = app._camera_text()
    app.request()


def _backend(name: str) -> str:
    from ..backends import resolve_backend

    return resolve_backend(name).name


def _volume(volume_or_path: Volume | str | Path, options: dict[str, Any]) -> Volume:
    if isinstance(volume_or_path, Volume):
        return volume_or_path
    from ..io import load

    return load(volume_or_path, **options)


def show(
    volume_or_path: Volume | str | Path,
    scene: Scene | None = None,
    *,
    labels: str | Path | None = None,
    height: int = 720,
    backend: str = "auto",
    output_dir: str = ".",
    display: bool = True,
    **reader_options,
) -> Viewer:
    """The interactive viewer of ``volume_or_path`` (a Volume, or a file that
    :func:`vomkit.load` reads, with ``labels`` and ``reader_options``) in the output cell.

    ``scene``: where to start (default: ``Scene()``). ``height``: the cell's height in
    pixels. ``output_dir``: where the page's "save PNG" and "save scene" write. ``display``:
    show it in the output cell now (as PyVista's ``show`` does); the returned
    :class:`Viewer` also shows itself when it is a cell's value.

    Returns the :class:`Viewer`: ``viewer.scene`` is the scene the page shows (set it to move
    every control), ``viewer.close()`` stops the page. Where the viewer cannot run, one line
    on stderr says why and the viewer is the still picture of the scene.
    """
    options = {k: v for k, v in reader_options.items() if v is not None}
    if labels is not None:
        options["labels"] = labels
    volume = _volume(volume_or_path, options)
    viewer = Viewer(volume, scene if scene is not None else Scene(), height=height)
    viewer.reason = why_still()
    if viewer.reason is None:
        viewer.start(backend=backend, output_dir=output_dir)
    else:
        print(f"vomkit.show: {viewer.reason}; showing the still picture", file=sys.stderr)
    if display and in_notebook():
        from IPython.display import display as show_output

        show_output(viewer)
    return viewer


__all__ = ["NOTEBOOK_PACKAGES", "Viewer", "show", "why_still"]
