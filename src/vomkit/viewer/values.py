"""Reading one value the browser sent, by type: the first check every UI value passes.

The browser is not trusted: a value may have any JSON (or msgpack) type, be NaN or
infinite, or name a choice that does not exist. Each reader returns the value as the
parameters' dataclasses expect it, or raises a one-line :class:`ParameterError`; the ranges
are then checked by those dataclasses, as for the command line.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from typing import Any

from ..errors import ParameterError

_MISSING = object()
#: Whole numbers beyond this are refused here, before a range check prints them whole.
MAX_WHOLE = 2**31


def required(ui: Mapping[str, Any], key: str, default: Any = _MISSING) -> Any:
    """``ui[key]``, or ``default``; ParameterError when missing and no default."""
    value = ui.get(key, default)
    if value is _MISSING:
        raise ParameterError(f"{key}: missing")
    return value


def flag(ui: Mapping[str, Any], key: str, default: Any = _MISSING) -> bool:
    """A switch or checkbox: true or false, nothing else."""
    value = required(ui, key, default)
    if not isinstance(value, bool):
        raise ParameterError(f"{key} must be true or false, got {shown(value)}")
    return value


def number(ui: Mapping[str, Any], key: str, default: Any = _MISSING) -> float:
    """A finite number (not a boolean, not text)."""
    value = required(ui, key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key} must be a number, got {shown(value)}")
    try:
        f = float(value)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise ParameterError(f"{key} must be a finite number, got {shown(value)}")
    return f


def whole(ui: Mapping[str, Any], key: str, default: Any = _MISSING) -> int:
    """A whole number (an integral float such as 3.0 too)."""
    value = required(ui, key, default)
    if isinstance(value, float) and math.isfinite(value) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(f"{key} must be a whole number, got {shown(value)}")
    if abs(value) > MAX_WHOLE:
        raise ParameterError(f"{key} is out of range, got {shown(value)}")
    return value


def choice(
    ui: Mapping[str, Any], key: str, options: Collection[Any], default: Any = _MISSING
) -> Any:
    """One of ``options`` (compared by type too: ``True`` is not ``1``)."""
    value = required(ui, key, default)
    if not any(type(value) is type(o) and value == o for o in options):
        raise ParameterError(
            f"{key} must be one of {', '.join(map(str, options))}, got {shown(value)}"
        )
    return value


def bounded(value: float, key: str, lo: float, hi: float) -> float:
    """``value`` if it lies in [lo, hi] (a slider's range); ParameterError otherwise."""
    if not lo <= value <= hi:
        raise ParameterError(f"{key} must be in [{lo:g}, {hi:g}], got {value:g}")
    return value


def shown(value: Any, limit: int = 60) -> str:
    """A value in an error message: its repr, cut to one short line."""
    text = repr(value).replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def ordered_pair(
    ui: Mapping[str, Any], key: str, lo: float = -math.inf, hi: float = math.inf
) -> tuple[float, float]:
    """A range slider's two ends ``[low, high]``: finite numbers in [lo, hi], the low one
    below the high one (a pair out of order, or two equal ends, is refused)."""
    value = required(ui, key)
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ParameterError(f"{key} must be two numbers [low, high], got {shown(value)}")
    low = bounded(number({key: value[0]}, key), key, lo, hi)
    high = bounded(number({key: value[1]}, key), key, lo, hi)
    if not low < high:
        raise ParameterError(f"{key}: the low end {low:g} must be below the high end {high:g}")
    return low, high
