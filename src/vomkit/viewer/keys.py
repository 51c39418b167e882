"""The state keys the viewer's page writes, and the JSON type each must have.

trame lets a client write any state key with any value. The viewer accepts only the keys
its page binds to a widget (:func:`writable_kinds`), each with the type of its widget
(:class:`Kind`): a switch sends true or false, a slider a number, a select a short text, a
color picker a color, a range slider two numbers. A value of another type is refused where
it arrives (:mod:`~vomkit.viewer.gate`), before any code reads it; its range is checked
afterwards, with the whole scene, by :func:`~vomkit.viewer.state.scene_from_ui`.

The scene options' widgets take their kind from their row of
:data:`vomkit.options.OPTIONS` (:func:`option_kind`); the hand-written widgets (the transfer
function, its curve, the frame size, the crop box, the structures) and the page's own keys
are listed here. Sizes are bounded too (texts, lists), so that no accepted value is large.
No GUI import.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from .. import options
from ..errors import ParameterError
from .cropping import CROP_KEYS
from .curve import MAX_POINTS
from .state import OPTIONS, StructureItem
from .values import shown

#: The longest text a select, a color or a setting may be (characters).
MAX_TEXT = 64
#: The longest file name field a page may send (characters; saving then refuses a name
#: over :data:`vomkit.viewer.saving.MAX_NAME`, with a message).
MAX_NAME = 255
#: The longest message the page may set (``message``, ``error``).
MAX_MESSAGE = 2000


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float))


def _is_text(limit: int) -> Callable[[Any], bool]:
    return lambda v: isinstance(v, str) and len(v) <= limit


def _is_color(v: Any) -> bool:
    """The shapes :func:`~vomkit.viewer.state.rgb_color` reads: ``#rrggbb`` text, a picker's
    ``{"r", "g", "b"[, "a"]}``, or ``[r, g, b]``."""
    if isinstance(v, str):
        return len(v) <= MAX_TEXT
    if isinstance(v, dict):
        return 3 <= len(v) <= 4 and set(v) <= set("rgba") and all(map(_is_number, v.values()))
    return isinstance(v, list) and len(v) == 3 and all(map(_is_number, v))


def _is_points(v: Any) -> bool:
    return (
        isinstance(v, list)
        and len(v) <= MAX_POINTS
        and all(isinstance(p, list) and len(p) == 2 and all(map(_is_number, p)) for p in v)
    )


def _is_pair(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(map(_is_number, v))


def _is_panels(v: Any) -> bool:
    return isinstance(v, list) and len(v) <= 16 and all(map(_is_text(16), v))


@dataclass(frozen=True)
class Kind:
    """A widget's JSON type: what it is called in a message, and the test of a value."""

    name: str
    test: Callable[[Any], bool]

    def check(self, key: str, value: Any) -> None:
        """ParameterError (one line) unless ``value`` has this kind."""
        if not self.test(value):
            raise ParameterError(f"{key} must be {self.name}, got {shown(value)}")


FLAG = Kind("true or false", lambda v: isinstance(v, bool))
NUMBER = Kind("a number", _is_number)
TEXT = Kind(f"a text of at most {MAX_TEXT} characters", _is_text(MAX_TEXT))
NAME = Kind(f"a file name of at most {MAX_NAME} characters", _is_text(MAX_NAME))
MESSAGE = Kind(f"a text of at most {MAX_MESSAGE} characters", _is_text(MAX_MESSAGE))
COLOR = Kind("a color (#rrggbb)", _is_color)
COLOR_OR_EMPTY = Kind("a color (#rrggbb) or empty", lambda v: v == "" or _is_color(v))
POINTS = Kind(f"a list of at most {MAX_POINTS} [value, opacity] points", _is_points)
PAIR = Kind("two numbers [low, high]", _is_pair)
SIZE = Kind("a frame size", lambda v: _is_number(v) or _is_text(MAX_TEXT)(v))
NUMBER_OR_EMPTY = Kind("a number or empty", lambda v: v in (None, "") or _is_number(v))
PANELS = Kind("a list of panel names", _is_panels)


def option_kind(option: options.Option) -> Kind:
    """The kind of a scene option's widget: a switch, a color, a select (a short text), a
    slider or number field (a number; empty too where the field may be None)."""
    if option.kind == options.FLAG:
        return FLAG
    if option.kind == options.COLOR:
        return COLOR
    if option.kind in (options.NUMBER, options.WHOLE):
        return NUMBER_OR_EMPTY if option.none_as is not None else NUMBER
    return TEXT  # a choice, or a text its own parser reads


#: The kind of each key of the UI state (:func:`~vomkit.viewer.state.ui_from_scene`) but the
#: structures': the scene options' widgets, then the hand-written ones.
UI_KINDS: dict[str, Kind] = {
    **{o.key: option_kind(o) for o in OPTIONS},
    "preset": TEXT,
    "opacity_points": POINTS,
    "viewport": SIZE,
    "pixel_ratio_cap": NUMBER,
    "display": TEXT,
    **{key: PAIR for key in CROP_KEYS},
}

#: The page's other keys: the drag mark, the level-of-detail switch, the open panels, the
#: file names and the snapshot's size, and the two message lines (which scripts clear).
PAGE_KINDS: dict[str, Kind] = {
    "dragging": FLAG,
    "level_of_detail": FLAG,
    "panels": PANELS,
    "png_path": NAME,
    "scene_path": NAME,
    "snapshot_path": NAME,
    "snapshot_edge": NUMBER,
    "message": MESSAGE,
    "error": MESSAGE,
}


def structure_kinds(structures: Iterable[StructureItem]) -> dict[str, Kind]:
    """The kinds of the structures panel's keys: two checkboxes and a color each."""
    kinds = {}
    for s in structures:
        kinds[s.halo_key] = FLAG
        kinds[s.vicinity_key] = FLAG
        kinds[s.color_key] = COLOR_OR_EMPTY
    return kinds


def writable_kinds(ui_keys: Iterable[str], structures: Iterable[StructureItem]) -> dict[str, Kind]:
    """Every key the page writes (``ui_keys``: the UI state's; the page's own,
    :data:`PAGE_KINDS`) and its kind. KeyError names a UI key without a kind."""
    known: Mapping[str, Kind] = {**UI_KINDS, **structure_kinds(structures)}
    kinds = {}
    for key in ui_keys:
        if key not in known:
            raise KeyError(f"the UI key {key!r} has no kind in vomkit.viewer.keys")
        kinds[key] = known[key]
    return {**kinds, **PAGE_KINDS}
