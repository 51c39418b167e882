"""Where a batch runs: a local cluster of worker processes, or an existing Dask scheduler.

Dask is imported here, inside the functions, so ``import vomkit`` works without it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from ..errors import VomkitError

INSTALL_HINT = 'pip install "vomkit[batch]"'
# One numba thread per worker process: the workers are the parallelism.
WORKER_ENV = {
    "NUMBA_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}


def require_distributed():
    """The ``distributed`` module, or a one-line VomkitError saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise VomkitError(f"running on workers needs dask.distributed: {INSTALL_HINT}") from None
    return distributed


def local_cluster(n_workers: int):
    """A LocalCluster of ``n_workers`` processes (one thread, one numba thread each) on
    127.0.0.1; its HTTP server (the dashboard, when bokeh is installed) on a free port."""
    distributed = require_distributed()
    import dask

    # Dask starts its workers with MALLOC_TRIM_THRESHOLD_ set, which turns off glibc's
    # adaptive mmap threshold: every scan-sized array is then mapped and faulted in afresh,
    # and a case read 40% slower than in a plain process (benchmarks/LOG.md). A case
    # allocates and frees the same sizes again and again, so the workers keep glibc's default.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        # None would still serve on 8787 and warn when that port is taken: a free port instead.
        return distributed.LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            env=dict(WORKER_ENV),
        )


@contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None) -> Iterator:
    """A ``distributed.Client``: on ``scheduler`` (or ``$DASK_SCHEDULER_ADDRESS``), else on a
    local cluster of ``workers`` processes (default: one per CPU). ``workers=0``: None, the
    batch runs in this process without Dask."""
    if workers is not None and scheduler:
        raise VomkitError("give either --workers or --scheduler, not both")
    scheduler = scheduler or (
        None if workers is not None else os.environ.get("DASK_SCHEDULER_ADDRESS")
    )
    if workers == 0:
        yield None
        return
    if workers is not None and workers < 0:
        raise VomkitError(f"--workers must be 0 or more, got {workers}")
    distributed = require_distributed()
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except OSError as e:
            raise VomkitError(f"cannot reach the scheduler {scheduler}: {e}") from None
        with client:
            yield client
        return
    with local_cluster(workers or os.cpu_count() or 1) as cluster, distributed.Client(cluster) as c:
        yield c


def dashboard_link(client) -> str | None:
    """The cluster's dashboard URL, or None when it serves none (no bokeh there)."""
    import urllib.request

    try:
        if "dashboard" not in client.scheduler_info().get("services", {}):
            return None
        link = client.dashboard_link
        with urllib.request.urlopen(link, timeout=2) as response:
            return link if response.status == 200 else None
    except Exception:  # unreachable, or the page is missing: no link to show
        return None


def restart_workers(client, workers: list[str]) -> str:
    """Restart ``workers`` (their nannies start fresh processes); "" when done, else the note
    for a stopped case's message saying that they could not be."""
    from .tasks import one_line

    try:
        status = client.restart_workers(list(workers), raise_for_error=False)
    except Exception as e:  # noqa: BLE001 - e.g. no nanny: the worker stays busy
        return f"; its worker could not be restarted ({one_line(e)})"
    failed = [status.get(w) for w in workers if status.get(w) not in ("OK", "removed")]
    if failed:
        return f"; its worker could not be restarted ({failed[0]})"
    return ""


def worker_count(client) -> int:
    return len(client.scheduler_info(n_workers=-1)["workers"]) if client is not None else 1
