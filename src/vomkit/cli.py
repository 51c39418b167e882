"""The ``vomkit`` command line: ``render`` and ``figure``.

Every user error ends in one line on stderr and a non-zero exit; outputs are written whole
or not at all.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from .errors import ParameterError, VomkitError, VomkitWarning

EXIT_USAGE = 2
# "numba" stays accepted (the name before "cpu"); the help lists the four.
BACKEND_CHOICES = ("auto", "cpu", "gl", "reference", "numba")


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error instead of usage + message."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_color(text: str) -> tuple[float, float, float]:
    """``"R,G,B"`` with floats in [0, 1], or ``"#rrggbb"``."""
    t = text.strip()
    try:
        if t.startswith("#") and len(t) == 7:
            rgb = tuple(int(t[i : i + 2], 16) / 255.0 for i in (1, 3, 5))
        else:
            rgb = tuple(float(v) for v in t.split(","))
    except ValueError:
        rgb = ()
    if len(rgb) != 3 or not all(0.0 <= v <= 1.0 for v in rgb):
        raise ParameterError(f"bad color {text!r}: expected R,G,B with each in [0, 1], or #rrggbb")
    return rgb  # type: ignore[return-value]


def _pair(text: str, what: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(f"bad {what} {text!r}: expected two numbers X,Y") from None
    return a, b


def _triple(kind):
    """argparse type for ``A,B,C`` (three numbers of ``kind``)."""

    def parse(text: str):
        try:
            values = tuple(kind(v) for v in text.split(","))
        except ValueError:
            values = ()
        if len(values) != 3:
            raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z, got {text!r}")
        return values

    return parse


def _add_input_options(p: argparse.ArgumentParser) -> None:
    """Options that tell ``io.load`` how to read the scan (passed on as reader options)."""
    g = p.add_argument_group("reading the scan")
    g.add_argument("--series", metavar="UID|NUMBER", help="DICOM series to read from a folder")
    g.add_argument("--allow-gaps", action="store_const", const=True, default=None,
                   help="DICOM: resample across missing slices instead of refusing")  # fmt: skip
    g.add_argument("--spacing", type=_triple(float), metavar="SX,SY,SZ",
                   help="voxel size in mm (.npy, TIFF, raw)")  # fmt: skip
    g.add_argument("--shape", type=_triple(int), metavar="X,Y,Z", help="raw file: voxels")
    g.add_argument("--dtype", help="raw file: voxel type, e.g. uint16, int16, float32")
    g.add_argument("--endian", choices=("little", "big"), help="raw file: byte order")
    g.add_argument("--offset", type=int, metavar="BYTES", help="raw file: header to skip")


def _load_options(args) -> dict:
    keys = ("series", "allow_gaps", "spacing", "shape", "dtype", "endian", "offset")
    return {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}


def _add_scene_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", nargs="?", help="volume file or folder (see vomkit info --help)")
    _add_input_options(p)
    p.add_argument("--sample", action="store_true", help="render the built-in phantom")
    p.add_argument("--labels", metavar="FILE", help="label volume on the same grid")
    p.add_argument("--scene", metavar="FILE", help="start from a saved scene (JSON)")
    p.add_argument("--save-scene", metavar="FILE", help="write every parameter as JSON")
    p.add_argument("--size", metavar="WxH", help="image size in pixels (default 512x512)")
    g = p.add_argument_group("transfer function")
    g.add_argument("--preset", help="ct-bone, ct-skin-bone, ct-vessels, mr-default, auto")
    g.add_argument("--tf", metavar="FILE", help="transfer function: JSON, Slicer .vp or .xml")
    g.add_argument("--tf-name", metavar="NAME", help="preset in a Slicer presets .xml")
    g.add_argument("--shift", type=float, help="window/level shift in data units")
    g = p.add_argument_group("camera")
    g.add_argument("--azimuth", type=float, help="degrees about the up axis")
    g.add_argument("--elevation", type=float, help="degrees above the horizon, -90..90")
    g.add_argument("--roll", type=float, help="degrees about the view direction")
    g.add_argument("--zoom", type=float, help="magnification (1 fits the volume)")
    g.add_argument("--pan", metavar="X,Y", help="view centre offset in mm (right, up)")
    g.add_argument("--projection", choices=("perspective", "orthographic"))
    g.add_argument("--view-angle", type=float, help="perspective field of view, degrees")
    g = p.add_argument_group("ray casting")
    g.add_argument("--sample-distance", type=float, help="step in voxels (default 0.5)")
    g.add_argument("--opacity-threshold", type=float, help="opacity of the depth sample (0.95)")
    g.add_argument("--no-jitter", action="store_true", help="no per-pixel ray-start jitter")
    g.add_argument("--no-shading", action="store_true", help="no Phong shading")
    g.add_argument("--ambient", type=float)
    g.add_argument("--diffuse", type=float)
    g.add_argument("--specular", type=float)
    g.add_argument("--shininess", type=float)
    g.add_argument("--background", metavar="R,G,B", help="background color (default white)")
    g.add_argument("--backend", choices=BACKEND_CHOICES, default="auto",
                   help="auto (GPU on a hardware OpenGL device, else cpu), cpu (numba), "
                   "gl (OpenGL compute shaders) or reference (slow numpy oracle)")  # fmt: skip
    g = p.add_argument_group("vicinity shading")
    g.add_argument("--no-vicinity", action="store_true", help="turn vicinity shading off")
    g.add_argument("--vicinity-size", type=int, help="window half-size in pixels")
    g.add_argument("--vicinity-factor", type=float, help="darkening factor")
    g.add_argument("--vicinity-power", type=float, help="exponent on the depth difference")
    g.add_argument("--vicinity-color", metavar="R,G,B", help="white darkens; a color tints")
    g.add_argument("--vicinity-structures", metavar="ID[,ID...]", help="restrict shading")
    from .params import OCCLUSION_OPERATORS

    g.add_argument("--occlusion", choices=OCCLUSION_OPERATORS, metavar="NAME",
                   help="occlusion operator for the vicinity term: "
                   f"{', '.join(OCCLUSION_OPERATORS)} (default vom, the paper's)")  # fmt: skip
    g.add_argument("--occlusion-size-mm", type=float, metavar="MM",
                   help="the operator's radius in mm (default: --vicinity-size px)")  # fmt: skip
    g = p.add_argument_group("halos")
    g.add_argument("--no-halo", action="store_true", help="turn halos off")
    g.add_argument("--halo-size", type=int, help="window half-size in pixels")
    g.add_argument("--halo-weight", type=float, help="halo strength")
    g.add_argument("--halo-color", metavar="R,G,B", help="halo color (default black)")
    g.add_argument("--halo-mode", choices=("additive", "blend"))
    g.add_argument("--halo-structures", metavar="ID[,ID...]", help="restrict halos")
    g.add_argument("--structure-color", action="append", metavar="ID:R,G,B",
                   help="halo color of one structure (repeatable)")  # fmt: skip
    p.add_argument("--structures", metavar="ID[,ID...]",
                   help="restrict both effects to these label ids or names")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="vomkit",
        description="Volume rendering with Vicinity Occlusion Maps (vicinity shading, halos).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("render", help="render a scan to PNG")
    _add_scene_options(r)
    r.add_argument("-o", "--output", default="vomkit.png", help="PNG to write")
    r.add_argument("--buffers", metavar="OUT.npz", help="also save color, depth, ids, image")
    r.set_defaults(func=cmd_render)
    f = sub.add_parser("figure", help="the paper's Figure 1 triptych as one PNG")
    _add_scene_options(f)
    f.add_argument("-o", "--output", default="vomkit-figure.png", help="PNG to write")
    f.add_argument("--caption", help="a line of text under the panels (e.g. attribution)")
    f.set_defaults(func=cmd_figure)
    cmp = sub.add_parser("compare", help="score the occlusion operators against ground truth")
    _add_scene_options(cmp)
    cmp.add_argument("-o", "--output", default="vomkit-compare.png", help="figure PNG to write")
    cmp.add_argument("--radius-mm", type=float, default=20.0, help="occlusion radius R (20)")
    cmp.add_argument("--rays", type=int, default=256, help="ground-truth rays per pixel (256)")
    cmp.add_argument("--operators", metavar="NAME[,NAME...]", help="which (default: all)")
    cmp.add_argument("--timing-size", metavar="WxH|none", default="512x512",
                     help="frame size of the operator timings (512x512; none: skip)")  # fmt: skip
    cmp.add_argument("--table", metavar="FILE.md", help="also write the table (Markdown)")
    cmp.add_argument("--json", metavar="FILE.json", help="also write the scores as JSON")
    cmp.set_defaults(func=cmd_compare)
    i = sub.add_parser("info", help="what a scan (and label file) holds")
    i.add_argument("scan", help="volume file or folder")
    i.add_argument("--labels", metavar="FILE", help="label map, .seg.nrrd or folder of masks")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    _add_input_options(i)
    i.set_defaults(func=cmd_info)
    c = sub.add_parser("convert", help="write a scan (or its labels) as NIfTI or NRRD")
    c.add_argument("scan", help="volume file or folder")
    c.add_argument("output", help="OUT.nii, OUT.nii.gz or OUT.nrrd")
    c.add_argument("--labels", metavar="FILE", help="label map to pair with the scan")
    c.add_argument("--write-labels", metavar="OUT", help="also write the labels on its grid")
    c.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    _add_input_options(c)
    c.set_defaults(func=cmd_convert)
    v = sub.add_parser("view", help="interactive viewer in the browser (needs vomkit[viewer])")
    v.add_argument("scan", nargs="?", help="volume file or folder; none: the built-in phantom")
    _add_input_options(v)
    v.add_argument("--labels", metavar="FILE", help="label volume on the same grid")
    v.add_argument("--scene", metavar="FILE", help="start from a saved scene (JSON)")
    v.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (127.0.0.1: this machine only)")  # fmt: skip
    v.add_argument("--port", type=int, default=8080, help="port to listen on (8080)")
    v.add_argument("--no-browser", action="store_true", help="print the URL only")
    v.add_argument("--backend", choices=BACKEND_CHOICES, default="auto",
                   help="auto (GPU when a hardware OpenGL device is present, else cpu), "
                   "cpu, gl or reference")  # fmt: skip
    v.set_defaults(func=cmd_view, sample=False)
    return parser


def _structure_ids(text: str, volume, what: str) -> tuple[int, ...]:
    """Parse ``ID[,ID...]`` (ids or structure names) and check them against the labels."""
    if volume.labels is None:
        raise ParameterError(f"{what} needs a label volume: give --labels FILE")
    present = volume.label_ids()
    names = {s.name.lower(): s.id for s in volume.structures}
    ids = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        if item.lstrip("-").isdigit():
            sid = int(item)
        elif item.lower() in names:
            sid = names[item.lower()]
        else:
            known = ", ".join(sorted(names)) or "none"
            raise ParameterError(f"{what}: unknown structure {item!r} (names: {known})")
        if sid not in present:
            shown = ", ".join(str(i) for i in present[:20]) or "none"
            raise ParameterError(
                f"{what}: structure {sid} is not in the label volume (ids present: {shown})"
            )
        ids.append(sid)
    if not ids:
        raise ParameterError(f"{what}: no structure given")
    return tuple(ids)


def _load_volume(args, scene):
    if args.scan and args.sample:
        raise ParameterError("give either a SCAN or --sample, not both")
    path = args.scan or (None if args.sample else scene.volume)
    labels = args.labels or (scene.labels if not args.scan and not args.sample else None)
    if path is None:
        from .phantom import cached_phantom

        volume = cached_phantom()
    else:
        from . import io  # the readers, imported only when a file is read

        volume = io.load(path, **_load_options(args))
    if labels:
        from . import io

        volume = io.load_labels(labels, volume)
    return volume, path, labels


_OPTION_NAMES = {"size_px": "size", "opacity_threshold": "opacity-threshold",
                 "sample_distance": "sample-distance", "view_angle": "view-angle"}  # fmt: skip


def _replace(params, changes: dict, *, option: str = "--", prefix: str = ""):
    """``dataclasses.replace`` whose errors name the command-line option that was wrong."""
    try:
        return replace(params, **changes)
    except ParameterError as e:
        message = str(e)
        for key in changes:
            if message.startswith(f"{prefix}{key} "):
                name = option + _OPTION_NAMES.get(key, key.replace("_", "-"))
                raise ParameterError(f"{name}: {message}") from None
        raise


def scene_from_args(args, volume, volume_path, labels_path):
    from .scene import Scene, load_scene, parse_size
    from .transfer import load_transfer_function, preset

    scene = load_scene(args.scene) if args.scene else Scene()
    ch: dict = {"volume": str(volume_path) if volume_path else None, "labels": labels_path}
    if args.size:
        ch["size"] = parse_size(args.size)
    if args.preset and args.tf:
        raise ParameterError("give either --preset or --tf, not both")
    if args.preset:
        if args.preset != "auto":
            preset(args.preset)  # validates the name
        ch["transfer_function"] = args.preset
    if args.tf:
        ch["transfer_function"] = load_transfer_function(args.tf, args.tf_name)
    elif args.tf_name:
        raise ParameterError("--tf-name needs --tf FILE.xml (a 3D Slicer presets file)")
    if args.shift is not None:
        ch["shift"] = args.shift
    if args.background:
        ch["background"] = parse_color(args.background)

    cam = {}
    for key in ("azimuth", "elevation", "roll", "zoom", "projection", "view_angle"):
        v = getattr(args, key)
        if v is not None:
            cam[key] = v
    if args.pan:
        cam["pan"] = _pair(args.pan, "pan")
    if cam:
        ch["camera"] = _replace(scene.camera, cam, prefix="camera ")

    rc = {}
    if args.sample_distance is not None:
        rc["sample_distance"] = args.sample_distance
    if args.opacity_threshold is not None:
        rc["opacity_threshold"] = args.opacity_threshold
        rc["termination"] = max(scene.raycast.termination, args.opacity_threshold)
    if args.no_jitter:
        rc["jitter"] = False
    if rc:
        ch["raycast"] = _replace(scene.raycast, rc)

    sh = {k: getattr(args, k) for k in ("ambient", "diffuse", "specular", "shininess")}
    sh = {k: v for k, v in sh.items() if v is not None}
    if args.no_shading:
        sh["enabled"] = False
    if sh:
        ch["shading"] = _replace(scene.shading, sh)

    both = _structure_ids(args.structures, volume, "--structures") if args.structures else None
    vi = {}
    if args.no_vicinity:
        vi["enabled"] = False
    for key, arg in (("size_px", "vicinity_size"), ("factor", "vicinity_factor"),
                     ("power", "vicinity_power")):  # fmt: skip
        if getattr(args, arg) is not None:
            vi[key] = getattr(args, arg)
    if args.vicinity_color:
        vi["color"] = parse_color(args.vicinity_color)
    if args.occlusion:
        vi["operator"] = args.occlusion
    if args.occlusion_size_mm is not None:
        if not 0 < args.occlusion_size_mm <= 1000:
            raise ParameterError("--occlusion-size-mm must be in (0, 1000] mm")
        vi["size_mm"] = args.occlusion_size_mm
    if both:
        vi["structures"] = both
    if args.vicinity_structures:
        vi["structures"] = _structure_ids(args.vicinity_structures, volume, "--vicinity-structures")
    if vi:
        ch["vicinity"] = _replace(scene.vicinity, vi, option="--vicinity-")

    ha = {}
    if args.no_halo:
        ha["enabled"] = False
    for key, arg in (("size_px", "halo_size"), ("weight", "halo_weight"), ("mode", "halo_mode")):
        if getattr(args, arg) is not None:
            ha[key] = getattr(args, arg)
    if args.halo_color:
        ha["color"] = parse_color(args.halo_color)
    if both:
        ha["structures"] = both
    if args.halo_structures:
        ha["structures"] = _structure_ids(args.halo_structures, volume, "--halo-structures")
    if args.structure_color:
        colors = dict(scene.halo.structure_colors)
        for item in args.structure_color:
            sid_text, sep, col = item.partition(":")
            (sid,) = _structure_ids(sid_text, volume, "--structure-color")
            if sep:
                colors[sid] = parse_color(col)
                continue
            own = volume.structure(sid)  # NAME alone: the color the label file gives it
            if own is None or own.color is None:
                raise ParameterError(
                    f"bad --structure-color {item!r}: the label file gives structure {sid} "
                    "no color; expected ID:R,G,B"
                )
            colors[sid] = own.color
        ha["structure_colors"] = colors
    if ha:
        ch["halo"] = _replace(scene.halo, ha, option="--halo-")
    return scene.replace(**ch)


def _check_backend(name: str) -> str:
    """The backend to run (``auto`` resolved); ``gl`` without EGL stops here, in one line."""
    from .gl import gl_context, resolve_backend

    backend = resolve_backend(name)
    if backend == "gl":
        gl_context()  # raises GlUnavailableError (a VomkitError) saying what is missing
    return backend


def _render_frame(args):
    from .render import render

    volume, path, labels = _load_volume(args, _base_scene(args))
    scene = scene_from_args(args, volume, path, labels)
    frame = render(
        volume,
        tf=scene.resolve_tf(volume.data),
        camera=scene.camera,
        size=scene.size,
        raycast_params=scene.raycast,
        shading=scene.shading,
        vicinity=scene.vicinity,
        halo=scene.halo,
        background=scene.background,
        backend=_check_backend(args.backend),
    )
    return volume, scene, frame


def _base_scene(args):
    from .scene import Scene, load_scene

    return load_scene(args.scene) if args.scene else Scene()


def _check_output(path: str, suffix: str, what: str) -> Path:
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise ParameterError(f"{what} {path!r} must end in {suffix}")
    if p.exists() and p.is_dir():
        raise ParameterError(f"{what} {path!r} is a folder")
    if not (p.parent if str(p.parent) else Path(".")).is_dir():
        raise ParameterError(f"{what} {path!r}: the folder {p.parent} does not exist")
    return p


def _report(args, frame, written: list[Path]) -> None:
    if args.quiet:
        return
    t = frame.timings
    h, w = frame.depth.shape
    files = ", ".join(str(p) for p in written)
    print(
        f"wrote {files} ({w}x{h}; ray casting {t['raycast'] * 1000:.0f} ms, "
        f"VOM {t['vom'] * 1000:.1f} ms)"
    )


def cmd_render(args) -> int:
    from .outputs import write_atomic, write_png
    from .scene import save_scene

    out = _check_output(args.output, ".png", "output")
    buf = _check_output(args.buffers, ".npz", "--buffers") if args.buffers else None
    scn = _check_output(args.save_scene, ".json", "--save-scene") if args.save_scene else None
    volume, scene, frame = _render_frame(args)
    write_png(out, frame.image)
    written = [out]
    if buf is not None:
        arrays = {"color": frame.color, "depth": frame.depth, "ids": frame.ids,
                  "image": frame.image}  # fmt: skip
        write_atomic(buf, lambda p: np.savez_compressed(p, **arrays))
        written.append(buf)
    if scn is not None:
        save_scene(scene, scn)
        written.append(scn)
    _report(args, frame, written)
    return 0


def cmd_figure(args) -> int:
    from .figure import compose_figure, figure_panels
    from .outputs import write_png
    from .scene import save_scene

    out = _check_output(args.output, ".png", "output")
    scn = _check_output(args.save_scene, ".json", "--save-scene") if args.save_scene else None
    volume, scene, frame = _render_frame(args)
    image = compose_figure(figure_panels(frame), caption=args.caption)
    write_png(out, image)
    written = [out]
    if scn is not None:
        save_scene(scene, scn)
        written.append(scn)
    _report(args, frame, written)
    return 0


def cmd_compare(args) -> int:
    from .occlusion.command import run_compare

    return run_compare(args)


def cmd_info(args) -> int:
    import json

    from . import io
    from .io.summary import describe, format_text

    options = _load_options(args)
    volume = io.load(args.scan, labels=args.labels, **options)
    reader = io.reader_for(args.scan, **options)
    info = describe(volume, format_name=reader.name, labels_source=args.labels)
    print(json.dumps(info) if args.json else format_text(info))
    return 0


def cmd_convert(args) -> int:
    from . import io
    from .io.writers import output_format, write_volume

    out = Path(args.output)
    output_format(out)
    outputs = [out]
    if args.write_labels:
        if not args.labels:
            raise ParameterError("--write-labels needs --labels FILE")
        output_format(Path(args.write_labels))
        outputs.append(Path(args.write_labels))
    inputs = [Path(args.scan)] + ([Path(args.labels)] if args.labels else [])
    for o in outputs:
        _check_output(str(o), o.suffix.lower(), "output")
        if any(o.resolve() == i.resolve() for i in inputs):
            raise ParameterError(f"output {str(o)!r} is an input file; it is never overwritten")
    if len(outputs) == 2 and outputs[0].resolve() == outputs[1].resolve():
        raise ParameterError("the volume and --write-labels outputs are the same file")
    volume = io.load(args.scan, labels=args.labels, **_load_options(args))
    write_volume(out, volume.data, volume.affine)
    if args.write_labels:
        write_volume(Path(args.write_labels), volume.labels, volume.affine, volume.structures)
    if not args.quiet:
        x, y, z = volume.shape[::-1]
        print(f"wrote {', '.join(str(o) for o in outputs)} ({x}x{y}x{z} voxels)")
    return 0


def cmd_view(args) -> int:
    from .viewer import require_viewer, run_viewer

    require_viewer()
    scene = _base_scene(args)
    volume, path, labels = _load_volume(args, scene)
    scene = scene.replace(
        volume=str(Path(path).resolve()) if path else None,
        labels=str(Path(labels).resolve()) if labels else None,
    )
    backend = _check_backend(args.backend)
    return run_viewer(
        volume, scene, host=args.host, port=args.port, open_browser=not args.no_browser,
        backend=backend,
    )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    def one_line_warning(message, category, filename, lineno, file=None, line=None):
        print(f"vomkit {args.command}: warning: {message}", file=sys.stderr)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", VomkitWarning)
            warnings.showwarning = one_line_warning  # restored when the block ends
            return args.func(args)
    except VomkitError as e:
        print(f"vomkit {args.command}: error: {e}", file=sys.stderr)
    except MemoryError:
        print(f"vomkit {args.command}: error: out of memory", file=sys.stderr)
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        print(f"vomkit {args.command}: error: {where}{e.strerror or e}", file=sys.stderr)
    except KeyboardInterrupt:
        print(f"vomkit {args.command}: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":
    sys.exit(main())
