"""The commands ``batch`` (many scans, one scene) and ``turntable`` (a movie of one scan).

Both take the scene options of ``render`` and run on Dask workers: ``--workers N`` starts a
local cluster, ``--scheduler ADDRESS`` (or ``$DASK_SCHEDULER_ADDRESS``) joins one, and
``--workers 0`` renders in this process without Dask. The work itself is ``vomkit.batch``.
"""

from __future__ import annotations

import argparse
import os
import sys
from copy import copy

from ..errors import ParameterError
from .scene_args import load_options, scan_paths, scene_from_args


def add_cluster_options(p: argparse.ArgumentParser, title: str | None = None) -> None:
    """``--workers`` and ``--scheduler``; with ``title`` (``render``, ``figure``) they are
    optional, and without either the scan is cast in this process."""
    g = p.add_argument_group(title or "where it runs (needs vomkit[batch])")
    default = "" if title else "default: one per CPU; "
    g.add_argument("--workers", type=int, metavar="N",
                   help=f"start a local cluster of N worker processes ({default}0: in this "
                   "process, without Dask)")  # fmt: skip
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="a running Dask scheduler (default: $DASK_SCHEDULER_ADDRESS)")  # fmt: skip


def add_memory_limit(p: argparse.ArgumentParser) -> None:
    """``--memory-limit``: the size a scan may take on one worker; larger ones are cast
    across all of them."""
    p.add_argument("--memory-limit", metavar="SIZE",
                   help="the memory a scan may take to render on one worker (8GB, 500MB; "
                   "default: $VOMKIT_MEMORY_LIMIT, else half the smallest worker's memory "
                   "limit); a larger scan has each frame cast across all the workers (with "
                   "--workers 0: brick by brick, out of core)")  # fmt: skip


def _memory_limit(args) -> int | None:
    from ..memory import parse_size

    return None if args.memory_limit is None else parse_size(args.memory_limit, "--memory-limit")


def add_parsers(sub, add_scene_options) -> None:
    """Register ``batch`` and ``turntable`` on the ``vomkit`` parser's subcommands."""
    b = sub.add_parser("batch", help="render many scans with one scene (Dask workers)")
    add_scene_options(b)
    scan = next(a for a in b._actions if a.dest == "scan")  # the scene options' positional
    scan.nargs, scan.metavar = None, "MANIFEST"
    scan.help = "CSV manifest (columns scan, labels, scene, structures, out) or a quoted glob"
    b.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder")
    b.add_argument("--views", metavar="VIEW[,VIEW...]",
                   help="cameras: front, back, left, right, top, bottom, an azimuth (30) or "
                   "AZIMUTH:ELEVATION (30:20); default: the scene's")  # fmt: skip
    b.add_argument("--figure", action="store_true", help="also the paper's triptych per view")
    b.add_argument("--caption", help="a line of text under each figure")
    b.add_argument("--resume", action="store_true",
                   help="skip cases whose outputs exist, made with the same scene")  # fmt: skip
    b.add_argument("--case-timeout", type=float, metavar="SECONDS",
                   help="stop a case (its read and all its views) after SECONDS; it becomes "
                   "an error row (default: no limit)")  # fmt: skip
    add_cluster_options(b)
    add_memory_limit(b)
    b.set_defaults(func=cmd_batch)
    t = sub.add_parser("turntable", help="a movie of a scan turning (Dask workers)")
    add_scene_options(t)
    t.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="OUT.mp4, .webm, .gif, .webp or a folder OUT/ of PNGs")  # fmt: skip
    t.add_argument("--frames", type=int, default=360, help="frames in the full turn (360)")
    t.add_argument("--fps", type=float, default=30.0, help="frames per second of the movie (30)")
    add_cluster_options(t)
    add_memory_limit(t)
    t.set_defaults(func=cmd_turntable)


def _backend(name: str) -> str:
    """The workers' backend: ``auto`` is the CPU one (workers rarely hold a GPU)."""
    from ..backends import resolve_backend

    return "cpu" if name == "auto" else resolve_backend(name).name


def _scene(args, scene_path: str | None):
    """The options applied over ``scene_path`` (or the defaults); structures are resolved
    on the workers against each scan's labels."""
    for option in ("vicinity_structures", "halo_structures", "structure_color"):
        if getattr(args, option):
            name = "--" + option.replace("_", "-")
            raise ParameterError(f"{name}: not for {args.command}; use --structures")
    ns = copy(args)
    ns.scene, ns.structures = scene_path, None
    return scene_from_args(ns, None, None, None)


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr)


