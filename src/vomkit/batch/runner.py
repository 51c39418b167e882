"""``render_batch``: many scans, one scene, several views, on a Dask cluster or in-process.

Each case is one task (its volume is read on the worker, once for all its views); results
are rows of ``results.csv``. Outputs are written atomically under names fixed by the case and
view, so a task that Dask re-runs after a worker died writes the same files again, whole;
the temporary files a killed worker left are removed when the next run starts.

``case_timeout`` bounds each case (its read and all its views). On Dask, each case logs its
start on the scheduler (an event), the client times it from when it sees that event, and a
case past its time is cancelled and its worker restarted by its nanny, which stops the
thread no Python code can interrupt. In this process (``client=None``), the cases run one
at a time in a child process, which is ended and replaced when a case runs past its time.
Either way the case is an ``error`` row and the batch goes on.

A case whose scan does not fit one worker (:mod:`.large`) is cast across all the workers,
one view at a time, from a thread of the client; such cases run one at a time once no small
case waits for a worker, and ``case_timeout`` bounds each from its start there. In this
process such a case is cast brick by brick, out of core.
"""

from __future__ import annotations

import math
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ParameterError
from ..outputs import is_complete_png, remove_partial
from ..scene import Scene, load_scene
from .cluster import restart_workers, worker_count
from .large import LargeCases, place
from .manifest import Case, scan_fingerprint
from .progress import Progress
from .report import INDEX, RESULTS, read_results, scene_hash, write_contact_sheet, write_results
from .tasks import (
    MEMORY,
    WORKERS,
    CaseJob,
    one_line,
    output_names,
    run_case,
    run_case_reporting,
    timed_out_row,
    warm_up_first,
)
from .views import SCENE_VIEW, View

SAVE_EVERY_S = 2.0  # results.csv is rewritten at most this often while cases finish
WARM_UP_TRIES = 3  # scans tried for the warm-up render before giving up on it
POLL_S = 0.1  # with a case timeout: how often finished cases are collected
LOOK_S = 1.0  # ... and how often the running cases' clocks are read, at most


@dataclass(kw_only=True)
class BatchResult:
    """What a batch did: every case's row (earlier runs' included), counts and seconds.

    ``warm_up_s`` maps each worker to its kernel warm-up (compile or cache load) seconds;
    ``casts`` counts the cases rendered by how their scan was cast (``memory``, ``bricks``,
    ``workers``: the ``cast`` column of ``results.csv``).
    """

    rows: dict[str, dict]
    rendered: int = 0
    skipped: int = 0
    failed: int = 0
    seconds: float = 0.0
    warm_up_s: dict[str, float] = field(default_factory=dict)
    casts: dict[str, int] = field(default_factory=dict)
    results: Path | None = None
    index: Path | None = None


def _outputs_complete(outdir: Path, row: dict) -> bool:
    """Every output the row names is a whole PNG (not cut short, not replaced by a stub)."""
    names = [n for n in (row.get("outputs") or "").split(";") if n]
    return bool(names) and all(is_complete_png(outdir / n) for n in names)


