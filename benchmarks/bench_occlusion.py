"""Depth-cue fidelity: every occlusion operator against ground-truth obscurance.

    python benchmarks/bench_occlusion.py [--size 256] [--radii 8,20] [--write-readme]

Runs ``vomkit.study.compare`` over every real scan in ``../shared/data`` that shows a surface
(``SCANS``: each one's transfer function and camera, chosen from its rendered picture) and the
built-in phantom, at each radius (the ground truth read from the vomkit cache when computed
before): Pearson r and Spearman rho against the ground truth over foreground
pixels, the best-fit RMSE beside the "no occlusion" predictor's, and each operator's median
milliseconds at 512x512 (after a warm-up call, so JIT compile time is excluded) with one
numba thread and with all of them; for ``vom-volume`` also its set-up, apart: the extinction
field (once per transfer function), its box filters (once per radius) and its distance to
the outside (once per transfer function).
``--write-readme`` replaces the section between the ``occlusion-benchmark`` markers of
``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VOMKIT_DATA", ROOT.parent / "shared" / "data"))
README = ROOT / "benchmarks" / "README.md"
BEGIN = "<!-- occlusion-benchmark:begin -->"
END = "<!-- occlusion-benchmark:end -->"

# name -> (file, preset, shift, camera keywords). Each transfer function and camera was chosen
# from the plain ray-cast picture, before any score: the preset (or shift) that shows the scan's
# surface, the view that shows the most of it. ct-head, ct-foot, cta-aorta: the README's figures.
SCANS = {
    "ct-head": ("ct-head/CThead.nhdr", "ct-bone", 1024.0,
                dict(azimuth=150, roll=180, elevation=-10)),
    "ct-head-quarter": ("ct-head-quarter/headsq.nhdr", "ct-skin-bone", 1024.0, {}),
    "ct-foot": ("ct-foot/foot.nhdr", "auto", 0.0, {}),
    "ct-aneurism": ("ct-aneurism/aneurism.nhdr", "auto", 0.0, dict(azimuth=30, elevation=20)),
    "cta-aorta": ("cta-aorta/ct.nii.gz", "ct-vessels", 0.0, {}),
    "ct-abdomen-dicom": ("ct-abdomen-dicom/series", "ct-skin-bone", 0.0, dict(elevation=60)),
    "ct-abdomen-small": ("ct-abdomen-small/ct.nii.gz", "ct-skin-bone", 0.0, {}),
    "mr-head": ("mr-head/mr.nii.gz", "mr-default", 0.0, {}),
    "mr-head-dicom": ("mr-head-dicom", "auto", 0.0, dict(azimuth=180)),
    "cta-head-avm": ("cta-head-avm/avm.nii.gz", "auto", 0.0, {}),
    "ct-engine": ("ct-engine/engine.nii.gz", "auto", -20.0, dict(azimuth=30, elevation=20)),
    "ct-bonsai": ("ct-bonsai/bonsai.nii.gz", "auto", 0.0, {}),
    "ct-tooth": ("ct-tooth/tooth.nhdr", "auto", 0.0, {}),
    "phantom": (None, "auto", 0.0, {}),
}  # fmt: skip


def describe(name: str) -> str:
    """The scan's transfer function and camera, for the table."""
    _, preset, shift, cam = SCANS[name]
    tf = preset + (f" {shift:+g}" if shift else "")
    view = ", ".join(f"{k} {v:g}" for k, v in cam.items()) or "default"
    return f"{tf}; {view}"


def load(name: str):
    import vomkit

    rel, preset, shift, cam = SCANS[name]
    vol = vomkit.sample() if rel is None else vomkit.load(DATA / rel)
    tf = vomkit.Scene(transfer_function=preset, shift=shift).resolve_tf(vol.data)
    return vol, tf, vomkit.Camera(**cam)


