"""The scene's options in one table: each a field of a :class:`~vomkit.scene.Scene`, how the
command line spells it and how the viewer shows it.

:data:`OPTIONS` holds one :class:`Option` per user-settable scene field: its path in the
scene (``vicinity.factor``), its kind (what its value is: :data:`NUMBER`, :data:`WHOLE`,
:data:`FLAG`, :data:`COLOR`, :data:`CHOICE`, or :data:`TEXT` read by its own parser), its
command-line flag and help, and, where the viewer has a widget for it, the viewer's state key
and the slider's range and unit. Its default is the dataclass's (:attr:`Option.default`, read
from ``Scene()``), never written here. The command line (``vomkit.cli.parser``:
``add_scene_parameters``; ``vomkit.cli.scene_args``: ``scene_from_args``) and the viewer
(``vomkit.viewer.state``: ``ui_from_scene``, ``scene_from_ui``, ``SLIDERS``) are built from
this table, so adding an option is one row.

Values reach the scene through :func:`with_options`, one option after the other, so that the
parameter classes check every value (their ``__post_init__`` holds each invariant, such as
``termination >= opacity_threshold``) and an error names the option that was wrong: its flag
on the command line (``--halo-size: size_px must be ...``), its state key in the viewer.

Hand-written beside the table, and why:

- ``--tf FILE`` and ``--tf-name``, and the viewer's ``preset`` item ``custom`` with its
  edited ``opacity_points``: a transfer function read from a file or edited on a curve is a
  value, not a name; ``--preset`` (a name) is a row.
- ``--level`` (``raycast_params.level``): a reading option too (the OME-Zarr level that
  ``info`` and ``convert`` read), declared with the other reading options.
- ``--structures``, ``--vicinity-structures``, ``--halo-structures``, ``--structure-color`` and
  the viewer's per-structure checkboxes and colors: ids or names checked against the volume's
  labels, which the table does not see.
- The viewer's ``viewport`` and ``pixel_ratio_cap`` (the frame size follows the page's
  picture area), ``crop_x``, ``crop_y`` and ``crop_z`` (sliders over the volume's extent),
  the camera (moved by the mouse) and ``display``; the command line's ``--size`` and
  ``--crop`` are rows.
- Not scene fields: the scan and its reader options, ``--sample``, ``--labels``, ``--scene``,
  ``--save-scene``, ``--backend`` and the outputs.
- Scene fields with no option at all, set in a scene file only: :data:`FILE_ONLY`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from typing import Any

from .camera import PROJECTIONS
from .crop import parse_crop
from .errors import ParameterError, VomkitError
from .occlusion import OPERATORS
from .params import HALO_MODES, SHADE_AT
from .scene import Scene, parse_size
from .transfer import preset, preset_names

#: A real number (``float``).
NUMBER = "number"
#: A whole number (``int``).
WHOLE = "whole"
#: A switch; its command-line flag sets the opposite of its default: ``--no-...`` turns a
#: switch that is on by default off, a switch that is off by default is turned on by its name.
FLAG = "flag"
#: An R,G,B color (:func:`vomkit.params.parse_color`).
COLOR = "color"
#: One of a fixed set of names (:attr:`Option.choices`).
CHOICE = "choice"
#: Text read by the option's own :attr:`Option.parse`.
TEXT = "text"
KINDS = (NUMBER, WHOLE, FLAG, COLOR, CHOICE, TEXT)


@dataclass(frozen=True)
class Option:
    """One user-settable field of a scene.

    Attributes:
        path: the field in the scene: ``"shift"``, or ``"group.field"`` for a field of one of
            its parameter groups (``"vicinity.factor"``).
        kind: one of :data:`KINDS`.
        flag: the command-line option (None: none); a :data:`FLAG`'s sets the switch to the
            opposite of its default (``--no-jitter``, ``--preintegrate``).
        help: the command line's help, without the default (added from the dataclass);
            ``{choices}`` is replaced by the choices.
        section: the command line's help group it is listed in ("": none).
        metavar: the command line's name for its value.
        choices: the names a :data:`CHOICE` takes (or a function giving them, for a
            registry that may grow); for :data:`TEXT`, the names listed in the help.
        parse: :data:`TEXT` only: ``parse(text, what) -> value``, raising a one-line
            :class:`~vomkit.errors.VomkitError` that starts with ``what``.
        show: how the help shows the default (None: numbers with ``%g``, joined by commas).
        key: the viewer's state key (None: no widget).
        slider: the viewer's slider ``(min, max, step)``, within the field's valid range.
        unit: the unit shown beside the slider's number (None: the viewer decides).
        none_as: the viewer's value for a field's None (``vicinity_size_mm``: 0, "use the
            size in pixels"); an empty field means None too.
        optional: the viewer's state may leave the key out (the field's default then).
    """

    path: str
    kind: str
    flag: str | None = None
    help: str = ""
    section: str = ""
    metavar: str | None = None
    choices: Sequence[str] | Callable[[], Sequence[str]] | None = None
    parse: Callable[[str, str], Any] | None = None
    show: Callable[[Any], str] | None = None
    key: str | None = None
    slider: tuple[float, float, float] | None = None
    unit: str | None = None
    none_as: float | None = None
    optional: bool = False

    @cached_property
    def group(self) -> str | None:
        """The scene's parameter group holding the field (None: a field of the scene)."""
        return self.path.split(".")[0] if "." in self.path else None

    @cached_property
    def name(self) -> str:
        """The field's name within its group (or the scene)."""
        return self.path.rsplit(".", 1)[-1]

    @property
    def dest(self) -> str:
        """The attribute argparse stores the flag's value under."""
        if self.flag is None:
            raise ValueError(f"{self.path} has no command-line flag")
        return self.flag.lstrip("-").replace("-", "_")

    def options(self) -> tuple[str, ...]:
        """The choices, resolved now (a registry's current names)."""
        choices = self.choices() if callable(self.choices) else self.choices
        return tuple(choices or ())

    def get(self, scene: Scene) -> Any:
        """The field's value in ``scene``."""
        holder = scene if self.group is None else getattr(scene, self.group)
        return getattr(holder, self.name)

    @property
    def default(self) -> Any:
        """The field's default: the dataclass's, as ``Scene()`` holds it."""
        return self.get(_default_scene())

    def default_text(self) -> str | None:
        """The default as the command line's help shows it (None: not shown)."""
        value = self.default
        if self.kind == FLAG or value is None:
            return None
        if self.show is not None:
            return self.show(value)
        if isinstance(value, tuple):
            return ",".join(f"{v:g}" for v in value)
        return f"{value:g}" if isinstance(value, float) else str(value)


