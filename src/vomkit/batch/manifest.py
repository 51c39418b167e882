"""The cases of a batch: a CSV manifest (one row a case) or a glob of scans.

A manifest has a ``scan`` column and, optionally, ``labels``, ``scene``, ``structures`` and
``out``; relative paths are read against the manifest's folder. A case's ``out`` names its
images in the output folder (default: the scan's name, made unique).
"""

from __future__ import annotations

import csv
import glob
import os
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import ParameterError
from ..io import remote

COLUMNS = ("scan", "labels", "scene", "structures", "out")
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


@dataclass(frozen=True, kw_only=True)
class Case:
    """One scan to render.

    Attributes:
        name: the case's name in ``results.csv`` and its images' file names (letters, digits,
            ``._-``; unique within a batch).
        scan: path (or fsspec URL a reader understands) of the volume.
        labels: path of its label map, or None.
        scene: path of this case's scene JSON (None: the batch's scene).
        structures: label ids or names (``ID[,ID...]``) for vicinity shading and halos, or
            None for the scene's own.
    """

    name: str
    scan: str
    labels: str | None = None
    scene: str | None = None
    structures: str | None = None

    def __post_init__(self) -> None:
        if not self.name or _SAFE.search(self.name) or self.name.startswith("."):
            raise ParameterError(f"case name {self.name!r}: use letters, digits, '.', '_', '-'")
        if not self.scan:
            raise ParameterError(f"case {self.name}: no scan")


def case_name(scan: str) -> str:
    """A file-name-safe name from a scan's path: ``scans/p01.nii.gz`` -> ``p01``."""
    base = os.path.basename(str(scan).rstrip("/\\")) or "case"
    for suffix in (".nii.gz", ".seg.nrrd", ".nhdr", ".nrrd", ".nii", ".npy", ".mha", ".mhd"):
        if base.lower().endswith(suffix) and len(base) > len(suffix):
            base = base[: -len(suffix)]
            break
    return _SAFE.sub("_", base).lstrip(".") or "case"


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for name in names:
        n = seen.get(name, 0)
        seen[name] = n + 1
        out.append(name if n == 0 else f"{name}-{n + 1}")
    if len(set(out)) != len(out):
        raise ParameterError("case names collide; give each row its own 'out'")
    return out


def _resolve(folder: Path, value: str) -> str:
    if "://" in value or os.path.isabs(value):
        return value
    return str(folder / value)


def read_manifest(path: str | Path) -> list[Case]:
    """The cases of a CSV manifest; errors name the file and the row."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise ParameterError(f"{p}: no such manifest") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"{p}: cannot read the manifest ({e.__class__.__name__})") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows:
        raise ParameterError(f"{p}: the manifest is empty (expected a header with 'scan')")
    header = [h.strip().lower() for h in rows[0]]
    unknown = [h for h in header if h not in COLUMNS]
    if unknown:
        raise ParameterError(f"{p}: unknown column {unknown[0]!r} (columns: {', '.join(COLUMNS)})")
    if "scan" not in header:
        raise ParameterError(f"{p}: no 'scan' column (columns: {', '.join(COLUMNS)})")
    if len(set(header)) != len(header):
        raise ParameterError(f"{p}: a column is named twice")
    folder = p.parent
    found = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) > len(header):
            raise ParameterError(f"{p}, line {line}: {len(row)} cells for {len(header)} columns")
        cells = {h: (row[i].strip() if i < len(row) else "") for i, h in enumerate(header)}
        if not cells["scan"]:
            raise ParameterError(f"{p}, line {line}: no scan")
        found.append((line, cells))
    if not found:
        raise ParameterError(f"{p}: the manifest lists no case")
    names = _unique([c.get("out") or case_name(c["scan"]) for _, c in found])
    cases = []
    for (line, c), name in zip(found, names, strict=True):
        try:
            cases.append(
                Case(
                    name=name,
                    scan=_resolve(folder, c["scan"]),
                    labels=_resolve(folder, c["labels"]) if c.get("labels") else None,
                    scene=_resolve(folder, c["scene"]) if c.get("scene") else None,
                    structures=c.get("structures") or None,
                )
            )
        except ParameterError as e:
            raise ParameterError(f"{p}, line {line}: {e}") from None
    return cases


def glob_cases(pattern: str) -> list[Case]:
    """One case per file (or folder) matching ``pattern`` (a path or a URL), sorted."""
    paths = sorted(
        remote.glob(pattern) if remote.is_url(pattern) else glob.glob(pattern, recursive=True)
    )
    if not paths:
        raise ParameterError(f"{pattern!r}: no scan matches")
    names = _unique([case_name(s) for s in paths])
    return [Case(name=n, scan=s) for n, s in zip(names, paths, strict=True)]


def read_cases(source: str) -> list[Case]:
    """A manifest (``.csv``) or a glob of scans."""
    if source.lower().endswith(".csv"):
        return read_manifest(source)
    return glob_cases(source)


def scan_fingerprint(case: Case) -> str:
    """``size:mtime`` of the scan and labels files (folders: of their files), or ``?``.

    Cheap and enough for ``--resume``: a changed or replaced file changes its mtime.
    """
    parts = []
    for path in (case.scan, case.labels):
        if path is None:
            continue
        parts.append(file_stamp(path))
    return "|".join(parts)


def file_stamp(path: str) -> str:
    """``size:mtime`` of a file or folder; a URL's size and version (``remote.stamp``)."""
    if remote.is_url(path):
        return remote.stamp(path)
    try:
        st = os.stat(path)
    except OSError:
        return "missing"
    if os.path.isdir(path):
        size, mtime = 0, st.st_mtime_ns
        for entry in os.scandir(path):
            if entry.is_file():
                s = entry.stat()
                size += s.st_size
                mtime = max(mtime, s.st_mtime_ns)
        return f"{size}:{mtime}"
    return f"{st.st_size}:{st.st_mtime_ns}"
