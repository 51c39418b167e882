"""vomkit's speed, measured: the paper's Table 1, VTK side by side, VOM cost, latency, memory.

    python benchmarks/bench_render.py all --json benchmarks/results/render.json
    python benchmarks/bench_render.py table1 | crop | vtk | effects | latency | memory [--quick]

Every figure is a median over several frames after a warm-up frame (JIT compile time is
reported apart, by ``latency``). Ratios compare runs made in the same process, alternating,
so a busy machine slows both sides alike. VTK (``pip install vtk``) is optional: without it
the ``vtk`` section says so and the others still run.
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

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VOMKIT_DATA", ROOT.parent / "shared" / "data"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

# name -> (file, preset, shift, camera keywords)
SCANS = {
    "ct-head": ("ct-head/CThead.nhdr", "ct-bone", 1024.0,
                dict(azimuth=150, roll=180, elevation=-10)),
    "ct-foot": ("ct-foot/foot.nhdr", "auto", 0.0, dict(azimuth=30, elevation=20)),
    "ct-aneurism": ("ct-aneurism/aneurism.nhdr", "auto", 0.0, dict(azimuth=30, elevation=20)),
    "cta-aorta": ("cta-aorta/ct.nii.gz", "ct-vessels", 0.0, {}),
    "mr-head": ("mr-head/mr.nii.gz", "mr-default", 0.0, {}),
    "ct-bonsai": ("ct-bonsai/bonsai.nii.gz", "auto", 0.0, dict(elevation=10)),
}  # fmt: skip


def median_time(fn, repeats: int) -> float:
    fn()  # warm-up (compiles on a cold cache)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def load_scan(name: str):
    import vomkit

    if name == "synthetic-600":
        return big_volume(), vomkit.preset("ct-bone"), vomkit.Camera()
    rel, preset_name, shift, cam = SCANS[name]
    vol = vomkit.load(DATA / rel)
    scene = vomkit.Scene(transfer_function=preset_name, shift=shift)
    return vol, scene.resolve_tf(vol.data), vomkit.Camera(**cam)


def big_volume():
    """512 x 512 x 600 int16 HU, the paper's largest (whole body): the phantom, resampled."""
    import vomkit

    small = vomkit.sample(160)
    zi = np.linspace(0, small.shape[0] - 1, 600).round().astype(int)
    yi = np.linspace(0, small.shape[1] - 1, 512).round().astype(int)
    data = small.data[zi][:, yi][:, :, yi]
    affine = np.diag([224 / 512, 224 / 512, 0.6, 1.0])
    return vomkit.Volume(data=np.ascontiguousarray(data), affine=affine, source="synthetic-600")


def available_scans(quick: bool) -> list[str]:
    names = [n for n in SCANS if (DATA / SCANS[n][0]).exists()]
    if quick:
        return names[:2]
    return names + ["synthetic-600"]


def bench_table1(quick: bool) -> list[dict]:
    import vomkit
    from vomkit import raycast
    from vomkit.render import apply_effects

    rows = []
    sizes = (256, 512)
    distances = (0.5,) if quick else (1 / 3, 0.5)
    repeats = 2 if quick else 3
    for name in available_scans(quick):
        vol, tf, cam = load_scan(name)
        for size in sizes:
            for sd in distances:
                for shaded in (False, True):
                    rp = vomkit.RaycastParams(sample_distance=sd)
                    sp = vomkit.LightingParams(enabled=shaded)
                    args = (vol, tf, cam, (size, size))
                    kw = dict(raycast_params=rp, lighting=sp)
                    buf = raycast(*args, **kw)
                    t_rc = median_time(lambda a=args, k=kw: raycast(*a, **k), repeats)
                    effects = (buf, vomkit.VicinityParams(), vomkit.HaloParams())
                    t_effects = median_time(lambda e=effects: apply_effects(*e), 10)
                    rows.append(
                        dict(
                            scan=name, slices=vol.shape[0], size=size, sample_distance=sd,
                            lighting=shaded, raycast_fps=1 / t_rc, effects_ms=t_effects * 1e3,
                            full_fps=1 / (t_rc + t_effects),
                            effects_share=t_effects / (t_rc + t_effects),
                        )
                    )  # fmt: skip
                    r = rows[-1]
                    print(
                        f"{name:13s} {r['slices']:4d} {size:4d} sd={sd:.2f} "
                        f"{'shaded' if shaded else 'flat  '}  ray casting {r['raycast_fps']:6.2f} "
                        f"fps  +effects {r['full_fps']:6.2f} fps  "
                        f"effects {r['effects_ms']:5.2f} ms "
                        f"({100 * r['effects_share']:.1f}%)",
                        flush=True,
                    )
    return rows


