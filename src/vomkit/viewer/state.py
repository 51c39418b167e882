"""The viewer's UI state and its mapping to and from a :class:`~vomkit.scene.Scene`.

The UI state is a flat dict of JSON values, one key per widget (trame syncs exactly such
keys with the browser). :func:`ui_from_scene` fills it from a scene, :func:`scene_from_ui`
turns it back into the scene that is rendered and saved. Neither imports a GUI library.
The widgets of scene fields are the rows of :data:`vomkit.options.OPTIONS` that have a
viewer key (:data:`OPTIONS` here): their keys, slider ranges and units, and their defaults.

The vicinity term's operator is a select (``vicinity_operator``) and its radius in mm a
slider (``vicinity_size_mm``) where 0 means "use the size in pixels" (``size_mm=None``).

Structure selection in the UI: one "halo" and one "vicinity" checkbox per label id. All
checked means no restriction (``structures=None``: every foreground pixel, labelled or not);
some checked restricts the effect to them; none checked turns the effect off (an empty
selection is not a valid parameter). Each structure may carry its own halo color; ``""``
means "the halo color".
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from ..errors import ParameterError
from ..occlusion import OPERATORS, reads
from ..options import CHOICE, COLOR, FLAG, WHOLE, Option, viewer_options, with_options
from ..params import Color, parse_color
from ..scene import Scene
from ..transfer import TransferFunction, preset, preset_names
from ..volume import Volume
from .cropping import CropSliders, crop_from_ui, crop_ui
from .curve import check_points, edited
from .values import bounded, choice, flag, number, required, shown, whole

#: Fixed frame sizes offered, in pixels (square); ``FIT`` is the default.
VIEWPORT_SIZES = (256, 512, 768, 1024)
#: The frame fits the picture's area: its size in CSS pixels times the screen's pixel ratio,
#: the ratio capped by ``pixel_ratio_cap`` (one of :data:`PIXEL_RATIO_CAPS`).
FIT = "fit"
PIXEL_RATIO_CAPS = (1.0, 1.5, 2.0, 3.0)
DEFAULT_PIXEL_RATIO_CAP = 2.0
#: The longest side of a frame fitted to the window, pixels (larger areas are scaled down).
MAX_FIT_EDGE = 4096
#: The shortest side of a fitted frame, pixels.
MIN_FIT_EDGE = 16

#: Display modes: key -> title shown in the UI.
DISPLAY_MODES = {
    "final": "Final image",
    "color": "Color map (ray casting only)",
    "depth": "Depth map",
    "vom_average": "VOM average depth",
}

#: Occlusion operators of the vicinity term (``occlusion.OPERATORS``, in its order):
#: key -> title shown in the UI.
OPERATOR_TITLES = {
    name: f"{name} ({op.note})" if op.note else name for name, op in OPERATORS.items()
}

#: The transfer-function item that stands for a scene's own (non-preset) transfer function.
CUSTOM_TF = "custom"

#: The options the viewer shows (:func:`vomkit.options.viewer_options`): one widget each.
OPTIONS = viewer_options()
#: Slider ranges: key -> (min, max, step). Within the parameters' valid ranges.
SLIDERS = {o.key: o.slider for o in OPTIONS if o.slider is not None}
#: The unit shown beside each slider's number ("" for a plain factor); the shift's is
#: :func:`shift_unit`.
SLIDER_UNITS = {o.key: o.unit for o in OPTIONS if o.slider is not None and o.unit is not None}


def shift_unit(hu: bool) -> str:
    """The shift slider's unit: HU for CT in Hounsfield units, else the data's own units."""
    return "HU" if hu else "data units"


def slider_ranges(base: Scene) -> dict[str, tuple[float, float, float]]:
    """:data:`SLIDERS`, each range widened to hold ``base``'s own value (a scene from the
    command line or a file may lie outside the usual range). The page refuses a typed value
    outside these ranges, and so does :func:`scene_from_ui`."""
    values = ui_from_scene(base, [])
    ranges = {}
    for key, (lo, hi, step) in SLIDERS.items():
        v = values[key]
        ranges[key] = (min(lo, v), max(hi, v), step)
    return ranges


def size_text(size: tuple[int, int]) -> str:
    return f"{size[0]}x{size[1]}"


def viewport_items(base: Scene) -> list:
    """The frame sizes offered: :data:`FIT`, the square sizes, and ``base``'s own size as
    ``"WxH"`` when it is not one of them."""
    items: list = [FIT, *VIEWPORT_SIZES]
    w, h = base.size
    if not (w == h and w in VIEWPORT_SIZES):
        items.append(size_text(base.size))
    return items


def fit_size(css_w: float, css_h: float, device_ratio: float, cap: float) -> tuple[int, int]:
    """The frame size that fills an area of ``css_w`` x ``css_h`` CSS pixels on a screen of
    ``device_ratio`` device pixels per CSS pixel, the ratio capped at ``cap``; the aspect is
    kept, the longest side at most :data:`MAX_FIT_EDGE`, each at least :data:`MIN_FIT_EDGE`."""
    r = min(float(device_ratio), float(cap))
    w, h = max(css_w * r, 1.0), max(css_h * r, 1.0)
    shrink = min(1.0, MAX_FIT_EDGE / max(w, h))
    return (
        max(MIN_FIT_EDGE, min(MAX_FIT_EDGE, round(w * shrink))),
        max(MIN_FIT_EDGE, min(MAX_FIT_EDGE, round(h * shrink))),
    )


_PALETTE = (
    (0.90, 0.30, 0.25),
    (0.25, 0.55, 0.90),
    (0.30, 0.75, 0.35),
    (0.95, 0.70, 0.20),
    (0.60, 0.40, 0.80),
    (0.20, 0.75, 0.75),
)


def hex_color(rgb: Color) -> str:
    """(r, g, b) in [0, 1] -> ``"#rrggbb"``."""
    return "#" + "".join(f"{round(min(max(float(c), 0.0), 1.0) * 255):02x}" for c in rgb)


def rgb_color(text: str | Color | dict, what: str = "color") -> Color:
    """A color from the page (``#rrggbb``, ``#rrggbbaa``, a picker's ``{"r", "g", "b"}`` in
    0..255, or a triple): :func:`vomkit.params.parse_color`, the one color parser, after a
    check of its shape (so that a huge or deeply nested value never reaches it)."""
    shaped = (
        (isinstance(text, str) and len(text) <= 64)
        or (isinstance(text, dict) and set(text) <= set("rgba"))
        or (isinstance(text, (list, tuple)) and len(text) == 3)
    )
    if shaped and isinstance(text, (dict, list, tuple)):
        parts = text.values() if isinstance(text, dict) else text
        shaped = all(not isinstance(v, bool) and isinstance(v, (int, float)) for v in parts)
    if not shaped:
        raise ParameterError(f"{what}: bad color {shown(text)}: expected #rrggbb")
    try:
        return parse_color(text, what)
    except OverflowError:
        raise ParameterError(f"{what}: bad color {shown(text)}: expected #rrggbb") from None


@dataclass(frozen=True)
class StructureItem:
    """One row of the structures panel: label id, name and display color (``#rrggbb``)."""

    id: int
    name: str
    color: str

    @property
    def halo_key(self) -> str:
        return f"s{self.id}_halo"

    @property
    def vicinity_key(self) -> str:
        return f"s{self.id}_vicinity"

    @property
    def color_key(self) -> str:
        return f"s{self.id}_halo_color"


def structure_items(volume: Volume) -> list[StructureItem]:
    """The structures of ``volume``'s labels: ids present in the label volume, with the names
    and colors of ``volume.structures`` (unnamed ids get ``label N`` and a palette color)."""
    items = []
    for n, sid in enumerate(volume.label_ids()):
        s = volume.structure(sid)
        name = s.name if s is not None and s.name else f"label {sid}"
        color = s.color if s is not None and s.color is not None else _PALETTE[n % len(_PALETTE)]
        items.append(StructureItem(id=sid, name=name, color=hex_color(color)))
    return items


def tf_items(scene: Scene) -> list[str]:
    """Transfer-function choices: ``auto``, the presets, and ``custom`` for a scene's own."""
    items = ["auto", *preset_names()]
    if isinstance(scene.transfer_function, TransferFunction):
        items.append(CUSTOM_TF)
    return items


def _checked(selection: tuple[int, ...] | None, sid: int) -> bool:
    return selection is None or sid in selection


def ui_from_scene(
    scene: Scene,
    structures: list[StructureItem],
    *,
    fit: bool = False,
    transfer_functions: Mapping[str, TransferFunction] | None = None,
    crop: CropSliders | None = None,
) -> dict[str, Any]:
    """The UI state that shows ``scene``: widget key -> JSON value. ``fit``: the frame fits
    the window (``viewport`` is :data:`FIT`); ``transfer_functions``: each transfer-function
    item resolved for the volume (:func:`resolved_transfer_functions`), whose opacity points
    the curve editor shows (without it, only a scene's own transfer function shows its
    points); ``crop``: the volume's crop sliders (:mod:`~vomkit.viewer.cropping`), whose
    ends show a scene without a crop."""
    tf = scene.transfer_function
    chosen = CUSTOM_TF if isinstance(tf, TransferFunction) else str(tf)
    shown_tf = (transfer_functions or {}).get(chosen)
    if shown_tf is None and isinstance(tf, TransferFunction):
        shown_tf = tf
    ui: dict[str, Any] = {
        "preset": chosen,
        "opacity_points": [] if shown_tf is None else [list(p) for p in shown_tf.opacity_points],
        **{o.key: _shown(o, o.get(scene)) for o in OPTIONS},
        "viewport": FIT if fit else _viewport(scene.size),
        "pixel_ratio_cap": DEFAULT_PIXEL_RATIO_CAP,
        "display": "final",
        **crop_ui(scene.crop, crop),
    }
    for s in structures:
        ui[s.halo_key] = _checked(scene.halo.structures, s.id)
        ui[s.vicinity_key] = _checked(scene.vicinity.structures, s.id)
        c = scene.halo.structure_colors.get(s.id)
        ui[s.color_key] = hex_color(c) if c is not None else ""
    return ui


def _shown(option: Option, value: Any) -> Any:
    """A scene field's value as its widget holds it: a color as ``#rrggbb``, None as the
    option's :attr:`~vomkit.options.Option.none_as`."""
    if value is None and option.none_as is not None:
        return option.none_as
    return hex_color(value) if option.kind == COLOR else value


def _read(option: Option, ui: dict[str, Any], ranges: dict, base: Scene) -> Any:
    """The value of ``option``'s widget in ``ui`` (browser-sent), checked by type
    (:mod:`~vomkit.viewer.values`) and within its slider's range; an optional key left
    out is the field's default. A color the page shows unchanged is ``base``'s own."""
    key = option.key
    default = (option.default,) if option.optional else ()
    if option.kind == FLAG:
        return flag(ui, key, *default)
    if option.kind == CHOICE:
        return choice(ui, key, option.options(), *default)
    if option.kind == COLOR:
        return _kept_color(required(ui, key, *default), key.replace("_", " "), option.get(base))
    if option.none_as is not None and ui.get(key) in (None, ""):
        return None  # an emptied number field
    value = (whole if option.kind == WHOLE else number)(ui, key, *default)
    if option.slider is not None:
        lo, hi, _ = ranges[key]
        value = bounded(value, key, lo, hi)
    if option.none_as is not None and value == option.none_as:
        return None
    return value


def _viewport(size: tuple[int, int]) -> int | str:
    """A scene's size as a ``viewport`` value: the square edge when it is offered, else
    ``"WxH"``."""
    w, h = size
    return w if w == h and w in VIEWPORT_SIZES else size_text(size)


def resolved_transfer_functions(base: Scene, data) -> dict[str, TransferFunction]:
    """Each item of :func:`tf_items` resolved for the volume's ``data`` (``auto`` picks by
    the data; ``custom`` is ``base``'s own): what the curve editor starts from."""
    out = {}
    for name in tf_items(base):
        if name == CUSTOM_TF:
            out[name] = base.transfer_function
        else:
            out[name] = Scene(transfer_function=name).resolve_tf(data)
    return out


def frame_size(ui: dict[str, Any], base: Scene, fitted: tuple[int, int] | None) -> tuple[int, int]:
    """The frame size ``ui``'s ``viewport`` asks for: ``fitted`` (the area's, from
    :func:`fit_size`; ``base.size`` until the page reports it) for :data:`FIT`, a square
    edge of :data:`VIEWPORT_SIZES`, or ``base``'s own ``"WxH"``."""
    value = required(ui, "viewport")
    if value == FIT:
        return fitted or base.size
    if not isinstance(value, bool) and isinstance(value, int) and value in VIEWPORT_SIZES:
        return (value, value)
    if isinstance(value, str) and value == size_text(base.size):
        return base.size
    items = ", ".join(map(str, viewport_items(base)))
    raise ParameterError(f"viewport must be one of {items}, got {shown(value)}")


def check_pixel_ratio_cap(value: Any) -> float:
    """The pixel-ratio cap the page chose: one of :data:`PIXEL_RATIO_CAPS`."""
    cap = number({"pixel_ratio_cap": value}, "pixel_ratio_cap")
    if cap not in PIXEL_RATIO_CAPS:
        caps = ", ".join(f"{c:g}" for c in PIXEL_RATIO_CAPS)
        raise ParameterError(f"pixel_ratio_cap must be one of {caps}, got {shown(value)}")
    return cap


def _selection(
    ui: dict[str, Any], structures: list[StructureItem], key: str
) -> tuple[bool, tuple[int, ...] | None]:
    """(effect stays on, structures) from the per-structure checkboxes of one effect."""
    if not structures:
        return True, None
    checked = tuple(s.id for s in structures if ui.get(getattr(s, key), True))
    if len(checked) == len(structures):
        return True, None
    if not checked:
        return False, None
    return True, checked


def _kept_color(value: Any, what: str, own: Color | None) -> Color:
    """The color the page shows as ``value``: ``own`` (the starting scene's, exactly) while
    the page shows it unchanged (the page holds 8-bit ``#rrggbb``), else ``value`` read by
    :func:`rgb_color`."""
    if own is not None and isinstance(value, str) and value == hex_color(own):
        return own
    return rgb_color(value, what)


def _resolved(
    name: str, base: Scene, transfer_functions: Mapping[str, TransferFunction] | None
) -> TransferFunction:
    """The transfer function item ``name`` stands for, resolved: from
    ``transfer_functions`` when given, else ``base``'s own (``custom``) or the preset."""
    if transfer_functions is not None and name in transfer_functions:
        return transfer_functions[name]
    if name == CUSTOM_TF:
        return base.transfer_function
    if name == "auto":
        raise ParameterError("the auto transfer function's curve can only be edited in the viewer")
    return preset(name)


def ui_keys(structures: list[StructureItem]) -> frozenset[str]:
    """Every key of the UI state that :func:`scene_from_ui` reads."""
    return frozenset(ui_from_scene(Scene(), structures))


def check_display(value: Any) -> str:
    """The display mode the page chose, if it is one of :data:`DISPLAY_MODES`."""
    return choice({"display": value}, "display", tuple(DISPLAY_MODES))


def scene_from_ui(
    ui: dict[str, Any],
    base: Scene,
    structures: list[StructureItem],
    *,
    camera=None,
    fitted: tuple[int, int] | None = None,
    transfer_functions: Mapping[str, TransferFunction] | None = None,
    crop: CropSliders | None = None,
) -> Scene:
    """The scene the UI state shows. ``base`` supplies what the UI does not edit (paths, the
    transfer function when ``preset`` is ``custom``, ray-casting and lighting details), and
    ``camera`` the current camera (``base.camera`` when None). ``fitted`` is the frame size
    of a ``viewport`` of :data:`FIT` (:func:`frame_size`). An ``opacity_points`` list that
    differs from the chosen transfer function's makes an edited copy of it
    (:func:`~vomkit.viewer.curve.edited`); ``transfer_functions`` gives each item resolved
    for the volume (needed to edit ``auto``'s curve). The crop box is read from its three
    pairs (:func:`~vomkit.viewer.cropping.crop_from_ui`, within ``crop``'s slider ranges).

    ``ui`` comes from the browser and is not trusted: every value is checked for its type
    (:mod:`~vomkit.viewer.values`), then for its range by the parameters' dataclasses, as
    the command line's are. Raises ParameterError (one line) on an unknown key, a value of
    the wrong type, NaN, out of range, or an unknown preset, operator or mode."""
    if not isinstance(ui, dict):
        raise ParameterError(f"the UI state must be an object, got {shown(ui)}")
    unknown = sorted(map(str, set(ui) - ui_keys(structures)))
    if unknown:
        raise ParameterError(f"unknown setting {shown(unknown[0])}")
    custom = isinstance(base.transfer_function, TransferFunction)
    own = (base.transfer_function,) if isinstance(base.transfer_function, str) else ()
    presets = ("auto", *preset_names(), *own, *((CUSTOM_TF,) if custom else ()))
    preset_name = choice(ui, "preset", presets, "auto")
    tf = base.transfer_function if preset_name == CUSTOM_TF else preset_name
    points = required(ui, "opacity_points", [])
    if points != []:
        curve = check_points(points)
        start = _resolved(preset_name, base, transfer_functions)
        if curve != start.opacity_points:
            tf = edited(start, curve)
    ranges = slider_ranges(base)
    scene = with_options(base, [(o, _read(o, ui, ranges, base)) for o in OPTIONS], _key)
    size = frame_size(ui, base, fitted)
    check_pixel_ratio_cap(required(ui, "pixel_ratio_cap", DEFAULT_PIXEL_RATIO_CAP))
    choice(ui, "display", tuple(DISPLAY_MODES), "final")
    for s in structures:
        flag(ui, s.halo_key, True)
        flag(ui, s.vicinity_key, True)

    vic_on, vic_sel = _selection(ui, structures, "vicinity_key")
    halo_on, halo_sel = _selection(ui, structures, "halo_key")
    known = {s.id for s in structures}
    colors = {
        s.id: _kept_color(
            ui[s.color_key], f"halo color of {s.name}", base.halo.structure_colors.get(s.id)
        )
        for s in structures
        if ui.get(s.color_key, "") != ""
    }
    colors.update({k: v for k, v in base.halo.structure_colors.items() if k not in known})
    vicinity, halo = scene.vicinity, scene.halo
    return scene.replace(
        transfer_function=tf,
        size=size,
        camera=base.camera if camera is None else camera,
        vicinity=replace(vicinity, enabled=vicinity.enabled and vic_on, structures=vic_sel),
        halo=replace(
            halo, enabled=halo.enabled and halo_on, structures=halo_sel, structure_colors=colors
        ),
        crop=crop_from_ui(ui, crop),
    )


def _key(option: Option) -> str:
    return option.key


def cast_normals(scene: Scene) -> bool:
    """Whether the viewer casts the normal buffer: while an operator reads it, and whenever
    lighting takes Phong's terms at the samples, where it costs nothing (the gradient is
    computed anyway), so that switching to ``vom-volume`` does not re-cast. With Phong at
    the voxels (the default) the buffer adds 15-30% to a frame, so it is cast only when
    read."""
    vicinity = scene.vicinity
    lighting = scene.lighting
    free = lighting.enabled and not lighting.at_voxels
    return free or (vicinity.enabled and "normal" in reads(vicinity.operator))


def cast_key(scene: Scene) -> tuple:
    """What the ray-cast buffers depend on. Two scenes with the same key share their buffers:
    everything else (vicinity, its operator and mm size, halos, background) is re-shaded on
    them without re-casting (a scene switching to ``vom-volume`` casts once, for the normal
    buffer, unless it came free: ``cast_normals``; buffers with one serve the same scene
    without it, ``RenderWorker._kept_key``)."""
    return (
        cast_normals(scene),
        scene.volume,
        scene.labels,
        scene.transfer_function,
        scene.shift,
        scene.size,
        scene.camera,
        scene.raycast_params,
        scene.lighting,
        scene.crop,
    )
