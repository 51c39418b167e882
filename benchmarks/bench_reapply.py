"""A re-shade that changes only how the occlusion term is used, with the term kept and without.

    python benchmarks/bench_reapply.py [--scan ct-head] [--size 512] [--repeats 9]
        [--operators vom-volume,hbao-smooth,ssao]

Vicinity shading's factor (likewise its power, its color and every halo control) acts after
the operator's term (eq. 5 and 7 of ``docs/method.md``), so ``vomkit.reapply_effects`` applies the
term it computed last (``vomkit.occlusion.memo``). For each operator at 20 mm: the median
time of a factor change with the term kept, and of the same re-shade with the term
computed again (the memo cleared first), alternating in one process after a warm-up (JIT
compile and the operator's tables excluded). The scan, its transfer function and camera
are those of ``bench_occlusion.py``; a missing scan falls back to the built-in phantom.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_occlusion import DATA, SCANS, load  # noqa: E402


def bench(vol, tf, cam, size: int, operator: str, repeats: int) -> dict:
    import vomkit
    from vomkit.occlusion import memo
    from vomkit.render import reapply_effects

    vic = vomkit.VicinityParams(operator=operator, size_mm=20.0)
    frame = vomkit.render(vol, size=(size, size), camera=cam, transfer_function=tf, vicinity=vic)
    kept, fresh = [], []
    for i in range(repeats):
        v = replace(vic, factor=2.0 + 0.5 * i)
        memo.forget()
        reapply_effects(frame, vicinity=v)  # the term of this frame is kept
        t = time.perf_counter()
        reapply_effects(frame, vicinity=replace(v, factor=v.factor + 0.1))
        kept.append(time.perf_counter() - t)
        memo.forget()
        t = time.perf_counter()
        reapply_effects(frame, vicinity=v)
        fresh.append(time.perf_counter() - t)
    return {"kept_ms": float(np.median(kept)) * 1e3, "computed_ms": float(np.median(fresh)) * 1e3}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", default="ct-head", help="a name of bench_occlusion.SCANS")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--operators", default="vom-volume,hbao-smooth,ssao")
    args = ap.parse_args(argv)
    if args.scan not in SCANS:
        ap.error(f"--scan: one of {', '.join(SCANS)}")
    name = args.scan
    if SCANS[name][0] is not None and not (DATA / SCANS[name][0]).exists():
        print(f"bench_reapply: no {DATA / SCANS[name][0]}; the built-in phantom instead")
        name = "phantom"
    vol, tf, cam = load(name)
    print(f"{name} at {args.size}x{args.size}, a factor change (medians of {args.repeats}):")
    for op in args.operators.split(","):
        r = bench(vol, tf, cam, args.size, op.strip(), args.repeats)
        kept, computed = r["kept_ms"], r["computed_ms"]
        print(f"  {op:12s} term kept {kept:.1f} ms, term computed {computed:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
