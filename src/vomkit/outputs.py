"""Writing outputs completely or not at all: write to a temporary file, then rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from .errors import VomkitError


def _part_affixes(path: Path) -> tuple[str, str]:
    """The prefix and suffix of the temporary names :func:`write_atomic` writes ``path`` under:
    ``.NAME.XXXXXXXX.part.SUFFIX`` beside it."""
    return f".{path.name}.", ".part" + path.suffix


def write_atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then move it into place.

    On any failure the temporary file is removed and ``path`` is left as it was. A process
    killed meanwhile leaves its temporary file (hidden, ``.NAME.XXXXXXXX.part.SUFFIX``):
    :func:`remove_partial` clears them.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise VomkitError(f"{path}: the folder {parent} does not exist")
    prefix, suffix = _part_affixes(path)
    fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def remove_partial(paths) -> int:
    """Remove the temporary files :func:`write_atomic` left beside each of ``paths`` (a
    process killed while writing); returns how many it removed. Each folder is listed once."""
    wanted: dict[Path, set[str]] = {}
    for path in paths:
        path = Path(path)
        wanted.setdefault(path.parent if str(path.parent) else Path("."), set()).add(path.name)
    removed = 0
    for folder, names in wanted.items():
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        for entry in entries:
            if _final_name(entry.name) in names and entry.is_file(follow_symlinks=False):
                try:
                    os.unlink(entry.path)
                    removed += 1
                except OSError:
                    pass
    return removed


def _final_name(name: str) -> str | None:
    """``NAME`` of a temporary name ``.NAME.XXXXXXXX.part.SUFFIX``, else None."""
    if not name.startswith(".") or ".part." not in name:
        return None
    stem, _, suffix = name[1:].rpartition(".part")
    final = stem[:-9]  # "." and mkstemp's 8 random characters
    if len(stem) < 10 or stem[-9] != "." or Path(final).suffix != suffix:
        return None
    return final


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def is_complete_png(path: Path) -> bool:
    """Whether ``path`` holds a whole PNG: the signature, an image header chunk first and
    the end chunk last (what a write cut short lacks); the pixels are not decoded."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
            fh.seek(0, os.SEEK_END)
            if fh.tell() < 8 + 25 + 12:
                return False
            fh.seek(-12, os.SEEK_END)
            tail = fh.read(12)
    except OSError:
        return False
    return head[:8] == _PNG_SIGNATURE and head[8:16] == b"\x00\x00\x00\rIHDR" and tail == _PNG_IEND


def write_text_atomic(path: Path, text: str) -> None:
    write_atomic(path, lambda p: p.write_text(text))


def _png_image(image):
    import numpy as np
    from PIL import Image

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        arr = (np.clip(arr, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    return Image.fromarray(arr)


def write_png(path: Path, image) -> None:
    """Write an (H, W, 3) float image in [0, 1] (or uint8) as PNG, atomically."""
    img = _png_image(image)
    write_atomic(Path(path), lambda p: img.save(p, format="PNG"))


def png_bytes(image) -> bytes:
    """The bytes :func:`write_png` would write for ``image`` (for a browser download)."""
    import io

    buf = io.BytesIO()
    _png_image(image).save(buf, format="PNG")
    return buf.getvalue()
