"""The gl backend's speed beside the numba one: fps with and without the VOM, VOM share.

    python benchmarks/bench_gl.py [--scan ct-head] [--size 512] [--frames 20] [--cpu]
        [--vom-volume] [--volume-agreement] [--json OUT.json]

Each figure is a median over ``--frames`` frames after a warm-up frame (shader compile and
texture upload are reported apart, as ``first_frame_s``). GPU times wait for the GPU
(``finish``), and count no read-back: the viewer shows the image from the GPU. ``raycast``
is a camera change (rays generated in the shader), ``vom`` a VOM parameter change (tables
and effects, buffers kept on the GPU). ``--cpu`` adds the numba backend, measured in the
same run. ``--vom-volume`` times the ``vom-volume`` operator's per-frame term (20 mm) on the
GPU (``term``: one dispatch over the kept buffers; ``shade``: the term and the effects), its
tables (steps 1-3, on the CPU, once per volume, transfer function and radius) apart, and with
``--cpu`` the numba term on the same buffers. ``--volume-agreement`` compares the gl term with
the numba term on the same buffers for every scan of ``bench_occlusion.py`` (its transfer
functions and cameras, 256x256, R = 8 and 20 mm). A missing scan falls back to the built-in
phantom (said in the output).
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
    from vomkit.backends import backend_name
    from vomkit.gl import default_renderer
    from vomkit.params import HaloParams, LightingParams, RaycastParams, VicinityParams
    from vomkit.raycaster import _block_ranges  # noqa: PLC2701
    from vomkit.raycaster.skipping import BLOCK, classify_blocks

    r = default_renderer()
    params, shading = RaycastParams(), LightingParams()
    vicinity, halo = VicinityParams(), HaloParams()
    lut = tf.lookup_table(*vol.value_range, params.sample_distance)
    occ = classify_blocks(*_block_ranges(vol), lut)

    def cast():
        r.raycast_camera(vol, cam, (size, size), lut, params, shading, occ, BLOCK)
        r.finish()

    def vom():
        r.effects(vicinity, halo, (1.0, 1.0, 1.0), read=False)
        r.finish()

    t = time.perf_counter()
    cast()
    vom()
    first = time.perf_counter() - t
    ray_s = median_time(cast, frames)
    effects_s = median_time(vom, frames)
    big = median_time(lambda: (r.effects(vicinity, HaloParams(size_px=64), read=False),
                               r.finish()), frames)  # fmt: skip

    def read():
        r.read_buffers()
        r.read_image()

    read_s = median_time(read, max(3, frames // 4))
    frame_s = ray_s + effects_s
    return {
        "backend": backend_name("gl"),
        "first_frame_s": first,
        "raycast_ms": ray_s * 1e3,
        "effects_ms": effects_s * 1e3,
        "vom_halo64_ms": big * 1e3,
        "readback_ms": read_s * 1e3,
        "fps_raycast": 1.0 / ray_s,
        "fps_raycast_vom": 1.0 / frame_s,
        "effects_share": effects_s / frame_s,
    }


VOLUME_RADIUS_MM = 20.0  # vom-volume's radius in the per-frame figures


def bench_volume(vol, tf, cam, size: int, frames: int, cpu: bool) -> dict:
    """``vom-volume``'s per-frame cost at ``size`` x ``size``: the GPU term and shade, and with
    ``cpu`` the numba term on the same frame."""
    from vomkit.camera import view_geometry
    from vomkit.effects.sat import selection_mask
    from vomkit.gl import default_renderer
    from vomkit.occlusion.operators import FRACTION_FACTOR_UNIT
    from vomkit.occlusion.volume_field import VolumeSource, term_inputs, volume_term
    from vomkit.params import HaloParams, LightingParams, RaycastParams, VicinityParams
    from vomkit.raycaster import _block_ranges  # noqa: PLC2701
    from vomkit.raycaster.skipping import BLOCK, classify_blocks

    r = default_renderer()
    params, shading = RaycastParams(), LightingParams()
    lut = tf.lookup_table(*vol.value_range, params.sample_distance)
    occ = classify_blocks(*_block_ranges(vol), lut)
    r.raycast_camera(vol, cam, (size, size), lut, params, shading, occ, BLOCK, normals=True)
    geometry = view_geometry(vol, cam, (size, size))
    source = VolumeSource(vol, tf)
    radius = VOLUME_RADIUS_MM
    t = time.perf_counter()
    term_inputs(geometry, source, radius)
    tables = time.perf_counter() - t
    vic = VicinityParams(operator="vom-volume", size_mm=radius)
    halo = HaloParams()
    factor = vic.factor / FRACTION_FACTOR_UNIT

    def term():
        r.volume_darkening(geometry, source, radius, None, factor, vic.power, read=False)
        r.finish()

    def shade():
        r.effects_volume(vic, halo, (1.0, 1.0, 1.0), geometry, source, radius, factor, read=False)
        r.finish()

    t = time.perf_counter()
    term()
    first = time.perf_counter() - t
    out = {
        "radius_mm": radius,
        "tables_s": tables,
        "first_term_s": first,
        "term_ms": median_time(term, frames) * 1e3,
        "shade_ms": median_time(shade, frames) * 1e3,
    }
    if cpu:
        b = r.read_buffers()
        mask = selection_mask(b.depth, b.ids, None)
        out["foreground_px"] = int(mask.sum())
        want = volume_term(b.depth, mask, b.normal, geometry, source, radius)  # compiles once
        got = r.volume_darkening(geometry, source, radius, None, 1.0, 1.0)
        out["term_max_abs_diff"] = float(np.abs(got - want)[mask].max()) if mask.any() else 0.0
        out["cpu_term_ms"] = median_time(
            lambda: volume_term(b.depth, mask, b.normal, geometry, source, radius),
            max(3, frames // 4),
        ) * 1e3  # fmt: skip
    return out


def volume_agreement(size: int = 256, radii=(8.0, 20.0), names=None) -> dict:
    """The gl term against the numba term on the numba cast's buffers, per scan (``names``:
    of ``bench_occlusion.SCANS``, all by default) and radius: mean and largest |difference|
    over the selected pixels, and their correlation."""
    from bench_occlusion import DATA as OCC_DATA
    from bench_occlusion import SCANS as OCC_SCANS
    from bench_occlusion import load as occ_load

    import vomkit
    from vomkit.effects.sat import selection_mask
    from vomkit.gl import default_renderer
    from vomkit.occlusion import operator_sizes
    from vomkit.occlusion.volume_field import volume_term
    from vomkit.raycaster import RayBuffers

    r = default_renderer()
    out = {}
    for name, (rel, *_) in OCC_SCANS.items():
        if names is not None and name not in names:
            continue
        if rel is not None and not (OCC_DATA / rel).exists():
            continue
        vol, tf, cam = occ_load(name)
        for radius in radii:
            vic = vomkit.VicinityParams(operator="vom-volume", size_mm=radius)
            f = vomkit.render(vol, size=(size, size), camera=cam, transfer_function=tf,
                              vicinity=vic, backend="cpu")  # fmt: skip
            mask = selection_mask(f.depth, f.ids, None)
            _, mm = operator_sizes(f.geometry, vic.size_px, vic.size_mm)
            want = volume_term(f.depth, mask, f.normal, f.geometry, f.source, mm)
            r.upload_buffers(RayBuffers(color=f.color, depth=f.depth, ids=f.ids, normal=f.normal))
            got = r.volume_darkening(f.geometry, f.source, mm, None, 1.0, 1.0)
            d = np.abs(got - want)[mask]
            out[f"{name} {radius:g} mm"] = {
                "pixels": int(mask.sum()),
                "mean_abs": float(d.mean()),
                "max_abs": float(d.max()),
                "r": float(np.corrcoef(got[mask], want[mask])[0, 1]),
            }
    return out


def bench_cpu(vol, tf, cam, size: int, frames: int) -> dict:
    import vomkit
    from vomkit.backends import backend_name
    from vomkit.render import apply_effects

    def cast():
        return vomkit.raycast(vol, tf, cam, (size, size), backend="cpu")

    buffers = cast()
    ray_s = median_time(cast, max(2, frames // 5))
    effects_s = median_time(
        lambda: apply_effects(buffers, vomkit.VicinityParams(), vomkit.HaloParams(), backend="cpu"),
        max(2, frames // 5),
    )
    return {
        "backend": backend_name("cpu"),
        "raycast_ms": ray_s * 1e3,
        "effects_ms": effects_s * 1e3,
        "fps_raycast_vom": 1.0 / (ray_s + effects_s),
        "effects_share": effects_s / (ray_s + effects_s),
    }


def agreement(vol, tf, cam, size: int) -> dict:
    """gl against numba on the same scene: the numbers test_gl.py bounds."""
    import vomkit

    kw = dict(size=(size, size), camera=cam, transfer_function=tf)
    a = vomkit.render(vol, backend="gl", **kw)
    b = vomkit.render(vol, backend="cpu", **kw)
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
    ap.add_argument("--vom-volume", action="store_true", help="also time vom-volume's term")
    ap.add_argument(
        "--volume-agreement", action="store_true",
        help="also compare the gl and numba vom-volume terms on every scan of bench_occlusion",
    )  # fmt: skip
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
    if args.vom_volume:
        result["vom_volume"] = bench_volume(vol, tf, cam, args.size, args.frames, args.cpu)
    if args.volume_agreement:
        result["volume_agreement"] = volume_agreement()
    if args.agreement:
        result["agreement"] = agreement(vol, tf, cam, min(args.size, 256))
    g = result["gl"]
    print(f"{name} {vol.shape} at {args.size}x{args.size} on {g['backend']}")
    print(f"  gl: ray casting {g['raycast_ms']:.2f} ms, effects {g['effects_ms']:.3f} ms "
          f"(halo 64 px: {g['vom_halo64_ms']:.3f} ms), {g['fps_raycast_vom']:.1f} fps with "
          f"vicinity + halos, effects share {g['effects_share']:.1%}, "
          f"read-back {g['readback_ms']:.1f} ms, "
          f"first frame {g['first_frame_s']:.2f} s")  # fmt: skip
    if "cpu" in result:
        c = result["cpu"]
        print(f"  cpu ({c['backend']}): ray casting {c['raycast_ms']:.1f} ms, VOM "
              f"{c['effects_ms']:.2f} ms, {c['fps_raycast_vom']:.1f} fps")  # fmt: skip
    if "vom_volume" in result:
        v = result["vom_volume"]
        cpu = ""
        if "cpu_term_ms" in v:
            cpu = (f", numba term {v['cpu_term_ms']:.1f} ms (gl - numba at most "
                   f"{v['term_max_abs_diff']:.1e})")  # fmt: skip
        print(
            f"  vom-volume ({v['radius_mm']:g} mm): gl term {v['term_ms']:.3f} ms, term and "
            f"effects {v['shade_ms']:.3f} ms{cpu}; tables {v['tables_s']:.2f} s and first "
            f"term {v['first_term_s']:.2f} s, once per volume, transfer function and radius"
        )
    for key, a in result.get("volume_agreement", {}).items():
        print(
            f"  vom-volume gl vs numba, {key:24s} {a['pixels']:6d} px: mean |d| "
            f"{a['mean_abs']:.1e}, max {a['max_abs']:.1e}, r {a['r']:.5f}"
        )
    if "agreement" in result:
        print("  gl vs numba:", json.dumps(result["agreement"]))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
