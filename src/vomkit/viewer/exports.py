"""What the viewer saves and downloads: the PNG of the view, the scene, a snapshot.

"save ..." writes a plain file name into the output folder fixed at launch
(:mod:`~vomkit.viewer.saving`'s rules), whole or not at all (:mod:`vomkit.outputs`);
"download ..." hands the same bytes to the browser through trame's
``utils.download(name, content, type)``: the button calls a server trigger that returns
them. A *snapshot* renders the current view at a chosen size, its longest side up to
:data:`MAX_SNAPSHOT_EDGE` pixels (the VOM windows in pixels scaled along, so it looks like
the view), off the on-screen frames: the view on screen does not change.
"""

from __future__ import annotations

import asyncio

import numpy as np

from ..errors import VomkitError
from ..outputs import png_bytes, write_png
from ..scene import Scene, save_scene, scene_json
from .state import check_display
from .values import bounded, whole
from .worker import scaled_scene

#: The names the browser saves downloads under.
DOWNLOAD_PNG = "vomkit-view.png"
DOWNLOAD_SCENE = "vomkit-view.json"
DOWNLOAD_SNAPSHOT = "vomkit-snapshot.png"
#: A snapshot's longest side, pixels.
MIN_SNAPSHOT_EDGE = 16
MAX_SNAPSHOT_EDGE = 4096


def snapshot_scene(scene: Scene, edge) -> Scene:
    """``scene`` with its longest side ``edge`` pixels (a whole number in
    [:data:`MIN_SNAPSHOT_EDGE`, :data:`MAX_SNAPSHOT_EDGE`]), aspect kept, VOM windows in
    pixels scaled along (:func:`~vomkit.viewer.worker.scaled_scene`). ParameterError on a
    bad ``edge``."""
    edge = whole({"snapshot_edge": edge}, "snapshot_edge")
    bounded(edge, "snapshot_edge", MIN_SNAPSHOT_EDGE, MAX_SNAPSHOT_EDGE)
    return scaled_scene(scene, edge / max(scene.size))


class Exports:
    """The save and download actions of :class:`~vomkit.viewer.app.ViewerApp` (a mixin:
    it uses the app's ``state``, ``output``, ``worker`` and ``current_scene``)."""

    async def _image(self, scene: Scene, *, keep: bool = True) -> np.ndarray:
        """``scene`` at full quality, (h, w, 3) uint8, rendered off the loop. Raises
        VomkitError."""
        display = check_display(self.state.display)
        loop = asyncio.get_running_loop()
        result = await loop.run_in_executor(
            None, lambda: self.worker.render_now(scene, display, keep=keep)
        )
        if result.error:
            raise VomkitError(result.error)
        return result.image

    async def _still_image(self) -> np.ndarray:
        """The current view at full quality (kept buffers reused)."""
        return await self._image(self.current_scene())

    def _show(self, message: str = "", error: str = "") -> None:
        with self.state:
            self.state.message, self.state.error = message, error

    async def _write_png(self, key: str, image_of) -> None:
        """Render with ``image_of()`` and write the PNG named by state ``{key}_path``."""
        try:
            self.output.target(self.state[f"{key}_path"], ".png")
            image = await image_of()
            path = self.output.target(self.state[f"{key}_path"], ".png")  # as it is now
            await asyncio.get_running_loop().run_in_executor(None, write_png, path, image)
            self.output.wrote(path)
            h, w = image.shape[:2]
            self._show(f"wrote {path} ({w}x{h})")
        except (VomkitError, OSError) as e:
            self._show(error=str(e))

    def save_png(self) -> None:
        from trame.app import asynchronous

        asynchronous.create_task(self._save_png())

    async def _save_png(self) -> None:
        await self._write_png("png", self._still_image)

    def save_scene(self) -> None:
        try:
            path = self.output.target(self.state.scene_path, ".json")
            save_scene(self.current_scene(), path)
            self.output.wrote(path)
            self._show(f"wrote {path}")
        except (VomkitError, OSError) as e:
            self._show(error=str(e))

    async def _snapshot_image(self) -> np.ndarray:
        scene = snapshot_scene(self.current_scene(), self.state.snapshot_edge)
        w, h = scene.size
        self._show(f"rendering a {w}x{h} snapshot")
        return await self._image(scene, keep=False)

    def save_snapshot(self) -> None:
        from trame.app import asynchronous

        asynchronous.create_task(self._save_snapshot())

    async def _save_snapshot(self) -> None:
        await self._write_png("snapshot", self._snapshot_image)

    async def _download(self, image_of, name: str) -> bytes | None:
        try:
            image = await image_of()
        except VomkitError as e:
            self._show(error=str(e))
            return None
        data = await asyncio.get_running_loop().run_in_executor(None, png_bytes, image)
        h, w = image.shape[:2]
        self._show(f"downloading {name} ({w}x{h})")
        return data

    async def download_png(self) -> bytes | None:
        """Trigger: the current view as PNG bytes for the browser (None, and the error shown,
        when it cannot be rendered)."""
        return await self._download(self._still_image, DOWNLOAD_PNG)

    async def download_snapshot(self) -> bytes | None:
        """Trigger: the snapshot as PNG bytes for the browser."""
        return await self._download(self._snapshot_image, DOWNLOAD_SNAPSHOT)

    def download_scene(self) -> str | None:
        """Trigger: the current scene's JSON (what "save scene" writes) for the browser."""
        try:
            text = scene_json(self.current_scene())
        except VomkitError as e:
            self._show(error=str(e))
            return None
        self._show(f"downloading {DOWNLOAD_SCENE}")
        return text
