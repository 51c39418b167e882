"""A Scene: every parameter of a rendering, saved as JSON so it re-renders exactly.

The same JSON is written by ``vomkit render --save-scene`` and the viewer, and read by
``vomkit render --scene``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .camera import Camera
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
#: Keys of version 1 scene files, read as their version 2 names.
_V1_KEYS = {"raycast": "raycast_params", "shading": "lighting"}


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
        volume, labels: paths of the scan and its label map (None: the built-in phantom /
            no labels); informative, a path given on the command line wins.
        transfer_function: a preset name, ``"auto"``, or a TransferFunction.
        shift: window/level shift in data units added to the transfer function's own.
        size: (width, height) in pixels.
        camera: the orbit camera.
        raycast_params: ray sampling, opacity threshold, early termination.
        lighting: Phong lighting of the ray-cast samples.
        vicinity: vicinity shading (eq. 5-7) and its occlusion operator.
        halo: halos (eq. 9-10).
        background: R,G,B in [0, 1].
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

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", parse_size(self.size))
        object.__setattr__(self, "background", parse_color(self.background, "background"))
        try:
            object.__setattr__(self, "shift", float(self.shift))
        except (TypeError, ValueError):
            raise ParameterError(f"shift must be a number, got {self.shift!r}") from None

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
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str = "scene") -> Scene:
        if not isinstance(d, dict):
            raise VomkitError(f"{source}: a scene must be a JSON object")
        d = dict(d)
        version = d.pop("vomkit_scene", None)
        if version not in (None, 1, SCENE_VERSION):
            raise VomkitError(f"{source}: unsupported scene version {version!r}")
        if version != SCENE_VERSION:  # version 1, or unversioned: its keys may be the old ones
            d = {_V1_KEYS.get(k, k): v for k, v in d.items()}
        known = {
            "volume", "labels", "transfer_function", "shift", "size", "camera",
            "raycast_params", "lighting", "vicinity", "halo", "background",
        }  # fmt: skip
        unknown = set(d) - known
        if unknown:
            raise VomkitError(f"{source}: unknown scene keys {sorted(unknown)}")
        kw: dict[str, Any] = {}
        try:
            for key in ("volume", "labels", "shift", "size", "background"):
                if key in d:
                    kw[key] = d[key]
            if "transfer_function" in d:
                tf = d["transfer_function"]
                kw["transfer_function"] = (
                    TransferFunction.from_dict(tf, source=source)
                    if isinstance(tf, dict)
                    else str(tf)
                )
            if "camera" in d:
                if not isinstance(d["camera"], dict):
                    raise ParameterError("camera must be a JSON object")
                cam = dict(d["camera"])
                if isinstance(cam.get("pan"), list):
                    cam["pan"] = tuple(cam["pan"])
                kw["camera"] = Camera(**cam)
            for key, klass in (
                ("raycast_params", RaycastParams),
                ("lighting", LightingParams),
                ("vicinity", VicinityParams),
                ("halo", HaloParams),
            ):
                if key in d:
                    kw[key] = klass.from_dict(d[key])
            return cls(**kw)
        except (ParameterError, TypeError, ValueError) as e:
            raise VomkitError(f"{source}: {e}") from None

    def replace(self, **changes: Any) -> Scene:
        """A copy with ``changes`` (field names; ``raycast`` and ``shading``, the names of the
        previous release, are read as ``raycast_params`` and ``lighting`` with a warning)."""
        for old, new in _V1_KEYS.items():
            if old in changes:
                _deprecated(f"Scene.replace({old}=...)", f"{new}=...")
                changes[new] = changes.pop(old)
        return replace(self, **changes)

    @property
    def raycast(self) -> RaycastParams:
        """Deprecated name of :attr:`raycast_params`."""
        _deprecated("Scene.raycast", "Scene.raycast_params")
        return self.raycast_params

    @property
    def shading(self) -> LightingParams:
        """Deprecated name of :attr:`lighting`."""
        _deprecated("Scene.shading", "Scene.lighting")
        return self.lighting


def _deprecated(old: str, new: str) -> None:
    import warnings

    warnings.warn(f"{old} is deprecated; use {new}", DeprecationWarning, stacklevel=3)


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
