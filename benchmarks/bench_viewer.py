"""Viewer responsiveness at 512x512: slider-to-frame latency and drag frame rate.

Two ways to measure, on the built-in phantom or a scan (``--scan``, e.g. ct-head):

- ``server`` (default): the server-side path the viewer runs for every change, without a
  browser: UI state -> Scene -> render worker (re-shade or re-cast) -> frame encoded and
  ready to push (JPEG at the reduced level of detail, PNG at full quality). No trame
  needed. The drag is measured twice in the same run: with the interactive level of detail
  (what the viewer does) and with every frame at full quality, and their ratio is given.
  ``--refine-delays 0.15,0.08`` repeats the level-of-detail drag once per refinement delay
  (the idle time before the full-quality frame starts), in the same run. It imports neither
  Playwright nor trame, so it runs where no browser is installed (a GPU machine).
- ``--browser``: the whole loop through a real ``vomkit view`` (``--size`` square frames)
  in a subprocess driven by headless Chromium (Debian's ``chromium`` + the ``playwright``
  package): from the mouse event in the page to the frame the server pushed, and the
  frames per second the page shows (images decoded) during a scripted drag, once with the
  level of detail and once with it switched off in the page (every frame at full quality),
  and their ratio. It waits for frames inside the page (a MutationObserver on the frame
  counter), so that nothing polls while the server casts; ``--poll`` reads the counter from
  the driver every 5 ms instead (100 to 200 ms of CPU per still frame on the same cores).

A ``--scan`` larger than the memory budget (``VOMKIT_MEMORY_LIMIT``) opens as the viewer opens
it, read by windows (``vomkit.io.open_volume``); server mode then times the first frame
(reduced, from a coarse level), the first full-quality frame, the level-of-detail drag and the
still frame after each release, with the bricks loaded and the peak resident memory.

``--backend`` (``auto``, as ``vomkit view``; ``cpu``, ``gl``) is the backend the viewer casts
and shades with; the summary and the JSON name it in words (``vomkit.backends.backend_name``).
JIT compile / kernel-cache load time (and on ``gl`` the shaders' compilation) is reported
apart from the steady-state numbers.

    python benchmarks/bench_viewer.py [--browser [--poll]] [--backend NAME] [--scan FILE]
        [--preset NAME] [--shift HU] [--sample-distance VOXELS]
        [--size 512] [--refine-delays 0.15,0.08] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import vomkit
import vomkit.memory
from vomkit.backends import backend_name, choices, resolve_backend
from vomkit.camera import Camera
from vomkit.errors import VomkitError
from vomkit.io import open_volume
from vomkit.lazy import LazyVolume
from vomkit.outputs import write_text_atomic
from vomkit.params import RaycastParams
from vomkit.scene import Scene
from vomkit.viewer.headless import CHROMIUM, CHROMIUM_ARGS, serving
from vomkit.viewer.interaction import CameraController
from vomkit.viewer.state import scene_from_ui, structure_items, ui_from_scene
from vomkit.viewer.worker import RenderWorker


def _stats(ms: list[float]) -> dict:
    ms = sorted(ms)
    return {
        "n": len(ms),
        "median_ms": statistics.median(ms),
        "p95_ms": ms[min(len(ms) - 1, int(0.95 * len(ms)))],
    }


class _Results:
    def __init__(self):
        self.items, self.cond = [], threading.Condition()

    def __call__(self, r):
        with self.cond:
            self.items.append(r)
            self.cond.notify_all()

    def wait(self, n: int, timeout: float = 60.0):
        with self.cond:
            if not self.cond.wait_for(lambda: len(self.items) >= n, timeout):
                raise TimeoutError(f"{len(self.items)} of {n} frames")
            return self.items[n - 1]


def _drag(
    worker, out, ui, base, items, volume, size, drag_s, interactive: bool, release: bool = False
) -> dict:
    """Mouse events at 60 Hz through the camera controller for ``drag_s``, as the app
    handles them: frames per second, per-frame latency, the scales, and the time from the
    last move to the full-quality frame: the button held (the refinement), or ``release``d
    right after the last move (the app asks for the full-quality frame at once)."""
    ctl, camera = CameraController(volume.bounds_world()), Camera()
    camera, _ = ctl.handle({"type": "LeftButtonPress", "x": 0, "y": 0}, camera)
    n0, t0, x = len(out.items), time.perf_counter(), 0
    submit_at: dict[int, float] = {}
    while time.perf_counter() - t0 < drag_s:
        x += 4
        camera, _ = ctl.handle({"type": "MouseMove", "x": x, "y": 0, "w": size, "h": size}, camera)
        scene = scene_from_ui(ui, base, items, camera=camera)
        submit_at[worker.submit(scene, interactive=interactive)] = time.perf_counter()
        time.sleep(1 / 60)
    t_last = time.perf_counter()
    span = t_last - t0
    dragged = out.items[n0:]
    lat = [(r.finished - submit_at[r.request.seq]) * 1000 for r in dragged]
    last = max(submit_at)
    if release:  # the app's request on the release: the same view at full quality
        last = worker.submit(scene)
        t_last = time.perf_counter()
    # Otherwise the button is still held: the full-quality frame follows by itself.
    deadline = time.perf_counter() + 60
    while time.perf_counter() < deadline:
        done = [r for r in out.items[n0:] if not r.reduced and r.request.seq == last]
        if done:
            break
        time.sleep(0.002)
    if release and done:
        r = done[0]
        return {
            "fps": len(dragged) / span,
            "release_to_full_frame_ms": (r.finished - t_last) * 1000,
            "waiting for the frame in flight_ms": (r.started - r.request.submitted) * 1000,
            "ray casting_ms": r.raycast_s * 1000,
            "effects_ms": r.effects_s * 1000,
            "encoding (PNG)_ms": r.encode_s * 1000,
            "renders interrupted so far": getattr(worker, "interrupted", None),
        }
    return {
        "fps": len(dragged) / span,
        "frame_latency_ms": _stats(lat) if lat else None,
        "scale": sorted({round(r.scale, 3) for r in dragged}),
        "full frames during the drag": sum(not r.reduced for r in dragged),
        "last_move_to_refine_start_ms": (done[0].started - t_last) * 1000 if done else None,
        "last_move_to_full_frame_ms": (done[0].finished - t_last) * 1000 if done else None,
    }


def _released_medians(released: list[dict]) -> dict:
    """The medians over the drags that ended in a release (none without such drags)."""
    if not released:
        return {}
    return {
        "release to full frame, median of the releases_ms": statistics.median(
            r.get("release_to_full_frame_ms", float("nan")) for r in released
        ),
        "drag fps (level of detail), median of the released drags": statistics.median(
            r["fps"] for r in released
        ),
    }


def _encoders() -> dict:
    """The still frame's encodings compared: the viewer's PNG and the others."""
    import io

    from PIL import Image

    from vomkit.viewer.png import png_bytes

    def pil(fmt: str, **kw):
        def encode(image):
            buf = io.BytesIO()
            Image.fromarray(image).save(buf, format=fmt, **kw)
            return buf.getvalue()

        return encode

    return {
        "PNG, the viewer's (vomkit.viewer.png)": png_bytes,
        "PNG, PIL compress_level 1": pil("PNG", compress_level=1),
        "WebP lossless, method 0": pil("WEBP", lossless=True, quality=0, method=0),
        "JPEG quality 95 (lossy)": pil("JPEG", quality=95),
    }


def still_pieces(volume, scene, repeats: int = 5, backend: str = "cpu") -> dict:
    """A full-quality frame of ``scene`` step by step, as the render worker makes it on
    ``backend`` (median ms of ``repeats``, the steps alternating): the ray casting (on
    ``cpu`` both kernel threads; on ``gl`` the dispatch and the read-back), the effects and
    display, and each encoding (with its size)."""
    from vomkit.camera import view_geometry
    from vomkit.render import apply_effects, cast_scene
    from vomkit.viewer.display import display_image, to_uint8
    from vomkit.viewer.state import cast_normals

    times: dict[str, list[float]] = {}
    sizes: dict[str, int] = {}
    geometry = view_geometry(volume, scene.camera, scene.size)
    for _ in range(repeats):
        t = time.perf_counter()
        buffers, source = cast_scene(volume, scene, backend=backend, normals=cast_normals(scene))
        times.setdefault("ray casting_ms", []).append(time.perf_counter() - t)
        t = time.perf_counter()
        final = apply_effects(buffers, scene.vicinity, scene.halo, scene.background,
                              backend=backend, geometry=geometry, source=source)  # fmt: skip
        image = to_uint8(display_image("final", buffers, final, scene.halo, scene.background))
        times.setdefault("effects and display_ms", []).append(time.perf_counter() - t)
        for name, encode in _encoders().items():
            t = time.perf_counter()
            sizes[name] = len(encode(image))
            times.setdefault(f"{name}_ms", []).append(time.perf_counter() - t)
    out = {k: statistics.median(v) * 1000 for k, v in times.items()}
    out.update({f"{k} bytes": n for k, n in sizes.items()})
    return out


def check_backend(name: str) -> str:
    """``name`` resolved (``auto``: ``gl`` on a hardware GPU, else ``cpu``), as ``vomkit view``
    does; ``gl`` without an EGL device stops here, saying what is missing."""
    backend = resolve_backend(name).name
    if backend == "gl":
        from vomkit.gl import gl_context

        gl_context()  # GlUnavailableError, one line
    return backend


def bench_server(
    size: int,
    repeats: int,
    drag_s: float,
    scan: str | None = None,
    tf: str = "auto",
    shift: float = 0.0,
    refine_delays: tuple[float, ...] = (),
    releases: int = 3,
    backend: str = "auto",
    sample_distance: float | None = None,
) -> dict:
    from vomkit.viewer.area import encode_frame  # PIL only

    chosen = check_backend(backend)
    t_open = time.perf_counter()
    volume = open_volume(scan) if scan else vomkit.sample()
    if isinstance(volume, LazyVolume):  # read by windows: what the viewer does on big data
        return bench_lazy(volume, size, drag_s, tf, shift, releases, chosen,
                          time.perf_counter() - t_open, sample_distance)  # fmt: skip
    items = structure_items(volume)
    base = _scene(size, tf, shift, sample_distance)
    ui = ui_from_scene(base, items)
    out = _Results()
    worker = RenderWorker(volume, out, encode=encode_frame, backend=chosen).start()
    res: dict = {"mode": "server", "size": size, "volume": volume.source,
                 "backend": backend_name(chosen),
                 "sample_distance": base.raycast_params.sample_distance}  # fmt: skip
    res["load average (1, 5, 15 min) at start"] = [round(x, 2) for x in os.getloadavg()]
    try:
        t0 = time.perf_counter()
        worker.submit(base)
        first = out.wait(1)
        res["first_frame_ms"] = (time.perf_counter() - t0) * 1000
        res["first_raycast_ms (JIT/cache load included)"] = first.raycast_s * 1000

        def latency(key: str, values) -> dict:
            """Each value in turn, then the scene's own again (the drags render the scene
            asked for)."""
            ms, casts, own = [], worker.casts, ui[key]
            for v in values:
                ui[key] = v
                n = len(out.items)
                t = time.perf_counter()
                worker.submit(scene_from_ui(ui, base, items))
                r = out.wait(n + 1)
                ms.append((r.finished - t) * 1000)
            recasts = worker.casts - casts
            ui[key] = own
            n = len(out.items)
            worker.submit(scene_from_ui(ui, base, items))
            out.wait(n + 1)
            return {**_stats(ms), "recasts": recasts}

        res["halo_size slider"] = latency("halo_size", [8 + (i * 7) % 40 for i in range(repeats)])
        res["vicinity_factor slider"] = latency(
            "vicinity_factor", [1.0 + (i * 1.3) % 8 for i in range(repeats)]
        )
        res["shift slider (re-cast)"] = latency(
            "shift", [float(10 * (i + 1)) for i in range(max(3, repeats // 4))]
        )

        lod = _drag(worker, out, ui, base, items, volume, size, drag_s, True)
        full = _drag(worker, out, ui, base, items, volume, size, drag_s, False)
        res["drag (level of detail)"] = lod
        res["drag (every frame full quality)"] = full
        # None: no full-quality frame finished during the drag (a slow backend)
        res["drag fps ratio, level of detail / full"] = (
            lod["fps"] / full["fps"] if full["fps"] else None
        )
        released = []
        for i in range(releases):
            run = _drag(worker, out, ui, base, items, volume, size, drag_s, True, release=True)
            res[f"drag (level of detail), then released {i + 1}"] = run
            released.append(run)
        res.update(_released_medians(released))
        last = out.items[-1].request.scene
        res["still frame pieces (the view the last drag ended on)"] = still_pieces(
            volume, last, backend=chosen
        )
        res["still frame pieces (the starting view)"] = still_pieces(volume, base, backend=chosen)
        if scan and Path(scan).name == "CThead.nhdr" and tf == "ct-bone":
            render_view = Camera(azimuth=150, roll=180, elevation=-10)  # bench_render.py's
            res["still frame pieces (bench_render.py's ct-head view)"] = still_pieces(
                volume, base.replace(camera=render_view), backend=chosen
            )
        for delay in refine_delays:
            worker.refine_delay_s = delay
            run = _drag(worker, out, ui, base, items, volume, size, drag_s, True)
            res[f"drag (level of detail, refine delay {delay * 1000:.0f} ms)"] = run
        res["load average (1, 5, 15 min) at end"] = [round(x, 2) for x in os.getloadavg()]
    finally:
        worker.close()
    return res


def _scene(size: int, tf: str, shift: float, sample_distance: float | None) -> Scene:
    """The viewer's starting scene; ``sample_distance`` None: the default step."""
    rays = RaycastParams() if sample_distance is None else RaycastParams(
        sample_distance=sample_distance)  # fmt: skip
    return Scene(size=(size, size), transfer_function=tf, shift=shift, raycast_params=rays)


