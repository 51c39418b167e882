"""Compiling the kernels ahead of use: ``vomkit warmup``, and second processes beside a render.

numba compiles the ray caster once per lighting mode (lit, flat; every voxel type reaches it
as int16, and labels, the normal buffer with lighting and empty-space skipping are runtime
flags) on its first use, and keeps it in its cache for every later process on the machine.

Two ways to pay that before a picture needs it, both opt-in (a plain ``vomkit.render`` starts
no process: it compiles what it uses):

- :func:`warmup` (``vomkit.warmup()``, ``vomkit warmup``): every standard variant, in
  processes of their own, once per machine: for container images, batch workers and CI. The
  ray caster's variants and the effects' kernels are different functions, so their families
  compile side by side without writing the same cache index (numba rewrites a function's
  index file whole: two processes adding variants of one function could each drop the other's
  entry).
- :func:`compile_ahead` (the command line, the viewer): one group of kernels in a second
  process while this one compiles another, so the first picture costs about the longer of
  the two compiles instead of their sum. :func:`enable_ahead` also lets a flat frame whose
  variant is not compiled yet be cast by the lit kernel under a light that changes nothing
  (``vomkit.backends``) while its own variant compiles for later frames, in a process that
  no one waits for.

The groups (:data:`AHEAD`) and what compiles each are named here, as imports the layer
contracts see; ``python -m vomkit.precompile GROUP`` is what a second process runs.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass

from . import jit

#: The readers' common voxel types (one compiled kernel serves them all; rendering each
#: checks that on the machine).
DTYPES = ("uint8", "int16", "uint16", "float32")


@dataclass(frozen=True)
class Family:
    """Kernels compiled together in one process."""

    name: str
    description: str


FAMILIES = (
    Family("raycast", "the ray caster, with and without lighting"),
    Family("effects", "the effects and the occlusion operators"),
)


def _tiny_volume(dtype: str, labels: bool):
    import numpy as np

    from .volume import volume_from_array

    z, y, x = np.mgrid[:12, :12, :12]
    ball = ((x - 5.5) ** 2 + (y - 5.5) ** 2 + (z - 5.5) ** 2) < 16
    data = np.where(ball, 200, 0).astype(dtype)
    lab = ball.astype(np.uint8) if labels else None
    return volume_from_array(data, labels=lab, source=f"warmup {dtype}")


def compile_family(name: str, dtypes: tuple[str, ...] = DTYPES) -> float:
    """Compile one family's kernels in this process; the seconds it took."""
    from .params import HaloParams, LightingParams, VicinityParams
    from .render import render
    from .transfer import TransferFunction

    tf = TransferFunction(color_points=[(0, 1, 1, 1), (255, 1, 1, 1)],
                          opacity_points=[(0, 0.0), (100, 0.0), (200, 0.8)])  # fmt: skip
    t0 = time.perf_counter()
    if name == "raycast":
        off = dict(vicinity=VicinityParams(enabled=False), halo=HaloParams(enabled=False))
        for dtype in dtypes:
            render(_tiny_volume(dtype, True), size=(8, 8), transfer_function=tf, **off)
            render(_tiny_volume(dtype, False), size=(8, 8), transfer_function=tf,
                   lighting=LightingParams(enabled=False), **off)  # fmt: skip
    elif name == "effects":
        from .occlusion import operator_names

        vol = _tiny_volume("uint8", True)
        for operator in operator_names():
            render(vol, size=(8, 8), transfer_function=tf,
                   vicinity=VicinityParams(operator=operator, size_mm=3.0))  # fmt: skip
        render(vol, size=(8, 8), transfer_function=tf,
               halo=HaloParams(structures=(1,), structure_colors={1: (1.0, 0.0, 0.0)}))  # fmt: skip
    else:
        raise ValueError(f"unknown kernel family {name!r}")
    return time.perf_counter() - t0


def warmup(jobs: int = 2, dtypes: tuple[str, ...] = DTYPES) -> dict[str, float]:
    """Compile every family, ``jobs`` processes at a time; seconds per family.

    The families run in processes of their own even with ``jobs=1`` (one after the other),
    so that this process's numba state stays as it was.
    """
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=context) as pool:
        futures = {f.name: pool.submit(compile_family, f.name, dtypes) for f in FAMILIES}
        return {name: future.result() for name, future in futures.items()}


def _effects() -> None:
    # the ray caster's small kernels first (the first process needs them after the ray
    # set-up; else it compiles them itself): the normal codes and their table, its lines and
    # finish, its two grid kernels; then the effects: the two compiles even out
    from .effects.numba_backend import compile_now
    from .raycaster.normals import compile_now as codes
    from .raycaster.numba_backend import compile_frame_kernels
    from .raycaster.skipping import compile_now as grids

    codes()
    compile_frame_kernels()
    grids()
    compile_now()