def bench_vtk(quick: bool) -> list[dict]:
    try:
        import vtk  # noqa: F401
    except ImportError:
        print("vtk is not installed (pip install vtk): side-by-side skipped")
        return []
    from vtk_reference import VtkScene

    import vomkit
    from vomkit import raycast
    from vomkit.effects import over_background

    rows = []
    repeats = 3 if quick else 9  # pairs with the fixed-point mapper; its times drift by 30%
    gpu_repeats = 3  # the GPU mapper on llvmpipe takes seconds a frame: for reference only
    names = [n for n in ("ct-head", "ct-foot") if (DATA / SCANS[n][0]).exists()]
    for name in names:
        vol, tf, cam = load_scan(name)
        for shaded in (False, True):
            rp = vomkit.RaycastParams(sample_distance=0.5)
            sp = vomkit.LightingParams(enabled=shaded)
            size = (512, 512)
            scenes = {"fixed": VtkScene(vol, tf, cam, size, rp, sp, (1, 1, 1), "fixed")}
            if not quick:
                scenes["gpu-llvmpipe"] = VtkScene(vol, tf, cam, size, rp, sp, (1, 1, 1), "gpu")
            ours = raycast(vol, tf, cam, size, raycast_params=rp, lighting=sp)
            images = {k: s.render() for k, s in scenes.items()}
            t_ours, t_vtk = [], {k: [] for k in scenes}
            for i in range(repeats):  # alternate so load hits both alike
                t = time.perf_counter()
                raycast(vol, tf, cam, size, raycast_params=rp, lighting=sp)
                t_ours.append(time.perf_counter() - t)
                for k, s in scenes.items():
                    if k == "fixed" or i < gpu_repeats:
                        t_vtk[k].append(s.time_frame())
            mine = over_background(ours.color, (1, 1, 1))
            row = dict(scan=name, lighting=shaded, vomkit_ms=1e3 * float(np.median(t_ours)))
            for k in scenes:
                row[f"vtk_{k}_ms"] = 1e3 * float(np.median(t_vtk[k]))
                row[f"speedup_vs_{k}"] = row[f"vtk_{k}_ms"] / row["vomkit_ms"]
                diff = np.abs(mine - images[k]).mean(axis=-1)
                row[f"image_diff_{k}_mean"] = float(diff.mean())
                row[f"image_diff_{k}_p99"] = float(np.percentile(diff, 99))
            rows.append(row)
            extra = "".join(
                f"  vtk-{k} {row[f'vtk_{k}_ms']:6.0f} ms (x{row[f'speedup_vs_{k}']:.2f}, "
                f"mean |diff| {row[f'image_diff_{k}_mean']:.3f})"
                for k in scenes
            )
            print(
                f"{name:8s} {'shaded' if shaded else 'flat  '} vomkit {row['vomkit_ms']:6.0f} ms"
                + extra,
                flush=True,
            )
    return rows