def bench_lazy(volume, size, drag_s, tf, shift, releases, backend, open_s,
               sample_distance=None) -> dict:  # fmt: skip
    """The viewer on a scan read by windows (``vomkit.io.open_volume`` gave a
    :class:`~vomkit.lazy.LazyVolume`): the first frame (reduced, from a coarse level) and
    the first full-quality one after opening, the level-of-detail drag's frame rate, and the
    still frame after each release, with the bricks each loaded. The sliders and the
    every-frame-full-quality drag of :func:`bench_server` are left out: on a scan this size
    they measure the cast of a level, which ``bench_bigvolume.py render`` times."""
    from vomkit.viewer.area import encode_frame  # PIL only

    items = structure_items(volume)
    base = _scene(size, tf, shift, sample_distance)
    ui = ui_from_scene(base, items)
    out = _Results()
    worker = RenderWorker(volume, out, encode=encode_frame, backend=backend)
    progress: list[tuple[float, int, int]] = []
    worker.on_progress = lambda done, total: progress.append((time.perf_counter(), done, total))
    levels = [tuple(level.shape) for level in volume.levels]
    res: dict = {"mode": "server, read by windows", "size": size, "volume": volume.source,
                 "backend": backend_name(backend), "levels": levels,
                 "sample_distance": base.raycast_params.sample_distance,
                 "memory budget (bytes)": vomkit.memory.memory_budget(),
                 "open_ms": open_s * 1000}  # fmt: skip
    res["load average (1, 5, 15 min) at start"] = [round(x, 2) for x in os.getloadavg()]
    try:
        t0 = time.perf_counter()
        worker.start()
        worker.submit(base, interactive=True)  # as the viewer's first frame: reduced, refined
        first = out.wait(1, timeout=600)
        res["first frame_ms (kernels compiled or loaded)"] = (first.finished - t0) * 1000
        res["first frame scale"] = round(first.scale, 3)
        full = next(r for r in (out.wait(n, timeout=600) for n in range(2, 100))
                    if not r.reduced)  # fmt: skip
        res["first full-quality frame_ms"] = (full.finished - t0) * 1000
        res["bricks loaded by the first frames"] = progress[-1][1:] if progress else None
        res["drag (level of detail)"] = _drag(
            worker, out, ui, base, items, volume, size, drag_s, True
        )
        released = []
        for i in range(releases):
            n = len(progress)
            run = _drag(worker, out, ui, base, items, volume, size, drag_s, True, release=True)
            run["brick progress reports"] = len(progress) - n
            res[f"drag (level of detail), then released {i + 1}"] = run
            released.append(run)
        res.update(_released_medians(released))
        res["peak resident memory (bytes)"] = _peak_rss()
        res["load average (1, 5, 15 min) at end"] = [round(x, 2) for x in os.getloadavg()]
    finally:
        worker.close()
    return res


