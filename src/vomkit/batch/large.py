"""Cases and turntables whose scan does not fit one worker: every frame cast across all the
workers (:func:`vomkit.batch.sortlast.render_distributed`), driven from the client.

Which scans fit is decided on the client, from the headers alone (:func:`rendered_size`: the
rendered size of ``io._memory.rendered_bytes``, plus the labels, as :func:`vomkit.io.open_volume`
counts it), against the budget of :func:`case_budget`: the memory limit given
(``memory_limit=``, ``--memory-limit``, ``VOMKIT_MEMORY_LIMIT``), else on a cluster half the
smallest worker's memory limit (``sortlast.worker_budget``), else in this process the memory
budget of :mod:`vomkit.memory`. A scan the client cannot size without downloading it (a URL
other than ``file://`` and OME-Zarr) or reading from a pipe goes to one worker, which opens
it with :func:`vomkit.io.open_volume`: read by windows there if it does not fit.

On a cluster the large cases run one at a time in a thread of the client (:class:`LargeCases`),
starting once no small case waits for a worker, so that their tasks take the workers the
small cases free and no small case waits behind them; each view is one sort-last frame, its
images written by the client. In this process (``client=None``) a large case is read by
windows and cast brick by brick here (``cast="bricks"``, :func:`.tasks.run_case`). Both open
the scan with :func:`vomkit.io.open_lazy` (its own levels): a batch gives the same pictures
on a cluster and in this process.
"""

from __future__ import annotations

import os
import queue
import stat
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..errors import VomkitError
from ..memory import ENV_VAR, memory_budget, memory_limit
from ..scene import Scene
from .tasks import (
    BRICKS,
    MEMORY,
    WORKERS,
    CaseJob,
    case_row,
    case_scene,
    forget_volumes,
    frame_output,
    one_line,
    timed_out_row,
)
from .views import View

POLL_S = 0.05  # how often a bounded header read is looked at


def given_limit(limit: str | int | None = None) -> int | None:
    """The memory limit given (bytes): ``limit`` (a size, ``"8GB"``), else the limit of a
    :func:`vomkit.memory.limit_memory` block or ``VOMKIT_MEMORY_LIMIT``; None when none is."""
    if limit is not None:
        return memory_budget(limit)
    value, origin = memory_limit()
    return value if origin in ("memory_limit", ENV_VAR) else None


def case_budget(client, given: int | None) -> int | None:
    """The bytes one case may take to render on one worker: ``given``, else half the smallest
    worker's memory limit (``client``), else this process's memory budget (None: unknown)."""
    if given is not None:
        return given
    if client is not None:
        from .sortlast import worker_budget

        return worker_budget(client)
    return memory_budget()


def sized_here(path: str) -> bool:
    """Whether this process reads the header of ``path`` without downloading the file or
    taking data from a pipe: a local file or folder, a ``file://`` URL, an OME-Zarr URL."""
    from ..io import remote

    if remote.is_url(path):
        from ..io.omezarr import is_zarr_url

        return path.startswith("file://") or is_zarr_url(path)
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return stat.S_ISREG(mode) or stat.S_ISDIR(mode)


def _label_bytes(labels: str, voxels: int) -> int:
    """What the labels add on the scan's grid: their type's size a voxel, from their header
    (float labels are cast to int32); one byte a voxel where the header does not say (a
    folder of masks, a ``.seg.nrrd``, a label file that is not sized here)."""
    from pathlib import Path

    from ..io import open_source
    from ..io.registry import reader_for

    try:
        if not sized_here(labels) or reader_for(Path(labels)).open is None:
            return voxels
        dtype = np.dtype(open_source(labels).dtype)
    except (VomkitError, OSError, ValueError):
        return voxels
    return voxels * (4 if dtype.kind == "f" else dtype.itemsize)


def rendered_size(scan: str, labels: str | None = None, options=()) -> int | None:
    """The bytes ``scan`` (with ``labels``) takes to render whole in one process, from its
    headers (:func:`vomkit.io.open_source`); None when it is not sized here
    (:func:`sized_here`) or its header cannot be read (its case will say why)."""
    from ..data import sample_name
    from ..io import open_source
    from ..io._memory import rendered_bytes

    if scan is None or sample_name(scan) is not None or not sized_here(scan):
        return None
    try:
        source = open_source(scan, **{k: v for k, v in dict(options).items() if v is not None})
    except (VomkitError, OSError, ValueError):
        return None
    shape = tuple(int(n) for n in source.shape)
    size = rendered_bytes(shape, np.dtype(source.dtype).itemsize)
    return size + (_label_bytes(labels, int(np.prod(shape))) if labels else 0)


