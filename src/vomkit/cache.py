"""A cache on disk for what vomkit computes and can compute again: the built-in phantom.

The folder is ``$VOMKIT_CACHE_DIR``, else ``$XDG_CACHE_HOME/vomkit``, else ``~/.cache/vomkit``;
``VOMKIT_CACHE_DIR=none`` turns the cache off. It is best-effort: a folder that cannot be
written, or an entry that cannot be read, only costs the time of computing again. Entries are
written to a temporary file and renamed, so a reader never sees half of one.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

OFF = "none"
_SCRATCH: dict[str, str] = {}  # cache_subdir's folders of this process when the cache is off


def cache_dir() -> Path | None:
    """The cache folder, or None when ``VOMKIT_CACHE_DIR`` is ``none``."""
    env = os.environ.get("VOMKIT_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in (OFF, "") else Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "vomkit"


def cache_subdir(name: str) -> Path:
    """The cache's folder ``name``, created; where the cache is off or cannot be written, a
    folder ``vomkit-<name>-*`` of this process (one per name), removed at exit."""
    root = cache_dir()
    if root is not None:
        try:
            (root / name).mkdir(parents=True, exist_ok=True)
            return root / name
        except OSError:
            pass
    if name not in _SCRATCH:
        _SCRATCH[name] = tempfile.mkdtemp(prefix=f"vomkit-{name}-")
        atexit.register(shutil.rmtree, _SCRATCH[name], True)
    return Path(_SCRATCH[name])


def source_digest(*parts: bytes | str) -> str:
    """A short key for what an entry depends on (a module's source, numpy's version, ...)."""
    h = hashlib.sha256()
    for p in parts:
        h.update(p.encode() if isinstance(p, str) else p)
        h.update(b"\0")
    return h.hexdigest()[:16]


def cached_arrays(
    name: str,
    digest: str,
    compute: Callable[[], dict[str, np.ndarray]],
    valid: Callable[[dict[str, np.ndarray]], bool],
) -> dict[str, np.ndarray]:
    """The arrays of entry ``name`` made by code with key ``digest``: read from the cache when
    ``valid`` accepts them, else computed and stored there (replacing entries of ``name``
    with another key)."""
    folder = cache_dir()
    if folder is None:
        return compute()
    path = folder / f"{name}-{digest}.npz"
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
        if valid(arrays):
            return arrays
    except FileNotFoundError:
        pass
    except Exception:  # noqa: BLE001 - unreadable or damaged (zip, npy, keys): build again
        pass
    arrays = compute()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}-", suffix=".npz.tmp")
        try:
            with os.fdopen(fd, "wb") as out:
                np.savez(out, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        for old in folder.glob(f"{name}-*.npz"):
            if old != path:
                old.unlink(missing_ok=True)
    except OSError:  # a read-only or full disk: the cache is best-effort
        pass
    return arrays
