"""``vomkit view``: an interactive viewer in the browser (trame + trame-vuetify + trame-rca).

The viewer sits on top of the pipeline and only calls its stages. Its pure parts import no
GUI library and are tested without a browser:

- :mod:`vomkit.viewer.state`: the UI state (a flat dict of JSON values, one key per widget)
  mapped to and from a :class:`~vomkit.scene.Scene`;
- :mod:`vomkit.viewer.interaction`: mouse events -> camera (orbit, pan, zoom);
- :mod:`vomkit.viewer.display`: what the viewport shows (final image, color map, depth map,
  VOM average depth);
- :mod:`vomkit.viewer.worker`: the render thread (latest request wins, kept buffers re-shaded
  without re-casting, reduced level of detail while dragging);
- :mod:`vomkit.viewer.values`: the type checks every value from the page passes;
- :mod:`vomkit.viewer.refine`: how long a view held still waits for its full-quality frame;
- :mod:`vomkit.viewer.access`: who may connect (Host and Origin checks, the token beyond
  loopback; SECURITY.md);
- :mod:`vomkit.viewer.saving`: "save" writes plain file names into one output folder;
- :mod:`vomkit.viewer.orientation`: the patient-direction letters at the picture's edges and
  the six axis views;
- :mod:`vomkit.viewer.curve`: the opacity curve editor's model (points, histogram);
- :mod:`vomkit.viewer.exports`: save and download (PNG, scene, snapshot);
- :mod:`vomkit.viewer.area`: frames to bytes, trame-rca's remote area;
- :mod:`vomkit.viewer.widgets` and ``web/``: the page's building blocks and its own Vue
  components.

:mod:`vomkit.viewer.app` is the trame layer; it is imported only by :func:`run_viewer`, so the
rest of vomkit works without the ``viewer`` extra installed.
"""

from __future__ import annotations

from importlib.util import find_spec

from ..errors import VomkitError

#: The packages of the ``viewer`` extra (``pip install 'vomkit[viewer]'``).
VIEWER_PACKAGES = {"trame": "trame", "trame_vuetify": "trame-vuetify", "trame_rca": "trame-rca"}


def require_viewer() -> None:
    """Raise a one-line VomkitError naming what to install when the viewer's stack is missing."""
    missing = [pip for mod, pip in VIEWER_PACKAGES.items() if find_spec(mod) is None]
    if missing:
        raise VomkitError(f"the viewer needs {', '.join(missing)}: pip install 'vomkit[viewer]'")


def run_viewer(*args, **kwargs):
    """Build the viewer app and serve it (blocks); see :func:`vomkit.viewer.app.run_viewer`."""
    from .app import run_viewer as _run

    return _run(*args, **kwargs)


__all__ = ["VIEWER_PACKAGES", "require_viewer", "run_viewer"]
