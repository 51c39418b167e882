"""Time vomkit's bounded NRRD and MetaImage data reads against pynrrd's and metaimageio's.

vomkit reads NRRD data itself (pynrrd parses the header) and compressed MetaImage data
itself (metaimageio reads uncompressed ones), decompressing in chunks to the declared size
(``src/vomkit/io/_bounded.py``). This measures what that costs against the libraries' own
reads of the same files: every NRRD scan of ``../shared/data`` as it is, and each of them
written as a zlib-compressed ``.mha`` (in a temporary folder). vomkit's MetaImage figure is
``read_metaimage`` whole (header, data, the Volume), the library's ``metaimageio.read``.
Each pair alternates in one process, ``--runs`` times; the table gives the medians and their
ratio (vomkit / library).

    python benchmarks/bench_loaders.py [--data DIR] [--runs 7] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULT = Path(__file__).resolve().parents[2] / "shared" / "data"


def vomkit_nrrd(path: Path) -> np.ndarray:
    from vomkit.io.nrrd_format import read_data, read_header

    with open(path, "rb") as fh:
        header, _ = read_header(path, fh)
        return read_data(path, fh, header)


def pynrrd(path: Path) -> np.ndarray:
    import nrrd

    return nrrd.read(str(path), index_order="F")[0]


def vomkit_mha(path: Path) -> np.ndarray:
    from vomkit.io.metaimage import read_metaimage

    return read_metaimage(path).data


def metaimageio_read(path: Path) -> np.ndarray:
    import metaimageio

    return metaimageio.read(path)[0]


def alternate(ours, theirs, path: Path, runs: int) -> tuple[float, float]:
    """Median seconds of each, run in turn (the first call of each warms the file cache)."""
    np.testing.assert_array_equal(np.asarray(ours(path)), np.asarray(theirs(path)))
    a, b = [], []
    for _ in range(runs):
        for fn, times in ((ours, a), (theirs, b)):
            t0 = time.perf_counter()
            fn(path)
            times.append(time.perf_counter() - t0)
    return statistics.median(a), statistics.median(b)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=DEFAULT)
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    scans = sorted([*args.data.glob("*/*.nhdr"), *args.data.glob("*/*.nrrd")])
    if not scans:
        print(f"no NRRD scans under {args.data}", file=sys.stderr)
        return 1
    import metaimageio

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scan in scans:
            ours, theirs = alternate(vomkit_nrrd, pynrrd, scan, args.runs)
            rows.append({"file": f"{scan.parent.name}/{scan.name}", "reader": "NRRD",
                         "vomkit_s": ours, "library_s": theirs})  # fmt: skip
            mha = Path(tmp) / f"{scan.parent.name}-{scan.name.split('.')[0]}.mha"
            metaimageio.write(mha, np.ascontiguousarray(pynrrd(scan).T), CompressedData=True)
            ours, theirs = alternate(vomkit_mha, metaimageio_read, mha, args.runs)
            rows.append({"file": "  the same as zlib .mha", "reader": "MetaImage",
                         "vomkit_s": ours, "library_s": theirs})  # fmt: skip
    print(f"{'file':<34} {'vomkit ms':>10} {'library ms':>11} {'ratio':>6}")
    for row in rows:
        row["ratio"] = row["vomkit_s"] / row["library_s"]
        print(
            f"{row['file']:<34} {row['vomkit_s'] * 1e3:>10.1f} {row['library_s'] * 1e3:>11.1f} "
            f"{row['ratio']:>6.2f}"
        )
    if args.json:
        args.json.write_text(json.dumps({"runs": args.runs, "rows": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