def named(name: str, message: str) -> str:
    """``message`` led by ``name`` (``--halo-size: ...``), unless it starts with it already."""
    return message if message.startswith(name) else f"{name}: {message}"


def with_options(
    scene: Scene, values: Iterable[tuple[Option, Any]], name: Callable[[Option], str]
) -> Scene:
    """``scene`` with each ``(option, value)`` set through the parameter classes
    (``dataclasses.replace``: each value is validated and normalised by its class).

    Raises:
        ParameterError: ``"<name(option)>: <the class's message>"`` for the first value, in
            order, that its class refuses.
    """
    values = list(values)
    try:
        return _with_values(scene, values)  # one replace per parameter group
    except ParameterError:
        pass
    for option, value in values:  # one at a time, to name the option that was refused
        try:
            scene = _with_values(scene, [(option, value)])
        except ParameterError as e:
            raise ParameterError(named(name(option), str(e))) from None
    return scene


def _with_values(scene: Scene, values: list[tuple[Option, Any]]) -> Scene:
    top: dict[str, Any] = {}
    groups: dict[str, dict[str, Any]] = {}
    for option, value in values:
        (top if option.group is None else groups.setdefault(option.group, {}))[option.name] = value
    for group, changes in groups.items():
        top[group] = replace(getattr(scene, group), **changes)
    return scene.replace(**top) if top else scene


@lru_cache(maxsize=1)
def _default_scene() -> Scene:
    return Scene()


def _size(text: str, what: str) -> tuple[int, int]:
    try:
        return parse_size(text)
    except ParameterError as e:
        raise ParameterError(named(what, str(e))) from None