def bounded_map(fn: Callable, items: Sequence, seconds: float | None) -> list:
    """``[fn(item) for item in items]`` in a daemon thread, each call given at most
    ``seconds`` (None: as long as it takes): a call past its time gives None and is left
    behind with its thread, and the items after it go on in a new thread. An error gives
    None."""
    results: list = [None] * len(items)
    lock = threading.Lock()
    start = 0
    while start < len(items):
        state = {"at": start, "since": time.monotonic(), "left": False}

        def work(first: int, state=state) -> None:
            for k in range(first, len(items)):
                with lock:
                    if state["left"]:
                        return
                    state["at"], state["since"] = k, time.monotonic()
                try:
                    value = fn(items[k])
                except Exception:  # noqa: BLE001 - its case reports it
                    value = None
                with lock:
                    if state["left"]:
                        return
                    results[k] = value
            with lock:
                state["at"] = len(items)

        thread = threading.Thread(target=work, args=(start,), daemon=True, name="vomkit-sizes")
        thread.start()
        while True:
            thread.join(POLL_S if seconds is not None else None)
            with lock:
                at, since = state["at"], state["since"]
                if not thread.is_alive() or at >= len(items):
                    start = len(items)
                    break
                if time.monotonic() - since > seconds:
                    state["left"] = True
                    start = at + 1
                    break
    return results


def place(
    todo: list[tuple[CaseJob, dict]],
    client,
    limit: str | int | None = None,
    read_timeout: float | None = None,
) -> list[tuple[CaseJob, dict]]:
    """Each case's job with how it is cast: ``cast=WORKERS`` (on a cluster) or ``BRICKS``
    (in this process) when its :func:`rendered_size` is over :func:`case_budget`, with that
    budget as its ``memory_limit``; else as planned (``MEMORY``), with the limit given. Each
    header read is given at most ``read_timeout`` seconds."""
    given = given_limit(limit)
    budget = case_budget(client, given)
    jobs = [replace(job, memory_limit=given) for job, _ in todo]
    if budget is None or not jobs:
        return list(zip(jobs, (h for _, h in todo), strict=True))
    sizes = bounded_map(lambda j: rendered_size(j.scan, j.labels, j.options), jobs, read_timeout)
    large = WORKERS if client is not None else BRICKS
    placed = []
    for job, (_, hashes), size in zip(jobs, todo, sizes, strict=True):
        if size is not None and size > budget:
            job = replace(job, cast=large, memory_limit=budget)
        placed.append((job, hashes))
    return placed


class CaseStopped(VomkitError):
    """A case past its time asked for another task."""


class CaseTasks:
    """``client`` as :func:`~.sortlast.render_distributed` uses it, keeping the futures of one
    case (released after each frame), so that a case past its time can be cancelled; once
    :meth:`stop` is called, it refuses new tasks."""

    def __init__(self, client) -> None:
        self._client = client
        self._lock = threading.Lock()
        self.futures: list = []
        self.stopped = False

    def submit(self, *args, **kwargs):
        with self._lock:
            if self.stopped:
                raise CaseStopped("the case was stopped")
            future = self._client.submit(*args, **kwargs)
            self.futures.append(future)
        return future

    def release(self) -> None:
        """Forget the frame's futures (their results leave the workers' memory)."""
        with self._lock:
            self.futures.clear()

    def stop(self) -> list:
        """Refuse new tasks; the futures of the frame in progress."""
        with self._lock:
            self.stopped = True
            return list(self.futures)

    def __getattr__(self, name: str):
        return getattr(self._client, name)


def distributed_view(scan: str, labels, options, limit, client) -> Callable:
    """The function that renders a scene of the scan across ``client``'s workers."""
    from .sortlast import render_distributed

    def render_view(scene: Scene):
        frame = render_distributed(scan, scene, client, labels=labels,
                                   options=dict(options), memory_limit=limit)  # fmt: skip
        release = getattr(client, "release", None)
        if release is not None:
            release()
        return frame

    return render_view


def render_case_on_workers(job: CaseJob, client) -> dict:
    """Render and write one case, each view cast across all ``client``'s workers; its row
    (``worker`` ``all``, ``cast`` ``workers``; ``load_s`` the headers read here, the bricks
    being read on the workers within ``raycast_s``)."""

    def opened():
        from ..io import open_lazy

        t0 = time.perf_counter()
        volume = open_lazy(job.scan, labels=job.labels, memory_limit=job.memory_limit,
                           **dict(job.options))  # fmt: skip
        render_view = distributed_view(job.scan, job.labels, job.options, job.memory_limit,
                                       client)  # fmt: skip
        return volume, time.perf_counter() - t0, WORKERS, render_view

    return case_row(job, "all", opened)


