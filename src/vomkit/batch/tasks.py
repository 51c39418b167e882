"""What a worker runs: open a case's volume (once per process), render its views, write them.

Tasks carry paths and scene dicts, never volumes; results carry the written paths and
timings (``run_case``) or the frames as PNG bytes (``render_frames``), never ray buffers.
Every function here runs as well in the calling process as on a Dask worker. A scan is
opened with :func:`vomkit.io.open_volume` (in memory when it fits the memory budget, else
read by windows), or, for a case planned out of core (``cast="bricks"``), with
:func:`vomkit.io.open_lazy`: its own levels, as the workers of a case cast across all of them
open it (:mod:`.large`).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import VomkitError
from ..scene import Scene
from ..volume import parse_structures
from .views import View

# The volumes a worker process keeps: the last few, keyed by path, labels, size+mtime and
# reader options, so a worker's frames of one turntable or views of one case load it once.
_VOLUMES: OrderedDict = OrderedDict()
_VOLUMES_LOCK = threading.Lock()  # a warm-up read may finish in its own thread
_KEEP = 1
_STATS = {"loads": 0, "renders": 0}

#: How a case's scan is cast (its row's ``cast``): whole in memory, by bricks out of core in
#: the one process that renders the case, or by bricks across all the workers (:mod:`.large`).
MEMORY, BRICKS, WORKERS = "memory", "bricks", "workers"


@dataclass(frozen=True, kw_only=True)
class CaseJob:
    """One case as a task: what to read, the scene (a dict), the views, where to write."""

    case: str
    scan: str
    labels: str | None
    options: tuple[tuple[str, object], ...]
    scene: dict
    structures: str | None
    views: tuple[View, ...]
    figure: bool
    caption: str | None
    outdir: str
    backend: str = "cpu"
    cast: str = MEMORY  # planned on the client (``large.place``): MEMORY, BRICKS or WORKERS
    memory_limit: int | None = None  # the budget given (bytes); None: each process's own


def one_line(error: BaseException) -> str:
    """An exception as the one line a user reads (no traceback, no newline)."""
    if isinstance(error, VomkitError):
        text = str(error)
    elif isinstance(error, OSError) and error.strerror:
        text = f"{error.filename}: {error.strerror}" if error.filename else error.strerror
    elif isinstance(error, MemoryError):
        text = "out of memory"
    else:
        text = f"{error.__class__.__name__}: {error}"
    return " ".join(text.split()) or error.__class__.__name__


def load_volume(scan: str, labels: str | None, options=(), memory_limit=None, lazy=False):
    """The case's volume (with labels), from this process's cache when the files are unchanged:
    :func:`vomkit.io.open_volume` (a Volume when it fits ``memory_limit``, else read by
    windows), or with ``lazy`` :func:`vomkit.io.open_lazy` (read by windows, the scan's own
    levels). A new volume replaces the one kept before it is opened, so that a process holds
    one at a time (a kept volume read by windows holds its brick cache).

    Returns ``(volume, seconds)``; 0 seconds when it came from the cache.
    """
    from .manifest import file_stamp

    key = (scan, labels, file_stamp(scan), labels and file_stamp(labels), tuple(options),
           memory_limit, lazy)  # fmt: skip
    with _VOLUMES_LOCK:
        if key in _VOLUMES:
            _VOLUMES.move_to_end(key)
            return _VOLUMES[key], 0.0
        while len(_VOLUMES) >= _KEEP:
            _VOLUMES.popitem(last=False)
    from .. import io  # the readers, imported where a file is read

    t0 = time.perf_counter()
    open_ = io.open_lazy if lazy else io.open_volume
    volume = open_(scan, labels=labels, memory_limit=memory_limit, **dict(options))
    with _VOLUMES_LOCK:
        _STATS["loads"] += 1
        _VOLUMES[key] = volume
        while len(_VOLUMES) > _KEEP:
            _VOLUMES.popitem(last=False)
    return volume, time.perf_counter() - t0


def forget_volumes() -> int:
    """Let go of the volumes this process keeps (before it casts bricks of a case that does
    not fit it); returns how many it held."""
    with _VOLUMES_LOCK:
        held = len(_VOLUMES)
        _VOLUMES.clear()
    return held


def worker_stats() -> dict:
    """How many volumes this process has read and frames it has rendered (for tests)."""
    return {"pid": os.getpid(), **_STATS}


def resolve_structures(text: str, volume) -> tuple[int, ...]:
    """``ID[,ID...]`` (label ids or structure names) checked against the volume's labels."""
    return parse_structures(volume, text, "structures", missing="give the case's labels")


