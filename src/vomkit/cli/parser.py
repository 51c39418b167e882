"""The ``vomkit`` command line's parser: every command and its options.

The commands themselves are in ``commands.py`` (``render``, ``figure``, ``info``,
``convert``, ``view``) and ``compare.py``; ``scene_args.py`` turns the options into a Scene.
"""

from __future__ import annotations

import argparse
from typing import Any

from ..backends import choices
from ..data import DEFAULT, names
from ..options import (
    CHOICE,
    FLAG,
    HALOS,
    NUMBER,
    RAYS,
    TF,
    VICINITY,
    WHOLE,
    Option,
    command_line_options,
)
from ..precompile import DTYPES
from ..viewer.refine import REFINE_DELAY_S
from . import batch, commands, compare

EXIT_USAGE = 2
SCENE_HELP = (
    "start from a saved scene (JSON); without it a built-in scan starts from its own view "
    "(vomkit.data.scene), a file from the defaults listed below"
)


# Options whose value is a list of numbers that may start with a minus sign (world mm):
# ``--crop -120,0,...`` is read as ``--crop=-120,0,...``, not as an unknown option.
NUMBER_LIST_OPTIONS = ("--crop", "--pan")


def join_number_lists(args: list[str]) -> list[str]:
    """``[..., "--crop", "-1,2,..."]`` -> ``[..., "--crop=-1,2,..."]`` (see above)."""
    out: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        nxt = args[i + 1] if i + 1 < len(args) else ""
        if a in NUMBER_LIST_OPTIONS and nxt[:1] == "-" and nxt[1:2] in "0123456789." and nxt[1:]:
            out.append(f"{a}={nxt}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error instead of usage + message."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        import sys

        args = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(join_number_lists(args), namespace)


def triple(kind):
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


def level_choice(text: str) -> int | str:
    """``--level``: ``auto`` or a level number >= 0."""
    if text == "auto":
        return text
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"expected auto or a level number >= 0, got {text!r}")
    return int(text)


def image_choice(text: str) -> int | str:
    """``--image``: an index when it is a number, else a name."""
    return int(text) if text.isdigit() else text


def add_input_options(p: argparse.ArgumentParser) -> None:
    """Options that tell ``io.load`` how to read the scan (passed on as reader options)."""
    g = p.add_argument_group("reading the scan")
    g.add_argument("--series", metavar="UID|NUMBER", help="DICOM series to read from a folder")
    g.add_argument("--allow-gaps", action="store_const", const=True, default=None,
                   help="DICOM: resample across missing slices instead of refusing")  # fmt: skip
    g.add_argument("--spacing", type=triple(float), metavar="SX,SY,SZ",
                   help="voxel size in mm (.npy, TIFF, raw)")  # fmt: skip
    g.add_argument("--shape", type=triple(int), metavar="X,Y,Z", help="raw file: voxels")
    g.add_argument("--dtype", help="raw file: voxel type, e.g. uint16, int16, float32")
    g.add_argument("--endian", choices=("little", "big"), help="raw file: byte order")
    g.add_argument("--offset", type=int, metavar="BYTES", help="raw file: header to skip")
    g.add_argument("--downsample", type=int, metavar="N",
                   help="keep every N-th voxel along each axis (large scans)")  # fmt: skip
    g.add_argument("--level", type=level_choice, metavar="auto|N",
                   help="the pyramid level: to render, auto (default: the coarsest whose "
                   "voxel projects to about one pixel) or N (0 the finest); info and convert "
                   "read level N of an OME-Zarr (default: the finest that fits the memory "
                   "limit)")  # fmt: skip
    g.add_argument("--label-image", metavar="NAME",
                   help="OME-Zarr: the label image under labels/ (default the first)")  # fmt: skip
    g.add_argument("--image", type=image_choice, metavar="NAME|N",
                   help="OME-Zarr: the multiscale image (default the first)")  # fmt: skip
    g.add_argument("--channel", type=int, metavar="N", help="OME-Zarr: the channel of a c axis")
    g.add_argument("--time", type=int, metavar="N", help="OME-Zarr: the time point of a t axis")


def add_sample_option(p: argparse.ArgumentParser) -> None:
    """``--sample [NAME]``: a scan built into vomkit (``vomkit.data``) instead of a file."""
    p.add_argument("--sample", nargs="?", const=DEFAULT, choices=names(), metavar="NAME",
                   help=f"a built-in scan: {', '.join(names())} (default {DEFAULT})")  # fmt: skip


