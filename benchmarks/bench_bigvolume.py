"""A volume larger than this machine's memory: make it, then render it under a budget.

    python benchmarks/bench_bigvolume.py make /data/big.ome.zarr [--shape 2048,2560,2560]
    python benchmarks/bench_bigvolume.py render /data/big.ome.zarr [--budget 2GB] [--json out.json]
    python benchmarks/bench_bigvolume.py bricking [--json out.json]
    python benchmarks/bench_bigvolume.py workers /data/big.ome.zarr [--json out.json]

``make`` writes an OME-Zarr pyramid (uint16, 0.1 x 0.1 x 0.11 mm voxels) of CThead (the
Stanford head, ``../shared/data/ct-head``) upsampled tenfold with a fine structure added in
the bone (a 0.8 mm lattice, 8 voxels a period: it shows at level 0 and 1 only), one slab at a
time through ``vomkit.io.omezarr.write_ome_zarr``; without CThead, a procedural head.

``render`` runs each view in a fresh process under ``VOMKIT_MEMORY_LIMIT`` and reports its wall
time and its peak resident memory over the process's size after the kernels compiled: the full
view at 512x512 from ``--level auto``, then zoomed views at level 0 (cold: bricks read from the
store; warm: the same view again in the same process, bricks from the cache).

``bricking`` is the cost of casting in bricks: a level that fits memory (CThead, or the phantom)
cast whole and as bricks of 32 to 128 cells, alternating, in one process (ratios).

``workers`` casts one frame of the big volume on a local Dask cluster of 1 and of 2 workers
(``vomkit.batch.sortlast``), alternating, beside the workload's own ceiling: two plain
processes casting the same frame's halves at once, against one casting both.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VOMKIT_DATA", ROOT.parent / "shared" / "data"))
CT_HEAD = DATA / "ct-head" / "CThead.nhdr"
VOXEL_MM = (0.1, 0.1, 0.11)  # x, y, z


class UpsampledHead:
    """A slab source (``vomkit.lazy.SlabSource``): CThead upsampled to ``shape`` (z, y, x)
    by trilinear interpolation, plus a lattice of period 0.8 mm where the scan is bone."""

    def __init__(self, shape: tuple[int, int, int]):
        import vomkit

        self.shape = tuple(int(v) for v in shape)
        self.dtype = np.dtype(np.uint16)
        self.affine = np.diag([*VOXEL_MM, 1.0])
        if CT_HEAD.exists():
            self.source = vomkit.load(CT_HEAD).data.astype(np.float32)  # uint16 0..3272
        else:  # a head of its own: skin, skull, brain (in CThead's units, HU + 1024)
            z, y, x = np.mgrid[:113, :256, :256].astype(np.float32)
            r = np.sqrt(((x - 128) / 100) ** 2 + ((y - 128) / 110) ** 2 + ((z - 56) / 50) ** 2)
            self.source = np.select([r < 0.85, r < 0.95, r < 1.0], [1050, 2200, 1000], 0)
            self.source = self.source.astype(np.float32)

    def _axis(self, n_out: int, n_in: int):
        t = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
        t = np.clip(t, 0, n_in - 1)
        i0 = np.minimum(t.astype(int), n_in - 2)
        return i0, (t - i0).astype(np.float32)

    def slabs(self, thickness: int):
        nz, ny, nx = self.shape
        sz, sy, sx = self.source.shape
        iy, fy = self._axis(ny, sy)
        ix, fx = self._axis(nx, sx)
        iz, fz = self._axis(nz, sz)
        period = 0.8
        ly = np.sin(2 * np.pi * np.arange(ny) * VOXEL_MM[1] / period).astype(np.float32)
        lx = np.sin(2 * np.pi * np.arange(nx) * VOXEL_MM[0] / period).astype(np.float32)
        plane = ly[:, None] * lx[None, :]
        for z0 in range(0, nz, thickness):
            z1 = min(nz, z0 + thickness)
            out = np.empty((z1 - z0, ny, nx), dtype=np.uint16)
            for k in range(z0, z1):
                a = self.source[iz[k]] * (1 - fz[k]) + self.source[iz[k] + 1] * fz[k]
                rows = a[iy] * (1 - fy)[:, None] + a[iy + 1] * fy[:, None]
                img = rows[:, ix] * (1 - fx)[None, :] + rows[:, ix + 1] * fx[None, :]
                lz = np.float32(np.sin(2 * np.pi * k * VOXEL_MM[2] / period))
                bone = img > 1700
                img[bone] += 400.0 * plane[bone] * lz
                out[k - z0] = np.clip(img, 0, 65535).astype(np.uint16)
            yield z0, out


def cmd_make(args) -> dict:
    from vomkit.io.omezarr import write_ome_zarr

    shape = tuple(int(v) for v in args.shape.split(","))
    source = UpsampledHead(shape)
    t0 = time.perf_counter()
    write_ome_zarr(args.path, source, chunks=(64, 64, 64), progress=True)
    seconds = time.perf_counter() - t0
    size = sum(f.stat().st_size for f in Path(args.path).rglob("*") if f.is_file())
    raw = int(np.prod(shape)) * 2
    print(f"wrote {args.path}: {shape[::-1]} voxels (x, y, z), {raw / 1e9:.1f} GB raw, "
          f"{size / 1e9:.1f} GB on disk, in {seconds:.0f} s")  # fmt: skip
    return {"shape": shape, "raw_bytes": raw, "disk_bytes": size, "seconds": seconds}


# One view in a fresh process: its time and peak resident growth after the warm-up.
_VIEW = r"""
import json, sys, time
import vomkit
from vomkit.raycaster.streamed import CastReport
import vomkit.raycaster.streamed as streamed
vomkit.render(vomkit.sample(24), size=(16, 16))  # the kernels, compiled or loaded: not counted
def kb(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
open("/proc/self/clear_refs", "w").write("5")
base = kb("VmRSS:")
spec = json.loads(sys.argv[1])
t0 = time.perf_counter()
volume = vomkit.open(spec["path"])
t1 = time.perf_counter()
reports = []
real = streamed.cast_level
def counted(*a, **k):
    k["report"] = r = CastReport()
    reports.append(r)
    return real(*a, **k)
streamed.cast_level = counted
import vomkit.raycaster as rc
rc_cast = rc.cast_cpu
out = []
for view in spec["views"]:
    scene = vomkit.Scene(size=(512, 512), transfer_function="ct-bone", shift=1024,
                         camera=vomkit.Camera(**view["camera"]),
                         raycast_params=vomkit.RaycastParams(level=view["level"]))
    for repeat in range(view.get("repeats", 1)):
        t = time.perf_counter()
        frame = vomkit.render(volume, scene)
        r = reports[-1]
        out.append({"name": view["name"], "repeat": repeat, "seconds": time.perf_counter() - t,
                    "level": r.level, "brick": r.brick, "visible": r.visible, "read": r.read,
                    "coverage": float(frame.buffers.foreground.mean())})
print(json.dumps({"open_s": t1 - t0, "views": out, "peak_growth": kb("VmHWM:") - base,
                  "levels": [list(l.shape) for l in volume.levels]}))
"""


def cmd_render(args) -> dict:
    from vomkit.memory import parse_size

    budget = parse_size(args.budget)
    spec = {
        "path": args.path,
        "views": [
            {"name": "full view, level auto", "level": "auto", "repeats": 2,
             "camera": {"azimuth": 150, "roll": 180, "elevation": -10}},
            {"name": "zoomed x8, level 0", "level": 0, "repeats": 2,
             "camera": {"azimuth": 150, "roll": 180, "elevation": -10, "zoom": 8.0,
                        "pan": [20.0, -30.0]}},
        ],
    }  # fmt: skip
    env = {**os.environ, "VOMKIT_MEMORY_LIMIT": str(budget)}
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _VIEW, json.dumps(spec)], env=env,
                          capture_output=True, text=True, timeout=7200)  # fmt: skip
    if done.returncode != 0:
        raise SystemExit(done.stderr[-4000:])
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result.update(budget=budget, wall_s=time.perf_counter() - t0, load=os.getloadavg())
    for v in result["views"]:
        print(f"{v['name']:24s} run {v['repeat']}: {v['seconds']:7.2f} s, level {v['level']}, "
              f"bricks of {v['brick']}: {v['visible']} visible, {v['read']} read")  # fmt: skip
    print(
        f"peak resident growth {result['peak_growth'] / 1e9:.2f} GB under a budget of "
        f"{budget / 1e9:.2f} GB; open {result['open_s']:.1f} s; load {result['load']}"
    )
    return result


def _scan_for_bricking():
    import vomkit

    if CT_HEAD.exists():
        return vomkit.load(CT_HEAD), 1024.0
    return vomkit.sample(256), 0.0


def cmd_bricking(args) -> dict:
    import vomkit
    from vomkit import lazy
    from vomkit.raycaster.streamed import CastReport, cast_level

    volume, shift = _scan_for_bricking()
    tf = vomkit.preset("ct-bone").with_shift(shift)
    camera = vomkit.Camera(azimuth=150, roll=180, elevation=-10)
    rp, lit = vomkit.RaycastParams(), vomkit.LightingParams()
    windowed = lazy.LazyVolume((lazy.Level(_Copying(volume.data), volume.affine),))

    def whole():
        return vomkit.raycast(volume, tf, camera, (512, 512), raycast_params=rp, lighting=lit)

    def bricks(budget):
        report = CastReport()
        cast_level(windowed, tf, camera, (512, 512), raycast_params=rp, lighting=lit,
                   budget=budget, report=report)  # fmt: skip
        return report

    whole()
    budgets = {32: 3_000_000, 64: 16_000_000, 128: 90_000_000}
    result = {"rounds": [], "scan": str(volume.source)}
    for budget in budgets.values():
        bricks(budget)  # warm: the brick cache holds every brick (a still view)
    for _ in range(args.rounds):
        row = {}
        t = time.perf_counter()
        whole()
        row["whole_s"] = time.perf_counter() - t
        for side, budget in budgets.items():
            t = time.perf_counter()
            report = bricks(budget)
            row[f"bricks{side}_s"] = time.perf_counter() - t
            row[f"bricks{side}_n"] = report.visible
        result["rounds"].append(row)
    for side in budgets:
        ratios = [r[f"bricks{side}_s"] / r["whole_s"] for r in result["rounds"]]
        n = result["rounds"][0][f"bricks{side}_n"]
        print(f"bricks of {side:3d} ({n:3d} visible) / whole: median {np.median(ratios):.2f}x "
              f"(range {min(ratios):.2f}-{max(ratios):.2f})")  # fmt: skip
        result[f"ratio{side}"] = float(np.median(ratios))
    result["load"] = os.getloadavg()
    return result


class _Copying:
    """A store over an array in memory that is not the in-memory array store: the renderer
    reads its windows as it would a file's."""

    def __init__(self, array):
        self.array, self.shape, self.dtype, self.chunks = array, array.shape, array.dtype, (64,) * 3

    def read(self, box):
        return np.ascontiguousarray(self.array[box])


def cmd_workers(args) -> dict:
    import distributed

    import vomkit
    from vomkit.batch.cluster import local_cluster
    from vomkit.batch.sortlast import Report, render_distributed

    scene = vomkit.Scene(size=(512, 512), transfer_function="ct-bone", shift=1024,
                         camera=vomkit.Camera(azimuth=150, roll=180, elevation=-10),
                         raycast_params=vomkit.RaycastParams(level=args.level))  # fmt: skip
    result = {"rounds": []}
    clusters = {}
    try:
        for n in (1, 2):
            cluster = local_cluster(n)
            clusters[n] = (cluster, distributed.Client(cluster))
        for n, (_, client) in clusters.items():  # warm: kernels, volume opened, bricks cached
            render_distributed(args.path, scene, client, runs=2 * n)
        for _ in range(args.rounds):
            row = {}
            for n, (_, client) in clusters.items():
                report = Report()
                t = time.perf_counter()
                render_distributed(args.path, scene, client, runs=2 * n, report=report)
                row[f"w{n}_s"] = time.perf_counter() - t
                row[f"w{n}_read"] = report.read
            result["rounds"].append(row)
    finally:
        for cluster, client in clusters.values():
            client.close()
            cluster.close()
    speedups = [r["w1_s"] / r["w2_s"] for r in result["rounds"]]
    result["speedup"] = float(np.median(speedups))
    print(
        f"2 workers against 1: median {result['speedup']:.2f}x "
        f"(range {min(speedups):.2f}-{max(speedups):.2f}); load {os.getloadavg()}"
    )
    result["ceiling"] = _ceiling(args.rounds)
    print(
        f"the workload's ceiling here, two processes at once against one: {result['ceiling']:.2f}x"
    )
    result["load"] = os.getloadavg()
    return result


_HALF = r"""
import sys, time, vomkit
volume = vomkit.sample(192)
tf = vomkit.preset("ct-bone")
vomkit.raycast(volume, tf, vomkit.Camera(), (64, 64))
t = time.perf_counter()
for _ in range(int(sys.argv[1])):
    vomkit.raycast(volume, tf, vomkit.Camera(azimuth=30), (512, 256))
print(time.perf_counter() - t)
"""


def _ceiling(rounds: int) -> float:
    """Two single-threaded processes casting a frame's half each at once, against one
    casting both halves: what the second core gives this kind of work on this machine."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    ratios = []
    for _ in range(max(1, rounds)):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", _HALF, "4"], env=env, check=True,
                       capture_output=True)  # fmt: skip
        one = time.perf_counter() - t
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", _HALF, "2"], env=env,
                                  stdout=subprocess.DEVNULL) for _ in range(2)]  # fmt: skip
        for p in procs:
            p.wait()
        two = time.perf_counter() - t
        ratios.append(one / two)
    return float(np.median(ratios))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("make")
    m.add_argument("path")
    m.add_argument("--shape", default="2048,2560,2560", help="z,y,x voxels (default 27 GB)")
    r = sub.add_parser("render")
    r.add_argument("path")
    r.add_argument("--budget", default="2GB")
    b = sub.add_parser("bricking")
    b.add_argument("--rounds", type=int, default=5)
    w = sub.add_parser("workers")
    w.add_argument("path")
    w.add_argument("--rounds", type=int, default=3)
    w.add_argument("--level", type=int, default=1, help="the level every frame casts")
    for s in (m, r, b, w):
        s.add_argument("--json", help="also write the result here")
    args = p.parse_args(argv)
    result = {"make": cmd_make, "render": cmd_render, "bricking": cmd_bricking,
              "workers": cmd_workers}[args.command](args)  # fmt: skip
    if args.json:
        from vomkit.outputs import write_text_atomic

        write_text_atomic(Path(args.json), json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
