"""The commands ``render``, ``figure``, ``info``, ``convert`` and ``view``.

Each takes the parsed arguments, writes its outputs whole or not at all and returns the exit
status; errors are :class:`~vomkit.errors.VomkitError` (one line, printed by ``main``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ParameterError
from .scene_args import (
    base_scene,
    check_backend,
    check_output,
    load_options,
    load_volume,
    render_frame,
    scene_from_args,
)


def report(args, frame, written: list[Path]) -> None:
    if args.quiet:
        return
    t = frame.timings
    h, w = frame.depth.shape
    files = ", ".join(str(p) for p in written)
    print(
        f"wrote {files} ({w}x{h}; ray casting {t['raycast'] * 1000:.0f} ms, "
        f"effects {t['effects'] * 1000:.1f} ms)"
    )


def cmd_render(args) -> int:
    from ..outputs import write_atomic, write_png
    from ..scene import save_scene

    out = check_output(args.output, ".png", "output")
    buf = check_output(args.buffers, ".npz", "--buffers") if args.buffers else None
    scn = check_output(args.save_scene, ".json", "--save-scene") if args.save_scene else None
    volume, scene, frame = render_frame(args)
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
    report(args, frame, written)
    return 0


def cmd_figure(args) -> int:
    from ..figure import compose_figure, figure_panels
    from ..outputs import write_png
    from ..scene import save_scene

    out = check_output(args.output, ".png", "output")
    scn = check_output(args.save_scene, ".json", "--save-scene") if args.save_scene else None
    volume, scene, frame = render_frame(args)
    image = compose_figure(figure_panels(frame), caption=args.caption)
    write_png(out, image)
    written = [out]
    if scn is not None:
        save_scene(scene, scn)
        written.append(scn)
    report(args, frame, written)
    return 0


def cmd_info(args) -> int:
    import json

    from .. import data, io
    from ..io.omezarr import describe_ome_zarr
    from ..io.summary import describe, format_text

    if args.scan and args.sample:
        raise ParameterError("give either a SCAN or --sample, not both")
    zarr = None
    if args.scan:
        options = load_options(args)
        volume = io.load(args.scan, labels=args.labels, **options)
        if is_ome_zarr(args.scan):
            format_name, sample = io.OME_ZARR.name, None
            zarr = describe_ome_zarr(args.scan, **options)
        else:
            format_name, sample = io.reader_for(args.scan, **options).name, None
    else:
        sample = data.get(args.sample or data.DEFAULT)
        volume = data.load(sample.name)
        if args.labels:
            volume = io.load_labels(args.labels, volume)
        format_name = "built-in scan"
    built_in = None if args.labels or sample is None else "built in"
    info = describe(volume, format_name=format_name, labels_source=args.labels or built_in)
    if zarr is not None:
        info.update(zarr)
        if not args.labels and zarr["label_image"]:
            info.get("labels", {})["source"] = f"label image {zarr['label_image']!r}"
    if sample is not None:
        info.update(sample=sample.name, attribution=sample.attribution, license=sample.license)
    if args.json:
        print(json.dumps(info))
        return 0
    print(format_text(info))
    if sample is not None:
        print(f"attribution  {sample.attribution}, {sample.license}")
    return 0


def is_ome_zarr(scan: str) -> bool:
    """Whether ``scan`` (a path or URL) is read as OME-Zarr."""
    from ..io import OME_ZARR, omezarr, remote

    if remote.is_url(scan):
        return omezarr.is_zarr_url(scan)
    return OME_ZARR.accepts(Path(scan))


def cmd_convert(args) -> int:
    from .. import io
    from ..io.writers import output_format, write_volume

    out = Path(args.output)
    if output_format(out) == "ome-zarr":
        return convert_ome_zarr(args, out)
    given = [f"--{k}" for k in ("chunks", "ngff", "levels") if getattr(args, k) is not None]
    if given:
        raise ParameterError(f"{', '.join(given)}: only for an OME-Zarr output (.ome.zarr)")
    outputs = [out]
    if args.write_labels:
        if not args.labels:
            raise ParameterError("--write-labels needs --labels FILE")
        output_format(Path(args.write_labels))
        outputs.append(Path(args.write_labels))
    inputs = [Path(args.scan)] + ([Path(args.labels)] if args.labels else [])
    for o in outputs:
        check_output(str(o), o.suffix.lower(), "output")
        if any(o.resolve() == i.resolve() for i in inputs):
            raise ParameterError(f"output {str(o)!r} is an input file; it is never overwritten")
    if len(outputs) == 2 and outputs[0].resolve() == outputs[1].resolve():
        raise ParameterError("the volume and --write-labels outputs are the same file")
    volume = io.load(args.scan, labels=args.labels, **load_options(args))
    write_volume(out, volume.data, volume.affine)
    if args.write_labels:
        write_volume(Path(args.write_labels), volume.labels, volume.affine, volume.structures)
    if not args.quiet:
        x, y, z = volume.shape[::-1]
        print(f"wrote {', '.join(str(o) for o in outputs)} ({x}x{y}x{z} voxels)")
    return 0


def convert_ome_zarr(args, out: Path) -> int:
    """``vomkit convert SCAN OUT.ome.zarr``: the pyramid with the labels inside it, streamed
    from the scan's windows or slabs (a scan larger than memory is never held whole)."""
    from .. import io
    from ..io.downsample import pyramid_shapes

    if args.write_labels:
        raise ParameterError(
            "--write-labels: an OME-Zarr keeps its labels inside (labels/); give --labels FILE"
        )
    if not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise ParameterError(f"output {str(out)!r}: the folder {out.parent} does not exist")
    inputs = [Path(args.scan)] + ([Path(args.labels)] if args.labels else [])
    if any(out.resolve() == i.resolve() for i in inputs if "://" not in str(i)):
        raise ParameterError(f"output {str(out)!r} is an input; it is never overwritten")
    chunks = 64 if args.chunks is None else args.chunks
    version = args.ngff or "0.4"
    shape, labelled = io.write_converted(
        args.scan, out, labels=args.labels, chunks=chunks, levels=args.levels,
        version=version, progress=False if args.quiet else None, **load_options(args),
    )  # fmt: skip
    if not args.quiet:
        x, y, z = shape[::-1]
        n = len(pyramid_shapes(shape, args.levels))
        labels = ", with its labels" if labelled else ""
        levels = f"{n} level{'s' if n > 1 else ''}"
        print(f"wrote {out} ({x}x{y}x{z} voxels, {levels}, NGFF {version}{labels})")
    return 0


