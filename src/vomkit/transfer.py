"""Transfer functions: data value -> color and opacity, piecewise linear, in data units.

A transfer function is defined in the units of the data (Hounsfield units for CT). Opacity is
given per *unit distance* of one voxel (of the finest axis) and corrected for the actual sample
distance when the lookup table is built: ``alpha' = 1 - (1 - alpha) ** sample_distance``.
A window/level ``shift`` (data units) moves every point at once, as the level slider of a
viewer does.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from importlib import resources

import numpy as np

from .errors import ParameterError, VomkitError

Point4 = tuple[float, float, float, float]
Point2 = tuple[float, float]


def _as_points(points, width: int, what: str) -> tuple:
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ParameterError(f"{what}: expected a list of {width}-number points") from None
    if arr.ndim != 2 or arr.shape[1] != width or arr.shape[0] < 1:
        raise ParameterError(f"{what}: expected a list of {width}-number points, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ParameterError(f"{what}: points must be finite numbers")
    if np.any(np.diff(arr[:, 0]) < 0):
        raise ParameterError(f"{what}: point values must be in increasing order")
    if np.any(arr[:, 1:] < 0) or np.any(arr[:, 1:] > 1):
        raise ParameterError(f"{what}: colors and opacities must lie in [0, 1]")
    return tuple(tuple(float(v) for v in row) for row in arr)


@dataclass(frozen=True, kw_only=True)
class TransferFunction:
    """Piecewise-linear color and opacity over data values.

    Attributes:
        color_points: ``(value, r, g, b)`` rows, values increasing, colors in [0, 1].
        opacity_points: ``(value, alpha)`` rows, values increasing, alpha in [0, 1] per voxel
            of travel (corrected for the sample distance when sampled).
        shift: window/level shift in data units, added to every point's value (default 0).
        name: a label for the viewer and messages.
        description: free text.
    """

    color_points: tuple[Point4, ...]
    opacity_points: tuple[Point2, ...]
    shift: float = 0.0
    name: str = "custom"
    description: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "color_points", _as_points(self.color_points, 4, "color_points"))
        object.__setattr__(
            self, "opacity_points", _as_points(self.opacity_points, 2, "opacity_points")
        )
        try:
            shift = float(self.shift)
        except (TypeError, ValueError, OverflowError):
            shift = float("nan")
        if isinstance(self.shift, bool) or not np.isfinite(shift):
            raise ParameterError(f"shift must be a finite number, got {self.shift!r}")
        object.__setattr__(self, "shift", shift)
        for name in ("name", "description"):
            if not isinstance(getattr(self, name), str):
                raise ParameterError(f"{name} must be a string, got {getattr(self, name)!r}")

    def evaluate(self, values: np.ndarray) -> np.ndarray:
        """RGBA (..., 4) float64 at data ``values`` (opacity per unit distance, uncorrected)."""
        v = np.asarray(values, dtype=np.float64)
        c = np.asarray(self.color_points)
        o = np.asarray(self.opacity_points)
        out = np.empty(v.shape + (4,))
        for ch in range(3):
            out[..., ch] = np.interp(v, c[:, 0] + self.shift, c[:, ch + 1])
        out[..., 3] = np.interp(v, o[:, 0] + self.shift, o[:, 1])
        return out

    def lookup_table(
        self,
        lo: float,
        hi: float,
        sample_distance: float,
        size: int | None = None,
        *,
        integers: bool = False,
        segments: bool = False,
    ) -> LookupTable:
        """Tabulate over data range [lo, hi] with opacity corrected for ``sample_distance``.

        ``sample_distance`` is in voxels (of the finest axis), the unit of the opacities.
        With ``integers`` (integer voxel types) a range below 65536 gets one entry per
        integer value (exact); float data get about 4096 entries, on integers when the range
        is a whole number. ``segments`` also tabulates the integrals of pre-integrated
        sampling over the same entries (:func:`segment_integrals`).
        """
        if not sample_distance > 0:
            raise ParameterError("sample_distance must be positive")
        lo, hi = float(lo), float(hi)
        if hi <= lo:
            hi = lo + 1.0
        size = table_size(lo, hi, size, integers)
        values = np.linspace(lo, hi, size)
        rgba = self.evaluate(values)
        integrals = segment_integrals(self, lo, hi, size) if segments else None
        rgba[:, 3] = 1.0 - (1.0 - np.clip(rgba[:, 3], 0.0, 1.0)) ** sample_distance
        step = (hi - lo) / (size - 1)
        return LookupTable(table=rgba.astype(np.float32), lo=lo, inv_step=1.0 / step,
                           segments=integrals, segment_length=float(sample_distance))  # fmt: skip

    def with_shift(self, shift: float) -> TransferFunction:
        return replace(self, shift=shift)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["color_points"] = [list(p) for p in self.color_points]
        d["opacity_points"] = [list(p) for p in self.opacity_points]
        return d

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "transfer function") -> TransferFunction:
        if not isinstance(d, dict):
            raise VomkitError(f"{source}: expected a JSON object")
        unknown = set(d) - {"color_points", "opacity_points", "shift", "name", "description"}
        if unknown:
            raise VomkitError(f"{source}: unknown keys {sorted(unknown)}")
        missing = {"color_points", "opacity_points"} - set(d)
        if missing:
            raise VomkitError(f"{source}: missing keys {sorted(missing)}")
        try:
            return cls(**d)
        except (ParameterError, TypeError, ValueError) as e:
            raise VomkitError(f"{source}: {e}") from None


def table_size(lo: float, hi: float, size: int | None, integers: bool) -> int:
    """Entries of a table over [lo, hi] (``TransferFunction.lookup_table``)."""
    if size is None:
        span = hi - lo
        if span == int(span) and 0 < span < 65536:
            # Entries on every integer value (integer data: exactly one per value; float
            # data: a whole number of entries per unit, about 4096 in all), so that
            # transfer-function points on integers fall on entries.
            per_unit = 1 if integers else max(1, 4095 // int(span))
            size = int(span) * per_unit + 1
        else:
            size = 4096
    return max(int(size), 2)


#: The extinction of an opacity of 1 per voxel: -ln(1e-12), so that the logarithm is finite.
MAX_EXTINCTION = 27.631021115928547
# Gauss-Legendre nodes and weights on [0, 1] (4 points: exact for polynomials of degree 7).
_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)
_GL_X, _GL_W = 0.5 * (_GL_X + 1.0), 0.5 * _GL_W


@lru_cache(maxsize=16)
def _segment_integrals(tf: TransferFunction, lo: float, hi: float, size: int) -> np.ndarray:
    values = np.linspace(lo, hi, size)
    rgba = tf.evaluate(values)
    alpha = np.clip(rgba[:, 3], 0.0, 1.0)
    color = np.clip(rgba[:, :3], 0.0, 1.0)
    # Between entries the table's own model: opacity and color linear in the value (as the
    # point-sampled table interpolates them), so that an interval holds extinction exactly
    # when one of its two entries has opacity (what the skipping grids test).
    f = _GL_X[None, :]
    a = alpha[:-1, None] * (1.0 - f) + alpha[1:, None] * f  # (size - 1, 4)
    tau = np.minimum(-np.log1p(-np.minimum(a, 1.0 - 1e-12)), MAX_EXTINCTION)
    tau[a <= 0.0] = 0.0
    out = np.zeros((size, 4))
    out[1:, 0] = np.cumsum(tau @ _GL_W)
    for ch in range(3):
        c = color[:-1, ch, None] * (1.0 - f) + color[1:, ch, None] * f
        out[1:, ch + 1] = np.cumsum((c * tau) @ _GL_W)
    out.flags.writeable = False
    return out


def segment_integrals(tf: TransferFunction, lo: float, hi: float, size: int) -> np.ndarray:
    """(size, 4) float64: the integrals of pre-integrated sampling over a table's entries
    (entry ``e`` at value ``lo + e (hi - lo) / (size - 1)``), in units of one entry:
    ``[:, 0]`` the extinction ``T(e) = integral from 0 to e of tau(u) du`` with
    ``tau = -ln(1 - alpha)`` (alpha per voxel of travel, uncorrected), ``[:, 1:]`` the
    extinction-weighted color ``K(e) = integral of c(u) tau(u) du``.

    A segment along which the value goes linearly from table position ``u1`` to ``u2`` over
    ``length`` voxels then has the opacity ``1 - exp(-length (T(u2) - T(u1)) / (u2 - u1))``,
    exactly (Engel, Kraus and Ertl 2001), and the color ``(K(u2) - K(u1)) / (T(u2) - T(u1))``
    times it: the extinction-weighted mean color over the segment's values, which leaves
    out only the order in which the colors are met inside the segment (a cheaper variant of
    their two-dimensional table, kept at one entry per value). Between entries both
    integrals are linear (the kernels interpolate them), opacity and color linear in the
    value as in the point-sampled table. Cached per transfer function and range.
    """
    return _segment_integrals(tf, float(lo), float(hi), int(size))


@dataclass(frozen=True, eq=False)
class LookupTable:
    """RGBA table over data values: entry ``i`` holds value ``lo + i / inv_step``.

    ``segments``: None, or the integrals of pre-integrated sampling over the same entries
    (:func:`segment_integrals`), for segments of ``segment_length`` voxels (the step, in the
    unit of the opacities)."""

    table: np.ndarray = field(repr=False)
    lo: float
    inv_step: float
    segments: np.ndarray | None = field(default=None, repr=False)
    segment_length: float = 1.0


def preset_names() -> list[str]:
    files = resources.files("vomkit.presets").iterdir()
    return sorted(p.name[:-5] for p in files if p.name.endswith(".json"))


def preset(name: str) -> TransferFunction:
    """One of the built-in presets (``preset_names()``)."""
    names = preset_names()
    if name not in names:
        raise VomkitError(f"unknown preset {name!r}; choose one of {', '.join(names + ['auto'])}")
    text = resources.files("vomkit.presets").joinpath(f"{name}.json").read_text()
    return TransferFunction.from_dict(json.loads(text), source=f"preset {name}")


def auto_transfer_function(data: np.ndarray) -> TransferFunction:
    """A generic preset for data of unknown units: a grey-to-warm ramp over the upper values.

    Opacity rises from 0 at the 60th percentile of the non-background values to 0.8 at the
    99th; meant as a starting point for MRI and non-HU scans, adjustable with ``shift``.
    """
    sample = data[:: max(1, data.shape[0] // 64), :: max(1, data.shape[1] // 64)].ravel()
    lo, hi = float(sample.min()), float(sample.max())
    fg = sample[sample > lo + 0.05 * (hi - lo)]
    if fg.size < 16:
        fg = sample
    p60, p99 = (float(v) for v in np.percentile(fg, [60, 99]))
    if p99 <= p60:
        p60, p99 = lo, max(hi, lo + 1.0)
    mid = 0.5 * (p60 + p99)
    return TransferFunction(
        name="auto",
        description="ramp over the 60th..99th percentile of the foreground values",
        opacity_points=((p60, 0.0), (mid, 0.35), (p99, 0.8)),
        color_points=((p60, 0.55, 0.35, 0.25), (mid, 0.85, 0.7, 0.55), (p99, 1.0, 0.98, 0.92)),
    )


def looks_like_hu(data: np.ndarray) -> bool:
    """True when the value range is that of CT in Hounsfield units (air near -1000)."""
    return bool(data.min() <= -500 and data.max() >= 100)


def resolve_transfer_function(name_or_tf, data: np.ndarray) -> TransferFunction:
    """A TransferFunction from a preset name, ``"auto"`` (by the data's range) or itself."""
    if isinstance(name_or_tf, TransferFunction):
        return name_or_tf
    if name_or_tf is None or name_or_tf == "auto":
        return preset("ct-bone") if looks_like_hu(data) else auto_transfer_function(data)
    return preset(str(name_or_tf))
