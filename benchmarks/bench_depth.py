"""The depth sample at large steps: its error against the converged cast, with and without
depth refinement (``RaycastParams.refine_depth``), and what the refinement costs a frame.

    python benchmarks/bench_depth.py [--scans ct-head,cta-aorta] [--size 512]
        [--steps 0.5,1,2] [--converged 0.03125] [--repeats 5] [--json out.json]

For every shared scan that shows a surface (``bench_occlusion.SCANS``, each with its own
transfer function and camera, orthographic), flat, at each step (voxels of the finest axis):
the depth error, in voxels, over the pixels both casts hit (mean and 99th percentile; the
depth buffer turned into voxels by the rays' ``dz`` and the finest voxel's size), against
the cast at ``--converged`` (1/32, no jitter); the structure ids that differ from the
converged cast's (where the scan has labels); and the frame time with the refinement over
the frame time without it, frames alternating (medians of ``--repeats``, the first of each
not counted). The load average is recorded with every scene.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_quality import load_scene, scenes  # noqa: E402


def depth_errors(vol, camera, size, got, want) -> tuple[float, float]:
    """Mean and 99th percentile of |got - want| depth in voxels (of the finest axis)."""
    from vomkit.params import LightingParams, RaycastParams
    from vomkit.raycaster import setup_rays

    rays = setup_rays(vol, camera, size, size, RaycastParams(), LightingParams(enabled=False))
    both = (got.depth < 1) & (want.depth < 1)
    if not both.any():
        return float("nan"), float("nan")
    voxel = float(min(vol.spacing))
    err = np.abs(got.depth - want.depth)[both] / np.abs(rays.dz[both]) / voxel
    return float(err.mean()), float(np.percentile(err, 99))


def run_scene(name: str, args) -> list[dict]:
    import vomkit
    from vomkit.params import LightingParams, RaycastParams

    vol, tf, camera = load_scene(name)
    flat = LightingParams(enabled=False)
    size = (args.size, args.size)
    conv = RaycastParams(sample_distance=args.converged, jitter=False, id_search=0.0)
    want = vomkit.raycast(vol, tf, camera, size, raycast_params=conv, lighting=flat)
    rows = []
    for step in args.steps:
        base = RaycastParams(sample_distance=step, id_search=0.0)
        casts, times = {}, {False: [], True: []}
        for _ in range(args.repeats + 1):
            for refine in (False, True):
                rp = dataclasses.replace(base, refine_depth=refine)
                t = time.perf_counter()
                casts[refine] = vomkit.raycast(vol, tf, camera, size, raycast_params=rp,
                                               lighting=flat)  # fmt: skip
                times[refine].append(time.perf_counter() - t)
        row = dict(scan=name, step=step, load=os.getloadavg()[0])
        for refine, key in ((False, "plain"), (True, "refined")):
            mean, p99 = depth_errors(vol, camera, args.size, casts[refine], want)
            hit = (casts[refine].depth < 1) & (want.depth < 1)
            wrong = float(((casts[refine].ids != want.ids) & hit).mean() / max(hit.mean(), 1e-9))
            row[key] = dict(mean=mean, p99=p99, ids=wrong if vol.labels is not None else None,
                            ms=1000 * float(np.median(times[refine][1:])))  # fmt: skip
        row["cost"] = row["refined"]["ms"] / row["plain"]["ms"]
        rows.append(row)
        p, r = row["plain"], row["refined"]
        print(f"{name:18s} step {step:5.3f}  depth error mean/p99 {p['mean']:.3f}/{p['p99']:.3f}"
              f" -> {r['mean']:.3f}/{r['p99']:.3f} voxel  frame {p['ms']:.1f} -> {r['ms']:.1f} ms"
              f" ({row['cost']:.2f}x)  load {row['load']:.1f}", flush=True)  # fmt: skip
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", help="comma-separated scan names (default: every one present)")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--steps", default="0.5,1,2")
    ap.add_argument("--converged", type=float, default=1 / 32)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    args.steps = [float(s) for s in args.steps.split(",")]
    names = args.scans.split(",") if args.scans else scenes()
    if not names:
        print("no shared scans: nothing to measure (see ../shared/data)")
        return 0
    rows = [row for name in names for row in run_scene(name, args)]
    by_step = {}
    for row in rows:
        by_step.setdefault(row["step"], []).append(row)
    for step, group in by_step.items():
        mean = np.mean([r["refined"]["mean"] for r in group])
        plain = np.mean([r["plain"]["mean"] for r in group])
        cost = float(np.exp(np.mean(np.log([r["cost"] for r in group]))))
        worst = max(r["refined"]["mean"] for r in group)
        print(f"step {step}: mean depth error {plain:.3f} -> {mean:.3f} voxel (worst scene "
              f"{worst:.3f}), frame time x{cost:.2f} (geomean)")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