def case_scene(scene: Scene, volume, structures: str | None) -> Scene:
    """The scene with ``structures`` (if any) restricting both vicinity shading and halos."""
    if not structures:
        return scene
    ids = resolve_structures(structures, volume)
    return scene.replace(
        vicinity=replace(scene.vicinity, structures=ids), halo=replace(scene.halo, structures=ids)
    )


def output_names(case: str, views: tuple[View, ...], figure: bool) -> list[str]:
    """The file names a case writes, in order: per view its image, then its figure."""
    names = []
    for view in views:
        stem = case if len(views) == 1 and view.name == "view" else f"{case}-{view.name}"
        names.append(f"{stem}.png")
        if figure:
            names.append(f"{stem}-figure.png")
    return names


def _where() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def timed_out_row(case: str, seconds: float, note: str = "") -> dict:
    """The row of a case stopped by ``--case-timeout``."""
    message = f"stopped after {seconds:g} s (--case-timeout){note}"
    return {"case": case, "status": "error", "message": message, "outputs": ""}


def run_case_reporting(job: CaseJob, topic: str) -> dict:
    """:func:`run_case` on a Dask worker, first logging ``{"case", "worker"}`` under
    ``topic`` on the scheduler: the client's clock for ``--case-timeout`` starts there."""
    try:
        from distributed import get_worker

        worker = get_worker()
        worker.log_event(topic, {"case": job.case, "worker": worker.address})
    except (ImportError, ValueError):  # not on a worker: nothing watches this case
        pass
    return run_case(job)


def run_case(job: CaseJob) -> dict:
    """Render and write one case here; a failure is a row with status ``error``, never a raise.

    Returns the row of ``results.csv`` (without the hashes, which the caller adds).
    """
    from ..lazy import LazyVolume
    from ..render import render

    def opened():
        volume, load_s = load_volume(job.scan, job.labels, job.options, job.memory_limit,
                                     lazy=job.cast == BRICKS)  # fmt: skip
        cast = BRICKS if isinstance(volume, LazyVolume) else MEMORY
        return volume, load_s, cast, lambda scene: render(volume, scene, backend=job.backend)

    return case_row(job, _where(), opened)


def case_row(job: CaseJob, worker: str, opened) -> dict:
    """Open the case (``opened()``: its volume, the seconds that took, how it is cast and the
    function that renders a scene of it), render its views, write them; its row.

    The volume serves the structures (names resolved against its labels); every image and
    figure is written atomically under :func:`output_names`. A failure is an ``error`` row.
    """
    from ..figure import compose_figure, figure_panels
    from ..outputs import write_png

    t0 = time.perf_counter()
    row: dict = {"case": job.case, "worker": worker}
    try:
        volume, load_s, row["cast"], render_view = opened()
        base = case_scene(Scene.from_dict(job.scene, source=job.case), volume, job.structures)
        base = base.replace(volume=job.scan, labels=job.labels)
        names = iter(output_names(job.case, job.views, job.figure))
        written, raycast_s, effects_s = [], 0.0, 0.0
        for view in job.views:
            frame = render_view(view.apply(base))
            _STATS["renders"] += 1
            raycast_s += frame.timings["raycast"]
            effects_s += frame.timings["effects"]
            name = next(names)
            write_png(Path(job.outdir) / name, frame.image)
            written.append(name)
            if job.figure:
                name = next(names)
                figure = compose_figure(figure_panels(frame), caption=job.caption)
                write_png(Path(job.outdir) / name, figure)
                written.append(name)
    except Exception as e:  # one bad case is a row, the others go on
        row.update(status="error", message=one_line(e), outputs="")
        row["seconds"] = round(time.perf_counter() - t0, 4)
        return row
    row.update(
        status="ok",
        message="",
        outputs=";".join(written),
        load_s=round(load_s, 4),
        raycast_s=round(raycast_s, 4),
        effects_s=round(effects_s, 4),
        seconds=round(time.perf_counter() - t0, 4),
    )
    return row


@dataclass(frozen=True, kw_only=True)
class FramesJob:
    """Frames ``indices`` of a turntable of one scan (each frame a camera azimuth)."""

    scan: str | None
    labels: str | None
    options: tuple[tuple[str, object], ...]
    scene: dict
    structures: str | None
    azimuths: tuple[float, ...]
    indices: tuple[int, ...]
    elevation: float | None
    folder: str | None = None  # write the PNGs here instead of returning them
    backend: str = "cpu"
    cast: str = MEMORY  # MEMORY or BRICKS (out of core here), as for a case
    memory_limit: int | None = None


