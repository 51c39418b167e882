"""Reading a JSON file with errors that name the file (scenes, transfer functions)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .errors import VomkitError


def read_json(path: str | Path, what: str = "file") -> Any:
    """The parsed contents of the JSON file ``path``.

    Raises:
        VomkitError: one line naming the file: missing (``no such {what}``), unreadable, or
            not valid JSON (with the line of the first error).
    """
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise VomkitError(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise VomkitError(f"{p}: cannot read ({e.__class__.__name__})") from None
    except json.JSONDecodeError as e:
        raise VomkitError(f"{p}: not valid JSON (line {e.lineno}: {e.msg})") from None
