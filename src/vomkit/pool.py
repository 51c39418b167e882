"""Whether numba's worker threads are likely awake: the VOM runs serially when they are not.

A parallel region ends at a barrier that waits for every worker. A worker that has been idle
for more than about 10-20 ms sleeps, and on the virtual machines vomkit is developed on, waking
it takes 4-6 ms: an isolated re-shade of 512x512 (a slider moved once) took 6-8 ms with two
threads and 2.8-3.3 ms with one (``benchmarks/README.md``). The kernels that leave the workers
busy (the ray cast) or that come in bursts (the VOM) call :func:`mark_busy`; the VOM asks
:func:`recently_busy` and takes one band on the calling thread when nothing ran for
:data:`IDLE_S`. In a burst (a drag, a render's ray cast then VOM, a benchmark's repeats) the
second call wakes the workers and the later ones find them awake.
"""

from __future__ import annotations

import time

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