def _scan_volume(scan, labels, options, memory_limit=None, lazy=False):
    from .. import data

    name = data.sample_name(scan) if scan is not None else data.DEFAULT
    if name is not None:  # a scan built into vomkit (``vomkit:NAME``)
        volume = data.load(name)
        if labels:
            from .. import io

            volume = io.load_labels(labels, volume)
        return volume, 0.0
    return load_volume(scan, labels, options, memory_limit, lazy)


def frame_output(index: int, image, folder: str | None) -> bytes | str:
    """Frame ``index`` of a turntable: written into ``folder`` (its name returned), or its
    PNG bytes (``folder`` None)."""
    from ..outputs import png_bytes, write_png

    if folder is None:
        return png_bytes(image)
    name = f"frame-{index:05d}.png"
    write_png(Path(folder) / name, image)
    return name


def render_frames(job: FramesJob) -> list[tuple[int, bytes | str, float]]:
    """Render the job's frames; returns ``(index, PNG bytes or written name, seconds)``."""
    from ..render import render

    volume, _ = _scan_volume(job.scan, job.labels, job.options, job.memory_limit,
                             lazy=job.cast == BRICKS)  # fmt: skip
    scene = case_scene(Scene.from_dict(job.scene, source="turntable"), volume, job.structures)
    out = []
    for index, azimuth in zip(job.indices, job.azimuths, strict=True):
        t0 = time.perf_counter()
        view = View(name=f"frame{index}", azimuth=azimuth, elevation=job.elevation)
        frame = render(volume, view.apply(scene), backend=job.backend)
        _STATS["renders"] += 1
        out.append((index, frame_output(index, frame.image, job.folder), time.perf_counter() - t0))
    return out


WARM_UP_SIZE = (16, 16)


def _scan_volume_within(seconds: float | None, scan, labels, options, memory_limit=None):
    """:func:`_scan_volume`, given at most ``seconds`` (None: as long as it takes). The read
    runs in a daemon thread; one that does not return in time (a scan that never ends, such
    as a pipe) is left behind, and TimeoutError raised."""
    if seconds is None:
        return _scan_volume(scan, labels, options, memory_limit)
    found: dict = {}

    def read() -> None:
        try:
            found["volume"] = _scan_volume(scan, labels, options, memory_limit)
        except BaseException as e:  # noqa: BLE001 - handed to the caller
            found["error"] = e

    thread = threading.Thread(target=read, name="vomkit-warm-up-read", daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        raise TimeoutError(f"{scan}: not read in {seconds:g} s")
    if "error" in found:
        raise found["error"]
    return found["volume"]


def warm_up(
    scan: str | None,
    labels: str | None,
    options,
    scene: dict,
    backend="cpu",
    read_timeout: float | None = None,
    memory_limit: int | None = None,
) -> float:
    """Compile (or load from numba's cache) the kernels for this scan's voxel type: a tiny
    render of the scan itself, which also leaves the volume in this process's cache.

    ``read_timeout``: the most seconds reading the scan may take (the render is tiny, and its
    sample count bounded, so it cannot stall). ``memory_limit``: the budget its cases open
    it with (:func:`load_volume`).

    Returns the seconds it took, or -1.0 when the scan could not be read (in time) or
    rendered (its case will report why).
    """
    from ..render import render

    try:
        volume, _ = _scan_volume_within(read_timeout, scan, labels, options, memory_limit)
        small = Scene.from_dict(scene, source="warm-up").replace(size=WARM_UP_SIZE)
        t0 = time.perf_counter()
        render(volume, small, backend=backend)
    except Exception:  # the case's own task reports what is wrong, in its row
        return -1.0
    return time.perf_counter() - t0


def warm_up_first(
    candidates,
    options,
    scene: dict,
    backend="cpu",
    read_timeout: float | None = None,
    memory_limit: int | None = None,
) -> float:
    """:func:`warm_up` on the first of ``candidates`` (``(scan, labels)`` pairs) that can be
    read and rendered; -1.0 when none can."""
    for scan, labels in candidates:
        seconds = warm_up(scan, labels, options, scene, backend, read_timeout, memory_limit)
        if seconds >= 0:
            return seconds
    return -1.0
