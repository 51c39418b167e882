"""3D Slicer volume properties: ``.vp`` files and ``presets.xml`` -> TransferFunction.

A ``.vp`` file (Slicer's vtkMRMLVolumePropertyStorageNode) is nine lines: interpolation,
shade, ambient, diffuse, specular, specular power, then three VTK function strings, each a
count of the numbers that follow and the numbers: scalar opacity ``"N v a v a ..."``,
gradient opacity (same form) and color ``"N v r g b ..."``. Slicer's ``presets.xml`` holds
``<VolumeProperty name=... scalarOpacity=... colorTransfer=... .../>`` elements with the
same strings as attributes.

VTK's scalar opacity is per unit distance in world units (1 mm by default); vomkit's is per
voxel of the finest axis, the same for 1 mm voxels. The gradient opacity is not used.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from .errors import VomkitError
from .transfer import TransferFunction


@dataclass(frozen=True)
class SlicerShading:
    """The shading a Slicer volume property asks for (Phong coefficients as VTK has them)."""

    shade: bool
    ambient: float
    diffuse: float
    specular: float
    specular_power: float


@dataclass(frozen=True)
class SlicerVolumeProperty:
    transfer_function: TransferFunction
    shading: SlicerShading | None


def _function(text: str, width: int, what: str, source: str) -> tuple[tuple[float, ...], ...]:
    try:
        numbers = [float(v) for v in text.split()]
    except ValueError:
        raise VomkitError(f"{source}: {what} is not a list of numbers") from None
    if not numbers:
        raise VomkitError(f"{source}: {what} is empty")
    count, values = int(numbers[0]), numbers[1:]
    if count != len(values) or count == 0 or count % width:
        raise VomkitError(
            f"{source}: {what} announces {count} numbers, has {len(values)} "
            f"(expected a multiple of {width})"
        )
    points = [tuple(values[i : i + width]) for i in range(0, count, width)]
    # Slicer points may repeat a value (a step); keep them in order, clamp colors to [0, 1].
    return tuple((p[0], *(min(max(c, 0.0), 1.0) for c in p[1:])) for p in points)


def _property(
    scalar_opacity: str, color_transfer: str, name: str, source: str, shading_fields
) -> SlicerVolumeProperty:
    opacity = _function(scalar_opacity, 2, "the scalar opacity", source)
    color = _function(color_transfer, 4, "the color transfer", source)
    try:
        tf = TransferFunction(
            color_points=color,
            opacity_points=opacity,
            name=name,
            description=f"3D Slicer volume property from {source}",
        )
    except VomkitError as exc:
        raise VomkitError(f"{source}: {exc}") from None
    shading = None
    try:
        shade, ambient, diffuse, specular, power = (float(v) for v in shading_fields)
        shading = SlicerShading(bool(shade), ambient, diffuse, specular, power)
    except (TypeError, ValueError):
        pass  # shading is optional; the transfer function is what matters
    return SlicerVolumeProperty(tf, shading)


def read_vp(path: str | Path) -> SlicerVolumeProperty:
    """Read a Slicer ``.vp`` file."""
    p = Path(path)
    lines = [line.strip() for line in _read_text(p).splitlines() if line.strip()]
    if len(lines) < 9:
        raise VomkitError(f"{p}: a Slicer .vp file has 9 lines, this one has {len(lines)}")
    return _property(lines[6], lines[8], p.stem, str(p), lines[1:6])


def read_presets_xml(path: str | Path, name: str | None = None) -> SlicerVolumeProperty:
    """The ``VolumeProperty`` called ``name`` in a Slicer presets XML (the only one if None)."""
    p = Path(path)
    try:
        root = ET.fromstring(_read_text(p))
    except ET.ParseError as exc:
        raise VomkitError(f"{p}: not valid XML ({exc})") from None
    elements = [e for e in root.iter() if e.tag == "VolumeProperty"]
    if not elements:
        raise VomkitError(f"{p}: no <VolumeProperty> elements (not a Slicer presets file)")
    names = [e.get("name", f"preset {i}") for i, e in enumerate(elements)]
    if name is None:
        if len(elements) > 1:
            raise VomkitError(f"{p}: holds {len(elements)} presets; pick one with --tf-name "
                              f"({', '.join(names)})")  # fmt: skip
        chosen = elements[0]
    else:
        matches = [e for e, n in zip(elements, names, strict=True) if n.lower() == name.lower()]
        if not matches:
            raise VomkitError(f"{p}: no preset named {name!r} (presets: {', '.join(names)})")
        chosen = matches[0]
    for attribute in ("scalarOpacity", "colorTransfer"):
        if chosen.get(attribute) is None:
            raise VomkitError(f"{p}: preset {chosen.get('name')!r} has no {attribute}")
    fields = [chosen.get(k) for k in ("shade", "ambient", "diffuse", "specular", "specularPower")]
    return _property(
        chosen.get("scalarOpacity", ""),
        chosen.get("colorTransfer", ""),
        chosen.get("name", p.stem),
        str(p),
        fields,
    )


def _read_text(p: Path) -> str:
    try:
        return p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise VomkitError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise VomkitError(f"{p}: cannot read ({exc.__class__.__name__})") from None