def bench_effects(quick: bool) -> dict:
    import vomkit
    from vomkit.render import apply_effects

    vol = vomkit.sample(128)
    out: dict = {"by_size": [], "by_viewport": []}
    frame = vomkit.render(vol, size=(512, 512))
    for s in (2, 5, 10, 20, 40):
        v, h = vomkit.VicinityParams(size_px=s), vomkit.HaloParams(size_px=s)
        t = median_time(lambda v=v, h=h: apply_effects(frame.buffers, v, h), 20)
        out["by_size"].append(dict(size_px=s, ms=t * 1e3))
        print(f"VOM (tables + both effects) at 512x512, window half-size {s:2d}: {t * 1e3:.2f} ms")
    settings = {
        "defaults": (vomkit.VicinityParams(), vomkit.HaloParams()),
        "selected structures": (
            vomkit.VicinityParams(structures=(2,)),
            vomkit.HaloParams(structures=(5,)),
        ),
        "per-structure halo colors": (
            vomkit.VicinityParams(),
            vomkit.HaloParams(structure_colors={2: (1.0, 0.9, 0.6), 5: (0.9, 0.1, 0.1)}),
        ),
        "vicinity power 2": (vomkit.VicinityParams(power=2.0), vomkit.HaloParams()),
    }
    out["by_setting"] = []
    for name, (v, h) in settings.items():
        t = median_time(lambda v=v, h=h: apply_effects(frame.buffers, v, h), 20)
        out["by_setting"].append(dict(setting=name, ms=t * 1e3))
        print(f"VOM at 512x512, {name}: {t * 1e3:.2f} ms")
    for px in (256, 512, 768, 1024):
        f = vomkit.render(vol, size=(px, px))
        t = median_time(lambda f=f: apply_effects(f.buffers, f.vicinity, f.halo), 10)
        out["by_viewport"].append(dict(viewport=px, ms=t * 1e3, ns_per_pixel=t * 1e9 / px**2))
        print(f"VOM at {px}x{px}: {t * 1e3:.2f} ms ({t * 1e9 / px**2:.1f} ns/pixel)")
    return out


def _wall(cmd: list[str], env: dict | None = None) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True)
    return time.perf_counter() - t


def bench_latency(quick: bool) -> dict:
    import vomkit

    vol = vomkit.sample()
    frame = vomkit.render(vol, size=(512, 512))
    halo = vomkit.HaloParams(size_px=15)
    reapply_effects = median_time(lambda: vomkit.reapply_effects(frame, halo=halo), 20)
    idle = []  # a slider moved once: each re-shade after 0.2 s of nothing
    for _ in range(10):
        time.sleep(0.2)
        t = time.perf_counter()
        vomkit.reapply_effects(frame, halo=halo)
        idle.append(time.perf_counter() - t)
    camera_move = median_time(
        lambda: vomkit.render(vol, size=(512, 512), camera=vomkit.Camera(azimuth=10)), 3
    )
    out = dict(
        reshade_ms=reapply_effects * 1e3,
        reshade_after_idle_ms=float(np.median(idle)) * 1e3,
        reshade_after_idle_max_ms=max(idle) * 1e3,
        camera_move_ms=camera_move * 1e3,
    )
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp)
        png = str(Path(tmp) / "x.png")
        cmd = [sys.executable, "-m", "vomkit", "render", "-q", "-o", png]
        out["cold_cache_render_s"] = _wall(cmd, env)  # includes compiling every kernel
        out["warm_cache_render_s"] = float(np.median([_wall(cmd, env) for _ in range(3)]))
    print(
        f"re-shade after a halo-size change, 512x512: {out['reshade_ms']:.2f} ms in a burst, "
        f"{out['reshade_after_idle_ms']:.2f} ms after 0.2 s idle (max "
        f"{out['reshade_after_idle_max_ms']:.2f})\n"
        f"camera move (ray cast + VOM), 512x512:      {out['camera_move_ms']:.0f} ms\n"
        f"`vomkit render` of the default scene, cold numba cache: "
        f"{out['cold_cache_render_s']:.1f} s (JIT compile included)\n"
        f"`vomkit render` of the default scene, warm cache:      "
        f"{out['warm_cache_render_s']:.2f} s wall"
    )
    return out


