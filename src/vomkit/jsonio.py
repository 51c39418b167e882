"""Reading a JSON file with errors that name the file (scenes, transfer functions)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .errors import VomkitError

# Nesting a scene or a transfer function needs (a scene is 3 levels deep, a Slicer-style
# transfer function 4); deeper files are refused before anything walks them recursively.
MAX_DEPTH = 32


def read_json(path: str | Path, what: str = "file") -> Any:
    """The parsed contents of the JSON file ``path``.

    Raises:
        VomkitError: one line naming the file: missing (``no such {what}``), unreadable,
            not valid JSON (with the line of the first error), or nested more than
            :data:`MAX_DEPTH` arrays and objects deep.
    """
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise VomkitError(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise VomkitError(f"{p}: cannot read ({e.__class__.__name__})") from None
    too_deep = VomkitError(f"{p}: JSON nested more than {MAX_DEPTH} levels deep")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise VomkitError(f"{p}: not valid JSON (line {e.lineno}: {e.msg})") from None
    except RecursionError:
        raise too_deep from None
    if _depth(value) > MAX_DEPTH:  # later steps (validation, messages) walk it recursively
        raise too_deep
    return value


def _depth(value: Any) -> int:
    """How deep lists and dicts nest in ``value`` (0 for a number or a string), walked
    without recursion."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            item = list(item.values())
        if isinstance(item, list):
            deepest = max(deepest, depth)
            stack.extend((child, depth + 1) for child in item)
    return deepest
