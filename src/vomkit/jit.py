"""Saying so while numba compiles: one line per kernel group, the first time it compiles.

numba compiles vomkit's kernels on their first use and keeps them in its cache
(``__pycache__`` beside the sources, or ``NUMBA_CACHE_DIR``), so a machine pays once per
kernel (every scan reaches the ray caster as int16: one kernel for all voxel types). A load
from that cache is silent; a real compile fires numba's ``numba:compile`` event, which
:func:`compile_notices` turns into one line such as
``compiling the ray caster for first use (once per machine): about 6 s``.

The effects' kernels (and the ray caster's grid kernels) take one set of argument types
whatever the scan, so on a machine that has not compiled them yet, :func:`compile_ahead`
compiles them in a second process while this one compiles the ray caster (numba compiles one
function at a time per process), and :func:`wait_ahead` waits for it before the effects run:
the first picture costs about the longer of the two compiles instead of their sum. A marker
in vomkit's cache folder, keyed by the kernels' source, numba's version and the cache
location, says they are compiled.
``vom-volume``'s term kernel (``vomkit.occlusion.volume_field``) compiles the same way, once
the command line knows the operator: in a second process while this one loads the scan,
casts the rays and compiles the operator's table kernels (the extinction field's argument
types follow the scan's). A flat frame whose ray-cast variant is not compiled yet is cast by
the shaded kernel meanwhile (``vomkit.backends``), and its variant compiles in a second
process that no one waits for.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

#: Module prefix -> (what it compiles, its typical first compile in seconds on the 2-core
#: development machine, ``benchmarks/bench_startup.py``).
GROUPS = {
    "vomkit.raycast": ("the ray caster", 6),
    "vomkit.vom": ("the VOM effects", 7),
    "vomkit.occlusion": ("the occlusion operator", 2),
    "vomkit.occlusion.volume_field": ("vom-volume's tables and term", 5),
    "vomkit.study": ("the ground-truth renderer", 5),
}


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


#: The groups a second process can compile ahead, with the code it runs.
_AHEAD_CODE = {
    # the ray caster's two grid kernels first (the first process needs them after the ray
    # set-up; else it compiles them itself), then the effects: the two compiles even out
    "vomkit.vom": "from vomkit.raycast.skipping import compile_now as grids; grids(); "
                  "from vomkit.vom.numba_backend import compile_now; compile_now()",
    "vomkit.occlusion.volume_field": (
        "from vomkit.occlusion.volume_field import compile_now; compile_now()"
    ),
}  # fmt: skip
#: Groups compiled ahead for later frames, which no one waits for (``vomkit.backends``: a
#: flat frame meanwhile comes from the shaded kernel). ``MODULE:VARIANT`` names one
#: variant of a module's kernels (its marker keyed by the module's source).
_UNAWAITED = ("vomkit.raycast:flat", "vomkit.raycast:flat-normals")
for _variant in _UNAWAITED:
    _AHEAD_CODE[_variant] = f"from vomkit.backends import compile_ray_variant as c; c({_variant!r})"
_AHEAD: dict[str, subprocess.Popen | None] = {}  # None: started, not awaited
_MARKED: set[str] = set()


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


def _marker(group: str) -> Path | None:
    from .cache import cache_dir

    folder = cache_dir()
    if folder is None:
        return None
    return folder / f"compiled-{group.replace(':', '.')}-{_digest(group)}"


def compiled(group: str) -> bool:
    """Whether ``group``'s kernels are known to be in numba's cache (its marker exists)."""
    marker = _marker(group)
    return marker is not None and marker.exists()


def mark_compiled(group: str) -> None:
    """Record that ``group``'s kernels are in numba's cache (once per process)."""
    if group in _MARKED:
        return
    _MARKED.add(group)
    marker = _marker(group)
    if marker is not None:
        try:
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.touch()
        except OSError:  # an unwritable cache only costs the ahead-of-time compile
            pass


def compile_ahead(group: str, say: Callable[[str], None] | None = None) -> bool:
    """Compile ``group``'s kernels in a second process, unless they are compiled; True when
    one was started (``say`` gets the compile notice)."""
    marker = _marker(group)
    if group in _AHEAD or group in _MARKED or marker is None or marker.exists():
        return False  # running, done, or no cache folder to keep the marker in
    quiet = dict(stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    command = [sys.executable, "-c", _AHEAD_CODE[group]]
    if group in _UNAWAITED:
        # Nobody waits for it, and it may outlive this process: started by a launcher that
        # exits at once, in a session of its own, so no child of ours is left running.
        launch = f"import subprocess as s; s.Popen({command!r}, start_new_session=True, " \
                 "stdin=s.DEVNULL, stdout=s.DEVNULL, stderr=s.DEVNULL)"  # fmt: skip
        subprocess.run([sys.executable, "-c", launch], **quiet, timeout=60, check=False)
        _AHEAD[group] = None
        return True
    _AHEAD[group] = subprocess.Popen(command, **quiet)
    if say is None and _SAYERS:
        say, announced = _SAYERS[-1]
        announced.add(group)  # this process's own compiles of the group say nothing more
    if say is not None:
        say(notice(group) + ", in a second process")
    return True


def wait_ahead(group: str, timeout: float = 900.0) -> None:
    """Wait for ``group``'s ahead-of-time compile, if one runs (its failure only means this
    process compiles the kernels itself)."""
    proc = _AHEAD.pop(group, None)
    if proc is None:
        return
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