def view_scene(args):
    """The scan and the first scene of ``vomkit view``: what ``vomkit render`` with the same
    options renders (:func:`~vomkit.cli.scene_args.scene_from_args`), with the scan's path
    made absolute so that a saved scene names it from anywhere."""
    from .. import data

    volume, path, labels = load_volume(args, base_scene(args))
    scene = scene_from_args(args, volume, path, labels)
    name = data.sample_name(path)
    scene = scene.replace(
        volume=path if name is not None else str(Path(path).resolve()),
        labels=str(Path(labels).resolve()) if labels else None,
    )
    return volume, scene


def cmd_view(args) -> int:
    from ..viewer import require_viewer, run_viewer
    from ..viewer.refine import check_refine_delay

    refine_delay_s = check_refine_delay(args.refine_delay)
    require_viewer()
    volume, scene = view_scene(args)
    backend = check_backend(args.backend)
    return run_viewer(
        volume, scene, host=args.host, port=args.port, open_browser=not args.no_browser,
        backend=backend, token=args.token, allow_origin=tuple(args.allow_origin),
        output_dir=args.output_dir, fit=args.size is None, refine_delay_s=refine_delay_s,
    )  # fmt: skip


def cmd_warmup(args) -> int:
    """``vomkit warmup``: compile the standard variants' kernels into numba's cache."""
    import time

    from ..precompile import DTYPES, FAMILIES, warmup

    dtypes = tuple(t.strip() for t in args.dtypes.split(",") if t.strip())
    unknown = sorted(set(dtypes) - set(DTYPES))
    if unknown or not dtypes:
        raise ParameterError(f"--dtypes: expected some of {','.join(DTYPES)}, got {args.dtypes!r}")
    if not 1 <= args.jobs <= 64:
        raise ParameterError("--jobs must be in [1, 64]")
    if not args.quiet:
        for family in FAMILIES:
            print(f"compiling {family.description}")
    t0 = time.perf_counter()
    seconds = warmup(args.jobs, dtypes)
    if not args.quiet:
        each = ", ".join(f"{name} {s:.1f} s" for name, s in seconds.items())
        print(f"compiled in {time.perf_counter() - t0:.1f} s ({each}); cached for every later run")
    return 0
