"""Scale-out on Dask: a turntable and a batch, in a plain loop, on 1 worker and on 2.

    python benchmarks/bench_batch.py [--quick] [--frames 120] [--cases 20] [--size 256x256]

The turntable is ct-head (``--preset ct-bone --shift 1024``) around the up axis, written as
MP4; the batch is ``--cases`` copies of ct-head (each its own files, so each case reads and
decompresses its scan) rendered to PNG. Four sides: a plain loop (``vomkit.load``,
``vomkit.render``, PNG), the same ``render_turntable`` / ``render_batch`` in this process
without Dask (``--workers 0``: the same outputs, ``results.csv`` and contact sheet, so against
1 worker it isolates what Dask costs), and a LocalCluster of 1 and of 2 worker processes. Rates
are frames or cases per second of the steady state: every side has compiled (or loaded from
numba's cache) its kernels first, and that warm-up is reported apart. The plain loop runs in
this process on one numba thread, as each worker does, so the ratios measure what Dask costs
and what a second worker gives. All runs are in one process, one after the other, on the same
machine; each side runs ``--repeat`` rounds, the sides alternating within each, and its best
run counts (this VM's speed drifts by up to half from one minute to the next). The machine's
own ceiling is measured too: how much two processes of pure Python arithmetic get done against
one, and the workload's: two plain processes, each rendering half the frames or half the
cases, started together, against one process rendering all (no scheduler, no client: what a
second worker could give at best on this machine).
The batch's seconds include its own warm-up call (cheap once compiled) and its first scan
read on every worker; the turntable's frames are PNG-decoded and encoded by this process.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # the plain loop: one thread, as a worker

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VOMKIT_DATA", ROOT.parent / "shared" / "data"))
SCAN = DATA / "ct-head" / "CThead.nhdr"


def scene_for(size):
    from vomkit import Camera
    from vomkit.scene import Scene

    cam = Camera(azimuth=150, roll=180, elevation=-10)
    return Scene(transfer_function="ct-bone", shift=1024.0, size=size, camera=cam)


def plain_turntable(scene, frames: int, out: Path) -> float:
    """vomkit.load once, vomkit.render each frame, PNG-encode it, write the MP4 (as the
    workers' frames go): seconds for the frames, the load not counted."""
    import vomkit
    from vomkit.batch.movie import write_video
    from vomkit.batch.turntable import _decode, turntable_azimuths
    from vomkit.batch.views import View
    from vomkit.outputs import png_bytes

    volume = vomkit.load(SCAN)
    t0 = time.perf_counter()

    def images():
        for i, az in enumerate(turntable_azimuths(scene.camera.azimuth, frames)):
            view = View(name=f"f{i}", azimuth=az)
            frame = vomkit.render(volume, view.apply(scene), backend="cpu")
            yield _decode(png_bytes(frame.image))

    write_video(out, images(), 30.0)
    return time.perf_counter() - t0


def plain_batch(cases, scene, outdir: Path) -> float:
    import vomkit
    from vomkit.outputs import write_png

    outdir.mkdir()
    t0 = time.perf_counter()
    for case in cases:
        frame = vomkit.render(vomkit.load(case.scan), scene, backend="cpu")
        write_png(outdir / f"{case.name}.png", frame.image)
    return time.perf_counter() - t0


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_ceiling(n: int = 10_000_000) -> float:
    """What a second process can give on this machine: the throughput of 2 processes of
    pure Python arithmetic over that of 1 (2.0 on two free cores)."""
    import multiprocessing

    one = _burn(n)
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        two = max(pool.map(_burn, [n, n]))
    return 2 * one / two


def _plain_part(kind: str, items: list, scene_dict: dict, barrier, results) -> None:
    """One process of the workload ceiling: warm up, wait for the others, then render
    ``items`` (turntable azimuths, or batch scan paths) as the plain loop does, PNG-encoded;
    puts its seconds on ``results``."""
    import vomkit
    from vomkit.batch.turntable import _decode
    from vomkit.batch.views import View
    from vomkit.outputs import png_bytes
    from vomkit.scene import Scene

    scene = Scene.from_dict(scene_dict, source="bench")
    volume = vomkit.load(SCAN)
    vomkit.render(volume, scene.replace(size=(16, 16)), backend="cpu")
    barrier.wait()
    t0 = time.perf_counter()
    for item in items:
        if kind == "turntable":
            frame = vomkit.render(volume, View(name="f", azimuth=item).apply(scene), backend="cpu")
            _decode(png_bytes(frame.image))
        else:
            png_bytes(vomkit.render(vomkit.load(item), scene, backend="cpu").image)
    results.put(time.perf_counter() - t0)


def workload_ceiling(scene, frames: int, cases) -> tuple[float, float]:
    """What a second process gives this workload on this machine, with no scheduler at all:
    the throughput of 2 plain processes (each half the frames, then half the cases, started
    together) over that of 1 process doing all of them (turntable, batch). The frames are
    PNG-encoded and decoded as the workers' are; no MP4 is written (one stream, one writer)."""
    import multiprocessing

    from vomkit.batch.turntable import turntable_azimuths

    ctx = multiprocessing.get_context("spawn")
    work = {"turntable": list(turntable_azimuths(scene.camera.azimuth, frames)),
            "batch": [c.scan for c in cases]}  # fmt: skip
    ratios = []
    for kind, items in work.items():
        seconds = {}
        for n in (1, 2):
            barrier, results = ctx.Barrier(n), ctx.Queue()
            procs = [ctx.Process(target=_plain_part,
                                 args=(kind, items[i::n], scene.to_dict(), barrier, results))
                     for i in range(n)]  # fmt: skip
            for p in procs:
                p.start()
            seconds[n] = max(results.get(timeout=900) for _ in procs)
            for p in procs:
                p.join()
        ratios.append(seconds[1] / seconds[2])
    return ratios[0], ratios[1]


def copies(n: int, folder: Path):
    from vomkit.batch import Case

    cases = []
    for i in range(n):
        d = folder / f"c{i:02d}"
        d.mkdir(parents=True)
        for f in ("CThead.nhdr", "CThead.raw.gz"):
            shutil.copy(SCAN.parent / f, d / f)
        cases.append(Case(name=f"c{i:02d}", scan=str(d / "CThead.nhdr")))
    return cases


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="24 frames, 6 cases, 1 run each")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--cases", type=int, default=20)
    ap.add_argument("--size", default="256x256")
    ap.add_argument("--repeat", type=int, default=3, help="rounds; each side's best counts")
    args = ap.parse_args(argv)
    if args.quick:
        args.frames, args.cases, args.repeat = 24, 6, 1
    if not SCAN.is_file():
        print(f"bench_batch: {SCAN} not found (set VOMKIT_DATA)", file=sys.stderr)
        return 1
    import distributed

    import vomkit
    from vomkit.batch import local_cluster, render_batch, render_turntable
    from vomkit.batch.tasks import warm_up
    from vomkit.scene import parse_size

    scene = scene_for(parse_size(args.size))
    tmp = Path(tempfile.mkdtemp(prefix="vomkit-bench-batch-"))
    best: dict[str, list[float]] = {}  # side -> [turntable s, batch s], the best of the rounds
    compile_s = {}
    one_rows: list[dict] = []
    ceilings: list[float] = []
    workload: list[tuple[float, float]] = []

    def keep(side: str, tt: float, b: float) -> None:
        old = best.get(side, [math.inf, math.inf])
        best[side] = [min(old[0], tt), min(old[1], b)]

    try:
        cases = copies(args.cases, tmp / "scans")
        t0 = time.perf_counter()
        vomkit.render(vomkit.load(SCAN), scene.replace(size=(16, 16)), backend="cpu")
        compile_s["plain loop (this process)"] = time.perf_counter() - t0
        # Both clusters live through the rounds (idle workers cost nothing), and the sides
        # alternate within each round, so a slow minute on this VM slows every side alike.
        with local_cluster(1) as c1, distributed.Client(c1) as one, local_cluster(2) as c2:
            with distributed.Client(c2) as two:
                for n, client in ((1, one), (2, two)):
                    warm = client.run(warm_up, str(SCAN), None, (), scene.to_dict())
                    compile_s[f"{n} worker(s), slowest"] = max(warm.values())
                for r in range(args.repeat):
                    ceilings.append(machine_ceiling())
                    workload.append(workload_ceiling(scene, args.frames, cases))
                    tt = plain_turntable(scene, args.frames, tmp / "plain.mp4")
                    b = plain_batch(cases, scene, tmp / f"plain-batch-{r}")
                    keep("plain loop", tt, b)
                    # The same functions without Dask (``--workers 0``): what Dask itself costs.
                    t = render_turntable(str(SCAN), scene, tmp / "inproc.mp4", frames=args.frames)
                    res = render_batch(cases, scene, tmp / f"inproc-batch-{r}", client=None)
                    keep("in process (--workers 0)", t.render_seconds, res.seconds)
                    for n, client in ((1, one), (2, two)):
                        out = tmp / f"w{n}.mp4"
                        t = render_turntable(
                            str(SCAN), scene, out, frames=args.frames, client=client
                        )
                        res = render_batch(cases, scene, tmp / f"w{n}-batch-{r}", client=client)
                        assert res.failed == 0, res.rows
                        keep(f"{n} worker(s)", t.render_seconds, res.seconds)
                        if n == 1:
                            one_rows = list(res.rows.values())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = [(side, args.frames / tt, args.cases / b) for side, (tt, b) in best.items()]
    w, h = scene.size
    print(f"\nct-head {w}x{h}: {args.frames}-frame turntable (MP4), {args.cases}-case batch (PNG)")
    print(f"{os.cpu_count()} CPU cores; one numba thread per worker and in the plain loop\n")
    print("| run | turntable frames/s | vs 1 worker | batch cases/s | vs 1 worker |")
    print("|---|---:|---:|---:|---:|")
    one = next(r for r in rows if r[0] == "1 worker(s)")
    for name, fps, cps in rows:
        print(f"| {name} | {fps:.2f} | {fps / one[1]:.2f}x | {cps:.2f} | {cps / one[2]:.2f}x |")
    print("\nkernel warm-up before the timed frames (compile, or load from numba's cache):")
    for name, s in compile_s.items():
        print(f"- {name}: {s:.2f} s")
    shown = ", ".join(f"{c:.2f}x" for c in ceilings)
    print(f"- machine ceiling, each round: 2 processes of pure Python compute {shown} one")
    shown = ", ".join(f"{a:.2f}x / {b:.2f}x" for a, b in workload)
    print(f"- workload ceiling, each round: 2 plain processes (turntable / batch) {shown} one")
    per_case = 1.0 / one[2]
    print(f"\none case (read + 1 view + PNG) on one worker: {per_case:.3f} s, of which (medians)")
    for col in ("load_s", "raycast_s", "effects_s", "seconds"):
        print(f"- {col}: {statistics.median(float(r[col]) for r in one_rows):.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