def add_scene_options(p: argparse.ArgumentParser) -> None:
    """The options of ``render``, ``figure``, ``compare`` and the batches: the scan, a saved
    scene to start from and to write, every scene parameter, ``-q``."""
    p.add_argument("scan", nargs="?", help=f"volume file or folder; none: --sample {DEFAULT}")
    add_input_options(p)
    add_sample_option(p)
    p.add_argument("--labels", metavar="FILE", help="label volume on the same grid")
    p.add_argument("--scene", metavar="FILE", help=SCENE_HELP)
    p.add_argument("--save-scene", metavar="FILE", help="write every parameter as JSON")
    add_scene_parameters(p)
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")


def add_option(p, option: Option) -> None:
    """One row of :data:`vomkit.options.OPTIONS` as an argparse option: numbers typed, a
    switch's flag stored as true, a choice's names offered; the help ends with the
    dataclass's default."""
    kw: dict = {"help": option.help.format(choices=", ".join(option.options())) or None}
    default = option.default_text()
    if default is not None:
        kw["help"] = f"{kw['help']} (default {default})" if kw["help"] else f"default {default}"
    if option.kind == FLAG:
        kw["action"] = "store_true"
    elif option.kind in (NUMBER, WHOLE):
        kw["type"] = float if option.kind == NUMBER else int
    elif option.kind == CHOICE:
        kw["choices"] = option.options()
    if option.metavar:
        kw["metavar"] = option.metavar
    p.add_argument(option.flag, **kw)


