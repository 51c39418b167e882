"""Command-line options -> the scan and the :class:`~vomkit.scene.Scene` they describe.

Every scene option is a row of :data:`vomkit.options.OPTIONS`; its value goes through the
parameters' own validation, and an error names the option.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..errors import ParameterError, VomkitError
from ..options import COLOR, FLAG, TEXT, Option, command_line_options, named, with_options
from ..params import parse_color
from ..volume import parse_structures


def load_options(args) -> dict:
    keys = ("series", "allow_gaps", "spacing", "shape", "dtype", "endian", "offset", "downsample",
            "level", "image", "channel", "time")  # fmt: skip
    options = {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
    if options.get("level") == "auto":  # read in memory: the reader's own default
        del options["level"]
    if getattr(args, "label_image", None) is not None:
        options["label"] = args.label_image  # the OME-Zarr reader's label image
    return options


def structure_ids(text: str, volume, what: str) -> tuple[int, ...]:
    """Parse ``ID[,ID...]`` (ids or structure names) and check them against the labels."""
    return parse_structures(volume, text, what, missing="give --labels FILE")


def scan_paths(args, scene) -> tuple[str, str | None]:
    """``(scan, labels)`` the options name, else the scene's, else the default built-in scan
    (``vomkit:NAME``); ``--sample NAME`` names a built-in one."""
    from .. import data

    if args.scan and args.sample:
        raise ParameterError("give either a SCAN or --sample, not both")
    path = args.scan or (data.PREFIX + args.sample if args.sample else scene.volume)
    labels = args.labels or (scene.labels if not args.scan and not args.sample else None)
    return path or data.PREFIX + data.DEFAULT, labels


def starting_scene(args, volume_path, labels_path):
    """The scene the options apply over: ``--scene FILE``, else a built-in scan's own view
    of it (when no other labels are given), else the defaults."""
    from .. import data
    from ..scene import Scene, load_scene

    name = data.sample_name(volume_path)
    if args.scene:
        return load_scene(args.scene)
    if name is not None and not labels_path:
        return data.scene(name)
    return Scene()


def load_volume(args, scene):
    """The scan the options (or the scene) name: ``(volume, path, labels path)``.

    With no file, a built-in scan (``--sample NAME``, default ``cta-aorta``); its ``path`` is
    then ``vomkit:NAME``, which is what a saved scene records.
    """
    from .. import data

    path, labels = scan_paths(args, scene)
    name = data.sample_name(path)
    if name is not None:
        volume = data.load(name)
        if labels:
            from .. import io

            volume = io.load_labels(labels, volume)
        return volume, path, labels
    from .. import io  # the readers, imported only when a file is read

    # In memory when it fits the budget, else read by windows: never refused for its size.
    # ``--level`` is the level the renderer casts (the scene's), not one the reader loads.
    options = {k: v for k, v in load_options(args).items() if k != "level"}
    volume = io.open_volume(path, labels=labels or None, **options)
    return volume, path, labels


def option_value(option: Option, raw):
    """The value ``option``'s flag gave (argparse's ``raw``), as its scene field takes it:
    a switch's flag is the opposite of its default, a color and a text are parsed here (their
    errors, :class:`~vomkit.errors.VomkitError`, name the flag)."""
    try:
        if option.kind == FLAG:
            return not option.default
        if option.kind == COLOR:
            return parse_color(raw, option.flag)
        if option.kind == TEXT:
            return option.parse(raw, option.flag)
    except VomkitError as e:
        raise ParameterError(named(option.flag, str(e))) from None
    return raw


def scene_from_args(args, volume, volume_path, labels_path):
    """The scene the options describe, over :func:`starting_scene`: every row of
    :data:`vomkit.options.OPTIONS` whose flag was given, then the transfer function file and
    the structures (checked against ``volume``'s labels). An error names the option."""
    from ..transfer_files import load_transfer_function

    scene = starting_scene(args, volume_path, labels_path)
    if args.preset and args.tf:
        raise ParameterError("give either --preset or --tf, not both")
    if args.tf_name and not args.tf:
        raise ParameterError("--tf-name needs --tf FILE.xml (a 3D Slicer presets file)")
    given = []
    for option in command_line_options():
        raw = getattr(args, option.dest)
        if raw is not None and raw is not False:
            given.append((option, option_value(option, raw)))
    scene = with_options(scene, given, lambda o: o.flag)
    ch: dict = {"volume": str(volume_path) if volume_path else None, "labels": labels_path}
    if args.tf:
        ch["transfer_function"] = load_transfer_function(args.tf, args.tf_name)
    level = getattr(args, "level", None)  # a reading option too: argparse checked it
    if level is not None:
        ch["raycast_params"] = replace(scene.raycast_params, level=level)

    both = structure_ids(args.structures, volume, "--structures") if args.structures else None
    vi = {}
    if both:
        vi["structures"] = both
    if args.vicinity_structures:
        vi["structures"] = structure_ids(args.vicinity_structures, volume, "--vicinity-structures")
    if vi:
        ch["vicinity"] = replace(scene.vicinity, **vi)

    ha = {}
    if both:
        ha["structures"] = both
    if args.halo_structures:
        ha["structures"] = structure_ids(args.halo_structures, volume, "--halo-structures")
    if args.structure_color:
        colors = dict(scene.halo.structure_colors)
        for item in args.structure_color:
            sid_text, sep, col = item.partition(":")
            (sid,) = structure_ids(sid_text, volume, "--structure-color")
            if sep:
                colors[sid] = parse_color(col, "--structure-color")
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
        ch["halo"] = replace(scene.halo, **ha)
    return scene.replace(**ch)


def check_backend(name: str) -> str:
    """The backend to run (``auto`` resolved); ``gl`` without EGL stops here, in one line."""
    from ..backends import resolve_backend

    backend = resolve_backend(name).name
    if backend == "gl":
        from ..gl import gl_context

        gl_context()  # raises GlUnavailableError (a VomkitError) saying what is missing
    return backend


def distributed_frame(args):
    """``render``/``figure`` with ``--workers`` or ``--scheduler``: the scan's bricks cast on
    Dask workers, each reading them from the file itself (``vomkit.batch.sortlast``)."""
    from .. import data, io
    from ..batch.cluster import open_client
    from ..batch.sortlast import render_distributed

    base = base_scene(args)
    path, labels = scan_paths(args, base)
    if data.sample_name(path) is not None:
        raise ParameterError(
            "--workers and --scheduler cast a scan file that every worker reads: give SCAN"
        )
    options = {k: v for k, v in load_options(args).items() if k != "level"}
    volume = io.open_lazy(path, labels=labels or None, **options)  # headers: for the scene
    scene = scene_from_args(args, volume, path, labels)
    warn_empty_crop(volume, scene)
    with open_client(args.workers, args.scheduler) as client:
        if client is None:  # --workers 0: in this process
            from ..render import render

            return volume, scene, render(volume, scene, backend=check_backend(args.backend))
        frame = render_distributed(path, scene, client, labels=labels or None, options=options)
    return volume, scene, frame


def render_frame(args):
    """Load the scan the options name, build their scene and render it."""
    if getattr(args, "workers", None) is not None or getattr(args, "scheduler", None):
        return distributed_frame(args)
    from ..occlusion import OPERATORS
    from ..precompile import compile_ahead
    from ..render import render

    backend = check_backend(args.backend)
    base = base_scene(args)
    if backend == "cpu":
        compile_ahead("vomkit.effects")  # the effects compile beside the ray caster
        operator = OPERATORS.get(getattr(args, "occlusion", None) or base.vicinity.operator)
        if operator is not None and operator.ahead is not None:
            compile_ahead(operator.ahead)  # beside the load and the cast
    volume, path, labels = load_volume(args, base)
    scene = scene_from_args(args, volume, path, labels)
    warn_empty_crop(volume, scene)
    frame = render(volume, scene, backend=backend)
    return volume, scene, frame


def warn_empty_crop(volume, scene) -> None:
    """A :class:`~vomkit.errors.VomkitWarning` when the scene's crop box holds no voxel of
    ``volume`` (the picture is then empty), naming the box and the volume's extent."""
    from ..crop import crop_bounds, crop_overlaps

    if not crop_overlaps(volume, scene.crop):
        import warnings

        from ..errors import VomkitWarning

        def mm(box):
            return ",".join(f"{v:g}" for v in box)

        warnings.warn(
            f"the crop box {mm(scene.crop)} (mm) holds no voxel of {volume.source}, whose "
            f"extent is {mm(crop_bounds(volume))}: the picture is empty",
            VomkitWarning,
            stacklevel=2,
        )


def base_scene(args):
    """The scene of ``--scene FILE``, or the defaults."""
    from ..scene import Scene, load_scene

    return load_scene(args.scene) if args.scene else Scene()


def check_output(path: str, suffix: str, what: str) -> Path:
    """``path`` as an output: the right suffix, not a folder, in a folder that exists."""
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise ParameterError(f"{what} {path!r} must end in {suffix}")
    if p.exists() and p.is_dir():
        raise ParameterError(f"{what} {path!r} is a folder")
    if not (p.parent if str(p.parent) else Path(".")).is_dir():
        raise ParameterError(f"{what} {path!r}: the folder {p.parent} does not exist")
    return p
