"""The kernels' threads: chunks of one kernel run on a small pool, and whether it is awake.

The ray caster and the VOM are serial ``nogil`` numba kernels over a range of tiles or rows;
:func:`run_chunks` runs their chunks on :func:`threads` threads (the calling one and a pool),
as a ``prange`` loop would. A kernel compiled without ``parallel=True`` compiles about three
times faster (the ray caster: 4 s against 12.5-15.8 s on 2 cores, ``benchmarks/LOG.md``),
and the frames are the same.

Whether the workers are likely awake: the VOM runs serially when they are not.

A parallel region ends at a barrier that waits for every worker. A worker that has been idle
for more than about 10-20 ms sleeps, and on the virtual machines vomkit is developed on, waking
it takes 4-6 ms: an isolated re-shade of 512x512 (a slider moved once) took 6-8 ms with two
threads and 2.8-3.3 ms with one (``benchmarks/LOG.md``). The kernels that leave the workers
busy (the ray cast) or that come in bursts (the VOM) call :func:`mark_busy`; the VOM asks
:func:`recently_busy` and takes one band on the calling thread when nothing ran for
:data:`IDLE_S`. In a burst (a drag, a render's ray cast then VOM, a benchmark's repeats) the
second call wakes the workers and the later ones find them awake.

A render that a newer request may supersede (the viewer's level-of-detail frames and
refinements, ``vomkit.viewer.worker``) runs under :func:`interruptible`: a kernel that can
stop between parts of its work (the ray caster, in up to :data:`ROUNDS` pieces of tiles a
thread, :func:`run_pieces`) asks the check between them, and raises :class:`Interrupted` once
it says so. Outside :func:`interruptible` nothing changes but that no check is asked.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, wait
from contextlib import contextmanager

IDLE_S = 0.010  # a parallel region this long after the last one finds the workers awake

_last_busy = float("-inf")


def mark_busy() -> None:
    """Record that a kernel has just returned."""
    global _last_busy
    _last_busy = time.perf_counter()


def recently_busy(idle_s: float | None = None) -> bool:
    """Did a kernel run within the last ``idle_s`` seconds (default :data:`IDLE_S`), so that
    the workers are awake?"""
    return time.perf_counter() - _last_busy < (IDLE_S if idle_s is None else idle_s)


#: The pieces a thread's share of a kernel's work is cut into (the ray caster: 512x512
#: frames in pieces of about 10-20 ms on two cores, each about 10 us of hand-over), which
#: the threads take as each is done with one and an interruptible kernel checks between.
ROUNDS = 8


class Interrupted(Exception):
    """A kernel stopped between rounds because its :func:`interruptible` check said so."""


_local = threading.local()


@contextmanager
def interruptible(check: Callable[[], bool]) -> Iterator[None]:
    """Within the block, kernels on this thread that can stop between rounds call ``check``
    between them and raise :class:`Interrupted` when it returns True."""
    before = getattr(_local, "check", None)
    _local.check = check
    try:
        yield
    finally:
        _local.check = before


def interrupt_check() -> Callable[[], bool] | None:
    """The :func:`interruptible` check of this thread, or None (run in one round)."""
    return getattr(_local, "check", None)


def check_interrupt() -> None:
    """Raise :class:`Interrupted` if this thread's :func:`interruptible` check says so."""
    check = getattr(_local, "check", None)
    if check is not None and check():
        raise Interrupted


_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()


def threads() -> int:
    """How many threads the kernels use: numba's thread count (``NUMBA_NUM_THREADS``, or
    ``numba.set_num_threads`` in this thread), at least 1."""
    import numba

    try:
        return max(1, int(numba.get_num_threads()))
    except (RuntimeError, ValueError):  # no threading layer: the machine's cores
        return max(1, os.cpu_count() or 1)


def _pool(size: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE < size:
            old = _POOL
            _POOL = ThreadPoolExecutor(max_workers=size, thread_name_prefix="vomkit-kernel")
            _POOL_SIZE = size
            if old is not None:
                old.shutdown(wait=False)
        return _POOL


def run_chunks(chunk: Callable[[int], None], n: int) -> None:
    """``chunk(i)`` for ``i`` in ``range(n)``: ``0`` on the calling thread, the others on the
    pool at the same time (the kernels release the GIL); returns when all are done and
    re-raises the first error."""
    if n <= 1:
        if n == 1:
            chunk(0)
        return
    futures = [_pool(n - 1).submit(chunk, i) for i in range(1, n)]
    try:
        chunk(0)
    finally:
        wait(futures)  # no chunk outlives the call, even when chunk 0 failed
    for f in futures:
        f.result()


def run_pieces(
    piece: Callable[[int], None], pieces: int, parts: int,
    check: Callable[[], bool] | None = None,
) -> None:  # fmt: skip
    """``piece(i)`` for ``i`` in ``range(pieces)`` on ``parts`` threads (as
    :func:`run_chunks`), each taking the next piece not yet taken once it is done with one: a
    dynamic schedule, so that a thread whose core another process takes casts fewer pieces
    instead of holding the others up at the end. With ``check`` (an :func:`interruptible`
    check), each thread asks it before each of its pieces but its first and raises
    :class:`Interrupted` once it says so."""
    taken = itertools.count()  # its next() is one C call: atomic under the GIL

    def run(_t: int) -> None:
        first = True
        while (i := next(taken)) < pieces:
            if not first and check is not None and check():
                raise Interrupted
            first = False
            piece(i)

    run_chunks(run, max(1, min(parts, pieces)))


def split(n: int, kernel: Callable[[int, int], None]) -> None:
    """``kernel(start, stop)`` over ``range(n)`` cut into one contiguous part per thread
    (as ``prange``'s static schedule cuts it), the parts run at the same time."""
    parts = max(1, min(threads(), n))
    run_chunks(lambda t: kernel(t * n // parts, (t + 1) * n // parts), parts)
