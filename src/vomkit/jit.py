"""Saying so while numba compiles: one line per kernel group, the first time it compiles.

numba compiles vomkit's kernels on their first use and keeps them in its cache
(``__pycache__`` beside the sources, or ``NUMBA_CACHE_DIR``), so a machine pays once per
kernel (every scan reaches the ray caster as int16: one kernel for all voxel types). A load
from that cache is silent; a real compile fires numba's ``numba:compile`` event, which
:func:`compile_notices` turns into one line such as
``compiling the ray caster for first use (once per machine): about 6 s``.

A marker in vomkit's cache folder, keyed by the kernels' source, numba's version and the cache
location, says a group is compiled (:func:`compiled`, :func:`mark_compiled`).

This module starts no process. Compiling a group in a second process, beside this one's own
compiles, is the policy of the command line, the viewer and batch workers
(``vomkit.precompile``): it installs a starter here (:func:`set_starter`) that the stages ask
through :func:`request_ahead`, and a waiter per group that :func:`wait_ahead` runs before
the group's kernels are used. A library call (``vomkit.render``) installs nothing: it
compiles what it uses, in its own process.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

#: Module prefix -> (what it compiles, its typical first compile in seconds on 2 cores,
#: ``benchmarks/bench_startup.py``).
GROUPS = {
    "vomkit.raycaster": ("the ray caster", 6),
    "vomkit.effects": ("the effects", 7),
    "vomkit.occlusion": ("the occlusion operator", 2),
    "vomkit.occlusion.volume_field": ("vom-volume's tables and term", 5),
    "vomkit.study": ("the ground-truth renderer", 5),
}

#: The markers of the ray caster's compiled variants (``MODULE:VARIANT``: one variant of a
#: module's kernels, its marker keyed by the module's source).
LIT = "vomkit.raycaster:lit"
FLAT = "vomkit.raycaster:flat"
FLAT_NORMALS = "vomkit.raycaster:flat-normals"


def _group(dispatcher) -> str | None:
    """The group of ``dispatcher``'s module: the longest prefix in ``GROUPS`` that holds it."""
    module = getattr(getattr(dispatcher, "py_func", None), "__module__", "") or ""
    found = [p for p in GROUPS if module == p or module.startswith(p + ".")]
    return max(found, key=len) if found else None


def notice(group: str) -> str:
    """The line said when ``group``'s kernels compile."""
    what, seconds = GROUPS[group.split(":")[0]]  # MODULE:VARIANT: the module's
    return f"compiling {what} for first use (once per machine): about {seconds} s"


# The open compile_notices blocks, innermost last: what each says with, what it announced.
_SAYERS: list[tuple[Callable[[str], None], set[str]]] = []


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
    entry = (say, announced)
    _SAYERS.append(entry)
    try:
        yield announced
    finally:
        _SAYERS.remove(entry)
        event.unregister("numba:compile", listener)


# What a layer above may install (``vomkit.precompile``, for the command line, the viewer
# and batch workers; a library call installs nothing, so it starts no process): a starter
# that compiles a group in a second process, and a waiter per group it started.
_STARTER: list[Callable[[str], bool]] = []
_WAITERS: dict[str, Callable[[], None]] = {}
_MARKED: set[str] = set()


def set_starter(starter: Callable[[str], bool] | None) -> None:
    """Install (or, with None, remove) what :func:`request_ahead` calls."""
    _STARTER[:] = [] if starter is None else [starter]


def starter() -> Callable[[str], bool] | None:
    """The installed starter, or None."""
    return _STARTER[0] if _STARTER else None


def request_ahead(group: str) -> bool:
    """Ask for ``group``'s kernels to compile in a second process: True when the installed
    starter compiles them there (now or already); False when none is installed (a library
    call: this process compiles what it uses)."""
    return bool(_STARTER) and _STARTER[0](group)


def add_waiter(group: str, wait: Callable[[], None]) -> None:
    """What :func:`wait_ahead` runs for ``group`` (once)."""
    _WAITERS[group] = wait


def current_sayer() -> tuple[Callable[[str], None], set[str]] | None:
    """The innermost open :func:`compile_notices` block's ``say`` and its announced groups."""
    return _SAYERS[-1] if _SAYERS else None


_DIGESTS: dict[tuple[str, str], str] = {}  # (group, NUMBA_CACHE_DIR) -> its sources' key


def _digest(group: str) -> str:
    """The key of ``group``'s kernels: their source, numba's version and the cache location
    (read once per process: a flat frame asks for it each time it is cast)."""
    numba_cache = os.environ.get("NUMBA_CACHE_DIR", "")
    key = (group, numba_cache)
    if key not in _DIGESTS:
        import numba

        from .cache import source_digest

        here = Path(__file__).resolve().parent
        module = group.split(":")[0]  # MODULE:VARIANT: the module's source
        part = here.joinpath(*module.split(".")[1:])  # a package's folder, or a module's file
        sources = sorted(part.glob("*.py")) if part.is_dir() else [part.with_suffix(".py")]
        _DIGESTS[key] = source_digest(
            numba.__version__, numba_cache, str(here), *(p.read_bytes() for p in sources)
        )
    return _DIGESTS[key]


def marker_path(group: str) -> Path | None:
    """The file in vomkit's cache folder that says ``group`` is compiled (None: no cache)."""
    from .cache import cache_dir

    folder = cache_dir()
    if folder is None:
        return None
    return folder / f"compiled-{group.replace(':', '.')}-{_digest(group)}"


def compiled(group: str) -> bool:
    """Whether ``group``'s kernels are known to be in numba's cache (its marker exists)."""
    marker = marker_path(group)
    return marker is not None and marker.exists()


def mark_compiled(group: str) -> None:
    """Record that ``group``'s kernels are in numba's cache (once per process)."""
    if group in _MARKED:
        return
    _MARKED.add(group)
    marker = marker_path(group)
    if marker is not None:
        try:
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.touch()
        except OSError:  # an unwritable cache only costs the ahead-of-time compile
            pass


def wait_ahead(group: str) -> None:
    """Wait for ``group``'s compile in a second process, if one was started (its failure only
    means this process compiles the kernels itself)."""
    wait = _WAITERS.pop(group, None)
    if wait is not None:
        wait()