def main(argv: list[str] | None = None) -> int:
    from vomkit.occlusion import OPERATORS
    from vomkit.study.compare import compare_operators, time_field, time_operators

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=256, help="ground-truth frame side (256)")
    ap.add_argument("--radii", default="8,20", help="radii in mm (8,20)")
    ap.add_argument("--rays", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--write-readme", action="store_true")
    ap.add_argument("--scans", default=None, help="comma-separated subset of SCANS")
    ap.add_argument("--no-timing", action="store_true", help="scores only")
    args = ap.parse_args(argv)
    radii = [float(r) for r in args.radii.split(",")]
    names = [n for n in SCANS if SCANS[n][0] is None or (DATA / SCANS[n][0]).exists()]
    if args.scans:
        names = [n for n in names if n in args.scans.split(",")]
    threads = numba.config.NUMBA_NUM_THREADS
    rows, per_op, setup_rows = [], {}, []
    t_start = time.perf_counter()
    for name in names:
        vol, tf, cam = load(name)
        for radius in radii:
            comp = compare_operators(vol, tf, cam, (args.size, args.size), radius_mm=radius,
                                     rays=args.rays, timing_size=None)  # fmt: skip
            ms = {n: {op: float("nan") for op in OPERATORS} for n in (1, threads)}
            for n in () if args.no_timing else (1, threads):
                numba.set_num_threads(n)
                ms[n] = time_operators(vol, tf, cam, OPERATORS, radius, repeats=args.repeats)
                if "vom-volume" in OPERATORS:
                    f = time_field(vol, tf, radius)
                    ms[n].update(f)
            numba.set_num_threads(threads)
            if "field" in ms[1] and not args.no_timing:
                from vomkit.occlusion.volume_field import field_block

                setup_rows.append(
                    f"| {name} | {radius:g} | {field_block(vol, radius)} "
                    f"| {ms[1]['field']:.1f} | {ms[threads]['field']:.1f} "
                    f"| {ms[1]['filter']:.1f} | {ms[threads]['filter']:.1f} "
                    f"| {ms[1]['distance']:.1f} | {ms[threads]['distance']:.1f} |"
                )
            for s in comp.scores:
                m1, mn = ms[1][s.operator], ms[threads][s.operator]
                data = SCANS[name][0] is not None
                per_op.setdefault((radius, s.operator), []).append(
                    (s.pearson, s.spearman, m1, mn, data)
                )
                rows.append(
                    f"| {name} | {radius:g} | {s.operator} | {s.pearson:.3f} | {s.spearman:.3f} "
                    f"| {s.rmse:.4f} | {s.rmse_none:.4f} | {s.rmse_ratio:.3f} | {m1:.2f} "
                    f"| {mn:.2f} |"
                )
            gt_s = comp.seconds["ground_truth"]
            print(f"{name} R={radius:g}: ground truth {gt_s:.1f} s", file=sys.stderr, flush=True)
    summary = []
    for (radius, op), vals in per_op.items():
        v = np.asarray(vals, dtype=np.float64)
        scans = v[v[:, 4] > 0]  # the real scans, without the phantom
        summary.append(
            f"| {radius:g} | {op} | {scans[:, 0].mean():.3f} | {scans[:, 1].mean():.3f} "
            f"| {v[:, 0].mean():.3f} | {np.median(v[:, 2]):.2f} | {np.median(v[:, 3]):.2f} |"
        )
    choices = [f"| {n} | {describe(n)} |" for n in names]
    machine = f"{platform.machine()}, {os.cpu_count()} cores, numba {numba.__version__}"
    text = "\n".join(
        [
            f"Ground truth at {args.size}x{args.size}, {args.rays} rays; operator sizes = R; "
            + (
                "no timings in this run (`--no-timing`: nan). "
                if args.no_timing
                else f"timings at 512x512 on {machine}, medians of {args.repeats} after a "
                f"warm-up (1 thread | {threads} threads). "
            )
            + f"Run took {time.perf_counter() - t_start:.0f} s.",
            "",
            "Each scan's transfer function and camera (chosen from the picture, before any score):",
            "",
            "| scan | transfer function; camera |",
            "|---|---|",
            *choices,
            "",
            "Mean over the real scans (all but the phantom), and with the phantom:",
            "",
            f"| R (mm) | operator | mean Pearson r | mean Spearman rho | mean r with phantom "
            f"| ms 1 thread | ms {threads} threads |",
            "|---|---|---|---|---|---|---|",
            *summary,
            "",
            "`vom-volume`'s set-up, apart from its per-frame time above (ms, 1 thread | "
            f"{threads} threads): the extinction field, built when the transfer function "
            "changes, its box filters, built when the radius changes, and the distance to the "
            "outside (on the finest field), built when the transfer function changes:",
            "",
            f"| scan | R (mm) | block | field, 1 | field, {threads} | filter, 1 "
            f"| filter, {threads} | distance, 1 | distance, {threads} |",
            "|---|---|---|---|---|---|---|---|---|",
            *setup_rows,
            "",
            "Per scan:",
            "",
            "| scan | R (mm) | operator | Pearson r | Spearman rho | RMSE (fit) | RMSE (none) "
            f"| RMSE ratio | ms 1 thread | ms {threads} threads |",
            "|---|---|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    print(text)
    if args.write_readme:
        write_section(text)
    return 0


def write_section(text: str) -> None:
    """Replace (or append) this benchmark's own section of benchmarks/README.md."""
    block = f"{BEGIN}\n{text}\n{END}"
    old = README.read_text() if README.exists() else "# Benchmarks\n"
    if BEGIN in old and END in old:
        head, rest = old.split(BEGIN, 1)
        new = head + block + rest.split(END, 1)[1]
    else:
        heading = "\n## Occlusion operators against ground truth (bench_occlusion.py)\n\n"
        new = old.rstrip("\n") + "\n" + heading + block + "\n"
    README.write_text(new)


if __name__ == "__main__":
    sys.exit(main())
