"""The NGFF (OME-Zarr) metadata vomkit reads and writes: versions, axes, units, transforms.

Pure functions on the JSON attributes (dicts), no Zarr I/O (:func:`is_ome_zarr` reads a
folder's metadata files only): :mod:`.omezarr` reads with them,
:mod:`.omezarr_write` writes what they build. NGFF 0.4 keeps its metadata in a Zarr v2
group's attributes (``multiscales``, each with its ``version``); 0.5 in a Zarr v3 group's
attributes under ``ome`` (with one ``version``).

The world of an OME-Zarr image is its NGFF physical space (:data:`NGFF_WORLD`): axes
``z, y, x`` are the volume's ``k, j, i`` with their scale and translation in millimetres,
and nothing is flipped, since NGFF states no anatomical orientation.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import LoadError

VERSIONS = ("0.4", "0.5")
SUFFIXES = (".ome.zarr", ".zarr")
ZARR_FORMAT = {"0.4": 2, "0.5": 3}
NGFF_WORLD = (
    "NGFF physical space in mm: axes z, y, x are the volume's k, j, i with their scale and "
    "translation, no flip (NGFF states no anatomical orientation)"
)
# The attribute of vomkit's own that keeps what NGFF cannot say (a rotated or flipped
# affine, the world it is in).
VOMKIT_KEY = "vomkit"
# NGFF's space units (UDUNITS-2 names) in millimetres.
_PREFIXES = {
    "yotta": 24, "zetta": 21, "exa": 18, "peta": 15, "tera": 12, "giga": 9, "mega": 6,
    "kilo": 3, "hecto": 2, "deca": 1, "": 0, "deci": -1, "centi": -2, "milli": -3,
    "micro": -6, "nano": -9, "pico": -12, "femto": -15, "atto": -18, "zepto": -21,
    "yocto": -24,
}  # fmt: skip
UNITS_MM = {f"{p}meter": 10.0 ** (e + 3) for p, e in _PREFIXES.items()}
UNITS_MM.update(angstrom=1e-7, inch=25.4, foot=304.8, yard=914.4, mile=1_609_344.0)
UNITS_MM["parsec"] = 3.0856775814913673e19


def _json(path: Path) -> dict | None:
    try:
        with open(path, encoding="utf-8") as fh:
            value = json.load(fh)
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def is_ome_zarr(path: Path, *, metadata_only: bool = False) -> bool:
    """Whether the folder ``path`` is an OME-Zarr image: ``.zattrs`` with ``multiscales``
    (or a bioformats2raw layout), or ``zarr.json`` with ``ome``, whatever its suffix; or,
    unless ``metadata_only``, a folder named ``*.zarr`` (so that a broken one is read, and
    its problem told, as OME-Zarr)."""
    path = Path(path)
    if not path.is_dir():
        return False
    attrs = _json(path / ".zattrs")
    if attrs is not None and ("multiscales" in attrs or "bioformats2raw.layout" in attrs):
        return True
    meta = _json(path / "zarr.json")
    if meta is not None and isinstance(meta.get("attributes", {}).get("ome"), dict):
        return True
    return not metadata_only and path.name.lower().endswith(SUFFIXES)


@dataclass(frozen=True)
class Axis:
    name: str
    type: str | None
    unit: str | None


@dataclass(frozen=True)
class Multiscale:
    """One ``multiscales`` entry, parsed: its axes, and per level the array path and the
    scale and translation of every axis (dataset's composed with the multiscale-wide)."""

    version: str
    name: str | None
    axes: tuple[Axis, ...]
    paths: tuple[str, ...]
    scales: tuple[tuple[float, ...], ...]
    translations: tuple[tuple[float, ...], ...]


def ngff_version(where: str, attrs: dict) -> tuple[str, dict]:
    """``(version, the dict holding multiscales/labels/image-label)`` of a group's
    attributes; a LoadError for a version vomkit does not read."""
    if isinstance(attrs.get("ome"), dict):
        ome = attrs["ome"]
        version = str(ome.get("version", ""))
        body = ome
    else:
        body = attrs
        entries = attrs.get("multiscales")
        versions = {str(m.get("version", "")) for m in entries or () if isinstance(m, dict)}
        label = attrs.get("image-label")
        if not versions and isinstance(label, dict):
            versions = {str(label.get("version", ""))}
        version = versions.pop() if len(versions) == 1 else ", ".join(sorted(versions))
    if version not in VERSIONS:
        shown = f"version {version}" if version else "no version"
        raise LoadError(
            where,
            f"unknown NGFF {shown} (vomkit reads OME-Zarr {' and '.join(VERSIONS)})",
        )
    return version, body


def _transforms(where: str, items: object, ndim: int) -> tuple[np.ndarray, np.ndarray]:
    """The scale and translation of a ``coordinateTransformations`` list."""
    scale, translation = np.ones(ndim), np.zeros(ndim)
    if items is None:
        return scale, translation
    if not isinstance(items, list):
        raise LoadError(where, "coordinateTransformations is not a list")
    for t in items:
        kind = t.get("type") if isinstance(t, dict) else None
        if kind == "identity":
            continue
        if kind not in ("scale", "translation"):
            raise LoadError(where, f"unsupported coordinate transformation {kind!r}")
        if kind not in t:
            raise LoadError(where, f"a {kind} transformation without values (a 'path' to them)")
        values = t[kind]
        try:
            v = np.array(values, dtype=np.float64)
        except (TypeError, ValueError):
            v = np.array([])
        if v.shape != (ndim,) or not np.isfinite(v).all():
            raise LoadError(where, f"{kind} {values!r} does not give {ndim} finite numbers")
        if kind == "scale":
            if (v <= 0).any():
                raise LoadError(where, f"scale {values!r} must be positive")
            scale, translation = scale * v, translation * v
        else:
            translation = translation + v
    return scale, translation


def parse_axes(where: str, entry: dict) -> tuple[Axis, ...]:
    axes = entry.get("axes")
    if not isinstance(axes, list) or not axes:
        raise LoadError(where, "the multiscale names no axes")
    out = []
    for a in axes:
        if not isinstance(a, dict) or not isinstance(a.get("name"), str):
            raise LoadError(where, f"axis {a!r} is not an object with a name (NGFF 0.4 and up)")
        unit = a.get("unit")
        out.append(Axis(a["name"], a.get("type"), unit if isinstance(unit, str) else None))
    return tuple(out)


def parse_multiscale(where: str, version: str, entry: object) -> Multiscale:
    """A ``multiscales`` entry as a :class:`Multiscale` (transforms composed, not checked
    against each other: see :func:`check_levels`)."""
    if not isinstance(entry, dict):
        raise LoadError(where, "a multiscales entry is not an object")
    axes = parse_axes(where, entry)
    datasets = entry.get("datasets")
    if not isinstance(datasets, list) or not datasets:
        raise LoadError(where, "the multiscale lists no datasets (levels)")
    ms_scale, ms_translation = _transforms(where, entry.get("coordinateTransformations"), len(axes))
    paths, scales, translations = [], [], []
    for d in datasets:
        if not isinstance(d, dict) or not isinstance(d.get("path"), str):
            raise LoadError(where, f"dataset {d!r} names no path")
        s, t = _transforms(f"{where}/{d['path']}", d.get("coordinateTransformations"), len(axes))
        paths.append(d["path"])
        scales.append(tuple(float(v) for v in s * ms_scale))
        translations.append(tuple(float(v) for v in t * ms_scale + ms_translation))
    name = entry.get("name")
    return Multiscale(
        version, name if isinstance(name, str) else None, axes, tuple(paths), tuple(scales),
        tuple(translations),
    )  # fmt: skip


def unit_mm(where: str, axis: Axis) -> tuple[float, bool]:
    """(millimetres per unit of ``axis``, whether the unit was given)."""
    if axis.unit is None:
        return 1.0, False
    factor = UNITS_MM.get(axis.unit.lower())
    if factor is None:
        raise LoadError(
            where, f"axis {axis.name!r} has unit {axis.unit!r}, not a length NGFF names"
        )
    return factor, True


def check_levels(
    where: str, shapes: Sequence[tuple[int, int, int]], scales: Sequence, translations: Sequence
) -> None:
    """Refuse levels that do not refine level 0: each coarser level's voxels no smaller
    (scale >= level 0's), covering the same box within half a voxel at its start and one
    voxel at its end (the halving of an odd size). ``scales``/``translations`` per level in
    mm along (z, y, x)."""
    s0, t0 = np.asarray(scales[0]), np.asarray(translations[0])
    start0 = t0 - s0 / 2
    end0 = t0 + s0 * (np.asarray(shapes[0]) - 0.5)
    for n in range(1, len(shapes)):
        s, t = np.asarray(scales[n]), np.asarray(translations[n])
        start, end = t - s / 2, t + s * (np.asarray(shapes[n]) - 0.5)
        tol = 1e-6 * np.maximum(np.abs(end0 - start0), 1e-12)
        bad = (
            (s < s0 * (1 - 1e-6))
            | (np.abs(start - start0) > s / 2 + tol)
            | (np.abs(end - end0) > s + tol)
        )
        if bad.any():
            axis = "zyx"[int(np.flatnonzero(bad)[0])]
            a = "zyx".index(axis)
            raise LoadError(
                where,
                f"level {n} is not a refinement of level 0 covering the same box: along "
                f"{axis} its voxels of {s[a]:g} mm span {start[a]:g} .. {end[a]:g} mm, level "
                f"0's of {s0[a]:g} mm span {start0[a]:g} .. {end0[a]:g} mm",
            )


def level_affine(scale_zyx: Sequence[float], translation_zyx: Sequence[float]) -> np.ndarray:
    """The voxel-to-world affine ``(i, j, k, 1) -> (x, y, z, 1)`` of NGFF's scale and
    translation along ``(z, y, x)`` (mm): no rotation, no flip."""
    affine = np.eye(4)
    affine[[0, 1, 2], [0, 1, 2]] = np.asarray(scale_zyx, dtype=np.float64)[::-1]
    affine[:3, 3] = np.asarray(translation_zyx, dtype=np.float64)[::-1]
    return affine


def axis_dicts(units: str = "millimeter") -> list[dict]:
    return [{"name": n, "type": "space", "unit": units} for n in "zyx"]


def multiscale_entry(
    version: str, name: str, scales: Sequence, translations: Sequence, paths: Sequence[str],
    method: str,
) -> dict:  # fmt: skip
    """One ``multiscales`` entry for levels along ``(z, y, x)`` in mm."""
    datasets = [
        {
            "path": p,
            "coordinateTransformations": [
                {"type": "scale", "scale": [float(v) for v in s]},
                {"type": "translation", "translation": [float(v) for v in t]},
            ],
        }
        for p, s, t in zip(paths, scales, translations, strict=True)
    ]
    entry: dict = {
        "name": name,
        "axes": axis_dicts(),
        "datasets": datasets,
        "type": method,
        "metadata": {"description": f"2x2x2 {method} of the level above", "method": "vomkit"},
    }
    if version == "0.4":
        entry = {"version": version, **entry}
    return entry


def image_attributes(version: str, multiscale: dict, extra: dict | None = None) -> dict:
    """A group's attributes for one multiscale image (``extra``: more NGFF keys such as
    ``image-label``, beside ``multiscales``)."""
    body = {"multiscales": [multiscale], **(extra or {})}
    if version == "0.4":
        return body
    return {"ome": {"version": version, **body}}


def labels_group_attributes(version: str, names: Sequence[str]) -> dict:
    body = {"labels": list(names)}
    return body if version == "0.4" else {"ome": {"version": version, **body}}


def image_label(version: str, structures: Sequence) -> dict:
    """NGFF's ``image-label`` for ``structures``: colors (RGBA 0-255) and names. Every id
    has a color entry; one without a color has no ``rgba`` (which NGFF makes optional)."""
    colors = [
        {"label-value": int(s.id)}
        | ({} if s.color is None else {"rgba": [int(round(c * 255)) for c in s.color] + [255]})
        for s in structures
    ]
    body: dict = {
        "colors": colors,
        "properties": [{"label-value": int(s.id), "name": s.name} for s in structures],
        "source": {"image": "../../"},
    }
    if version == "0.4":
        body = {"version": version, **body}
    return body


def parse_image_label(where: str, body: dict) -> list:
    """The :class:`~vomkit.volume.Structure` s an ``image-label`` names: every label value
    with a color or properties; the name from ``name`` (else ``label-name``, ``class``,
    else ``label <id>``), the color from ``rgba`` (0-255)."""
    from ..volume import Structure

    info = body.get("image-label")
    if not isinstance(info, dict):
        return []
    names: dict[int, str] = {}
    colors: dict[int, tuple[float, float, float]] = {}
    for p in info.get("properties") or ():
        if isinstance(p, dict) and _label_value(p) is not None:
            for key in ("name", "label-name", "label_name", "class"):
                if isinstance(p.get(key), str) and p[key]:
                    names[_label_value(p)] = p[key]  # type: ignore[index]
                    break
    for c in info.get("colors") or ():
        value = _label_value(c) if isinstance(c, dict) else None
        rgba = c.get("rgba") if isinstance(c, dict) else None
        if value is None or not isinstance(rgba, list) or len(rgba) < 3:
            continue
        try:
            rgb = tuple(min(max(float(v) / 255.0, 0.0), 1.0) for v in rgba[:3])
        except (TypeError, ValueError):
            raise LoadError(where, f"label color {rgba!r} is not numbers") from None
        colors[value] = rgb  # type: ignore[assignment]
    ids = sorted((set(names) | set(colors)) - {0})
    return [Structure(id=i, name=names.get(i, f"label {i}"), color=colors.get(i)) for i in ids]


def _label_value(entry: dict) -> int | None:
    v = entry.get("label-value")
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return int(v) if float(v).is_integer() and v >= 0 else None