def _volume_term() -> None:
    from .occlusion.volume_field import compile_now

    compile_now()


def compile_ray_variant(variant: str) -> None:
    """Compile (or load from numba's cache) the ray-cast ``variant``
    (``backends.ray_variant``) on a tiny volume, and mark it compiled."""
    import numpy as np

    from .camera import Camera
    from .params import LightingParams
    from .raycaster import cast_cpu
    from .transfer import TransferFunction
    from .volume import volume_from_array

    z, y, x = np.mgrid[:6, :6, :6]
    ball = ((x - 2.5) ** 2 + (y - 2.5) ** 2 + (z - 2.5) ** 2 < 5).astype(np.int16) * 100
    volume = volume_from_array(ball, labels=(ball > 0).astype(np.uint8), source="warm-up")
    tf = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.0), (100, 0.8)])
    lighting = LightingParams(enabled=variant == LIT)
    cast_cpu(volume, tf, Camera(), (4, 4), lighting=lighting, normals=variant.endswith("normals"))
    jit.mark_compiled(variant)


LIT, FLAT, FLAT_NORMALS = jit.LIT, jit.FLAT, jit.FLAT_NORMALS  # the ray caster's variants

#: The groups a second process can compile, each with what compiles it. ``MODULE:VARIANT``
#: names one variant of a module's kernels (its marker keyed by the module's source).
AHEAD: dict[str, Callable[[], None]] = {
    "vomkit.effects": _effects,
    "vomkit.occlusion.volume_field": _volume_term,
    FLAT: lambda: compile_ray_variant(FLAT),
    FLAT_NORMALS: lambda: compile_ray_variant(FLAT_NORMALS),
}
#: Groups compiled for later frames, which no one waits for.
UNAWAITED = (FLAT, FLAT_NORMALS)
_STARTED: set[str] = set()


def compile_ahead(group: str, say: Callable[[str], None] | None = None) -> bool:
    """Compile ``group``'s kernels in a second process, unless they are compiled or already
    compiling; True when one was started (``say`` gets the compile notice; by default the
    innermost ``jit.compile_notices`` block's)."""
    if group not in AHEAD:
        raise ValueError(f"no kernel group {group!r} to compile ahead")
    if group in _STARTED or jit.compiled(group) or jit.marker_path(group) is None:
        return False  # running, done, or no cache folder to keep the marker in
    _STARTED.add(group)
    quiet = dict(stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    command = [sys.executable, "-m", "vomkit.precompile", group]
    if group in UNAWAITED:
        # Nobody waits for it, and it may outlive this process: started by a launcher that
        # exits at once, in a session of its own, so no child of ours is left running.
        launch = f"import subprocess as s; s.Popen({command!r}, start_new_session=True, " \
                 "stdin=s.DEVNULL, stdout=s.DEVNULL, stderr=s.DEVNULL)"  # fmt: skip
        subprocess.run([sys.executable, "-c", launch], **quiet, timeout=60, check=False)
        return True
    proc = subprocess.Popen(command, **quiet)

    def wait(timeout: float = 900.0) -> None:
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()

    jit.add_waiter(group, wait)
    sayer = jit.current_sayer()
    if say is None and sayer is not None:
        say, announced = sayer
        announced.add(group)  # this process's own compiles of the group say nothing more
    if say is not None:
        say(jit.notice(group) + ", in a second process")
    return True


def _start_unawaited(group: str) -> bool:
    """The starter :func:`enable_ahead` installs: flat variants compile in a process of
    their own (True: started now or before)."""
    if group not in UNAWAITED:
        return False
    compile_ahead(group)
    return group in _STARTED


def enable_ahead() -> None:
    """Let the stages ask for kernels to compile in a second process (the viewer calls this
    for its lifetime; a library call does not)."""
    jit.set_starter(_start_unawaited)


@contextmanager
def ahead_enabled() -> Iterator[None]:
    """:func:`enable_ahead` within the block (the command line's commands, the viewer's
    lifetime); the starter before it is put back at the end."""
    before = jit.starter()
    enable_ahead()
    try:
        yield
    finally:
        jit.set_starter(before)


def main(argv: list[str] | None = None) -> int:
    """``python -m vomkit.precompile GROUP``: compile one group (:data:`AHEAD`) and mark it."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or args[0] not in AHEAD:
        print(f"usage: python -m vomkit.precompile {{{','.join(AHEAD)}}}", file=sys.stderr)
        return 2
    AHEAD[args[0]]()
    jit.mark_compiled(args[0])
    return 0


__all__ = [
    "AHEAD",
    "DTYPES",
    "ahead_enabled",
    "FAMILIES",
    "Family",
    "compile_ahead",
    "compile_family",
    "compile_ray_variant",
    "enable_ahead",
    "warmup",
]

if __name__ == "__main__":
    raise SystemExit(main())