def check_case_timeout(seconds: float | None) -> float | None:
    """``case_timeout`` as seconds > 0 (None: no limit), or a ParameterError."""
    if seconds is None:
        return None
    if isinstance(seconds, bool) or not isinstance(seconds, int | float):
        raise ParameterError(f"--case-timeout must be a number of seconds, got {seconds!r}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise ParameterError(f"--case-timeout must be more than 0 seconds, got {seconds:g}")
    return float(seconds)


def plan(
    cases: Sequence[Case],
    scene: Scene,
    outdir: Path,
    *,
    views: Sequence[View],
    figure: bool,
    caption: str | None,
    reader_options: dict,
    scene_of: Callable[[str], Scene],
    backend: str,
) -> list[tuple[CaseJob, dict]]:
    """Each case's job and the hashes that identify its outputs."""
    jobs = []
    options = tuple(sorted(reader_options.items()))
    scenes: dict[str, Scene] = {}
    for case in cases:
        if case.scene and case.scene not in scenes:
            scenes[case.scene] = scene_of(case.scene)
        s = scenes[case.scene] if case.scene else scene
        extra = {
            "views": [(v.name, v.azimuth, v.elevation) for v in views],
            "figure": figure,
            "caption": caption,
            "structures": case.structures,
            "backend": backend,
            "options": [list(o) for o in options],
        }
        job = CaseJob(
            case=case.name,
            scan=case.scan,
            labels=case.labels,
            options=options,
            scene=s.to_dict(),
            structures=case.structures,
            views=tuple(views),
            figure=figure,
            caption=caption,
            outdir=str(outdir),
            backend=backend,
        )
        hashes = {
            "scan": case.scan,
            "labels": case.labels or "",
            "scene_hash": scene_hash(s, **extra),
            "scan_hash": scan_fingerprint(case),
        }
        jobs.append((job, hashes))
    return jobs


def render_batch(
    cases: Sequence[Case],
    scene: Scene,
    outdir: str | Path,
    *,
    client=None,
    views: Sequence[View] = (SCENE_VIEW,),
    figure: bool = False,
    caption: str | None = None,
    resume: bool = False,
    reader_options: dict | None = None,
    scene_of: Callable[[str], Scene] = load_scene,
    backend: str = "cpu",
    progress: bool | None = False,
    case_timeout: float | None = None,
    memory_limit: str | int | None = None,
) -> BatchResult:
    """Render every case's views into ``outdir``; write ``results.csv`` and ``index.html``.

    Args:
        cases: the scans (``manifest.read_cases``); their names must be unique.
        scene: the scene of every case without a ``scene`` file of its own.
        client: a ``distributed.Client`` to run on; None renders in this process.
        views: the cameras (``views.parse_views``).
        figure: also write the paper's triptych of each view.
        resume: skip cases whose outputs exist and were made from the same scene and the
            same scan files (``scene_hash`` and ``scan_hash`` in ``results.csv``).
        reader_options: passed to ``vomkit.load`` for every scan.
        scene_of: reads a case's own scene file (the CLI applies its options on top).
        case_timeout: the most seconds one case may take (see the module docstring); None:
            no limit.
        memory_limit: the bytes (or a size, ``"8GB"``) a case may take to render on one
            worker; default ``VOMKIT_MEMORY_LIMIT``, else half the smallest worker's memory
            limit (in this process: the memory budget). A case over it is cast across all
            the workers (in this process: brick by brick); its row's ``worker`` is ``all``
            and its ``cast`` ``workers`` (``bricks``).

    A case that fails is a row with status ``error`` and a one-line message; the others
    complete. The bar (``progress``: True draws it, None only on a terminal or in a notebook)
    counts cases done and failed. Temporary files that an earlier run's killed worker left
    beside this batch's outputs are removed first; ``resume`` trusts an output only when it
    is a whole PNG.
    """
    t0 = time.perf_counter()
    case_timeout = check_case_timeout(case_timeout)
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise ParameterError(f"output folder {outdir} is a file")
    if len({c.name for c in cases}) != len(cases):
        raise ParameterError("case names must be unique")
    outdir.mkdir(parents=True, exist_ok=True)
    jobs = plan(
        cases, scene, outdir, views=tuple(views), figure=figure, caption=caption,
        reader_options=reader_options or {}, scene_of=scene_of, backend=backend,
    )  # fmt: skip
    names = [n for job, _ in jobs for n in output_names(job.case, job.views, job.figure)]
    remove_partial(outdir / n for n in (*names, RESULTS, INDEX))
    rows = read_results(outdir)
    todo = []
    result = BatchResult(rows=rows)
    for job, hashes in jobs:
        old = rows.get(job.case)
        if (
            resume
            and old is not None
            and old.get("status") == "ok"
            and old.get("scene_hash") == hashes["scene_hash"]
            and old.get("scan_hash") == hashes["scan_hash"]
            and old.get("outputs") == ";".join(output_names(job.case, job.views, job.figure))
            and _outputs_complete(outdir, old)
        ):
            result.skipped += 1
            continue
        todo.append((job, hashes))
    todo = place(todo, client, memory_limit, case_timeout)  # from the headers, on this side
    order = [job.case for job, _ in jobs]
    if todo and not (client is None and case_timeout is not None):  # the child warms up
        result.warm_up_s = _warm_up(client, _warm_up_jobs(todo), case_timeout)
    last_save = time.perf_counter()
    with Progress(len(todo), "case", enabled=progress) as bar:
        try:
            for job, hashes, row in _run(client, todo, case_timeout, result.warm_up_s):
                rows[job.case] = {**row, **hashes}
                ok = row["status"] == "ok"
                result.rendered += 1
                result.failed += not ok
                if ok:
                    cast = row.get("cast", MEMORY)
                    result.casts[cast] = result.casts.get(cast, 0) + 1
                bar.update(ok=ok)
                if time.perf_counter() - last_save > SAVE_EVERY_S:
                    write_results(outdir, _ordered(rows, order))
                    last_save = time.perf_counter()
        finally:  # an interrupted run keeps what it finished
            result.rows = _ordered(rows, order)
            result.results = write_results(outdir, result.rows)
            result.index = write_contact_sheet(outdir, result.rows)
    result.seconds = time.perf_counter() - t0
    return result


def _ordered(rows: dict[str, dict], order: list[str]) -> dict[str, dict]:
    """This batch's cases in its order, then those only an earlier run had."""
    return {**{c: rows[c] for c in order if c in rows}, **rows}


def _warm_up(client, jobs: list[CaseJob], read_timeout: float | None) -> dict[str, float]:
    """Each worker compiles (or loads from numba's cache) the kernels before its first timed
    case, on the first readable scan of ``jobs``; seconds per worker (-1: none could be read,
    each read given at most ``read_timeout`` seconds)."""
    args = _warm_up_args(jobs, read_timeout)
    if client is None:
        return {"local": warm_up_first(*args)}
    return client.run(warm_up_first, *args, on_error="ignore")  # a worker lost meanwhile: skipped


def _warm_up_jobs(todo) -> list[CaseJob]:
    """The first cases whose scans fit one worker (a large scan is never read whole for a
    warm-up); none: the first case, whose warm-up renders the built-in scan."""
    small = [job for job, _ in todo if job.cast == MEMORY][:WARM_UP_TRIES]
    return small or [todo[0][0]]


def _warm_up_args(jobs: list[CaseJob], read_timeout: float | None) -> tuple:
    if jobs[0].cast == MEMORY:
        candidates = [(j.scan, j.labels) for j in jobs]
    else:  # the brick kernels are the in-memory ones: compiled on a small built-in scan
        candidates = [(None, None)]
    return (candidates, jobs[0].options, jobs[0].scene, jobs[0].backend, read_timeout,
            jobs[0].memory_limit if jobs[0].cast == MEMORY else None)  # fmt: skip


def _run(client, todo, case_timeout: float | None = None, warm_up_s: dict | None = None):
    """Yield ``(job, hashes, row)`` as cases finish."""
    if client is None:
        if case_timeout is not None:
            yield from _run_in_child(todo, case_timeout, {} if warm_up_s is None else warm_up_s)
            return
        for job, hashes in todo:
            yield job, hashes, run_case(job)
        return
    from distributed import as_completed

    topic = f"vomkit-case-started-{uuid.uuid4().hex}"
    large = LargeCases(client, [(j, h) for j, h in todo if j.cast == WORKERS], case_timeout)
    futures = {}
    for job, hashes in todo:
        if job.cast == WORKERS:
            continue
        key = f"vomkit-case-{job.case}-{hashes['scene_hash']}"
        if case_timeout is None:
            future = client.submit(run_case, job, key=key, pure=False)
        else:
            future = client.submit(run_case_reporting, job, topic, key=key, pure=False)
        futures[future] = (job, hashes)
    try:
        if case_timeout is None and not large.todo:
            for future in as_completed(futures):
                job, hashes = futures[future]
                yield job, hashes, _result_row(future, job)
        else:
            yield from _watch(client, futures, topic, case_timeout, large)
    finally:
        client.cancel(list(futures))
        large.close()


def _result_row(future, job: CaseJob) -> dict:
    try:
        return future.result()
    except Exception as e:  # e.g. KilledWorker: the case's workers kept dying
        return {"case": job.case, "status": "error", "message": one_line(e), "outputs": ""}


def _watch(client, futures: dict, topic: str, timeout: float | None, large: LargeCases):
    """Yield ``(job, hashes, row)`` as each case finishes, or is stopped after running
    ``timeout`` seconds (None: none is): a case on one worker timed from when the client
    first saw its start event (the clocks of the client, the scheduler and the workers are
    never compared). The ``large`` cases start once fewer small cases are left than there
    are workers: none of those waits for a worker then."""
    pending = set(futures)
    by_case = {job.case: future for future, (job, _) in futures.items()}
    started: dict[str, tuple[float, str]] = {}  # case -> (first seen, worker)
    seen: set = set()
    look_every = LOOK_S if timeout is None else min(LOOK_S, timeout / 4)
    next_look = 0.0
    workers = max(1, worker_count(client)) if large.todo else 1
    while pending or large.active:
        done = [f for f in pending if f.done()]
        for future in done:
            pending.discard(future)
            job, hashes = futures[future]
            yield job, hashes, _result_row(future, job)
        now = time.monotonic()
        if timeout is not None and now >= next_look:
            next_look = now + look_every
            for event in client.get_events(topic):
                stamp, message = event
                key = (stamp, message["case"], message["worker"])
                if key not in seen:  # a case started (or started again, elsewhere)
                    seen.add(key)
                    started[message["case"]] = (now, message["worker"])
            overdue = [
                (case, worker)
                for case, (since, worker) in started.items()
                if now - since > timeout and by_case.get(case) in pending
            ]
            for case, worker in overdue:
                future = by_case[case]
                pending.discard(future)
                client.cancel([future])
                note = restart_workers(client, [worker])
                job, hashes = futures[future]
                yield job, hashes, timed_out_row(case, timeout, note)
        if large.todo and not large.started and len(pending) < workers:
            large.start()
        found = large.collect() if large.started else []
        yield from found
        if not done and not found:
            time.sleep(POLL_S)


def _ready() -> bool:
    """A child's first task: the renderer imported, before any case's clock starts."""
    import vomkit.render  # noqa: F401

    return True


def _run_in_child(todo, timeout: float, warm_up_s: dict):
    """The cases one at a time in a child process (spawned, so without this process's
    threads), ended and replaced when a case runs past ``timeout`` seconds."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    pool = None
    try:
        for job, hashes in todo:
            if pool is None:
                pool = ctx.Pool(1)
                pool.apply(_ready)
                args = _warm_up_args(_warm_up_jobs(todo), timeout)
                warm_up_s.setdefault("local", pool.apply(warm_up_first, args))
            pending = pool.apply_async(run_case, (job,))
            try:
                row = pending.get(timeout)
            except multiprocessing.TimeoutError:
                pool.terminate()
                pool.join()
                pool = None
                row = timed_out_row(job.case, timeout)
            yield job, hashes, row
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