@dataclass
class _Running:
    job: CaseJob
    hashes: dict
    tasks: CaseTasks
    since: float


class LargeCases:
    """The cases of ``todo`` (all ``cast=WORKERS``) rendered one at a time, in order, in a
    thread of the client (:meth:`start`); :meth:`collect` gives ``(job, hashes, row)`` of
    those finished. ``timeout``: a case running longer (timed from its start here) is
    stopped: no new task of it is sent, those sent are cancelled, and its row says it was
    stopped."""

    def __init__(self, client, todo: list[tuple[CaseJob, dict]], timeout: float | None) -> None:
        self.client = client
        self.todo = list(todo)
        self.timeout = timeout
        self._rows: queue.Queue = queue.Queue()
        self._lock = threading.Lock()
        self._running: _Running | None = None
        self._closed = False
        self._thread: threading.Thread | None = None

    @property
    def started(self) -> bool:
        return self._thread is not None

    @property
    def active(self) -> bool:
        """Cases not yet collected."""
        if not self.todo:
            return False
        alive = self._thread is None or self._thread.is_alive()
        return alive or not self._rows.empty()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._drive, daemon=True, name="vomkit-large")
        self._thread.start()

    def _drive(self) -> None:
        try:  # the workers let go of the small cases' volumes: theirs the bricks now
            self.client.run(forget_volumes, on_error="ignore")
        except Exception:  # noqa: BLE001 - a worker lost meanwhile: it holds nothing
            pass
        for job, hashes in self.todo:
            tasks = CaseTasks(self.client)
            with self._lock:
                if self._closed:
                    return
                self._running = _Running(job, hashes, tasks, time.monotonic())
            try:
                row = render_case_on_workers(job, tasks)
            except BaseException as e:  # noqa: BLE001 - a cancelled future, a lost client
                row = {"case": job.case, "worker": "all", "cast": WORKERS, "status": "error",
                       "message": one_line(e), "outputs": ""}  # fmt: skip
            with self._lock:
                self._running = None
                if tasks.stopped:  # its row is the timeout's, given already
                    continue
            self._rows.put((job, hashes, row))

    def collect(self) -> list[tuple[CaseJob, dict, dict]]:
        """The rows of the cases finished (or stopped) since the last call."""
        out = []
        stopped = self._overdue()
        if stopped is not None:
            out.append(stopped)
        while True:
            try:
                out.append(self._rows.get_nowait())
            except queue.Empty:
                return out

    def _overdue(self):
        if self.timeout is None:
            return None
        with self._lock:
            running = self._running
            if running is None or time.monotonic() - running.since <= self.timeout:
                return None
            futures = running.tasks.stop()
            self._running = None
        # Its tasks are runs of bricks, each a part of one frame: cancelled, a run in progress
        # ends on its own, and no worker (nor the small cases it may hold) is restarted.
        self.client.cancel(futures)
        row = {**timed_out_row(running.job.case, self.timeout), "worker": "all",
               "cast": WORKERS}  # fmt: skip
        return running.job, running.hashes, row

    def close(self) -> None:
        """Start no other case; cancel the tasks of the one in progress."""
        with self._lock:
            self._closed = True
            running = self._running
        if running is not None:
            self.client.cancel(running.tasks.stop())


def frames_on_workers(
    scan: str,
    scene: dict,
    client,
    *,
    labels: str | None,
    structures: str | None,
    options,
    limit: int,
    azimuths: Sequence[float],
    elevation: float | None,
    folder: str | None,
) -> Iterator[bytes | str]:
    """A turntable's frames in order, each cast across all ``client``'s workers (their brick
    caches kept from frame to frame: a frame's picture does not depend on those before it);
    each yielded as :func:`.tasks.frame_output` gives it."""
    from ..io import open_lazy

    volume = open_lazy(scan, labels=labels, memory_limit=limit, **dict(options))  # headers
    base = case_scene(Scene.from_dict(scene, source="turntable"), volume, structures)
    # One frame at a time: two in flight (a thread each) measured no faster on 2 cores, the
    # workers being busy with one frame's runs already (12 frames, 128x128 and 320x320).
    tasks = CaseTasks(client)
    render_view = distributed_view(scan, labels, options, limit, tasks)
    for index, azimuth in enumerate(azimuths):
        view = View(name=f"frame{index}", azimuth=azimuth, elevation=elevation)
        yield frame_output(index, render_view(view.apply(base)).image, folder)


__all__ = [
    "BRICKS",
    "MEMORY",
    "WORKERS",
    "CaseTasks",
    "LargeCases",
    "bounded_map",
    "case_budget",
    "frames_on_workers",
    "given_limit",
    "place",
    "render_case_on_workers",
    "rendered_size",
    "sized_here",
]
