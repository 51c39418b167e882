"""Transfer functions in files: vomkit's JSON, 3D Slicer's ``.vp`` and ``presets.xml``.

:mod:`vomkit.transfer` defines the transfer function; :mod:`vomkit.transfer_slicer` parses
Slicer's files; this module picks the reader by suffix and writes vomkit's JSON.
"""

from __future__ import annotations

import json
from pathlib import Path

from .errors import VomkitError
from .jsonio import read_json
from .transfer import TransferFunction
from .transfer_slicer import read_presets_xml, read_vp


def load_transfer_function(path: str | Path, name: str | None = None) -> TransferFunction:
    """Read a transfer function: vomkit JSON, a 3D Slicer ``.vp``, or Slicer presets ``.xml``.

    ``name`` picks a preset in a presets XML (needed when it holds several). The shading a
    Slicer file carries is read by :mod:`vomkit.transfer_slicer` (``read_vp``).
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".vp", ".xml"):
        prop = read_vp(p) if suffix == ".vp" else read_presets_xml(p, name)
        return prop.transfer_function
    if name is not None:
        raise VomkitError(f"{p}: a preset name applies to a Slicer presets .xml, not JSON")
    return TransferFunction.from_dict(read_json(p), source=str(p))


def save_transfer_function(tf: TransferFunction, path: str | Path) -> None:
    from .outputs import write_text_atomic

    write_text_atomic(Path(path), json.dumps(tf.to_dict(), indent=1) + "\n")
