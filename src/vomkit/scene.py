"""A Scene: every parameter of a rendering, saved as JSON so it re-renders exactly.

The same JSON is written by ``vomkit render --save-scene`` and the viewer, and read by
``vomkit render --scene``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .camera import Camera
from .crop import Crop, parse_crop
from .errors import ParameterError, VomkitError
from .params import (
    Color,
    HaloParams,
    LightingParams,
    RaycastParams,
    VicinityParams,
    parse_color,
)
from .transfer import TransferFunction, resolve_transfer_function

SCENE_VERSION = 2


def parse_size(text: str | tuple | list) -> tuple[int, int]:
    """``"512x384"`` (width x height) or a pair -> (width, height)."""
    try:
        if isinstance(text, str):
            w, h = text.lower().split("x")
        else:
            w, h = text
        size = (int(w), int(h))
    except (ValueError, TypeError):
        raise ParameterError(f"size must be WIDTHxHEIGHT, e.g. 512x512, got {text!r}") from None
    if not (1 <= size[0] <= 8192 and 1 <= size[1] <= 8192):
        raise ParameterError(f"size must be between 1x1 and 8192x8192, got {text!r}")
    return size


@dataclass(frozen=True, kw_only=True)
class Scene:
    """Everything but the data: what to render and how.

    Attributes:
        volume, labels: paths of the scan and its label map, or a built-in scan as
            ``vomkit:NAME`` (None: none recorded, and the command line shows its default
            scan, ``vomkit:cta-aorta``; no labels); informative, a path given on the
            command line wins.
        transfer_function: a preset name, ``"auto"``, or a TransferFunction.
        shift: window/level shift in data units added to the transfer function's own.
        size: (width, height) in pixels.
        camera: the orbit camera.
        raycast_params: ray sampling, opacity threshold, early termination.
        lighting: Phong lighting of the ray-cast samples.
        vicinity: vicinity shading (eq. 5-7) and its occlusion operator.
        halo: halos (eq. 9-10).
        background: R,G,B in [0, 1].
        crop: None (the whole volume) or the crop box ``(x0, x1, y0, y1, z0, z1)`` in the
            volume's world frame (RAS+ mm, as 3D Slicer's ROI; ``vomkit.crop`` says why and
            gives the full extent, ``crop_bounds``): outside it, space is empty for the ray
            caster and every effect. JSON: ``"crop"``, six numbers or null (absent: null).
    """

    volume: str | None = None
    labels: str | None = None
    transfer_function: str | TransferFunction = "auto"
    shift: float = 0.0
    size: tuple[int, int] = (512, 512)
    camera: Camera = field(default_factory=Camera)
    raycast_params: RaycastParams = field(default_factory=RaycastParams)
    lighting: LightingParams = field(default_factory=LightingParams)
    vicinity: VicinityParams = field(default_factory=VicinityParams)
    halo: HaloParams = field(default_factory=HaloParams)
    background: Color = (1.0, 1.0, 1.0)
    crop: Crop | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", parse_size(self.size))
        object.__setattr__(self, "crop", parse_crop(self.crop))
        object.__setattr__(self, "background", parse_color(self.background, "background"))
        try:
            shift = float(self.shift)
        except (TypeError, ValueError, OverflowError):
            shift = float("nan")
        if isinstance(self.shift, bool) or not math.isfinite(shift):
            raise ParameterError(f"shift must be a finite number, got {self.shift!r}")
        object.__setattr__(self, "shift", shift)
        for key in ("volume", "labels"):
            if getattr(self, key) is not None and not isinstance(getattr(self, key), str):
                raise ParameterError(f"{key} must be a path or null, got {getattr(self, key)!r}")

    def resolve_tf(self, data) -> TransferFunction:
        tf = resolve_transfer_function(self.transfer_function, data)
        return tf.with_shift(tf.shift + self.shift) if self.shift else tf

    def to_dict(self) -> dict[str, Any]:
        tf = self.transfer_function
        return {
            "vomkit_scene": SCENE_VERSION,
            "volume": self.volume,
            "labels": self.labels,
            "transfer_function": tf.to_dict() if isinstance(tf, TransferFunction) else tf,
            "shift": self.shift,
            "size": list(self.size),
            "camera": self.camera.to_dict(),
            "raycast_params": self.raycast_params.to_dict(),
            "lighting": self.lighting.to_dict(),
            "vicinity": self.vicinity.to_dict(),
            "halo": self.halo.to_dict(),
            "background": list(self.background),
            "crop": None if self.crop is None else list(self.crop),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = "scene") -> Scene:
        """A Scene from its JSON object; every key is optional (missing: the default).

        Raises:
            VomkitError: one line, ``"<source>: <key>.<field> <problem>"`` (or
                ``"<source>: <key>: <problem>"``), for any wrong type, value or key.
        """
        if not isinstance(d, dict):
            raise VomkitError(f"{source}: a scene must be a JSON object")
        d = dict(d)
        version = d.pop("vomkit_scene", None)
        if isinstance(version, bool) or version not in (None, SCENE_VERSION):
            raise VomkitError(f"{source}: unsupported scene version (vomkit_scene) {version!r}")
        written = {k: k for k in d}  # each key as the file spells it, for messages
        known = {
            "volume", "labels", "transfer_function", "shift", "size", "camera",
            "raycast_params", "lighting", "vicinity", "halo", "background", "crop",
        }  # fmt: skip
        unknown = set(d) - known
        if unknown:
            raise VomkitError(f"{source}: unknown scene keys {sorted(unknown)}")
        kw: dict[str, Any] = {}
        if "transfer_function" in d:
            tf = d["transfer_function"]
            if isinstance(tf, dict):
                where = f"{source}: {written['transfer_function']}"
                kw["transfer_function"] = TransferFunction.from_dict(tf, source=where)
            elif isinstance(tf, str):
                kw["transfer_function"] = tf
            else:
                raise VomkitError(
                    f"{source}: transfer_function must be a preset name or a transfer function "
                    f"object, got {tf!r}"
                )
        groups = (
            ("camera", Camera, _camera),
            ("raycast_params", RaycastParams, RaycastParams.from_dict),
            ("lighting", LightingParams, LightingParams.from_dict),
            ("vicinity", VicinityParams, VicinityParams.from_dict),
            ("halo", HaloParams, HaloParams.from_dict),
        )
        for key, klass, build in groups:
            if key in d:
                try:
                    kw[key] = build(d[key])
                except (ParameterError, TypeError, ValueError) as e:
                    message = _in_group(written[key], str(e), {f.name for f in fields(klass)})
                    raise VomkitError(f"{source}: {message}") from None
        if d.get("crop") is not None and not isinstance(d["crop"], list):
            raise VomkitError(
                f"{source}: crop must be a list of six numbers [x0, x1, y0, y1, z0, z1] (mm) "
                f"or null, got {d['crop']!r}"
            )
        try:
            for key in ("volume", "labels", "shift", "size", "background", "crop"):
                if key in d:
                    kw[key] = d[key]
            return cls(**kw)
        except (ParameterError, TypeError, ValueError) as e:
            raise VomkitError(f"{source}: {e}") from None

    def replace(self, **changes: Any) -> Scene:
        """A copy with ``changes`` (field names)."""
        return replace(self, **changes)


def _camera(d: Any) -> Camera:
    if not isinstance(d, dict):
        raise ParameterError(f"must be a JSON object, got {d!r}")
    unknown = set(d) - {f.name for f in fields(Camera)}
    if unknown:
        raise ParameterError(f"unknown keys {sorted(unknown)}")
    cam = dict(d)
    if isinstance(cam.get("pan"), list):
        cam["pan"] = tuple(cam["pan"])
    return Camera(**cam)


def _in_group(key: str, message: str, names: set[str]) -> str:
    """A parameter group's message naming the group: ``size_px must`` -> ``halo.size_px must``.

    ``key``: the group's key as the file spells it; ``names``: the group's fields. Messages
    that already start with the group's name (``halo color: ...``, ``camera zoom must ...``)
    are kept; others get ``key: `` in front.
    """
    first = message.split(" ", 1)[0]
    if first in names:
        return f"{key}.{message}"
    if first in (key, key.split("_")[0]):
        return message
    return f"{key}: {message}"


def load_scene(path: str | Path) -> Scene:
    """Read a scene file (``vomkit render --save-scene``, the viewer's "save scene")."""
    from .jsonio import read_json

    return Scene.from_dict(read_json(path, "scene file"), source=str(Path(path)))


def scene_json(scene: Scene) -> str:
    """The text :func:`save_scene` writes: what ``vomkit render --scene`` reads."""
    return json.dumps(scene.to_dict(), indent=1) + "\n"


def save_scene(scene: Scene, path: str | Path) -> None:
    from .outputs import write_text_atomic

    write_text_atomic(Path(path), scene_json(scene))
