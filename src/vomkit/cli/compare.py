"""``vomkit compare SCAN``: the fidelity study (:mod:`vomkit.study`) from the command line."""

from __future__ import annotations

import json

from ..errors import ParameterError
from ..occlusion import check_operator, operator_names
from .scene_args import base_scene, check_output, load_volume, scene_from_args


def _operators(text: str | None) -> tuple[str, ...]:
    if not text:
        return operator_names()
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    try:
        for n in names:
            check_operator(n)
    except ParameterError as e:
        raise ParameterError(f"--operators: {e}") from None
    if not names:
        raise ParameterError("--operators: no operator given")
    return names


def cmd_compare(args) -> int:
    """``vomkit compare``: every operator against ground truth, a figure and a table."""
    from ..outputs import write_png, write_text_atomic
    from ..scene import parse_size
    from ..study.compare import compare_operators, comparison_figure, format_table

    out = check_output(args.output, ".png", "output")
    table = check_output(args.table, ".md", "--table") if args.table else None
    js = check_output(args.json, ".json", "--json") if args.json else None
    if not 0 < args.radius_mm <= 1000:
        raise ParameterError("--radius-mm must be in (0, 1000] mm")
    if not 1 <= args.rays <= 65536:
        raise ParameterError("--rays must be in [1, 65536]")
    operators = _operators(args.operators)
    timing = None if args.timing_size.lower() == "none" else parse_size(args.timing_size)
    volume, path, labels = load_volume(args, base_scene(args))
    scene = scene_from_args(args, volume, path, labels)
    if scene.crop is not None:
        raise ParameterError(
            "--crop: compare scores the operators against a ground truth of the whole volume; "
            "give no crop (--crop none clears a --scene's)"
        )
    size = parse_size(args.size) if args.size else (256, 256)
    comp = compare_operators(
        volume, scene.resolve_tf(volume.data), scene.camera, size,
        radius_mm=args.radius_mm, rays=args.rays, operators=operators,
        params=scene.raycast_params, timing_size=timing,
    )  # fmt: skip
    name = str(path) if path else "phantom"
    comp.background = scene.background
    write_png(out, comparison_figure(comp, caption=f"{name}, R = {args.radius_mm:g} mm"))
    text = format_table(name, args.radius_mm, comp.scores, timing)
    written = [out]
    if table is not None:
        write_text_atomic(table, text + "\n")
        written.append(table)
    if js is not None:
        rows = [dict(s.__dict__, rmse_ratio=s.rmse_ratio) for s in comp.scores]
        doc = {"scan": name, "radius_mm": args.radius_mm, "size": list(size), "scores": rows}
        write_text_atomic(js, json.dumps(doc, indent=1) + "\n")
        written.append(js)
    if not args.quiet:
        print(text)
        gt = comp.seconds.get("ground_truth", 0.0)
        print(f"wrote {', '.join(str(p) for p in written)} (ground truth {gt:.1f} s)")
    return 0