def _preset(text: str, what: str) -> str:
    """A preset's name, or ``auto`` (picked by the data when rendered)."""
    if text != "auto":
        try:
            preset(text)
        except VomkitError as e:
            raise ParameterError(named(what, str(e))) from None
    return text


def _pan(text: str, what: str) -> tuple[float, float]:
    try:
        right, up = (float(v) for v in text.split(","))
    except ValueError:
        raise ParameterError(
            f"{what}: bad pan {text!r}: expected two numbers X,Y (mm, right and up)"
        ) from None
    return right, up


def _crop(text: str, what: str):
    """A crop box ``X0,X1,Y0,Y1,Z0,Z1`` (mm), or ``none`` for no crop."""
    return None if text.strip().lower() == "none" else parse_crop(text, what)


def _size_text(size: tuple[int, int]) -> str:
    return f"{size[0]}x{size[1]}"


def _operators() -> tuple[str, ...]:
    return tuple(OPERATORS)


def _presets() -> tuple[str, ...]:
    return (*preset_names(), "auto")


TF, CAMERA, RAYS, VICINITY, HALOS = (
    "transfer function", "camera", "ray casting", "vicinity shading", "halos",
)  # fmt: skip

#: Every option, in the command line's order within each section.
OPTIONS: tuple[Option, ...] = (
    Option("size", TEXT, "--size", "image size in pixels (view: fit the window)",
           metavar="WxH", parse=_size, show=_size_text),
    Option("transfer_function", TEXT, "--preset", "transfer function preset: {choices}",
           section=TF, metavar="NAME", choices=_presets, parse=_preset),
    Option("shift", NUMBER, "--shift", "window/level shift in data units", section=TF,
           key="shift", slider=(-1500.0, 1500.0, 10.0)),
    Option("camera.azimuth", NUMBER, "--azimuth", "degrees about the up axis", section=CAMERA),
    Option("camera.elevation", NUMBER, "--elevation", "degrees above the horizon, -90..90",
           section=CAMERA),
    Option("camera.roll", NUMBER, "--roll", "degrees about the view direction", section=CAMERA),
    Option("camera.zoom", NUMBER, "--zoom", "magnification (1 fits the volume)",
           section=CAMERA),
    Option("camera.pan", TEXT, "--pan", "view centre offset in mm (right, up)", section=CAMERA,
           metavar="X,Y", parse=_pan),
    Option("camera.projection", CHOICE, "--projection", "how the camera projects", section=CAMERA,
           choices=PROJECTIONS),
    Option("camera.view_angle", NUMBER, "--view-angle", "perspective field of view, degrees",
           section=CAMERA),
    Option("raycast_params.sample_distance", NUMBER, "--sample-distance",
           "step along the ray, in voxels", section=RAYS),
    Option("raycast_params.opacity_threshold", NUMBER, "--opacity-threshold",
           "accumulated opacity of the depth sample", section=RAYS,
           key="opacity_threshold", slider=(0.05, 1.0, 0.01), unit=""),
    Option("raycast_params.jitter", FLAG, "--no-jitter",
           "no per-pixel ray-start jitter (point sampling: pre-integrated rays never jitter)",
           section=RAYS),
    Option("raycast_params.preintegrate", FLAG, "--preintegrate",
           "composite the segments between samples, integrated over the values they pass "
           "(pre-integrated transfer functions), instead of each sample alone", section=RAYS),
    Option("raycast_params.refine_depth", FLAG, "--refine-depth",
           "find the depth sample and the structure id again in samples 1/32 voxel apart "
           "around the sample that crossed the opacity threshold", section=RAYS),
    Option("crop", TEXT, "--crop", "crop box in world (RAS) mm: outside it, space is empty; "
           "none: no crop (clears a --scene's)", section=RAYS, metavar="X0,X1,Y0,Y1,Z0,Z1",
           parse=_crop),
    Option("lighting.enabled", FLAG, "--no-lighting",
           "no Phong lighting of the samples (flat colors)", section=RAYS, key="lighting"),
    Option("lighting.ambient", NUMBER, "--ambient", "lighting: ambient coefficient",
           section=RAYS),
    Option("lighting.diffuse", NUMBER, "--diffuse", "lighting: diffuse coefficient",
           section=RAYS),
    Option("lighting.specular", NUMBER, "--specular", "lighting: specular coefficient",
           section=RAYS),
    Option("lighting.shininess", NUMBER, "--shininess", "lighting: specular exponent",
           section=RAYS),
    Option("lighting.shade_at", CHOICE, "--shade-at",
           "lighting: where Phong's terms are evaluated: voxels (at the 8 voxels around a "
           "sample, then interpolated) or samples (at each sample, from its interpolated "
           "gradient)", section=RAYS, choices=SHADE_AT),
    Option("background", COLOR, "--background", "background color", section=RAYS,
           metavar="R,G,B", key="background"),
    Option("vicinity.enabled", FLAG, "--no-vicinity", "turn vicinity shading off",
           section=VICINITY, key="vicinity_on"),
    Option("vicinity.size_px", WHOLE, "--vicinity-size", "window half-size in pixels",
           section=VICINITY, key="vicinity_size", slider=(1, 64, 1), unit="px"),
    Option("vicinity.factor", NUMBER, "--vicinity-factor",
           "factor of the darkening, factor * term ** power",
           section=VICINITY, key="vicinity_factor", slider=(0.0, 20.0, 0.1), unit=""),
    Option("vicinity.power", NUMBER, "--vicinity-power",
           "power of the darkening, factor * term ** power",
           section=VICINITY, key="vicinity_power", slider=(0.1, 4.0, 0.05), unit=""),
    Option("vicinity.color", COLOR, "--vicinity-color", "white darkens; a color tints",
           section=VICINITY, metavar="R,G,B", key="vicinity_color"),
    Option("vicinity.operator", CHOICE, "--occlusion",
           "the occlusion operator whose term vicinity shading darkens by: {choices} (vom is the "
           "paper's)", section=VICINITY,
           metavar="NAME", choices=_operators, key="vicinity_operator", optional=True),
    Option("vicinity.size_mm", NUMBER, "--occlusion-size-mm",
           "the operator's radius in mm (default: --vicinity-size px)", section=VICINITY,
           metavar="MM", key="vicinity_size_mm", slider=(0.0, 100.0, 0.5), unit="mm",
           none_as=0.0, optional=True),
    Option("halo.enabled", FLAG, "--no-halo", "turn halos off", section=HALOS, key="halo_on"),
    Option("halo.size_px", WHOLE, "--halo-size", "window half-size in pixels", section=HALOS,
           key="halo_size", slider=(1, 64, 1), unit="px"),
    Option("halo.weight", NUMBER, "--halo-weight", "halo strength", section=HALOS,
           key="halo_weight", slider=(0.0, 20.0, 0.1), unit=""),
    Option("halo.color", COLOR, "--halo-color", "halo color", section=HALOS, metavar="R,G,B",
           key="halo_color"),
    Option("halo.mode", CHOICE, "--halo-mode", "blend shows dark halos over any background; "
           "additive is the paper's eq. 9", section=HALOS, choices=HALO_MODES,
           key="halo_mode"),
)  # fmt: skip

#: Scene fields no option sets (a scene file does): paths as in :attr:`Option.path`.
FILE_ONLY = (
    "volume",
    "labels",
    "raycast_params.termination",
    "raycast_params.id_search",
    "raycast_params.skip_empty",
    "lighting.light_azimuth",
    "lighting.light_elevation",
)
#: Scene fields set by hand-written options (see above): structures need the labels;
#: ``--level`` is a reading option as well.
BY_HAND = (
    "raycast_params.level",
    "vicinity.structures",
    "halo.structures",
    "halo.structure_colors",
)


def command_line_options() -> tuple[Option, ...]:
    """The options with a command-line flag, in the table's order."""
    return tuple(o for o in OPTIONS if o.flag is not None)


def viewer_options() -> tuple[Option, ...]:
    """The options with a viewer state key, in the table's order."""
    return tuple(o for o in OPTIONS if o.key is not None)


def option(path: str) -> Option:
    """The option of the field ``path`` (``"halo.size_px"``)."""
    for o in OPTIONS:
        if o.path == path:
            return o
    raise KeyError(path)
