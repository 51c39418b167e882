"""Saying so while numba compiles: one line per kernel group, the first time it compiles.

numba compiles vomkit's kernels on their first use and keeps them in its cache
(``__pycache__`` beside the sources, or ``NUMBA_CACHE_DIR``), so a machine pays once per
kernel and voxel type. A load from that cache is silent; a real compile fires numba's
``numba:compile`` event, which :func:`compile_notices` turns into one line such as
``compiling the ray caster for first use (once per machine and voxel type): about 12 s``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: Module prefix -> (what it compiles, its typical first compile in seconds on the 2-core
#: development machine, ``benchmarks/bench_startup.py``).
GROUPS = {
    "vomkit.raycast": ("the ray caster", 12),
    "vomkit.vom": ("the VOM effects", 10),
    "vomkit.occlusion": ("the occlusion operator", 3),
    "vomkit.study": ("the ground-truth renderer", 5),
}


def _group(dispatcher) -> str | None:
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    for prefix in GROUPS:
        if module == prefix or module.startswith(prefix + "."):
            return prefix
    return None


def notice(group: str) -> str:
    """The line said when ``group``'s kernels compile."""
    what, seconds = GROUPS[group]
    return f"compiling {what} for first use (once per machine and voxel type): about {seconds} s"


@contextmanager
def compile_notices(say: Callable[[str], None]) -> Iterator[set[str]]:
    """Within the block, call ``say(line)`` once for each kernel group numba compiles.

    Yields the set of groups announced so far. Loads from numba's cache say nothing.
    """
    from numba.core import event

    announced: set[str] = set()

    class _Listener(event.Listener):
        def on_start(self, ev):
            group = _group((ev.data or {}).get("dispatcher"))
            if group is not None and group not in announced:
                announced.add(group)
                say(notice(group))

        def on_end(self, ev):
            pass

    listener = _Listener()
    event.register("numba:compile", listener)
    try:
        yield announced
    finally:
        event.unregister("numba:compile", listener)