def bench_memory(quick: bool) -> dict:
    """Peak resident memory of a fresh process that loads a 512x512x600 int16 .npy and
    renders it, against the volume's size. The volume is written first by this process, so
    the temporaries of building it are not counted."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.npy"
        np.save(path, big_volume().data)
        code = (
            "import re, vomkit\n"
            "# VmHWM: this address space's peak (ru_maxrss would keep the parent's, across exec)\n"
            "rss = lambda: 1024 * int(re.search(r'VmHWM:\\s+(\\d+)',"
            " open('/proc/self/status').read()).group(1))\n"
            "vomkit.render(vomkit.sample(24), size=(8, 8))  # kernels loaded before measuring\n"
            "start = rss()\n"
            f"vol = vomkit.load({str(path)!r}, spacing=(224 / 512, 224 / 512, 0.6))\n"
            "loaded = rss()\n"
            "vomkit.render(vol, size=(512, 512))\n"
            "print(vol.data.nbytes, start, loaded, rss())\n"
        )
        run = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        )
    nbytes, start, loaded, peak = (int(v) for v in run.stdout.split())
    out = dict(
        volume_mb=nbytes / 2**20,
        rss_before_load_mb=start / 2**20,
        rss_after_load_mb=loaded / 2**20,
        peak_rss_mb=peak / 2**20,
        peak_over_volume=peak / nbytes,
        added_over_volume=(peak - start) / nbytes,
    )
    print(
        f"512x512x600 int16 ({out['volume_mb']:.0f} MB): peak RSS {out['peak_rss_mb']:.0f} MB "
        f"= {out['peak_over_volume']:.2f}x the volume; above the {out['rss_before_load_mb']:.0f}"
        f" MB of Python, numpy and numba before loading: {out['added_over_volume']:.2f}x"
    )
    return out


def bench_crop(quick: bool) -> list[dict]:
    """Ray casting with a crop box against none, on the same scan and camera, alternating
    frame by frame (medians of wall and of process CPU time: on a shared machine the CPU
    time moves less): the box that removes nothing (the volume's own extent), the half
    x <= middle, and the middle eighth. Cropped space is skipped by the rays' intervals, so
    a smaller box should cost less, and the whole box as much as none."""
    import vomkit
    from vomkit import raycast
    from vomkit.crop import crop_bounds

    name = "ct-head" if (DATA / SCANS["ct-head"][0]).exists() else None
    if name is not None:
        vol, tf, cam = load_scan(name)
    else:
        vol, name = vomkit.sample(160), "phantom-160"
        tf, cam = vomkit.Scene().resolve_tf(vol.data), vomkit.Camera()
    b = crop_bounds(vol)
    mid = [0.5 * (b[2 * a] + b[2 * a + 1]) for a in range(3)]
    quarter = [0.25 * (b[2 * a + 1] - b[2 * a]) for a in range(3)]
    boxes = {
        "none": None,
        "whole extent": b,
        "half (x <= middle)": (b[0], mid[0], b[2], b[3], b[4], b[5]),
        "middle eighth": tuple(
            v for a in range(3) for v in (mid[a] - quarter[a], mid[a] + quarter[a])
        ),
    }
    repeats = 3 if quick else 7
    rows = []
    for size in (256,) if quick else (256, 512):
        kw = dict(lighting=vomkit.LightingParams(enabled=True))
        for crop in boxes.values():
            raycast(vol, tf, cam, (size, size), crop=crop, **kw)  # warm-up (JIT, caches)
        wall: dict[str, list[float]] = {k: [] for k in boxes}
        cpu: dict[str, list[float]] = {k: [] for k in boxes}
        for _ in range(repeats):
            for label, crop in boxes.items():
                t, c = time.perf_counter(), time.process_time()
                raycast(vol, tf, cam, (size, size), crop=crop, **kw)
                wall[label].append(time.perf_counter() - t)
                cpu[label].append(time.process_time() - c)
        base, base_cpu = float(np.median(wall["none"])), float(np.median(cpu["none"]))
        for label in boxes:
            ms, cpu_ms = float(np.median(wall[label])) * 1e3, float(np.median(cpu[label])) * 1e3
            rows.append(dict(scan=name, size=size, crop=label, ms=ms, ratio=ms / (base * 1e3),
                             cpu_ms=cpu_ms, cpu_ratio=cpu_ms / (base_cpu * 1e3)))  # fmt: skip
            print(f"{name} {size}x{size} crop {label:20s} {ms:7.1f} ms wall "
                  f"({ms / (base * 1e3):.2f}x of no crop), {cpu_ms:7.1f} ms CPU "
                  f"({cpu_ms / (base_cpu * 1e3):.2f}x)", flush=True)  # fmt: skip
    return rows


SECTIONS = {
    "table1": bench_table1,
    "crop": bench_crop,
    "vtk": bench_vtk,
    "effects": bench_effects,
    "latency": bench_latency,
    "memory": bench_memory,
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("section", choices=[*SECTIONS, "all"])
    p.add_argument("--quick", action="store_true", help="fewer scans and repeats")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)
    import numba

    results = {
        "machine": dict(cpus=os.cpu_count(), numba_threads=numba.get_num_threads()),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }
    names = list(SECTIONS) if args.section == "all" else [args.section]
    for name in names:
        print(f"\n## {name}", flush=True)
        results[name] = SECTIONS[name](args.quick)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
