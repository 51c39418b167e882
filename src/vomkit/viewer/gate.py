"""What a client may ask of ``vomkit view`` over its WebSocket: the calls its page makes.

wslink answers every method that wslink, trame and trame-rca register, for any client that
said hello: among them ``application.exit`` (stops the server), ``trame.lifecycle.update``
(runs the server's start-up callbacks again: the URL with its token printed, a browser
opened), ``trame.rca.push`` (sends any picture to every page) and ``trame.force.push``.
Each also keeps what a client names: a new state key, a new area's frame-drop limit, a new
event type. :class:`Gate` lets through only what the viewer's page sends (trame-client 4.1
and trame-rca 2.11, read from their page scripts):

- ``trame.state.update``: the keys of :func:`~vomkit.viewer.keys.writable_kinds`, each
  value of its kind; the rest of the changes is refused key by key (:meth:`Gate.changes`);
- ``trame.state.get``; ``trame.trigger`` of a trigger the page has (its buttons);
- ``trame.lifecycle.update`` for ``client_connected`` and ``client_exited`` only;
- ``trame.rca.size``, ``trame.rca.event`` (an event type of :data:`EVENT_TYPES`) and
  trame-rca's video negotiation, for the page's one area;
- ``trame.error.client`` (a page's error report; logged within the log's bounds).

Anything else is refused with one line (:meth:`Gate.check`). Pure functions of the
message; no wslink import.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ParameterError
from .keys import MAX_TEXT, Kind
from .values import shown

#: The lifecycle events the page reports (trame-client's page, on load and unload).
PAGE_LIFECYCLE = ("client_connected", "client_exited")
#: The interaction event types trame-rca's page sends: the events of vtk.js's interactor
#: (which it forwards) and those of its remote interactor style.
EVENT_TYPES = frozenset(
    {
        *(f"{p}Animation" for p in ("Start", "", "End")),
        "PointerEnter",
        "PointerLeave",
        "MouseEnter",
        "MouseLeave",
        *(f"{p}MouseMove" for p in ("Start", "", "End")),
        *(f"{b}Button{e}" for b in ("Left", "Middle", "Right") for e in ("Press", "Release")),
        *(f"{k}{e}" for k in ("Key", "key") for e in ("Press", "Down", "Up")),
        *(f"{p}MouseWheel" for p in ("Start", "", "End")),
        *(f"{p}{g}" for p in ("Start", "", "End") for g in ("Pinch", "Pan", "Rotate")),
        "Tap",
        "LongTap",
        "Button3D",
        "Move3D",
        "StartPointerLock",
        "EndPointerLock",
        *(f"{p}Interaction{e}" for p in ("Start", "", "End") for e in ("", "Event")),
        "AnimationFrameRateUpdate",
    }
)
#: The most state changes one message may carry, and trigger arguments.
MAX_CHANGES = 256
MAX_ARGS = 8


def _args(args: Any, n: int, method: str) -> list:
    if not isinstance(args, list) or len(args) != n:
        raise ParameterError(f"{method}: expected {n} arguments")
    return args


@dataclass(frozen=True)
class Gate:
    """The calls one viewer's page makes. ``kinds``: the state keys it writes and their
    kinds; ``area``: its remote-controlled area's name; ``has_trigger(name)``: whether the
    page has that trigger."""

    kinds: Mapping[str, Kind]
    area: str
    has_trigger: Callable[[str], bool]

    def changes(self, changes: Any) -> tuple[list[dict], list[tuple[str, str]]]:
        """A ``trame.state.update``'s changes -> (the accepted ones, ``(key, why)`` of each
        refused one). ParameterError when the message itself is malformed."""
        if not isinstance(changes, list) or len(changes) > MAX_CHANGES:
            raise ParameterError(
                f"trame.state.update: expected a list of at most {MAX_CHANGES} changes"
            )
        accepted, refused = [], []
        for change in changes:
            if not isinstance(change, dict) or not isinstance(change.get("key"), str):
                raise ParameterError("trame.state.update: each change must be {key, value}")
            key, value = change["key"], change.get("value")
            kind = self.kinds.get(key)
            if kind is None:
                refused.append((key, f"refused: the page has no setting {shown(key)}"))
                continue
            try:
                kind.check(key, value)
            except ParameterError as e:
                refused.append((key, str(e)))
                continue
            accepted.append({"key": key, "value": value})
        return accepted, refused

    def check(self, method: str, args: Any, kwargs: Any) -> None:
        """ParameterError (one line) unless the page makes this call with such arguments
        (``trame.state.update``'s changes are checked by :meth:`changes`)."""
        if kwargs not in (None, {}):
            raise ParameterError(f"{shown(method)}: no keyword arguments expected")
        check = _CHECKS.get(method)
        if check is None:
            raise ParameterError(f"refused: the page does not call {shown(method)}")
        check(self, args)

    def _area(self, name: Any, method: str) -> None:
        if name != self.area:
            raise ParameterError(f"{method}: no area {shown(name)}")


def _state_update(gate: Gate, args) -> None:
    _args(args, 1, "trame.state.update")


def _state_get(gate: Gate, args) -> None:
    _args(args, 0, "trame.state.get")


def _trigger(gate: Gate, args) -> None:
    name, targs, tkwargs = _args(args, 3, "trame.trigger")
    if not isinstance(name, str) or len(name) > MAX_TEXT or not gate.has_trigger(name):
        raise ParameterError(f"trame.trigger: the page has no trigger {shown(name)}")
    if not isinstance(targs, list) or len(targs) > MAX_ARGS or not isinstance(tkwargs, dict):
        raise ParameterError(f"trame.trigger {name}: expected a short list of arguments")
    if tkwargs:
        raise ParameterError(f"trame.trigger {name}: no keyword arguments expected")


def _lifecycle(gate: Gate, args) -> None:
    (name,) = _args(args, 1, "trame.lifecycle.update")
    if name not in PAGE_LIFECYCLE:
        raise ParameterError(f"refused: trame.lifecycle.update {shown(name)} is the server's")


def _error_report(gate: Gate, args) -> None:
    _args(args, 1, "trame.error.client")


def _rca_size(gate: Gate, args) -> None:
    area, origin, size = _args(args, 3, "trame.rca.size")
    gate._area(area, "trame.rca.size")
    if not isinstance(origin, str) or len(origin) > MAX_TEXT or not isinstance(size, dict):
        raise ParameterError("trame.rca.size: expected an origin and a size")


def _rca_event(gate: Gate, args) -> None:
    area, origin, event = _args(args, 3, "trame.rca.event")
    gate._area(area, "trame.rca.event")
    if not isinstance(origin, str) or len(origin) > MAX_TEXT or not isinstance(event, dict):
        raise ParameterError("trame.rca.event: expected an origin and an event")
    kind = event.get("type")
    if not isinstance(kind, str) or kind not in EVENT_TYPES:
        raise ParameterError(f"trame.rca.event: no event type {shown(kind)}")


def _rca_codecs(gate: Gate, args) -> None:
    (area,) = _args(args, 1, "trame.rca.video.codecs")
    gate._area(area, "trame.rca.video.codecs")


def _rca_negotiate(gate: Gate, args) -> None:
    area, codecs = _args(args, 2, "trame.rca.video.negotiate")
    gate._area(area, "trame.rca.video.negotiate")
    if not isinstance(codecs, list) or len(codecs) > 16:
        raise ParameterError("trame.rca.video.negotiate: expected a short list of codecs")
    if not all(isinstance(c, str) and len(c) <= MAX_TEXT for c in codecs):
        raise ParameterError("trame.rca.video.negotiate: each codec must be a short text")


_CHECKS: dict[str, Callable[[Gate, Any], None]] = {
    "trame.state.update": _state_update,
    "trame.state.get": _state_get,
    "trame.trigger": _trigger,
    "trame.lifecycle.update": _lifecycle,
    "trame.error.client": _error_report,
    "trame.rca.size": _rca_size,
    "trame.rca.event": _rca_event,
    "trame.rca.video.codecs": _rca_codecs,
    "trame.rca.video.negotiate": _rca_negotiate,
}

#: The methods the page calls.
PAGE_METHODS = frozenset(_CHECKS)