def _peak_rss() -> int:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


#: Installed before the page's scripts: the arrival (wall-clock ms) and size of every
#: websocket message, and the picture's loads, pointer releases and moves.
PAGE_CLOCKS = """
(() => {
  const now = () => performance.timeOrigin + performance.now();
  window.__ws = []; window.__loads = []; window.__ups = []; window.__moves = [];
  const Native = window.WebSocket;
  class Timed extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener('message', (e) => {
        const d = e.data;
        window.__ws.push([now(), d.byteLength ?? d.size ?? d.length ?? 0]);
      });
    }
  }
  window.WebSocket = Timed;
  addEventListener('pointerup', () => window.__ups.push(now()), true);
  addEventListener('pointermove', () => window.__moves.push(now()), true);
  document.addEventListener('load', (e) => {
    const t = e.target;
    if (t.tagName === 'IMG' && t.closest('.vk-area'))
      window.__loads.push([now(), t.naturalWidth, t.naturalHeight]);
  }, true);
})();
"""


def _shown_breakdown(page, since_ms: float, size: int) -> dict:
    """Where the time of the last full-quality frame went, from ``since_ms`` (the release, or
    the last move: the page's wall clock) to the page's ``load`` of the picture: the server's
    own record (``frame_timing``: asked, started, ray casting, effects, encoding, pushed) and
    the page's (the websocket message of the frame, the picture's load)."""
    ws, loads = page.evaluate("[window.__ws, window.__loads]")
    if not page.locator(".vk-timing").count():  # a viewer without the record: the total only
        load = next((t for t, w, h in loads if t >= since_ms and (w, h) == (size, size)), None)
        return {"total, to the picture shown_ms": None if load is None else load - since_ms}
    timing = json.loads(page.locator(".vk-timing").text_content() or "{}")
    load = next(
        (t for t, w, h in loads if t >= timing["pushed"] - 1 and (w, h) == (size, size)), None
    )
    msg = next((t for t, n in ws if t >= timing["pushed"] - 1 and n >= timing["bytes"]), None)
    out = {
        "cause": timing["cause"],
        "to the request (the release's trip, or the refine timer)_ms": timing["asked"] - since_ms,
        "waiting for the frame in flight_ms": timing["wait_ms"],
        "ray casting_ms": timing["raycast_ms"],
        "effects_ms": timing["effects_ms"],
        "encoding (PNG)_ms": timing["encode_ms"],
        "frame bytes": timing["bytes"],
        "onto the event loop and pushed_ms": timing["push_ms"],
    }
    if msg is not None:
        out["websocket to the page_ms"] = msg - timing["pushed"]
    if msg is not None and load is not None:
        out["decode and show_ms"] = load - msg
    if load is not None:
        out["total, to the picture shown_ms"] = load - since_ms
    out["renders interrupted so far"] = timing["interrupted"]
    return out


