"""The gl backend's speed beside the numba one: fps with and without the VOM, VOM share.

    python benchmarks/bench_gl.py [--scan ct-head] [--size 512] [--frames 20] [--cpu]
        [--json OUT.json]

Each figure is a median over ``--frames`` frames after a warm-up frame (shader compile and
texture upload are reported apart, as ``first_frame_s``). GPU times wait for the GPU
(``finish``), and count no read-back: the viewer shows the image from the GPU. ``raycast``
is a camera change (rays generated in the shader), ``vom`` a VOM parameter change (tables
and effects, buffers kept on the GPU). ``--cpu`` adds the numba backend, measured in the
same run. A missing scan falls back to the built-in phantom (said in the output).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_render import DATA, SCANS, load_scan, median_time  # noqa: E402


def _scene(name: str):
    import vomkit

    if name in SCANS and (DATA / SCANS[name][0]).exists():
        vol, tf, cam = load_scan(name)
        return name, vol, tf, cam
    vol = vomkit.sample(256)
    return f"phantom-256 (no {name} under {DATA})", vol, vomkit.preset("ct-bone"), vomkit.Camera()


def bench_gl(vol, tf, cam, size: int, frames: int) -> dict:
    from vomkit.gl import backend_name, default_renderer
    from vomkit.params import HaloParams, LightingParams, RaycastParams, VicinityParams
    from vomkit.raycast import _block_ranges  # noqa: PLC2701
    from vomkit.raycast.skipping import BLOCK, classify_blocks

    r = default_renderer()
    params, shading = RaycastParams(), LightingParams()
    vicinity, halo = VicinityParams(), HaloParams()
    lut = tf.lookup_table(*vol.value_range, params.sample_distance)
    occ = classify_blocks(*_block_ranges(vol), lut)

    def cast():
        r.raycast_camera(vol, cam, (size, size), lut, params, shading, occ, BLOCK)
        r.finish()

    def vom():
        r.shade(vicinity, halo, (1.0, 1.0, 1.0), read=False)
        r.finish()

    t = time.perf_counter()
    cast()
    vom()
    first = time.perf_counter() - t
    ray_s = median_time(cast, frames)
    vom_s = median_time(vom, frames)
    big = median_time(lambda: (r.shade(vicinity, HaloParams(size_px=64), read=False),
                               r.finish()), frames)  # fmt: skip

    def read():
        r.read_buffers()
        r.read_image()

    read_s = median_time(read, max(3, frames // 4))
    frame_s = ray_s + vom_s
    return {
        "backend": backend_name("gl"),
        "first_frame_s": first,
        "raycast_ms": ray_s * 1e3,
        "vom_ms": vom_s * 1e3,
        "vom_halo64_ms": big * 1e3,
        "readback_ms": read_s * 1e3,
        "fps_raycast": 1.0 / ray_s,
        "fps_raycast_vom": 1.0 / frame_s,
        "vom_share": vom_s / frame_s,
    }


def bench_cpu(vol, tf, cam, size: int, frames: int) -> dict:
    import vomkit
    from vomkit.gl import backend_name
    from vomkit.render import apply_effects

    def cast():
        return vomkit.raycast(vol, tf, cam, (size, size), backend="numba")

    buffers = cast()
    ray_s = median_time(cast, max(2, frames // 5))
    vom_s = median_time(
        lambda: apply_effects(
            buffers, vomkit.VicinityParams(), vomkit.HaloParams(), backend="numba"
        ),
        max(2, frames // 5),
    )
    return {
        "backend": backend_name("cpu"),
        "raycast_ms": ray_s * 1e3,
        "vom_ms": vom_s * 1e3,
        "fps_raycast_vom": 1.0 / (ray_s + vom_s),
        "vom_share": vom_s / (ray_s + vom_s),
    }


def agreement(vol, tf, cam, size: int) -> dict:
    """gl against numba on the same scene: the numbers test_gl.py bounds."""
    import vomkit

    kw = dict(size=(size, size), camera=cam, transfer_function=tf)
    a = vomkit.render(vol, backend="gl", **kw)
    b = vomkit.render(vol, backend="numba", **kw)
    dd = np.abs(a.depth - b.depth)
    di = np.abs(a.image - b.image).max(axis=-1)
    return {
        "depth_max_abs": float(dd.max()),
        "depth_frac_over_1e-4": float((dd > 1e-4).mean()),
        "image_max_abs": float(di.max()),
        "image_frac_over_2/255": float((di > 2 / 255).mean()),
        "ids_frac_differ": float((a.ids != b.ids).mean()),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scan", default="ct-head")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--cpu", action="store_true", help="also time the numba backend")
    ap.add_argument("--agreement", action="store_true", help="also compare gl with numba")
    ap.add_argument("--json", metavar="OUT.json")
    args = ap.parse_args(argv)
    from vomkit.gl import GlUnavailableError, gl_context

    try:
        gl_context()
    except GlUnavailableError as e:
        print(f"bench_gl: {e}", file=sys.stderr)
        return 1
    name, vol, tf, cam = _scene(args.scan)
    result = {"scan": name, "shape": list(vol.shape), "size": args.size}
    result["gl"] = bench_gl(vol, tf, cam, args.size, args.frames)
    if args.cpu:
        result["cpu"] = bench_cpu(vol, tf, cam, args.size, args.frames)
    if args.agreement:
        result["agreement"] = agreement(vol, tf, cam, min(args.size, 256))
    g = result["gl"]
    print(f"{name} {vol.shape} at {args.size}x{args.size} on {g['backend']}")
    print(f"  gl: ray casting {g['raycast_ms']:.2f} ms, VOM {g['vom_ms']:.3f} ms "
          f"(halo 64 px: {g['vom_halo64_ms']:.3f} ms), {g['fps_raycast_vom']:.1f} fps with "
          f"vicinity + halos, VOM share {g['vom_share']:.1%}, read-back {g['readback_ms']:.1f} ms, "
          f"first frame {g['first_frame_s']:.2f} s")  # fmt: skip
    if "cpu" in result:
        c = result["cpu"]
        print(f"  cpu ({c['backend']}): ray casting {c['raycast_ms']:.1f} ms, VOM "
              f"{c['vom_ms']:.2f} ms, {c['fps_raycast_vom']:.1f} fps")  # fmt: skip
    if "agreement" in result:
        print("  gl vs numba:", json.dumps(result["agreement"]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
