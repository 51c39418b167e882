"""``render_batch``: many scans, one scene, several views, on a Dask cluster or in-process.

Each case is one task (its volume is read on the worker, once for all its views); results
are rows of ``results.csv``. Outputs are written atomically under names fixed by the case and
view, so a task that Dask re-runs after a worker died writes the same files again, whole.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ParameterError
from ..scene import Scene, load_scene
from .manifest import Case, scan_fingerprint
from .progress import Progress
from .report import read_results, scene_hash, write_contact_sheet, write_results
from .tasks import CaseJob, one_line, output_names, run_case, warm_up_first
from .views import SCENE_VIEW, View

SAVE_EVERY_S = 2.0  # results.csv is rewritten at most this often while cases finish
WARM_UP_TRIES = 3  # scans tried for the warm-up render before giving up on it


@dataclass(kw_only=True)
class BatchResult:
    """What a batch did: every case's row (earlier runs' included), counts and seconds.

    ``warm_up_s`` maps each worker to its kernel warm-up (compile or cache load) seconds.
    """

    rows: dict[str, dict]
    rendered: int = 0
    skipped: int = 0
    failed: int = 0
    seconds: float = 0.0
    warm_up_s: dict[str, float] = field(default_factory=dict)
    results: Path | None = None
    index: Path | None = None


def _outputs_exist(outdir: Path, row: dict) -> bool:
    names = [n for n in (row.get("outputs") or "").split(";") if n]
    return bool(names) and all((outdir / n).is_file() for n in names)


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

    A case that fails is a row with status ``error`` and a one-line message; the others
    complete. The bar (``progress``: True draws it, None only on a terminal or in a notebook)
    counts cases done and failed.
    """
    t0 = time.perf_counter()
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
            and _outputs_exist(outdir, old)
        ):
            result.skipped += 1
            continue
        todo.append((job, hashes))
    order = [job.case for job, _ in jobs]
    if todo:
        result.warm_up_s = _warm_up(client, [job for job, _ in todo[:WARM_UP_TRIES]])
    last_save = time.perf_counter()
    with Progress(len(todo), "case", enabled=progress) as bar:
        try:
            for job, hashes, row in _run(client, todo):
                rows[job.case] = {**row, **hashes}
                ok = row["status"] == "ok"
                result.rendered += 1
                result.failed += not ok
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


def _warm_up(client, jobs: list[CaseJob]) -> dict[str, float]:
    """Each worker compiles (or loads from numba's cache) the kernels before its first timed
    case, on the first readable scan of ``jobs``; seconds per worker (-1: none could be read)."""
    candidates = [(j.scan, j.labels) for j in jobs]
    args = (candidates, jobs[0].options, jobs[0].scene, jobs[0].backend)
    if client is None:
        return {"local": warm_up_first(*args)}
    return client.run(warm_up_first, *args, on_error="ignore")  # a worker lost meanwhile: skipped


def _run(client, todo):
    """Yield ``(job, hashes, row)`` as cases finish."""
    if client is None:
        for job, hashes in todo:
            yield job, hashes, run_case(job)
        return
    from distributed import as_completed

    futures = {}
    for job, hashes in todo:
        key = f"vomkit-case-{job.case}-{hashes['scene_hash']}"
        futures[client.submit(run_case, job, key=key, pure=False)] = (job, hashes)
    try:
        for future in as_completed(futures):
            job, hashes = futures[future]
            try:
                row = future.result()
            except Exception as e:  # e.g. KilledWorker: the case's workers kept dying
                row = {"case": job.case, "status": "error", "message": one_line(e), "outputs": ""}
            yield job, hashes, row
    finally:
        client.cancel(list(futures))