def _settle(frames, before: int, timeout: float = 60.0, quiet_s: float = 0.5) -> None:
    """Until a frame newer than ``before`` is pushed with nothing left to render, or nothing
    is left to render for ``quiet_s`` (the release asked for the frame already shown).
    ``frames`` is the page's ``.vk-frames`` reader (polled every 5 ms from here) or a
    :class:`_PageWait` (waits inside the page)."""
    if isinstance(frames, _PageWait):
        frames.wait(before, timeout, quiet_s)
        return
    end, calm = time.monotonic() + timeout, None
    while time.monotonic() < end:
        n, done = frames()
        if done and n > before:
            return
        calm = (calm or time.monotonic()) if done else None
        if calm is not None and time.monotonic() - calm > quiet_s:
            return
        time.sleep(0.005)
    raise TimeoutError(f"no settled frame after {before}: {frames()}")


#: Resolves when ``.vk-frames`` reads more than ``before`` frames, settled (or settled for
#: ``quiet`` ms): a MutationObserver in the page, so nothing polls while the frame renders.
PAGE_WAIT = """
([before, quiet, timeout]) => new Promise((resolve) => {
  const el = document.querySelector('.vk-frames');
  let calm = null;
  const obs = new MutationObserver(() => check());
  const limit = setTimeout(() => finish(false), timeout);
  function finish(ok) { obs.disconnect(); clearTimeout(limit); clearTimeout(calm); resolve(ok); }
  function check() {
    const [n, state] = (el.textContent || '0 busy').trim().split(/\\s+/);
    const done = state === 'settled';
    if (done && Number(n) > before) return finish(true);
    if (done && quiet >= 0 && calm === null) calm = setTimeout(() => finish(true), quiet);
    if (!done && calm !== null) { clearTimeout(calm); calm = null; }
  }
  obs.observe(el, { childList: true, characterData: true, subtree: true });
  check();
})
"""


