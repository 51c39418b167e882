"""The viewer's UI state and its mapping to and from a :class:`~vomkit.scene.Scene`.

The UI state is a flat dict of JSON values, one key per widget (trame syncs exactly such
keys with the browser). :func:`ui_from_scene` fills it from a scene, :func:`scene_from_ui`
turns it back into the scene that is rendered and saved. Neither imports a GUI library.

The vicinity term's operator is a select (``vicinity_operator``) and its radius in mm a
slider (``vicinity_size_mm``) where 0 means "use the size in pixels" (``size_mm=None``).

Structure selection in the UI: one "halo" and one "vicinity" checkbox per label id. All
checked means no restriction (``structures=None``: every foreground pixel, labelled or not);
some checked restricts the effect to them; none checked turns the effect off (an empty
selection is not a valid parameter). Each structure may carry its own halo color; ``""``
means "the halo color".
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from ..errors import ParameterError
from ..occlusion import OPERATORS, needs_volume
from ..params import HALO_MODES, Color, HaloParams, VicinityParams, parse_color
from ..scene import Scene
from ..transfer import TransferFunction, preset_names
from ..volume import Volume
from .values import choice, flag, number, required, shown, whole

#: Viewport edge lengths offered, in pixels (square viewports).
VIEWPORT_SIZES = (256, 512, 768, 1024)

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

#: Slider ranges: key -> (min, max, step). Within the parameters' valid ranges.
SLIDERS = {
    "shift": (-1500.0, 1500.0, 10.0),
    "opacity_threshold": (0.05, 1.0, 0.01),
    "vicinity_size": (1, 64, 1),
    "vicinity_size_mm": (0.0, 100.0, 0.5),  # 0: use vicinity_size (pixels)
    "vicinity_factor": (0.0, 20.0, 0.1),
    "vicinity_power": (0.1, 4.0, 0.05),
    "halo_size": (1, 64, 1),
    "halo_weight": (0.0, 20.0, 0.1),
}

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


def ui_from_scene(scene: Scene, structures: list[StructureItem]) -> dict[str, Any]:
    """The UI state that shows ``scene``: widget key -> JSON value."""
    tf = scene.transfer_function
    ui: dict[str, Any] = {
        "preset": CUSTOM_TF if isinstance(tf, TransferFunction) else str(tf),
        "shift": scene.shift,
        "opacity_threshold": scene.raycast_params.opacity_threshold,
        "shading": scene.lighting.enabled,
        "background": hex_color(scene.background),
        "vicinity_on": scene.vicinity.enabled,
        "vicinity_size": scene.vicinity.size_px,
        "vicinity_factor": scene.vicinity.factor,
        "vicinity_power": scene.vicinity.power,
        "vicinity_color": hex_color(scene.vicinity.color),
        "vicinity_operator": scene.vicinity.operator,
        "vicinity_size_mm": 0.0 if scene.vicinity.size_mm is None else scene.vicinity.size_mm,
        "halo_on": scene.halo.enabled,
        "halo_size": scene.halo.size_px,
        "halo_weight": scene.halo.weight,
        "halo_color": hex_color(scene.halo.color),
        "halo_mode": scene.halo.mode,
        "viewport": _viewport(scene.size),
        "display": "final",
    }
    for s in structures:
        ui[s.halo_key] = _checked(scene.halo.structures, s.id)
        ui[s.vicinity_key] = _checked(scene.vicinity.structures, s.id)
        c = scene.halo.structure_colors.get(s.id)
        ui[s.color_key] = hex_color(c) if c is not None else ""
    return ui


def _viewport(size: tuple[int, int]) -> int:
    """The offered viewport size nearest to a scene's (the viewer's viewports are square)."""
    edge = max(size)
    return min(VIEWPORT_SIZES, key=lambda v: abs(v - edge))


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


def _size_mm(ui: dict[str, Any]) -> float | None:
    """The mm widget's value -> ``VicinityParams.size_mm``: 0 or empty is None (pixels);
    anything else is checked by VicinityParams (a negative radius is an error)."""
    value = ui.get("vicinity_size_mm")
    if value is None or value == "":
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"vicinity size in mm must be a number, got {shown(value)}")
    mm = number(ui, "vicinity_size_mm")
    return None if mm == 0 else mm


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
) -> Scene:
    """The scene the UI state shows. ``base`` supplies what the UI does not edit (paths, the
    transfer function when ``preset`` is ``custom``, ray-casting and shading details), and
    ``camera`` the current camera (``base.camera`` when None).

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
    preset = choice(ui, "preset", presets, "auto")
    tf = base.transfer_function if preset == CUSTOM_TF else preset
    threshold = number(ui, "opacity_threshold")
    edge = choice(ui, "viewport", VIEWPORT_SIZES)
    choice(ui, "display", tuple(DISPLAY_MODES), "final")
    for s in structures:
        flag(ui, s.halo_key, True)
        flag(ui, s.vicinity_key, True)

    vic_on, vic_sel = _selection(ui, structures, "vicinity_key")
    halo_on, halo_sel = _selection(ui, structures, "halo_key")
    known = {s.id for s in structures}
    colors = {
        s.id: rgb_color(ui[s.color_key], f"halo color of {s.name}")
        for s in structures
        if ui.get(s.color_key, "") != ""
    }
    colors.update({k: v for k, v in base.halo.structure_colors.items() if k not in known})
    vicinity = VicinityParams(
        enabled=flag(ui, "vicinity_on") and vic_on,
        size_px=whole(ui, "vicinity_size"),
        factor=number(ui, "vicinity_factor"),
        power=number(ui, "vicinity_power"),
        color=rgb_color(required(ui, "vicinity_color"), "vicinity color"),
        structures=vic_sel,
        operator=choice(ui, "vicinity_operator", tuple(OPERATORS), "vom"),
        size_mm=_size_mm(ui),
    )
    halo = HaloParams(
        enabled=flag(ui, "halo_on") and halo_on,
        size_px=whole(ui, "halo_size"),
        weight=number(ui, "halo_weight"),
        color=rgb_color(required(ui, "halo_color"), "halo color"),
        mode=choice(ui, "halo_mode", HALO_MODES),
        structures=halo_sel,
        structure_colors=colors,
    )
    return base.replace(
        transfer_function=tf,
        shift=number(ui, "shift"),
        size=(edge, edge),
        camera=base.camera if camera is None else camera,
        raycast_params=replace(
            base.raycast_params,
            opacity_threshold=threshold,
            termination=max(base.raycast_params.termination, threshold),
        ),
        lighting=replace(base.lighting, enabled=flag(ui, "shading")),
        vicinity=vicinity,
        halo=halo,
        background=rgb_color(required(ui, "background"), "background"),
    )


def cast_normals(scene: Scene) -> bool:
    """Whether the viewer casts the normal buffer: with shading on it costs nothing (the
    gradient is computed anyway), so switching to ``vom-volume`` never re-casts; without
    shading only while an operator reads it."""
    vicinity = scene.vicinity
    return scene.lighting.enabled or (vicinity.enabled and needs_volume(vicinity.operator))


def cast_key(scene: Scene) -> tuple:
    """What the ray-cast buffers depend on. Two scenes with the same key share their buffers:
    everything else (vicinity, its operator and mm size, halos, background) is re-shaded on
    them without re-casting (an unshaded scene switching to ``vom-volume`` casts once, for
    the normal buffer: ``cast_normals``)."""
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
