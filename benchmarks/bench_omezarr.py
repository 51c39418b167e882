"""OME-Zarr: writing the pyramid, the brick-range pass, and bricks read with their apron.

    python benchmarks/bench_omezarr.py [--shape 256,512,512] [--brick 32] [--apron 2]
        [--json out.json]

On a synthetic uint16 volume (smooth ramps plus noise, the shape ``z,y,x``), in one
process: ``write_ome_zarr`` to NGFF 0.4 and 0.5 (all levels, MB of level 0 per second);
``brick_ranges`` of level 0 (one streaming pass); then every brick of ``--brick`` voxels
with an apron of ``--apron`` voxels read in raster order through a ``ZarrStore`` with its
chunk cache (64 MB) and without it (``cache_bytes=0``), alternating three times each: the
time and the chunks decompressed, as ratios.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def synthetic(shape: tuple[int, int, int]) -> np.ndarray:
    rng = np.random.default_rng(0)
    z, y, x = (np.arange(n, dtype=np.float32) for n in shape)
    out = np.empty(shape, dtype=np.uint16)
    for k in range(shape[0]):
        plane = 1000 + 400 * np.sin(z[k] / 17) + 3 * y[:, None] + 2 * x[None, :]
        out[k] = plane + rng.normal(0, 20, plane.shape)
    return out


def read_bricks(store, brick: int, apron: int) -> tuple[float, int]:
    t = time.perf_counter()
    before = store.chunk_reads
    for k in range(0, store.shape[0], brick):
        for j in range(0, store.shape[1], brick):
            for i in range(0, store.shape[2], brick):
                store.read(
                    tuple(
                        slice(max(0, a - apron), min(n, a + brick + apron))
                        for a, n in zip((k, j, i), store.shape, strict=True)
                    )
                )
    return time.perf_counter() - t, store.chunk_reads - before


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="256,512,512", help="z,y,x voxels (uint16)")
    ap.add_argument("--brick", type=int, default=32)
    ap.add_argument("--apron", type=int, default=2)
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args(argv)
    shape = tuple(int(v) for v in args.shape.split(","))

    from vomkit.bricks import brick_ranges
    from vomkit.io.omezarr import open_ome_zarr, write_ome_zarr
    from vomkit.io.zarr_store import ZarrStore
    from vomkit.volume import Volume

    data = synthetic(shape)  # type: ignore[arg-type]
    mb = data.nbytes / 1e6
    work = Path(tempfile.mkdtemp(prefix="bench-omezarr-"))
    results: dict = {"shape": list(shape), "megabytes": mb}
    try:
        for version in ("0.4", "0.5"):
            out = work / f"v{version}.ome.zarr"
            t = time.perf_counter()
            write_ome_zarr(out, Volume(data), version=version, progress=False)
            seconds = time.perf_counter() - t
            results[f"write_{version}"] = {"s": seconds, "mb_per_s": mb / seconds}
        volume = open_ome_zarr(work / "v0.4.ome.zarr")
        t = time.perf_counter()
        brick_ranges(volume, 0, 16)
        seconds = time.perf_counter() - t
        results["brick_ranges"] = {"s": seconds, "mb_per_s": mb / seconds}
        array = volume.levels[0].data.array
        cached, uncached = [], []
        for _ in range(3):
            cached.append(read_bricks(ZarrStore(array), args.brick, args.apron))
            uncached.append(read_bricks(ZarrStore(array, cache_bytes=0), args.brick, args.apron))
        c_s, u_s = np.median([c[0] for c in cached]), np.median([u[0] for u in uncached])
        results["bricks"] = {
            "brick": args.brick,
            "apron": args.apron,
            "cached_s": float(c_s),
            "uncached_s": float(u_s),
            "speedup": float(u_s / c_s),
            "cached_chunk_reads": cached[0][1],
            "uncached_chunk_reads": uncached[0][1],
        }
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"volume {'x'.join(map(str, shape[::-1]))} uint16, {mb:.0f} MB")
    for key in ("write_0.4", "write_0.5", "brick_ranges"):
        r = results[key]
        print(f"  {key:<14} {r['s']:6.2f} s  {r['mb_per_s']:6.0f} MB/s of level 0")
    b = results["bricks"]
    print(
        f"  bricks of {b['brick']} + apron {b['apron']}: {b['cached_s']:.2f} s with the chunk "
        f"cache ({b['cached_chunk_reads']} chunks), {b['uncached_s']:.2f} s without "
        f"({b['uncached_chunk_reads']} chunks): {b['speedup']:.2f}x"
    )
    if args.json:
        from vomkit.outputs import write_text_atomic

        write_text_atomic(Path(args.json), json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