def add_scene_parameters(p: argparse.ArgumentParser) -> None:
    """Every option that sets a scene parameter (size, transfer function, camera, ray
    casting, lighting, effects, structures, backend): one definition for ``render`` and
    ``view``, so that a command line moves from one to the other by changing the verb.

    The scene fields' options are the rows of :data:`vomkit.options.OPTIONS`; the ones by
    hand here are files (``--tf``), structures (checked against the labels) and the
    backend (not a scene field); ``--level`` is among the reading options."""
    groups: dict[str, Any] = {"": p}
    for option in command_line_options():
        if option.section not in groups:
            groups[option.section] = p.add_argument_group(option.section)
        add_option(groups[option.section], option)
    g = groups[TF]
    g.add_argument("--tf", metavar="FILE", help="transfer function: JSON, Slicer .vp or .xml")
    g.add_argument("--tf-name", metavar="NAME", help="preset in a Slicer presets .xml")
    groups[RAYS].add_argument("--backend", choices=choices(), default="auto",
                   help="auto (GPU on a hardware OpenGL device, else cpu), cpu (numba), "
                   "gl (OpenGL compute shaders) or reference (slow numpy oracle)")  # fmt: skip
    groups[VICINITY].add_argument("--vicinity-structures", metavar="ID[,ID...]",
                   help="restrict vicinity shading to these label ids or names")  # fmt: skip
    g = groups[HALOS]
    g.add_argument("--halo-structures", metavar="ID[,ID...]",
                   help="restrict halos to these label ids or names")  # fmt: skip
    g.add_argument("--structure-color", action="append", metavar="ID:R,G,B",
                   help="halo color of one structure (repeatable)")  # fmt: skip
    p.add_argument("--structures", metavar="ID[,ID...]",
                   help="restrict both effects to these label ids or names")  # fmt: skip


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="vomkit",
        description="Volume rendering with Vicinity Occlusion Maps (vicinity shading, halos).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    r = sub.add_parser("render", help="render a scan to PNG")
    add_scene_options(r)
    r.add_argument("-o", "--output", default="vomkit.png", help="PNG to write")
    r.add_argument("--buffers", metavar="OUT.npz", help="also save color, depth, ids, image")
    batch.add_cluster_options(r, "cast the scan's bricks on Dask workers (vomkit[batch])")
    r.set_defaults(func=commands.cmd_render)
    f = sub.add_parser("figure", help="the paper's Figure 1 triptych as one PNG")
    add_scene_options(f)
    f.add_argument("-o", "--output", default="vomkit-figure.png", help="PNG to write")
    f.add_argument("--caption", help="a line of text under the panels (e.g. attribution)")
    batch.add_cluster_options(f, "cast the scan's bricks on Dask workers (vomkit[batch])")
    f.set_defaults(func=commands.cmd_figure)
    cmp = sub.add_parser("compare", help="score the occlusion operators against ground truth")
    add_scene_options(cmp)
    cmp.add_argument("-o", "--output", default="vomkit-compare.png", help="figure PNG to write")
    cmp.add_argument("--radius-mm", type=float, default=20.0, help="occlusion radius R (20)")
    cmp.add_argument("--rays", type=int, default=256, help="ground-truth rays per pixel (256)")
    cmp.add_argument("--operators", metavar="NAME[,NAME...]", help="which (default: all)")
    cmp.add_argument("--timing-size", metavar="WxH|none", default="512x512",
                     help="frame size of the operator timings (512x512; none: skip)")  # fmt: skip
    cmp.add_argument("--table", metavar="FILE.md", help="also write the table (Markdown)")
    cmp.add_argument("--json", metavar="FILE.json", help="also write the scores as JSON")
    cmp.set_defaults(func=compare.cmd_compare)
    i = sub.add_parser("info", help="what a scan (and label file) holds")
    i.add_argument("scan", nargs="?", help=f"volume file or folder; none: --sample {DEFAULT}")
    add_sample_option(i)
    i.add_argument("--labels", metavar="FILE", help="label map, .seg.nrrd or folder of masks")
    i.add_argument("--json", action="store_true", help="print one JSON object")
    add_input_options(i)
    i.set_defaults(func=commands.cmd_info)
    c = sub.add_parser("convert", help="write a scan (or its labels) as NIfTI, NRRD or OME-Zarr")
    c.add_argument("scan", help="volume file or folder")
    c.add_argument("output", help="OUT.nii, OUT.nii.gz, OUT.nrrd or OUT.ome.zarr (streamed)")
    c.add_argument("--labels", metavar="FILE", help="label map to pair with the scan")
    c.add_argument("--write-labels", metavar="OUT", help="also write the labels on its grid")
    g = c.add_argument_group("OME-Zarr output (the pyramid, with the labels inside)")
    g.add_argument("--chunks", type=int, metavar="N", help="chunks of N^3 voxels (64)")
    g.add_argument("--ngff", choices=("0.4", "0.5"), help="NGFF version: 0.4 (Zarr v2, the "
                   "default) or 0.5 (Zarr v3)")  # fmt: skip
    g.add_argument("--levels", type=int, metavar="N",
                   help="pyramid levels (default: to 64 voxels on the longest axis)")  # fmt: skip
    c.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_input_options(c)
    c.set_defaults(func=commands.cmd_convert)
    w = sub.add_parser("warmup", help="compile the kernels once per machine (parallel processes)")
    w.add_argument("--jobs", type=int, default=2, help="processes at a time (2)")
    w.add_argument("--dtypes", metavar="T[,T...]", default=",".join(DTYPES),
                   help=f"voxel types of the ray caster ({','.join(DTYPES)})")  # fmt: skip
    w.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    w.set_defaults(func=commands.cmd_warmup)
    v = sub.add_parser("view", help="interactive viewer in the browser (needs vomkit[viewer])")
    v.add_argument("scan", nargs="?", help=f"volume file or folder; none: --sample {DEFAULT}")
    add_sample_option(v)
    add_input_options(v)
    v.add_argument("--labels", metavar="FILE", help="label volume on the same grid")
    v.add_argument("--scene", metavar="FILE", help=SCENE_HELP)
    add_scene_parameters(v)
    v.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (127.0.0.1: local connections only; any "
                   "other needs a token, see SECURITY.md)")  # fmt: skip
    v.add_argument("--port", type=int, default=8080, help="port to listen on (8080)")
    v.add_argument("--no-browser", action="store_true", help="print the URL only")
    v.add_argument("--token", metavar="TOKEN",
                   help="require this token (?token=... in the URL); beyond loopback a "
                   "random one is made when not given")  # fmt: skip
    v.add_argument("--allow-origin", action="append", default=[], metavar="HOST[:PORT]",
                   help="another name the page is reached under, e.g. a proxy or a tunnel's "
                   "local port (repeatable)")  # fmt: skip
    v.add_argument("--output-dir", default=".", metavar="DIR",
                   help="folder that save PNG / save scene write into (default: .)")  # fmt: skip
    v.add_argument("--refine-delay", type=float, default=REFINE_DELAY_S, metavar="S",
                   help="seconds a view held still (button down) waits for its full-quality "
                   f"frame ({REFINE_DELAY_S}; letting go asks for it at once)")  # fmt: skip
    v.set_defaults(func=commands.cmd_view)
    batch.add_parsers(sub, add_scene_options)
    return parser