class _PageWait:
    """The page's frame counter, read once per call (``frames()``), and waited on inside the
    page (:data:`PAGE_WAIT`): a driver polling every 5 ms (a Playwright call each, through
    the driver to Chromium) took 100 to 200 ms of CPU per still frame from the two cores the
    server casts on."""

    def __init__(self, page):
        self.page = page

    def __call__(self) -> tuple[int, bool]:
        n, state = (self.page.locator(".vk-frames").text_content() or "0 busy").split()
        return int(n), state == "settled"

    def wait(self, before: int, timeout: float = 60.0, quiet_s: float | None = 0.5) -> None:
        quiet = -1 if quiet_s is None else quiet_s * 1000
        self.page.wait_for_selector(".vk-frames", state="attached", timeout=timeout * 1000)
        if not self.page.evaluate(PAGE_WAIT, [before, quiet, timeout * 1000]):
            raise TimeoutError(f"no settled frame after {before}: {self()}")


def _browser_drag(page, frames, drag_s: float, size: int, hold_s: float = 0.0) -> dict:
    """A scripted drag across the picture (mouse moves every 16 ms, the button held), then
    (``hold_s``) the button held still that long, then the release: frames pushed by the
    server and shown by the page (images decoded) per second, the time from the release (or
    from the last move, when held) to the full-quality frame shown, and its breakdown."""
    box = page.locator(".vk-area").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    n0 = frames()[0]
    page.mouse.move(cx, cy)
    page.mouse.down()
    loads0 = page.evaluate("window.__loads.length")
    t0, k = time.perf_counter(), 0
    while time.perf_counter() - t0 < drag_s:
        k += 1
        page.mouse.move(cx + 150 * ((k % 60) / 60 - 0.5), cy + 20 * ((k % 10) / 10))
        page.wait_for_timeout(16)
    span = time.perf_counter() - t0
    pushed, shown = frames()[0] - n0, page.evaluate("window.__loads.length") - loads0
    res = {"pushed_fps": pushed / span, "shown_fps": shown / span}
    if hold_s:
        last_move = page.evaluate("window.__moves[window.__moves.length - 1]")
        page.wait_for_timeout(hold_s * 1000)
        res["held still: last move to the full frame"] = _shown_breakdown(page, last_move, size)
    n = frames()[0]
    page.mouse.up()
    _settle(frames, n)
    if not hold_s:
        up = page.evaluate("window.__ups[window.__ups.length - 1]")
        res["release to the full frame"] = _shown_breakdown(page, up, size)
    return res


