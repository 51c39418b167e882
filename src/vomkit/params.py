"""Parameters of each stage: frozen, keyword-only, validated dataclasses that serialize to JSON.

Units and typical ranges are in each docstring. Change one with ``dataclasses.replace``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from .errors import ParameterError
from .occlusion.operators import OPERATORS

Color = tuple[float, float, float]
HALO_MODES = ("additive", "blend")
#: Where lighting evaluates Phong's terms (``LightingParams.shade_at``).
SHADE_AT = ("samples", "voxels")


def parse_color(value: Any, what: str = "color") -> Color:
    """A color in any of the forms vomkit reads -> (r, g, b) floats in [0, 1].

    Accepts ``"R,G,B"`` (floats in [0, 1]), ``"#rrggbb"`` (or ``#rrggbbaa``, alpha
    ignored), a sequence of three numbers in [0, 1], or a color picker's
    ``{"r": .., "g": .., "b": ..}`` in 0..255. The command line, the scene files and the
    viewer all read colors through this one function.

    Raises:
        ParameterError: one line naming ``what`` and the value.
    """
    bad = ParameterError(
        f"{what}: bad color {value!r}: expected R,G,B with each in [0, 1], or #rrggbb"
    )
    try:
        if isinstance(value, dict):
            c = tuple(float(value[k]) / 255.0 for k in "rgb")
        elif isinstance(value, str):
            t = value.strip()
            if t.startswith("#"):
                if len(t) not in (7, 9):
                    raise bad
                c = tuple(int(t[i : i + 2], 16) / 255.0 for i in (1, 3, 5))
            else:
                c = tuple(float(v) for v in t.split(","))
        else:
            c = tuple(float(v) for v in value)
    except (TypeError, ValueError, KeyError):
        raise bad from None
    if len(c) != 3 or not all(np.isfinite(c)) or min(c) < 0 or max(c) > 1:
        raise bad
    return c  # type: ignore[return-value]


def _number(obj: Any, name: str, lo: float, hi: float, *, lo_open: bool = False) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a number, got {v!r}")
    try:
        v = float(v)
    except OverflowError:  # an integer beyond the float range (JSON allows any)
        raise ParameterError(f"{name} must be in [{lo}, {hi}], got {v}") from None
    ok = (v > lo if lo_open else v >= lo) and v <= hi
    if not (np.isfinite(v) and ok):
        left = "(" if lo_open else "["
        raise ParameterError(f"{name} must be in {left}{lo}, {hi}], got {v}")
    object.__setattr__(obj, name, v)


def _size(obj: Any, name: str, lo: int = 1, hi: int = 256) -> None:
    v = getattr(obj, name)
    if (
        isinstance(v, bool)
        or not isinstance(v, (int, np.integer))
        and not (isinstance(v, float) and v.is_integer())
    ):
        raise ParameterError(f"{name} must be a whole number of pixels, got {v!r}")
    v = int(v)
    if not lo <= v <= hi:
        raise ParameterError(f"{name} must be in [{lo}, {hi}] pixels, got {v}")
    object.__setattr__(obj, name, v)


def _flag(obj: Any, name: str) -> None:
    """A true/false field: a bool (or 0/1); anything else is an error naming the field."""
    v = getattr(obj, name)
    if not isinstance(v, (bool, np.bool_)) and not (isinstance(v, int) and v in (0, 1)):
        raise ParameterError(f"{name} must be true or false, got {v!r}")
    object.__setattr__(obj, name, bool(v))


def _structures(value: Any, what: str) -> tuple[int, ...] | None:
    if value is None:
        return None
    try:
        ids = tuple(sorted({int(v) for v in value}))
    except (TypeError, ValueError):
        raise ParameterError(f"{what} must be a list of integer label ids, got {value!r}") from None
    except OverflowError:
        raise ParameterError(f"{what}: label ids must be whole numbers") from None
    if any(i <= 0 for i in ids):
        raise ParameterError(f"{what}: label ids must be positive (0 is background)")
    if not ids:
        raise ParameterError(f"{what}: the list of structures is empty")
    return ids


class _Serializable:
    def to_dict(self) -> dict:
        return asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, d: dict):
        """Build from a JSON object; errors say which parameter group was wrong."""
        if not isinstance(d, dict):
            raise ParameterError(f"{cls.__name__} must be a JSON object")
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(d) - names
        if unknown:
            raise ParameterError(f"unknown {cls.__name__} keys {sorted(unknown)}")
        try:
            return cls(**d)
        except TypeError as e:
            raise ParameterError(f"{cls.__name__}: {e}") from None


@dataclass(frozen=True, kw_only=True)
class RaycastParams(_Serializable):
    """Ray casting.

    Attributes:
        sample_distance: step along the ray, in voxels of the finest axis, (0, 4];
            default 1/3, the paper's three samples a voxel: no other step or sampling
            reaches its picture's closeness to the converged one at less cost
            (benchmarks/README.md, the default step).
        opacity_threshold: accumulated opacity at which the depth and id are taken, (0, 1];
            default 0.95 (the paper's "opacity gets to one").
        termination: accumulated opacity at which a ray stops (early ray termination),
            at least ``opacity_threshold``; default 0.99.
        id_search: voxels (of the finest axis) to look further along the ray for a label when
            the depth sample itself is unlabeled, [0, 8]. The depth sample sits on the
            rendered surface, where a nearest-neighbour label lookup falls outside a mask that
            ends at that same surface about half the time; 0 gives the strict definition of
            docs/method.md (the id at the depth sample only), the default 2 makes selections solid.
        jitter: offset each ray's first sample by a fixed per-pixel fraction of a step,
            which trades the concentric "wood-grain" rings of fixed-step sampling on smooth
            surfaces for a fine, deterministic noise (the same image on every run).
            Point sampling only (:attr:`jittered`): a pre-integrated segment finds a crossing
            wherever it lies, so it has no rings to trade, and its rays cross the box in
            whole segments from the entry to the exit (``preintegrate``).
        skip_empty: step over blocks of voxels the transfer function makes fully transparent
            (empty-space skipping); the image is the same either way, only faster.
        preintegrate: composite each segment between two samples, its opacity and color
            integrated over the values it passes (pre-integrated transfer functions), instead
            of each sample's own: a surface crossed between two samples is neither missed
            nor moved to a sample, so a larger step gives the picture of a smaller one; the
            depth is where the opacity crosses the threshold inside the segment. Each ray
            crosses the volume's box in whole segments of at most ``sample_distance``, from
            its entry to its exit, unjittered.
        refine_depth: find the depth sample again in finer samples around the one that
            crossed the opacity threshold (through its step and the steps before and after
            it, 2, then 8, then 32 samples a voxel, each with the table's opacity corrected
            to its length): the depth and the structure id of a cast at 1/32 voxel from a
            cast at any step, for about 10-20 samples a ray, once. The picture is the
            cast's own.
            Point sampling only (pre-integrated segments find their crossing from the
            integrals).
        level: the level of a pyramid to cast (a volume read by windows,
            :class:`vomkit.lazy.LazyVolume`): ``"auto"`` (the default), the coarsest level
            whose voxel projects to at most about one pixel at the focal plane, or a level
            number (0 the finest; a number beyond the coarsest is an error at render time).
            A volume in memory has one level.
    """

    sample_distance: float = 1 / 3
    opacity_threshold: float = 0.95
    termination: float = 0.99
    id_search: float = 2.0
    jitter: bool = True
    skip_empty: bool = True
    preintegrate: bool = False
    refine_depth: bool = False
    level: str | int = "auto"

    def __post_init__(self) -> None:
        _number(self, "sample_distance", 0.0, 4.0, lo_open=True)
        _number(self, "opacity_threshold", 0.0, 1.0, lo_open=True)
        _number(self, "termination", 0.0, 1.0, lo_open=True)
        _number(self, "id_search", 0.0, 8.0)
        _flag(self, "jitter")
        _flag(self, "skip_empty")
        _flag(self, "preintegrate")
        _flag(self, "refine_depth")
        level = self.level
        if isinstance(level, float) and level.is_integer():
            level = int(level)
        if level != "auto" and (
            isinstance(level, bool) or not isinstance(level, int | np.integer) or level < 0
        ):
            raise ParameterError(f"level must be auto or a level number >= 0, got {self.level!r}")
        object.__setattr__(self, "level", level if level == "auto" else int(level))
        if self.termination < self.opacity_threshold:
            object.__setattr__(self, "termination", self.opacity_threshold)

    @property
    def jittered(self) -> bool:
        """Whether the rays' first samples are offset (``jitter``, point sampling only)."""
        return self.jitter and not self.preintegrate


@dataclass(frozen=True, kw_only=True)
class LightingParams(_Serializable):
    """Phong lighting of the ray-cast samples from the volume gradient (the light follows the
    camera by default).

    Attributes:
        enabled: shade at all (off: the transfer function's color as is).
        ambient, diffuse, specular: Phong coefficients in [0, 2] (defaults 0.1, 0.9, 0.2,
            3D Slicer's CT-Bone values).
        shininess: specular exponent in [1, 256] (default 10).
        light_azimuth, light_elevation: light direction relative to the camera, degrees
            (0, 0: a headlight).
        shade_at: where Phong's terms are evaluated. ``"voxels"`` (the default): at the
            8 voxels around the sample, from each voxel's own gradient (its direction
            encoded in 16 bits: 0.3 degrees off on average, at most 0.65), the terms then
            interpolated, the
            specular term with the half vector of the frame's view direction; the picture
            converges with the step as the flat one does (``raycaster.normals``).
            ``"samples"``: at each sample, from the trilinearly interpolated gradient and
            each ray's own half vector.
    """

    enabled: bool = True
    ambient: float = 0.1
    diffuse: float = 0.9
    specular: float = 0.2
    shininess: float = 10.0
    light_azimuth: float = 0.0
    light_elevation: float = 0.0
    shade_at: str = "voxels"

    def __post_init__(self) -> None:
        _flag(self, "enabled")
        if self.shade_at not in SHADE_AT:
            raise ParameterError(
                f"shade_at must be one of {', '.join(SHADE_AT)}, got {self.shade_at!r}"
            )
        for name in ("ambient", "diffuse", "specular"):
            _number(self, name, 0.0, 2.0)
        _number(self, "shininess", 1.0, 256.0)
        _number(self, "light_azimuth", -360.0, 360.0)
        _number(self, "light_elevation", -90.0, 90.0)

    @property
    def at_voxels(self) -> bool:
        """Whether frames are lit with Phong's terms at the voxels (lighting on and
        ``shade_at == "voxels"``); lit frames that are not, light at the samples."""
        return self.enabled and self.shade_at == "voxels"


@dataclass(frozen=True, kw_only=True)
class VicinityParams(_Serializable):
    """Vicinity shading (paper eq. 5-7), on foreground pixels.

    ``dark_v = factor * max(avg - d, 0) ** power``; ``F = RC - dark_v * color``.

    Attributes:
        enabled: apply vicinity shading.
        size_px: window half-size s in pixels, [1, 256]: the window is (2s+1)^2 (paper 5..12).
        factor: vicinityFactor, [0, 100]; nearness differences are in units of the volume's
            depth extent, so useful values are a few units (default 4).
        power: exponent on the operator's term, (0, 8] (1 = the paper's linear form).
        color: vicinity color R,G,B in [0, 1]; white darkens, another color tints.
        structures: label ids the shading is restricted to (None: every foreground pixel).
        operator: the occlusion operator that gives the term (``vom``, the
            default, is the paper's ``max(avg - d, 0)``; ``vom-clamped``, ``vom-plane``,
            ``ssao``, ``hbao``, ``hbao-smooth``, ``vom-volume``: see ``vomkit.occlusion``).
        size_mm: the operator's radius in mm, (0, 1000]; None uses ``size_px`` (pixels at the
            volume's centre).
    """

    enabled: bool = True
    size_px: int = 10
    factor: float = 4.0
    power: float = 1.0
    color: Color = (1.0, 1.0, 1.0)
    structures: tuple[int, ...] | None = None
    operator: str = "vom"
    size_mm: float | None = None

    def __post_init__(self) -> None:
        _flag(self, "enabled")
        _size(self, "size_px")
        _number(self, "factor", 0.0, 100.0)
        _number(self, "power", 0.0, 8.0, lo_open=True)
        object.__setattr__(self, "color", parse_color(self.color, "vicinity color"))
        object.__setattr__(self, "structures", _structures(self.structures, "vicinity structures"))
        if not isinstance(self.operator, str) or self.operator not in OPERATORS:
            raise ParameterError(
                f"vicinity operator must be one of {', '.join(OPERATORS)}, got {self.operator!r}"
            )
        if self.size_mm is not None:
            _number(self, "size_mm", 0.0, 1000.0, lo_open=True)


@dataclass(frozen=True, kw_only=True)
class HaloParams(_Serializable):
    """Halos (paper eq. 9-10), on background pixels.

    ``dark_h = (avg - d) * weight * N / resolution``; additive: ``F = RC + dark_h * color``;
    blend: ``F = (1 - a) RC + a color`` with ``a = clamp(dark_h, 0, 1)``.

    Attributes:
        enabled: draw halos.
        size_px: window half-size s in pixels, [1, 256] (paper 5..12).
        weight: halo_w, [0, 100] (default 3).
        color: halo color R,G,B in [0, 1] (default black, a shadow-like halo).
        mode: ``"blend"`` (default; shows dark halos over any background) or ``"additive"``
            (the paper's eq. 9).
        structures: label ids that get halos (None: all foreground).
        structure_colors: per-structure halo colors, ``{id: (r, g, b)}``; a background pixel
            takes the nearness-weighted mix of the colors of the structures in its window;
            structures without an entry use ``color``.
    """

    enabled: bool = True
    size_px: int = 12
    weight: float = 3.0
    color: Color = (0.0, 0.0, 0.0)
    mode: str = "blend"
    structures: tuple[int, ...] | None = None
    structure_colors: dict[int, Color] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _flag(self, "enabled")
        _size(self, "size_px")
        _number(self, "weight", 0.0, 100.0)
        object.__setattr__(self, "color", parse_color(self.color, "halo color"))
        if not isinstance(self.mode, str) or self.mode not in HALO_MODES:
            raise ParameterError(
                f"halo mode must be one of {', '.join(HALO_MODES)}, got {self.mode!r}"
            )
        object.__setattr__(self, "structures", _structures(self.structures, "halo structures"))
        if not isinstance(self.structure_colors, dict):
            raise ParameterError("halo structure_colors must map label ids to R,G,B colors")
        colors: dict[int, Color] = {}
        for k, v in self.structure_colors.items():
            try:
                sid = int(k)
            except (TypeError, ValueError, OverflowError):
                raise ParameterError(f"halo structure_colors: bad label id {k!r}") from None
            if sid <= 0:
                raise ParameterError("halo structure_colors: label ids must be positive")
            colors[sid] = parse_color(v, f"halo structure_colors[{sid}]")
        object.__setattr__(self, "structure_colors", colors)

    def __hash__(self) -> int:  # dict field: hash by value for caching
        return hash(
            (
                self.enabled,
                self.size_px,
                self.weight,
                self.color,
                self.mode,
                self.structures,
                tuple(sorted(self.structure_colors.items())),
            )
        )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["structure_colors"] = {str(k): list(v) for k, v in self.structure_colors.items()}
        return d
