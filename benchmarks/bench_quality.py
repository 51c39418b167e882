"""Speed at equal quality: each renderer's error against its own converged picture, by step.

    python benchmarks/bench_quality.py [--scans ct-head,ct-foot] [--size 512]
        [--steps 2,1.5,1,0.75,0.5,0.375,0.25] [--converged 0.125] [--repeats 3]
        [--modes point,...] [--turn AZ,EL] [--no-vtk] [--json out.json] [--plots DIR]
    python benchmarks/bench_quality.py --normal-quantization

For every shared scan that shows a surface (``bench_occlusion.SCANS``: each with its own
transfer function and camera, the camera orthographic here, turned by ``--turn`` degrees of
azimuth and elevation: 7 of the scenes look along a grid axis, where samples at a step that
divides the voxel fall on the voxel planes), flat and lit, at each sample step (voxels of the
finest axis):

- the **error** of a picture: the mean absolute difference over the whole picture (RGB over a
  white background, in [0, 1]) against the same renderer's picture at ``--converged`` (1/8);
- its **time**: the median of ``--repeats`` frames, the renderers alternating frame by frame
  (vomkit's ray casting, ``vomkit.raycast``, against VTK's ``vtkFixedPointVolumeRayCastMapper``
  rendering the same scene, ``vtk_reference.py``), so that a busy machine slows both alike.

vomkit's modes are named ``RaycastParams`` settings, and ``LightingParams`` ones (``MODES``:
Phong's terms at the voxels, the default, or at the samples); vomkit's converged picture is
that of ``CONVERGED_MODE`` at the converged step with the mode's lighting, so that the
sampling modes' curves share one reference and each lighting has its own.

The summary gives, per scene and lighting, VTK's error at step 1/2, the largest step at which
each vomkit mode is at least as close to its converged picture (the error interpolated
linearly in log-log between the measured steps), vomkit's time there (interpolated the same
way) and the speed-up: VTK's time at 1/2 over that time. It also gives the speed-up at equal
step (1/2 and 1/3). ``--plots`` writes one PNG per scene (matplotlib): error against time,
flat and lit, both renderers. The load average is recorded with every scene.
``--normal-quantization`` prints how far each renderer's 16-bit normal codes put the same
directions, and nothing else.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from fractions import Fraction
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_occlusion import DATA, SCANS  # noqa: E402  (the scans, their TFs and cameras)

#: vomkit's modes: RaycastParams overrides, and LightingParams ones under "lighting" (a mode
#: that differs in its lighting alone is run lit only).
MODES: dict[str, dict] = {
    "point": {"preintegrate": False},
    "preintegrated": {"preintegrate": True},
    "point-phong-at-samples": {"preintegrate": False, "lighting": {"shade_at": "samples"}},
}
CONVERGED_MODE = "point"
STEPS = (2.0, 1.5, 1.0, 0.75, 0.5, 1 / 3, 0.25)
EQUAL_STEPS = (0.5, 1 / 3)
VTK_TARGET_STEP = 0.5


def scenes() -> list[str]:
    """The real scans present (the phantom apart)."""
    return [n for n, s in SCANS.items() if s[0] is not None and (DATA / s[0]).exists()]


def load_scene(name: str, turn: tuple[float, float] = (0.0, 0.0)):
    """The scan, its transfer function and its orthographic camera, turned by ``turn``
    (degrees of azimuth and elevation added to the scene's own)."""
    import vomkit

    rel, preset, shift, cam = SCANS[name]
    vol = vomkit.load(DATA / rel)
    tf = vomkit.Scene(transfer_function=preset, shift=shift).resolve_tf(vol.data)
    cam = dict(cam)
    cam["azimuth"] = cam.get("azimuth", 0.0) + turn[0]
    cam["elevation"] = cam.get("elevation", 0.0) + turn[1]
    return vol, tf, vomkit.Camera(projection="orthographic", **cam)


def error(image: np.ndarray, reference: np.ndarray) -> float:
    """Mean absolute difference over the picture, RGB in [0, 1]."""
    return float(np.abs(image - reference).mean())


class Vomkit:
    """vomkit's ray casting of one scene in one mode."""

    def __init__(self, vol, tf, cam, size, lit: bool, overrides: dict):
        import vomkit

        self.args = (vol, tf, cam, size)
        overrides = dict(overrides)
        self.lighting = vomkit.LightingParams(enabled=lit, **overrides.pop("lighting", {}))
        self.overrides = overrides

    def params(self, step: float):
        import vomkit

        return dataclasses.replace(vomkit.RaycastParams(sample_distance=step), **self.overrides)

    def render(self, step: float) -> np.ndarray:
        import vomkit
        from vomkit.effects import over_background

        buf = vomkit.raycast(*self.args, raycast_params=self.params(step), lighting=self.lighting)
        return over_background(buf.color, (1, 1, 1)).astype(np.float64)

    def time_frame(self, step: float) -> tuple[float, float]:
        import vomkit

        rp = self.params(step)
        t, c = time.perf_counter(), time.process_time()
        vomkit.raycast(*self.args, raycast_params=rp, lighting=self.lighting)
        return time.perf_counter() - t, time.process_time() - c


class Vtk:
    """VTK's fixed-point mapper on the same scene, one pipeline per step."""

    def __init__(self, vol, tf, cam, size, lit: bool):
        import vomkit

        self.args = (vol, tf, cam, size)
        self.lighting = vomkit.LightingParams(enabled=lit)
        self._scenes: dict = {}

    def scene(self, step: float):
        from vtk_reference import VtkScene

        import vomkit

        s = self._scenes.get(step)
        if s is None:
            rp = vomkit.RaycastParams(sample_distance=step)
            s = self._scenes[step] = VtkScene(*self.args, rp, self.lighting, (1, 1, 1), "fixed")
        return s

    def render(self, step: float) -> np.ndarray:
        return self.scene(step).render()

    def time_frame(self, step: float) -> tuple[float, float]:
        scene = self.scene(step)
        t, c = time.perf_counter(), time.process_time()
        scene.win.Render()
        return time.perf_counter() - t, time.process_time() - c

    def release(self, step: float) -> None:
        self._scenes.pop(step, None)


def _ms(times: list[tuple[float, float]]) -> dict:
    """Medians of wall and process CPU time (every thread), ms."""
    wall, cpu = zip(*times, strict=True)
    return dict(ms=1e3 * float(np.median(wall)), cpu_ms=1e3 * float(np.median(cpu)))


def step_at_error(steps, errors, target: float) -> float | None:
    """The largest step whose error is at most ``target``, interpolated linearly in log-log
    between the measured steps (None: no measured step is that close)."""
    pts = sorted(zip(steps, errors, strict=True), reverse=True)  # largest step first
    for (s0, e0), (s1, e1) in zip(pts, pts[1:], strict=False):
        if e0 <= target:
            return s0
        if e1 <= target:  # the crossing lies between s0 and s1
            if e1 <= 0 or e0 <= 0 or e0 == e1:
                return s1
            w = (math.log(target) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(s0) + w * (math.log(s1) - math.log(s0)))
    if pts and pts[-1][1] <= target:
        return pts[-1][0]
    return None


def time_at_step(steps, times, step: float) -> float:
    """Time at ``step``, linear in log-log between the measured steps."""
    pts = sorted(zip(steps, times, strict=True))
    ls = [math.log(s) for s, _ in pts]
    lt = [math.log(t) for _, t in pts]
    return math.exp(float(np.interp(math.log(step), ls, lt)))


def run_scene(name: str, args, modes: dict) -> list[dict]:
    vol, tf, cam = load_scene(name, args.turn)
    size = (args.size, args.size)
    rows = []
    for lit in (False, True):
        # a mode with lighting of its own is the same picture as another when flat
        ours = {m: Vomkit(vol, tf, cam, size, lit, o) for m, o in modes.items()
                if lit or "lighting" not in o}  # fmt: skip
        refs: dict[str, np.ndarray] = {}  # the converged picture of each lighting
        for o in (modes[m] for m in ours):
            key = json.dumps(o.get("lighting", {}), sort_keys=True)
            if key not in refs:
                conv = {**MODES[CONVERGED_MODE], "lighting": o.get("lighting", {})}
                refs[key] = Vomkit(vol, tf, cam, size, lit, conv).render(args.converged)
        vtk = None if args.no_vtk else Vtk(vol, tf, cam, size, lit)
        ref_vtk = None
        if vtk is not None:
            ref_vtk = vtk.render(args.converged)
            vtk.release(args.converged)
        load = os.getloadavg()[0]
        for step in args.steps:
            images = {m: r.render(step) for m, r in ours.items()}  # also the warm-up
            times: dict[str, list[tuple[float, float]]] = {m: [] for m in ours}
            vtk_image, vtk_times = None, []
            if vtk is not None:
                vtk_image = vtk.render(step)
            for _ in range(args.repeats):  # alternate, so that load hits both alike
                for m, r in ours.items():
                    times[m].append(r.time_frame(step))
                if vtk is not None:
                    vtk_times.append(vtk.time_frame(step))
            for m in ours:
                ref = refs[json.dumps(modes[m].get("lighting", {}), sort_keys=True)]
                rows.append(dict(scan=name, lighting=lit, renderer="vomkit", mode=m, step=step,
                                 error=error(images[m], ref), **_ms(times[m]),
                                 load=load))  # fmt: skip
            if vtk is not None:
                rows.append(dict(scan=name, lighting=lit, renderer="vtk", mode="fixed-point",
                                 step=step, error=error(vtk_image, ref_vtk), **_ms(vtk_times),
                                 load=load))  # fmt: skip
                vtk.release(step)
            line = "  ".join(
                f"{r['mode']} {r['error']:.4f} {r['ms']:6.0f} ms ({r['cpu_ms']:4.0f} CPU)"
                for r in rows
                if r["scan"] == name and r["lighting"] == lit and r["step"] == step
            )
            print(f"{name:16s} {'lit ' if lit else 'flat'} step {step:.3f}  {line}  "
                  f"(load {load:.1f})", flush=True)  # fmt: skip
    return rows


def summarize(rows: list[dict]) -> list[dict]:
    """Per scene and lighting: VTK's error and time at 1/2; each mode's step and time at that
    error, and the speed-ups (at equal error; at equal steps), by wall and by CPU time."""
    out = []
    keys = sorted({(r["scan"], r["lighting"]) for r in rows}, key=lambda k: (k[0], k[1]))
    for scan, lit in keys:
        sel = [r for r in rows if r["scan"] == scan and r["lighting"] == lit]
        vtk = sorted((r for r in sel if r["renderer"] == "vtk"), key=lambda r: r["step"])
        modes = sorted({r["mode"] for r in sel if r["renderer"] == "vomkit"})
        target = next((r for r in vtk if abs(r["step"] - VTK_TARGET_STEP) < 1e-9), None)
        for m in modes:
            mine = sorted((r for r in sel if r["mode"] == m), key=lambda r: r["step"])
            steps = [r["step"] for r in mine]
            load = float(np.mean([r["load"] for r in sel]))
            row = dict(scan=scan, lighting=lit, mode=m, load=load)
            for s in EQUAL_STEPS:
                a = next((r for r in mine if abs(r["step"] - s) < 1e-9), None)
                b = next((r for r in vtk if abs(r["step"] - s) < 1e-9), None)
                if a and b:
                    row[f"speedup_at_step_{s:.3f}"] = b["ms"] / a["ms"]
                    row[f"cpu_speedup_at_step_{s:.3f}"] = b["cpu_ms"] / a["cpu_ms"]
            if target is not None:
                row["vtk_error"] = target["error"]
                step = step_at_error(steps, [r["error"] for r in mine], target["error"])
                row["step_at_vtk_error"] = step
                for key, prefix in (("ms", ""), ("cpu_ms", "cpu_")):
                    row[f"vtk_{key}"] = target[key]
                    if step is not None:
                        ms = time_at_step(steps, [r[key] for r in mine], step)
                        row[f"{key}_at_vtk_error"] = ms
                        row[f"{prefix}speedup_at_equal_error"] = target[key] / ms
            out.append(row)
    return out


def _geomean(values) -> float:
    return math.exp(float(np.mean(np.log(values))))


def print_summary(summary: list[dict]) -> None:
    print("\nscan             light mode            VTK err@1/2  step at it  vomkit ms  VTK ms"
          "  speed-up wall | CPU   at equal step 1/2, 1/3 (wall | CPU)")  # fmt: skip
    nan = float("nan")
    for r in summary:
        step = r.get("step_at_vtk_error")
        eq = "  ".join(
            f"{r[k]:.2f}x | {r['cpu_' + k]:.2f}x" for k in r if k.startswith("speedup_at_step")
        )
        print(
            f"{r['scan']:16s} {'lit ' if r['lighting'] else 'flat'}  {r['mode']:15s} "
            f"{r.get('vtk_error', nan):.4f}      "
            f"{'-' if step is None else f'{step:.3f}':>8s}  "
            f"{r.get('ms_at_vtk_error', nan):8.0f}  {r.get('vtk_ms', nan):6.0f}"
            f"  {r.get('speedup_at_equal_error', nan):5.2f}x | "
            f"{r.get('cpu_speedup_at_equal_error', nan):5.2f}x   {eq}   (load {r['load']:.1f})"
        )
    for lit in (False, True):
        for m in sorted({r["mode"] for r in summary}):
            sel = [r for r in summary if r["lighting"] == lit and r["mode"] == m]
            for prefix, clock in (("", "wall"), ("cpu_", "CPU")):
                eqe = [r[f"{prefix}speedup_at_equal_error"] for r in sel
                       if f"{prefix}speedup_at_equal_error" in r]  # fmt: skip
                eqs = [r[f"{prefix}speedup_at_step_0.500"] for r in sel
                       if f"{prefix}speedup_at_step_0.500" in r]  # fmt: skip
                if eqe:
                    print(f"{'lit ' if lit else 'flat'} {m} ({clock}): at VTK's error at 1/2, "
                          f"geomean {_geomean(eqe):.2f}x, worst {min(eqe):.2f}x over "
                          f"{len(eqe)} scenes; at step 1/2 geomean {_geomean(eqs):.2f}x, "
                          f"worst {min(eqs):.2f}x")  # fmt: skip


def plot(rows: list[dict], folder: Path, size: int = 512, turn=(0.0, 0.0)) -> list[Path]:
    """One PNG per scene: error against time (log-log), flat and lit side by side (a turned
    run's named for its turn, ``quality-SCAN-turned-AZ-EL.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for scan in sorted({r["scan"] for r in rows}):
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=False)
        for ax, lit in zip(axes, (False, True), strict=True):
            sel = [r for r in rows if r["scan"] == scan and r["lighting"] == lit]
            for label in sorted({(r["renderer"], r["mode"]) for r in sel}):
                pts = sorted((r for r in sel if (r["renderer"], r["mode"]) == label),
                             key=lambda r: -r["step"])  # fmt: skip
                name = "VTK fixed-point" if label[0] == "vtk" else f"vomkit {label[1]}"
                ax.plot([p["ms"] for p in pts], [max(p["error"], 1e-5) for p in pts], "o-",
                        ms=3, label=name, color="0.3" if label[0] == "vtk" else None)  # fmt: skip
                for p in pts:
                    if p["step"] in (2.0, 1.0, 0.5, 0.25):
                        ax.annotate(
                            f"{p['step']:g}",
                            (p["ms"], max(p["error"], 1e-5)),
                            fontsize=6,
                            xytext=(2, 2),
                            textcoords="offset points",
                        )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(f"ms a frame ({size}x{size})")
            ax.set_ylabel("mean |difference| to its own step-1/8 picture")
            turned = "" if not any(turn) else ", turned {:g}, {:g} degrees".format(*turn)
            ax.set_title(f"{scan}, {'lit' if lit else 'flat'}{turned}", fontsize=9)
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=6)
        fig.tight_layout()
        suffix = "" if not any(turn) else "-turned-{:g}-{:g}".format(*turn)
        path = folder / f"quality-{scan}{suffix}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def normal_quantization(side: int = 64, seed: int = 3) -> dict:
    """How far each renderer's 16-bit normal codes put a direction: the same directions (the
    central differences of ``side``^3 voxels of noise, normalized) through vomkit's
    octahedral codes (``vomkit.raycaster.normals``) and through VTK's
    ``vtkSphericalDirectionEncoder`` (the fixed-point mapper's: 256 azimuths, 255
    elevations), in degrees."""
    from vtkmodules.vtkRenderingVolume import vtkSphericalDirectionEncoder

    from vomkit.raycaster import normals
    from vomkit.raycaster.reference import central_differences

    data = np.random.default_rng(seed).normal(size=(side, side, side))
    grad = np.stack(central_differences(data), axis=-1).reshape(-1, 3)
    exact = grad / np.linalg.norm(grad, axis=1, keepdims=True)
    ours = normals.decode_normals(normals.encode_normals(data, np.eye(3))).reshape(-1, 3)
    enc = vtkSphericalDirectionEncoder()
    theirs = np.array([enc.GetDecodedGradient(enc.GetEncodedDirection(v)) for v in
                       exact.astype(np.float32).tolist()], np.float64)  # fmt: skip
    theirs /= np.linalg.norm(theirs, axis=1, keepdims=True)
    out = {}
    for name, got in (("vomkit, octahedral", ours), ("VTK, spherical", theirs)):
        angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", got, exact), -1.0, 1.0)))
        out[name] = {"mean": float(angle.mean()), "p99": float(np.percentile(angle, 99)),
                     "max": float(angle.max())}  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", help="comma-separated subset (default: every scan present)")
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--steps", default=",".join(f"{s:g}" for s in STEPS))
    ap.add_argument("--converged", type=float, default=0.125)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--modes", default=",".join(MODES), help="vomkit modes (MODES)")
    ap.add_argument("--no-vtk", action="store_true", help="vomkit only")
    ap.add_argument("--turn", default="0,0",
                    help="AZ,EL: degrees added to every scene's camera (--turn 17,13: no ray "
                         "along a grid axis)")  # fmt: skip
    ap.add_argument("--json", help="write the rows and the summary here")
    ap.add_argument("--plots", help="write one PNG per scene into this folder")
    ap.add_argument("--from-json", help="summarize and plot a run written before")
    ap.add_argument("--normal-quantization", action="store_true",
                    help="only each renderer's normal codes' error in degrees")  # fmt: skip
    args = ap.parse_args(argv)
    try:
        args.turn = tuple(float(v) for v in args.turn.split(","))
    except ValueError:
        args.turn = ()
    if len(args.turn) != 2 or not all(math.isfinite(v) for v in args.turn):
        ap.error("--turn takes two numbers of degrees, AZ,EL")
    if args.normal_quantization:
        try:
            errors = normal_quantization()
        except ImportError:
            print("vtk is not installed (pip install 'vomkit[bench]')")
            return 1
        for name, e in errors.items():
            print(
                f"{name:20s} mean {e['mean']:.3f}  p99 {e['p99']:.3f}  max {e['max']:.3f} degrees"
            )
        return 0
    if args.from_json:
        saved = json.loads(Path(args.from_json).read_text())
        rows, args.size = saved["rows"], saved["meta"]["size"]
        args.turn = tuple(saved["meta"].get("turn", args.turn))
    else:
        args.steps = [float(Fraction(s)) for s in args.steps.split(",")]
        modes = {m: MODES[m] for m in args.modes.split(",")}
        names = scenes() if not args.scans else args.scans.split(",")
        unknown = [n for n in names if n not in scenes()]
        if unknown:
            ap.error(f"no such scene with its scan present: {', '.join(unknown)} (present: "
                     f"{', '.join(scenes()) or 'none'}; the scans: {DATA})")  # fmt: skip
        if not args.no_vtk:
            try:
                import vtk  # noqa: F401
            except ImportError:
                print("vtk is not installed (pip install 'vomkit[bench]'): vomkit only")
                args.no_vtk = True
        rows = []
        t0 = time.perf_counter()
        for name in names:
            rows += run_scene(name, args, modes)
        print(f"run took {time.perf_counter() - t0:.0f} s")
    summary = summarize(rows)
    print_summary(summary)
    if args.json:
        import numba

        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        meta = dict(date=time.strftime("%Y-%m-%d %H:%M"), cpus=os.cpu_count(),
                    numba_threads=numba.get_num_threads(), size=args.size,
                    turn=list(args.turn))  # fmt: skip
        Path(args.json).write_text(
            json.dumps(dict(meta=meta, rows=rows, summary=summary), indent=1) + "\n"
        )
    if args.plots:
        for p in plot(rows, Path(args.plots), args.size, args.turn):
            print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
