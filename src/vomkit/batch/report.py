"""A batch's records: ``results.csv`` (one row a case) and the ``index.html`` contact sheet.

Both are written atomically (a temporary file, then a rename); ``results.csv`` is merged with
the rows of an earlier run, so an interrupted batch loses nothing it had finished.
"""

from __future__ import annotations

import csv
import hashlib
import html
import io
import json
from pathlib import Path

from ..outputs import write_text_atomic
from ..scene import Scene

RESULTS = "results.csv"
INDEX = "index.html"
COLUMNS = (
    "case", "status", "message", "scan", "labels", "outputs", "scene_hash", "scan_hash",
    "load_s", "raycast_s", "effects_s", "seconds", "worker", "cast",
)  # fmt: skip


def scene_hash(scene: Scene, **extra) -> str:
    """16 hex digits of SHA-256 over the scene (without its volume and label paths) and
    ``extra`` (views, figure, structures): equal hashes, equal images."""
    d = scene.replace(volume=None, labels=None).to_dict()
    text = json.dumps({"scene": d, **extra}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_results(outdir: Path) -> dict[str, dict]:
    """The rows of ``outdir/results.csv`` by case (empty when there is none)."""
    path = Path(outdir) / RESULTS
    try:
        text = path.read_text()
    except FileNotFoundError:
        return {}
    return {row["case"]: row for row in csv.DictReader(io.StringIO(text)) if row.get("case")}


def write_results(outdir: Path, rows: dict[str, dict]) -> Path:
    """Write ``rows`` (by case, in order) as ``outdir/results.csv``, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows.values():
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in COLUMNS})
    path = Path(outdir) / RESULTS
    write_text_atomic(path, buf.getvalue())
    return path


_STYLE = """
body { font-family: sans-serif; margin: 1em; }
.case { display: inline-block; vertical-align: top; margin: 0.4em; padding: 0.4em;
        border: 1px solid #ccc; border-radius: 4px; max-width: 90vw; }
.case img { width: 160px; height: auto; margin: 2px; image-rendering: auto; }
.case img.figure { width: 400px; }
.error { background: #fee; color: #900; width: 160px; }
h2 { font-size: 0.95em; margin: 0 0 0.3em 0; }
"""


def contact_sheet(rows: dict[str, dict], title: str = "vomkit batch") -> str:
    """The HTML of a page of thumbnails, one box a case; links are relative (no server)."""
    ok = sum(r.get("status") == "ok" for r in rows.values())
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p>{ok} of {len(rows)} cases rendered; details in <a href="{RESULTS}">{RESULTS}</a>.</p>',
    ]
    for case, row in rows.items():
        name = html.escape(case)
        if row.get("status") != "ok":
            message = html.escape(row.get("message") or "failed")
            parts.append(f'<div class="case error"><h2>{name}</h2><p>{message}</p></div>')
            continue
        images = []
        for out in filter(None, (row.get("outputs") or "").split(";")):
            src = html.escape(out, quote=True)
            kind = ' class="figure"' if out.endswith("-figure.png") else ""
            images.append(f'<a href="{src}"><img{kind} src="{src}" alt="{src}" loading="lazy"></a>')
        parts.append(f'<div class="case"><h2>{name}</h2>{"".join(images)}</div>')
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_contact_sheet(outdir: Path, rows: dict[str, dict]) -> Path:
    path = Path(outdir) / INDEX
    write_text_atomic(path, contact_sheet(rows))
    return path
