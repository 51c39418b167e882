"""``render_turntable``: N frames around the up axis, spread over the workers.

Frames go out in chunks; a worker reads the volume once (``tasks.load_volume`` keeps it per
process) and renders all the frames of its chunks. The frames come back as PNG bytes and are
encoded in order as they arrive (a folder of PNGs is written by the workers themselves).

A scan that does not fit one worker (:mod:`.large`) is rendered a frame at a time, each
frame cast across all the workers, which keep the bricks they read for the next frames; in
this process it is cast brick by brick, out of core, its bricks kept likewise.
"""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..scene import Scene
from .cluster import worker_count
from .large import case_budget, frames_on_workers, given_limit, rendered_size
from .movie import check_movie_size, movie_kind, write_animation, write_video
from .progress import Progress
from .tasks import BRICKS, MEMORY, WORKERS, FramesJob, render_frames, warm_up


@dataclass(kw_only=True)
class TurntableResult:
    """The written output, its frame count, the seconds, the workers' warm-up seconds and
    how the scan was cast (``memory``: on each worker; ``workers``: every frame across all
    of them; ``bricks``: out of core in this process)."""

    out: Path
    frames: int
    seconds: float
    render_seconds: float
    warm_up_s: dict[str, float] = field(default_factory=dict)
    cast: str = MEMORY

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.render_seconds if self.render_seconds > 0 else math.inf


def turntable_azimuths(start: float, frames: int) -> tuple[float, ...]:
    """``frames`` azimuths a full turn apart, from ``start`` (degrees)."""
    return tuple(start + 360.0 * i / frames for i in range(frames))


def frame_chunks(frames: int, workers: int) -> list[tuple[int, ...]]:
    """Frame indices in chunks that shrink towards the end of the turn (guided scheduling):
    each chunk holds ``1 / (2 workers)`` of the frames still left, at least one. The first,
    large chunks keep the task count near ``2 workers ln(frames)``; the last ones are single
    frames, so workers finish within about one frame of each other (with equal chunks, four a
    worker, the last worker ran up to a whole chunk after the others)."""
    chunks, start = [], 0
    while start < frames:
        size = max(1, math.ceil((frames - start) / (2 * max(1, workers))))
        chunks.append(tuple(range(start, min(start + size, frames))))
        start += size
    return chunks


def _decode(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def render_turntable(
    scan: str | None,
    scene: Scene,
    out: str | Path,
    *,
    frames: int = 360,
    elevation: float | None = None,
    labels: str | None = None,
    structures: str | None = None,
    reader_options: dict | None = None,
    client=None,
    fps: float = 30.0,
    backend: str = "cpu",
    progress: bool | None = False,
    memory_limit: str | int | None = None,
) -> TurntableResult:
    """Render a turntable of ``scan`` (a path, ``vomkit:NAME`` for a built-in scan, or None:
    the default built-in scan) and write it to ``out``.

    Args:
        out: ``.mp4``/``.webm`` (PyAV), ``.gif``/``.webp`` (Pillow) or a folder (a trailing
            slash or no suffix) of ``frame-00000.png``...
        frames: the number of frames of the full turn; ``elevation`` the camera's (degrees,
            None: the scene's). The azimuth starts at the scene's.
        structures: ids or names whose halo (and vicinity shading) stays on for the movie.
        client: a ``distributed.Client``; None renders in this process.
        progress: a bar of frames done: True draws it, None only on a terminal or in a
            notebook, False never.
        memory_limit: the bytes (or a size, ``"8GB"``) the scan may take to render on one
            worker (default as for :func:`~vomkit.batch.render_batch`); a scan over it has
            every frame cast across all the workers (in this process: brick by brick).
    """
    t0 = time.perf_counter()
    if not 1 <= frames <= 100_000:
        raise ParameterError(f"--frames must be in [1, 100000], got {frames}")
    if not 0 < fps <= 240:
        raise ParameterError(f"--fps must be in (0, 240], got {fps}")
    out_text = str(out)
    kind = movie_kind(out_text)
    check_movie_size(out_text, scene.size)
    out = Path(out)
    folder = None
    if kind == "folder":
        out.mkdir(parents=True, exist_ok=True)
        folder = str(out)
    elif not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise ParameterError(f"output {out_text!r}: the folder {out.parent} does not exist")
    options = tuple(sorted((reader_options or {}).items()))
    azimuths = turntable_azimuths(scene.camera.azimuth, frames)
    d = scene.to_dict()
    given = given_limit(memory_limit)
    budget = case_budget(client, given)
    size = None if budget is None else rendered_size(scan, labels, options)
    cast = MEMORY if size is None or size <= budget else WORKERS if client else BRICKS
    limit = given if cast == MEMORY else budget
    jobs = [
        FramesJob(
            scan=scan,
            labels=labels,
            options=options,
            scene=d,
            structures=structures,
            azimuths=tuple(azimuths[i] for i in chunk),
            indices=chunk,
            elevation=elevation,
            folder=folder,
            backend=backend,
            cast=cast,
            memory_limit=limit,
        )  # fmt: skip
        for chunk in frame_chunks(frames, worker_count(client))
    ]
    # a large scan is never read whole for a warm-up: the built-in one compiles the kernels
    args = (scan, labels, options, d, backend, None, limit) if cast == MEMORY else (
        None, None, (), d, backend)  # fmt: skip
    warm = (
        {"local": warm_up(*args)}
        if client is None
        else client.run(warm_up, *args, on_error="ignore")
    )
    t1 = time.perf_counter()
    with Progress(frames, "frame", enabled=progress) as bar:
        if cast == WORKERS:
            ordered = _counted(frames_on_workers(
                scan, d, client, labels=labels, structures=structures, options=options,
                limit=limit, azimuths=azimuths, elevation=elevation, folder=folder,
            ), bar)  # fmt: skip
        else:
            ordered = _in_order(client, jobs, bar)
        if kind == "folder":
            written = sum(1 for _ in ordered)
        elif kind == "video":
            written = write_video(out, (_decode(b) for b in ordered), fps)
        else:
            written = write_animation(out, (_decode(b) for b in ordered), fps)
    return TurntableResult(
        out=out, frames=written, seconds=time.perf_counter() - t0,
        render_seconds=time.perf_counter() - t1, warm_up_s=warm, cast=cast,
    )  # fmt: skip


def _counted(frames, bar: Progress):
    for data in frames:
        bar.update()
        yield data


def _in_order(client, jobs: list[FramesJob], bar: Progress):
    """Yield each frame's result (PNG bytes or written name) in frame order."""
    if client is None:
        for job in jobs:
            for _, data, _ in render_frames(job):
                bar.update()
                yield data
        return
    from distributed import as_completed

    futures = [client.submit(render_frames, job, pure=False) for job in jobs]
    pending: dict[int, bytes | str] = {}
    following = 0
    try:
        for future in as_completed(futures):
            for index, data, _ in future.result():
                pending[index] = data
                bar.update()
            while following in pending:
                yield pending.pop(following)
                following += 1
    finally:
        client.cancel(futures)
