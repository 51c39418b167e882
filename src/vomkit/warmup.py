"""``vomkit warmup``: compile the kernels of the standard variants once, in parallel processes.

numba compiles the ray caster once per lighting mode (shaded, flat; every voxel type reaches
it as int16, and labels, the normal buffer with lighting and empty-space skipping are
runtime flags) on its first use,
and keeps it in its cache for every later process on the machine. A container image, a
batch worker or CI can pay that once, up front: :func:`warmup` renders tiny volumes of each
standard variant. The ray caster's variants and the effects' kernels are different functions,
so their families compile in separate processes side by side without writing the same cache
index (numba rewrites a function's index file whole: two processes adding variants of one
function could each drop the other's entry).
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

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
    Family("effects", "the VOM effects and the occlusion operators"),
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
        from .occlusion import OPERATOR_NAMES

        vol = _tiny_volume("uint8", True)
        for operator in OPERATOR_NAMES:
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


__all__ = ["DTYPES", "FAMILIES", "Family", "compile_family", "warmup"]
