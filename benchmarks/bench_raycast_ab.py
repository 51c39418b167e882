"""Ray casting at git revisions against each other, frame by frame in turn (the bisect tool).

    python benchmarks/bench_raycast_ab.py REV [REV ...] [--scans cta-aorta,ct-head]
        [--steps 0.5,0.333] [--lighting flat,lit] [--frames 9] [--size 512] [--preintegrate]
        [--shade-at voxels|samples]

Each revision (``WORKTREE``: this working tree's ``src``) is extracted with ``git archive`` and
run in a process of its own (its own numba cache), which loads every scene once (the scans of
``bench_occlusion.SCANS``, each with its transfer function and camera, orthographic) and then
casts one frame each time the driver asks. The driver asks every step and revision in turn,
frame after frame, so that a busy machine slows them alike; it prints, per scene, each
revision's median wall and process CPU time and its ratio to the first revision's, and with
several steps each step's time over the first step's. The first
frame of each (the compile, or the numba cache's load) is not counted.

Revisions from before the package's renames are driven through the names they had then
(``vomkit.raycast`` as a package, ``ShadingParams``, ``shading=``, ``params=``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tarfile
import tempfile
from io import BytesIO
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent

WORKER = r"""
import json, sys, time, dataclasses
sys.path.insert(0, sys.argv[1])
import vomkit
sys.path.insert(0, sys.argv[2])
from bench_occlusion import DATA, SCANS
import inspect
raycast = vomkit.raycast if callable(vomkit.raycast) else vomkit.raycast.raycast
Lighting = getattr(vomkit, "LightingParams", None) or getattr(vomkit, "ShadingParams")
names = inspect.signature(raycast).parameters
key = "lighting" if "lighting" in names else "shading"
rkey = "raycast_params" if "raycast_params" in names else "params"
scenes = {}
size = int(sys.argv[3])
for line in sys.stdin:
    cmd = json.loads(line)
    name, step, lit = cmd["scan"], cmd["step"], cmd["lit"]
    if name not in scenes:
        rel, preset, shift, cam = SCANS[name]
        vol = vomkit.load(DATA / rel)
        from vomkit.transfer import resolve_transfer_function
        tf = resolve_transfer_function(preset, vol.data)
        tf = tf.with_shift(tf.shift + shift) if shift else tf
        scenes[name] = (vol, tf, vomkit.Camera(projection="orthographic", **cam))
    vol, tf, cam = scenes[name]
    extra = {"preintegrate": True} if cmd["preintegrate"] else {}
    light = {"shade_at": cmd["shade_at"]} if cmd["shade_at"] else {}
    kw = {key: Lighting(enabled=lit, **light),
          rkey: vomkit.RaycastParams(sample_distance=step, **extra)}
    t, c = time.perf_counter(), time.process_time()
    buf = raycast(vol, tf, cam, (size, size), **kw)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    print(json.dumps(dict(wall=wall, cpu=cpu, alpha=float(buf.color[..., 3].mean()))), flush=True)
"""


def extract(rev: str, folder: Path) -> Path:
    """``src`` of ``rev`` (or this working tree's for ``WORKTREE``) under ``folder``."""
    if rev == "WORKTREE":
        return ROOT / "src"
    out = folder / rev
    data = subprocess.run(["git", "archive", rev, "src"], cwd=ROOT, check=True,
                          capture_output=True).stdout  # fmt: skip
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(out, filter="data")
    return out / "src"


class Worker:
    def __init__(self, rev: str, src: Path, size: int, cache: Path):
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache / f"numba-{rev}"),
                   VOMKIT_CACHE_DIR=str(cache / f"vomkit-{rev}"))  # fmt: skip
        self.rev = rev
        self.proc = subprocess.Popen(
            [sys.executable, "-c", WORKER, str(src), str(HERE), str(size)], env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )  # fmt: skip

    def frame(self, scan: str, step: float, lit: bool, preintegrate: bool = False,
              shade_at: str | None = None) -> dict:  # fmt: skip
        cmd = dict(scan=scan, step=step, lit=lit, preintegrate=preintegrate, shade_at=shade_at)
        self.proc.stdin.write(json.dumps(cmd) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the worker of {self.rev} stopped")
        return json.loads(line)

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("revs", nargs="+", help="git revisions (WORKTREE: the working tree)")
    ap.add_argument("--scans", default="cta-aorta,cta-head-avm,ct-head")
    ap.add_argument("--steps", default="0.5")
    ap.add_argument("--lighting", default="flat,lit")
    ap.add_argument("--frames", type=int, default=9)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument(
        "--preintegrate",
        action="store_true",
        help="pre-integrated sampling (revisions that have it)",
    )
    ap.add_argument("--shade-at", choices=["voxels", "samples"],
                    help="LightingParams.shade_at (revisions that have it)")  # fmt: skip
    ap.add_argument("--json", help="write the medians here")
    args = ap.parse_args(argv)
    steps = [float(s) for s in args.steps.split(",")]
    lights = [v == "lit" for v in args.lighting.split(",")]
    results = []
    with tempfile.TemporaryDirectory(prefix="vomkit-ab-") as tmp:
        tmp = Path(tmp)
        workers = [Worker(r, extract(r, tmp), args.size, tmp) for r in args.revs]
        try:
            for scan in args.scans.split(","):
                for lit in lights:
                    for step in steps:
                        for w in workers:  # the compile or the cache's load, not counted
                            w.frame(scan, step, lit, args.preintegrate, args.shade_at)
                    # every step and revision in turn, frame after frame
                    times = {(step, w.rev): [] for step in steps for w in workers}
                    alpha = {}
                    for _ in range(args.frames):
                        for step in steps:
                            for w in workers:
                                r = w.frame(scan, step, lit, args.preintegrate, args.shade_at)
                                times[step, w.rev].append((r["wall"], r["cpu"]))
                                alpha[step, w.rev] = r["alpha"]
                    med = {k: np.median(np.array(v), axis=0) * 1e3 for k, v in times.items()}
                    load = os.getloadavg()[0]
                    for step in steps:
                        base = med[step, args.revs[0]]
                        cells = "  ".join(
                            f"{rev} {m[0]:6.1f} ms ({m[0] / base[0]:.3f}) CPU {m[1]:6.1f} "
                            f"({m[1] / base[1]:.3f})"
                            for (st, rev), m in med.items()
                            if st == step
                        )
                        print(f"{scan:14s} step {step:.3f} {'lit ' if lit else 'flat'}  {cells}"
                              f"  (load {load:.1f})", flush=True)  # fmt: skip
                        results.append(dict(scan=scan, step=step, lighting=lit, load=load,
                                            preintegrate=args.preintegrate,
                                            ms={rev: list(m) for (st, rev), m in med.items()
                                                if st == step},
                                            mean_alpha={rev: a for (st, rev), a in alpha.items()
                                                        if st == step}))  # fmt: skip
                    for step in steps[1:]:  # each step's time over the first step's
                        ratios = "  ".join(
                            f"{w.rev} {med[step, w.rev][0] / med[steps[0], w.rev][0]:.3f} "
                            f"(CPU {med[step, w.rev][1] / med[steps[0], w.rev][1]:.3f})"
                            for w in workers
                        )
                        print(f"{scan:14s} step {step:.3f} {'lit ' if lit else 'flat'}  over "
                              f"step {steps[0]:.3f}: {ratios}", flush=True)  # fmt: skip
        finally:
            for w in workers:
                w.close()
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
