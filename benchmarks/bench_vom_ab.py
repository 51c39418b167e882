"""The VOM kernel of a git revision against the working tree's, alternating in one process.

    python benchmarks/bench_vom_ab.py REV [--threads N] [--calls N]

Loads ``src/vomkit/vom/numba_backend.py`` as it was at REV (``git show``) beside the current
one and times ``effects_numba`` on 512x512 ray-cast buffers of ct-bonsai, mr-head and ct-head
(the phantom where ``../shared/data`` is absent), for the default effects, a structure
selection, per-structure halo colors and a vicinity power. The calls alternate, so a busy
machine slows both alike; medians and the largest image difference are printed. The scans'
ray casts carry no labels: ids 1 and 2 are made from the depth for the selection and colors.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MODULE = "src/vomkit/vom/numba_backend.py"


def load_revision(rev: str, folder: Path):
    """The kernel module at ``rev``, its relative imports made absolute (numba caches it in
    ``folder``)."""
    text = subprocess.run(
        ["git", "show", f"{rev}:{MODULE}"], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout
    path = folder / "vom_at_revision.py"
    path.write_text(text.replace("from ..", "from vomkit."))
    spec = importlib.util.spec_from_file_location("vom_at_revision", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def buffers():
    import vomkit
    from vomkit import raycast

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_render import DATA, SCANS, load_scan

    rp = vomkit.RaycastParams(sample_distance=0.5)
    names = [n for n in ("ct-bonsai", "mr-head", "ct-head") if (DATA / SCANS[n][0]).exists()]
    for name in names:
        vol, tf, cam = load_scan(name)
        b = raycast(vol, tf, cam, (512, 512), raycast_params=rp)
        ids = (b.depth < 0.5).astype(np.int32) + (b.depth < 1).astype(np.int32)
        yield name, (b.color, b.depth, ids)
    if not names:
        f = vomkit.render(vomkit.sample(), size=(512, 512))
        yield "phantom", (f.color, f.depth, f.ids)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("rev", help="the git revision to compare against, e.g. 68043b7")
    p.add_argument("--threads", type=int, default=None, help="numba threads (default: all)")
    p.add_argument("--calls", type=int, default=150, help="calls of each kernel per setting")
    args = p.parse_args(argv)
    import numba

    import vomkit
    from vomkit.effects import numba_backend as new

    if args.threads:
        numba.set_num_threads(args.threads)
    settings = {
        "defaults": (vomkit.VicinityParams(), vomkit.HaloParams()),
        "selected": (
            vomkit.VicinityParams(structures=(1, 2)),
            vomkit.HaloParams(structures=(1,), mode="additive"),
        ),
        "colors": (
            vomkit.VicinityParams(),
            vomkit.HaloParams(structure_colors={1: (1.0, 0.0, 0.0)}),
        ),
        "power 2": (vomkit.VicinityParams(power=2.0), vomkit.HaloParams()),
    }
    with tempfile.TemporaryDirectory() as tmp:
        old = load_revision(args.rev, Path(tmp))
        print(f"effects_numba at 512x512, {numba.get_num_threads()} threads: {args.rev} -> tree")
        for name, (c, d, i) in buffers():
            for label, (v, h) in settings.items():
                call = (c, d, i, v, h, (1.0, 1.0, 1.0))
                run = [lambda m=m, a=call: m.effects_numba(*a) for m in (old, new)]
                diff = float(np.abs(run[0]() - run[1]()).max())  # also the compile
                times: list[list[float]] = [[], []]
                for _ in range(args.calls):
                    for k, f in enumerate(run):
                        t = time.perf_counter()
                        f()
                        times[k].append(time.perf_counter() - t)
                a, b = (1e3 * float(np.median(t)) for t in times)
                print(
                    f"{name:10s} {label:9s} {a:6.2f} -> {b:6.2f} ms ({100 * (b / a - 1):+.0f}%)"
                    f"  max image diff {diff:.1e}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