def bench_browser(
    size: int,
    repeats: int,
    drag_s: float,
    scan: str | None = None,
    tf: str = "auto",
    shift: float = 0.0,
    releases: int = 3,
    poll: bool = False,
    backend: str = "auto",
    sample_distance: float | None = None,
) -> dict:
    from playwright.sync_api import sync_playwright

    folder = Path(tempfile.mkdtemp(prefix="vomkit-bench-"))
    volume = str(Path(scan).resolve()) if scan else "vomkit:phantom"
    args = ["--preset", tf, "--shift", str(shift)] if tf != "auto" or shift else []
    args += ["--backend", backend]
    if sample_distance is not None:
        args += ["--sample-distance", repr(sample_distance)]
    res: dict = {"mode": "browser", "size": size, "volume": volume, "backend": backend,
                 "sample_distance": RaycastParams().sample_distance
                 if sample_distance is None else sample_distance,
                 "waiting": "driver polls every 5 ms" if poll else "in the page"}  # fmt: skip
    res["load average (1, 5, 15 min) at start"] = [round(x, 2) for x in os.getloadavg()]
    try:
        with (
            serving(folder, size, timeout_s=120, args=args, volume=volume) as url,
            sync_playwright() as p,
        ):
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 1100})
            page.add_init_script(PAGE_CLOCKS)
            page.goto(url)

            page_wait = _PageWait(page)

            def frames() -> tuple[int, bool]:
                return page_wait()

            def wait_settled(before: int, timeout: float = 60.0) -> float:
                if not poll:
                    page_wait.wait(before, timeout, quiet_s=None)
                    return time.perf_counter()
                end = time.monotonic() + timeout
                while time.monotonic() < end:
                    n, done = frames()
                    if n > before and done:
                        return time.perf_counter()
                    time.sleep(0.005)
                raise TimeoutError(f"no settled frame after {before}: {frames()}")

            waiter = frames if poll else page_wait

            t = time.perf_counter()
            wait_settled(0, timeout=180)
            res["page load to first settled frame_ms (JIT/cache load included)"] = (
                time.perf_counter() - t
            ) * 1000
            label = page.locator(".vk-backend")  # the server's own words for its backend
            if label.count():
                res["backend"] = (label.text_content() or "").strip() or backend
            page.locator(".vk-halo-size .v-slider-track").scroll_into_view_if_needed()
            track = page.locator(".vk-halo-size .v-slider-track").bounding_box()
            ms = []
            for i in range(repeats):
                n = frames()[0]
                fx = 0.3 + 0.6 * (i % 2) + 0.03 * (i % 3)  # never on the thumb
                t = time.perf_counter()
                page.mouse.click(track["x"] + fx * track["width"], track["y"] + track["height"] / 2)
                ms.append((wait_settled(n) - t) * 1000)
            res["halo_size slider (click -> frame pushed)"] = _stats(ms)

            lod = [_browser_drag(page, waiter, drag_s, size) for _ in range(releases)]
            held = _browser_drag(page, waiter, drag_s, size, hold_s=1.5)
            switch = page.locator(".vk-level-of-detail input")
            switch.scroll_into_view_if_needed()
            switch.click()  # off: every frame at full quality
            page.wait_for_timeout(300)
            full = _browser_drag(page, waiter, drag_s, size)
            res["drag (level of detail)"] = lod[0]
            for i, run in enumerate(lod[1:], 2):
                res[f"drag (level of detail) {i}"] = run
            res["release to the full frame, median of the drags_ms"] = statistics.median(
                r["release to the full frame"].get("total, to the picture shown_ms", float("nan"))
                for r in lod
            )
            res["drag (level of detail), then held still"] = held
            res["drag (every frame full quality)"] = full
            shown_fps = statistics.median(r["shown_fps"] for r in lod)
            res["shown fps while dragging (level of detail), median of the drags"] = shown_fps
            res["shown fps ratio, level of detail / full"] = shown_fps / max(
                full["shown_fps"], 1e-9
            )
            res["load average (1, 5, 15 min) at end"] = [round(x, 2) for x in os.getloadavg()]
            browser.close()
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return res


