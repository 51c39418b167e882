"""The OpenGL context: one headless EGL context per process, and what device it runs on.

moderngl is imported here only, so the rest of vomkit never needs it. ``gl_context()``
creates the context once (OpenGL 4.3 core: compute shaders, SSBOs, image load/store) and
raises :class:`GlUnavailableError`, one line saying why, when moderngl, EGL or a 4.3 device
is missing. ``hardware_gl()`` tells a GPU from Mesa's software rasterizers, which is what
``backend="auto"`` decides on.
"""

from __future__ import annotations

import functools
import re
import threading
from importlib import resources

from ..errors import VomkitError

REQUIRED_GL = 430
_INCLUDE = re.compile(r'^#include "([\w.]+)"$', re.MULTILINE)
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software rasterizer")
_INSTALL_HINT = (
    "pip install 'vomkit[gl]' and the EGL/Mesa libraries "
    "(apt-get install libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)"
)


class GlUnavailableError(VomkitError):
    """The gl backend cannot run here (no moderngl, no EGL device, or OpenGL below 4.3)."""


_lock = threading.Lock()
_state: dict = {}
_executor: list = []


def on_gl_thread(fn, *args, **kwargs):
    """Run ``fn`` on the one thread that owns the context (EGL makes a context current on one
    thread only), wait, and return its result or raise its exception."""
    with _lock:
        if not _executor:
            from concurrent.futures import ThreadPoolExecutor

            _executor.append(ThreadPoolExecutor(1, thread_name_prefix="vomkit-gl"))
        ex = _executor[0]
    if threading.current_thread().name.startswith("vomkit-gl"):
        return fn(*args, **kwargs)
    return ex.submit(fn, *args, **kwargs).result()


def gl_thread(method):
    """Decorator: the method runs on the GL thread (see ``on_gl_thread``)."""

    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        return on_gl_thread(method, *args, **kwargs)

    return wrapper


def _create():
    try:
        import moderngl
    except ImportError:
        return None, f"the gl backend needs moderngl: {_INSTALL_HINT}"
    try:
        return moderngl.create_standalone_context(backend="egl", require=REQUIRED_GL), None
    except Exception as e:  # glcontext raises bare Exceptions with the EGL reason
        reason = " ".join(str(e).split()) or e.__class__.__name__
        return None, f"no OpenGL 4.3 EGL device for the gl backend ({reason}); {_INSTALL_HINT}"


def gl_context():
    """The process-wide moderngl context (created on first use, on the GL thread), or
    GlUnavailableError. Use it only inside ``on_gl_thread``."""
    if "ctx" not in _state and "error" not in _state:
        ctx, error = on_gl_thread(_create)
        _state["ctx" if ctx is not None else "error"] = ctx if ctx is not None else error
    if "error" in _state:
        raise GlUnavailableError(_state["error"])
    return _state["ctx"]


def gl_info() -> dict[str, str]:
    """``GL_RENDERER``, ``GL_VENDOR`` and ``GL_VERSION`` of the context."""
    if "info" not in _state:
        info = on_gl_thread(lambda: gl_context().info)
        keys = ("GL_RENDERER", "GL_VENDOR", "GL_VERSION")
        _state["info"] = {k: str(info.get(k, "")) for k in keys}
    return dict(_state["info"])


def is_software(renderer: str) -> bool:
    r = renderer.lower()
    return any(name in r for name in SOFTWARE_RENDERERS)


def gl_available() -> bool:
    """True when a context can be created (software rasterizers included)."""
    try:
        gl_context()
    except GlUnavailableError:
        return False
    return True


def _gpu_device_nodes() -> bool:
    """A GPU's device node exists (Linux): without one, EGL can only offer llvmpipe, and
    ``auto`` need not create a context (which costs time and may print EGL warnings)."""
    import glob
    import os
    import sys

    if not sys.platform.startswith("linux"):
        return False
    return os.path.exists("/dev/nvidiactl") or bool(glob.glob("/dev/dri/renderD*"))


def hardware_gl() -> bool:
    """True when the context runs on a hardware device (not llvmpipe / softpipe / swrast)."""
    if "hardware" not in _state:
        _state["hardware"] = (
            _gpu_device_nodes() and gl_available() and not is_software(gl_info()["GL_RENDERER"])
        )
    return _state["hardware"]


def shader_source(name: str, defines: dict[str, object] | None = None) -> str:
    """A ``shaders/*.glsl`` file, with ``#define``s inserted after its ``#version`` line."""
    folder = resources.files("vomkit.gl").joinpath("shaders")
    text = folder.joinpath(name).read_text()
    version, _, body = text.partition("\n")
    if not version.startswith("#version"):
        raise ValueError(f"shader {name} must start with a #version line")
    # '#include "file.glsl"' (one level): GLSL has no includes of its own.
    body = _INCLUDE.sub(lambda m: folder.joinpath(m.group(1)).read_text(), body)
    lines = [f"#define {k} {v}" for k, v in (defines or {}).items()]
    return "\n".join([version, *lines, body])
