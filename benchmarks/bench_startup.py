"""The first picture: cold and warm start-up, with numba's cache cleared first.

    python benchmarks/bench_startup.py [--json FILE] [--skip-types] [--skip-operators]

Every figure is a whole process (``vomkit ...`` run with ``sys.executable``) with
``NUMBA_CACHE_DIR`` pointed at a new, empty folder, so the kernels compile exactly as on a
fresh machine after ``pip install .``, and ``VOMKIT_CACHE_DIR`` at a new folder too:

- ``first render``: the README's first command, ``vomkit render -o vomkit.png`` (the built-in
  ``cta-aorta``, int16 with labels, 512x512), cold; then the same command warm;
- ``voxel types``: after that, the extra seconds of the first render of each new voxel type
  (uint8, uint16, float32), with labels and lighting, and of an int16 scan without labels,
  then without lighting;
- ``operators``: the extra seconds of the first render with each occlusion operator;
- ``warmup``: ``vomkit warmup`` from an empty cache, and a first render after it.

Medians are not taken: a cold start happens once per cache; run the script twice to see the
spread. JIT compile time is what this measures; steady-state speed is ``bench_render.py``'s.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TYPES = ("uint8", "uint16", "float32")


def run(args: list[str], env: dict, cwd: Path) -> float:
    """Seconds of ``vomkit ARGS`` as a whole process (it must succeed)."""
    cmd = [sys.executable, "-c", "import sys; from vomkit.cli import main; sys.exit(main())", *args]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=1800)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed: {proc.stderr.strip()}")
    return seconds


def scan_of_type(folder: Path, dtype: str, labels: bool) -> list[str]:
    """A 96^3 ball scan of ``dtype`` (and its labels) in ``folder``; the CLI arguments."""
    z, y, x = np.mgrid[:96, :96, :96]
    r = np.sqrt((x - 47.5) ** 2 + (y - 47.5) ** 2 + (z - 47.5) ** 2)
    data = np.where(r < 30, 200, 10) + 0.37 * np.sin(r)  # floats: not whole numbers
    data = data.astype(dtype) if dtype.startswith("float") else np.rint(data).astype(dtype)
    path = folder / f"{dtype}.npy"
    np.save(path, data)
    args = ["render", str(path), "--preset", "auto"]
    if labels:
        np.save(folder / f"{dtype}-labels.npy", (r < 30).astype(np.uint8))
        args += ["--labels", str(folder / f"{dtype}-labels.npy")]
    return args


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the figures as JSON")
    ap.add_argument("--skip-types", action="store_true", help="no new-voxel-type figures")
    ap.add_argument("--skip-operators", action="store_true", help="no operator figures")
    opts = ap.parse_args()
    from vomkit.occlusion import operator_names

    results: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp / "numba"),
               "VOMKIT_CACHE_DIR": str(tmp / "vomkit")}  # fmt: skip
        out = ["-o", str(tmp / "vomkit.png"), "-q"]
        results["first render, cold"] = run(["render", *out], env, tmp)
        results["first render, warm"] = run(["render", *out], env, tmp)
        print(f"vomkit render (cta-aorta, 512x512): cold {results['first render, cold']:.1f} s,"
              f" warm {results['first render, warm']:.1f} s")  # fmt: skip
        small = ["--size", "256x256", *out]
        if not opts.skip_types:
            base = run([*scan_of_type(tmp, "int16", True), *small], env, tmp)  # a warm baseline
            for dtype in TYPES:
                args = scan_of_type(tmp, dtype, True)
                extra = run([*args, *small], env, tmp) - base
                results[f"new voxel type {dtype}"] = extra
                print(f"first {dtype} scan (labels, lighting): +{extra:.1f} s")
            args = scan_of_type(tmp, "int16", False)
            extra = run([*args, *small], env, tmp) - base
            results["int16 without labels"] = extra
            print(f"first int16 scan without labels: +{extra:.1f} s")
            extra = run([*args, "--no-lighting", *small], env, tmp) - base
            results["int16 without lighting"] = extra
            print(f"first int16 scan without lighting: +{extra:.1f} s")
        if not opts.skip_operators:
            base = run(["render", *small], env, tmp)
            for name in operator_names()[1:]:
                extra = run(["render", "--occlusion", name, *small], env, tmp) - base
                results[f"operator {name}"] = extra
                print(f"first --occlusion {name}: +{extra:.1f} s")
        env2 = {**env, "NUMBA_CACHE_DIR": str(tmp / "numba2")}
        results["warmup, cold"] = run(["warmup", "-q"], env2, tmp)
        results["first render after warmup"] = run(["render", *out], env2, tmp)
        print(f"vomkit warmup: {results['warmup, cold']:.1f} s; then vomkit render "
              f"{results['first render after warmup']:.1f} s")  # fmt: skip
    if opts.json:
        Path(opts.json).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
