"""Time loading ../shared/data/mr-head-dicom (120 slices) with vomkit against a plain pydicom loop.

The plain loop is what a script would do: ``dcmread`` each file (sorted by name), stack the
``pixel_array``s; no grouping, sorting by position, spacing checks or rescale. Reports the
median of ``--runs`` runs of each, measured in one process, and their ratio.

    python benchmarks/bench_dicom.py [--data DIR] [--runs 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "data" / "mr-head-dicom"


def plain_pydicom(folder: Path) -> np.ndarray:
    import pydicom

    files = sorted(p for p in folder.rglob("*") if p.is_file())
    return np.stack([pydicom.dcmread(p).pixel_array for p in files])


def vomkit_load(folder: Path) -> np.ndarray:
    from vomkit.io import load

    return load(folder).data


def median_seconds(fn, folder: Path, runs: int) -> float:
    fn(folder)  # warm the file cache and imports
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn(folder)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if not args.data.is_dir():
        print(f"no data at {args.data}", file=sys.stderr)
        return 1
    shape = vomkit_load(args.data).shape
    results = {
        "data": str(args.data),
        "shape_zyx": list(shape),
        "runs": args.runs,
        "plain_pydicom_s": median_seconds(plain_pydicom, args.data, args.runs),
        "vomkit_s": median_seconds(vomkit_load, args.data, args.runs),
    }
    results["ratio_vomkit_over_plain"] = results["vomkit_s"] / results["plain_pydicom_s"]
    print(f"{args.data.name}: {shape[0]} slices of {shape[1]}x{shape[2]}, median of {args.runs}")
    print(f"  {'plain pydicom loop':<20} {results['plain_pydicom_s']:8.3f} s")
    print(f"  {'vomkit.io.load':<20} {results['vomkit_s']:8.3f} s")
    print(f"  {'ratio vomkit/plain':<20} {results['ratio_vomkit_over_plain']:8.2f}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