def _fmt(v) -> str:
    if isinstance(v, dict) and "median_ms" in v:
        text = f"median {v['median_ms']:.1f} ms, p95 {v['p95_ms']:.1f} ms, n={v['n']}"
        return text + (f", re-casts {v['recasts']}" if "recasts" in v else "")
    if isinstance(v, dict):
        return "; ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def _table(res: dict) -> str:
    where = f", {res['volume']}" if "volume" in res else ""
    on = f", backend {res['backend']}" if "backend" in res else ""
    lines = [f"vomkit view benchmark ({res['mode']}, {res['size']}x{res['size']}{where}{on})"]
    skip = ("mode", "size", "volume", "backend")
    lines += [f"  {k:<44} {_fmt(v)}" for k, v in res.items() if k not in skip]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--browser", action="store_true", help="drive vomkit view in chromium")
    ap.add_argument("--size", type=int, default=512, help="viewport edge in pixels (512)")
    ap.add_argument("--repeats", type=int, default=20, help="slider moves to time (20)")
    ap.add_argument("--drag-seconds", type=float, default=3.0, help="drag duration (3 s)")
    ap.add_argument("--scan", metavar="FILE", help="a scan instead of the phantom")
    ap.add_argument("--preset", default="auto", help="transfer function (auto)")
    ap.add_argument("--shift", type=float, default=0.0, help="transfer-function shift (0)")
    ap.add_argument(
        "--backend", choices=choices(), default="auto",
        help="the viewer's backend (auto, as vomkit view: gl on a hardware GPU, else cpu)",
    )  # fmt: skip
    ap.add_argument(
        "--refine-delays", metavar="S,S", default="",
        help="server mode: repeat the level-of-detail drag with each refinement delay (s)",
    )  # fmt: skip
    ap.add_argument("--releases", type=int, default=3, help="drags ended by a release (3)")
    ap.add_argument(
        "--sample-distance", type=float, metavar="VOXELS",
        help="the scene's ray step (default: vomkit's default step)",
    )  # fmt: skip
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    ap.add_argument(
        "--poll", action="store_true",
        help="--browser: wait for frames by reading the page every 5 ms from the driver "
        "(CPU the server's cast shares) instead of waiting inside the page",
    )  # fmt: skip
    args = ap.parse_args(argv)
    scene = {"scan": args.scan, "tf": args.preset, "shift": args.shift,
             "releases": args.releases, "backend": args.backend,
             "sample_distance": args.sample_distance}  # fmt: skip
    try:
        if args.browser:
            res = bench_browser(args.size, args.repeats, args.drag_seconds, **scene,
                                poll=args.poll)  # fmt: skip
        else:
            delays = tuple(float(d) for d in args.refine_delays.split(",") if d.strip())
            res = bench_server(args.size, args.repeats, args.drag_seconds, **scene,
                               refine_delays=delays)  # fmt: skip
    except VomkitError as e:  # e.g. --backend gl without an EGL device: one line
        print(f"bench_viewer: {e}", file=sys.stderr)
        return 1
    print(_table(res))
    if args.json:
        write_text_atomic(Path(args.json), json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