def _warm_up_line(warm: dict[str, float]) -> str:
    good = [s for s in warm.values() if s >= 0]
    if not good:
        return "warm-up: skipped (the first scan could not be read)"
    return (
        f"warm-up (kernel compile or cache load, before the timed frames): {len(good)} "
        f"worker(s), up to {max(good):.1f} s"
    )


def _announce(args, client) -> None:
    """The workers and the dashboard's link, where there is one."""
    from ..batch.cluster import dashboard_link, worker_count

    if client is not None:
        link = dashboard_link(client)
        _say(args, f"{worker_count(client)} worker(s)" + (f"; dashboard: {link}" if link else ""))


_HOW = {"workers": "across all workers", "bricks": "brick by brick, out of core"}


def cmd_batch(args) -> int:
    from ..batch import open_client, read_cases, render_batch
    from ..batch.runner import check_case_timeout
    from ..batch.views import parse_views
    from ..scene import save_scene

    if args.sample:
        raise ParameterError("--sample: a batch renders the scans of its MANIFEST")
    if args.labels:
        raise ParameterError("--labels: give each case's labels in the manifest's labels column")
    cases = read_cases(args.scan)
    if args.structures:
        from dataclasses import replace

        cases = [c if c.structures else replace(c, structures=args.structures) for c in cases]
    views = parse_views(args.views)
    check_case_timeout(args.case_timeout)
    limit = _memory_limit(args)
    scene = _scene(args, args.scene)
    backend = _backend(args.backend)
    if args.save_scene:
        save_scene(scene, args.save_scene)
    with open_client(args.workers, args.scheduler) as client:
        _announce(args, client)
        result = render_batch(
            cases, scene, args.output, client=client, views=views, figure=args.figure,
            caption=args.caption, resume=args.resume, reader_options=load_options(args),
            scene_of=lambda path: _scene(args, path), backend=backend,
            progress=False if args.quiet else None, case_timeout=args.case_timeout,
            memory_limit=limit,
        )  # fmt: skip
    if result.warm_up_s:
        _say(args, _warm_up_line(result.warm_up_s))
    ok = result.rendered - result.failed
    how = [f"{n} {_HOW[cast]}" for cast, n in sorted(result.casts.items()) if cast in _HOW]
    how_text = f" ({', '.join(how)})" if how else ""
    _say(
        args,
        f"{ok} case(s) rendered{how_text}, {result.failed} failed, {result.skipped} skipped "
        f"in {result.seconds:.1f} s; {result.results}, {result.index}",
    )
    for row in result.rows.values():
        if row.get("status") == "error" and row["case"] in {c.name for c in cases}:
            _say(args, f"  {row['case']}: {row.get('message')}")
    return 1 if result.failed else 0


def cmd_turntable(args) -> int:
    from .. import data
    from ..batch import open_client, render_turntable
    from ..scene import save_scene

    if args.scan and args.sample:
        raise ParameterError("give either a SCAN or --sample, not both")
    base = _scene(args, args.scene)
    scan, labels = scan_paths(args, base)
    for path, what in ((scan, "scan"), (labels, "--labels")):
        if data.sample_name(path) is not None:
            continue
        if path and "://" not in path and not os.path.exists(path):
            raise ParameterError(f"{path}: no such file or folder ({what})")
    scene = base.replace(volume=scan, labels=labels)
    limit = _memory_limit(args)
    if args.save_scene:
        save_scene(scene, args.save_scene)
    with open_client(args.workers, args.scheduler) as client:
        _announce(args, client)
        result = render_turntable(
            scan, scene, args.output, frames=args.frames, labels=labels,
            structures=args.structures, reader_options=load_options(args), client=client,
            fps=args.fps, backend=_backend(args.backend),
            progress=False if args.quiet else None, memory_limit=limit,
        )  # fmt: skip
    _say(args, _warm_up_line(result.warm_up_s))
    w, h = scene.size
    how = f", each {_HOW[result.cast]}" if result.cast in _HOW else ""
    _say(
        args,
        f"wrote {result.out} ({result.frames} frames {w}x{h}{how}, "
        f"{result.frames_per_second:.1f} frames/s)",
    )
    return 0
