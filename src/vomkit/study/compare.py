"""The depth-cue study behind ``vomkit compare``: each operator against ground truth.

Per operator, over the foreground pixels where the ground truth is defined:

- Pearson ``r`` and Spearman ``rho`` between the operator's term and the ground-truth
  occlusion (the term's scale is arbitrary: ``vom`` is in depth units, ``hbao`` a fraction);
- ``rmse``: the RMSE of the best affine fit ``a + b * term`` to the ground truth, beside
  ``rmse_none``, that of the "no occlusion" predictor (0 everywhere), and their ratio;
- ``ms``: the operator's median time at ``timing_size`` (512x512 by default) on buffers of the
  same scene, after a warm-up call (JIT compile time excluded).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..backends import raycast
from ..camera import Camera, ViewGeometry, view_geometry
from ..effects import over_background
from ..occlusion.operators import occlusion_term, operator_names, reads
from ..occlusion.volume_field import VolumeSource
from ..params import RaycastParams
from ..raycaster import RayBuffers
from ..transfer import TransferFunction
from ..volume import Volume
from .groundtruth import GroundTruth, cached_ground_truth, ground_truth_occlusion


def _ranks(a: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 with ties given their average rank."""
    order = np.argsort(a, kind="mergesort")
    ranks = np.empty(len(a))
    sorted_a = a[order]
    edges = np.flatnonzero(np.diff(sorted_a)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(a)]])
    mean_rank = (starts + ends - 1) / 2.0
    ranks[order] = np.repeat(mean_rank, ends - starts)
    return ranks


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    a = a - a.mean()
    b = b - b.mean()
    den = np.sqrt((a * a).sum() * (b * b).sum())
    return float((a * b).sum() / den) if den > 0 else 0.0


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    return pearson(_ranks(a), _ranks(b))


def affine_fit(term: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Least-squares ``(a, b)`` of ``truth ~ a + b * term``."""
    design = np.stack([np.ones_like(term), term], axis=-1)
    (a, b), *_ = np.linalg.lstsq(design, truth, rcond=None)
    return float(a), float(b)


@dataclass(frozen=True)
class Score:
    operator: str
    pearson: float
    spearman: float
    rmse: float
    rmse_none: float
    ms: float | None = None

    @property
    def rmse_ratio(self) -> float:
        return self.rmse / self.rmse_none if self.rmse_none > 0 else float("nan")


def score(name: str, term: np.ndarray, truth: np.ndarray, valid: np.ndarray) -> Score:
    t = term[valid]
    g = truth[valid]
    a, b = affine_fit(t, g)
    rmse = float(np.sqrt(np.mean((a + b * t - g) ** 2)))
    return Score(name, pearson(t, g), spearman(t, g), rmse, float(np.sqrt(np.mean(g * g))))


@dataclass(eq=False)
class Comparison:
    """One scene's study: the buffers, the ground truth, each operator's term and score."""

    buffers: RayBuffers
    truth: GroundTruth
    valid: np.ndarray
    terms: dict[str, np.ndarray]
    scores: list[Score]
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    seconds: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class _Inputs:
    """What every operator reads for one frame: the buffers (with normals when an operator
    needs them), the receiving mask, the view geometry and the volume source."""

    buffers: RayBuffers
    mask: np.ndarray
    geometry: ViewGeometry
    source: VolumeSource

    def term(self, name: str, radius_mm: float) -> np.ndarray:
        b = self.buffers
        return occlusion_term(name, b.depth, self.mask, self.geometry, size_mm=radius_mm,
                              normal=b.normal, source=self.source)  # fmt: skip


def _inputs(volume, tf, camera, size, operators, params) -> _Inputs:
    normals = any("normal" in reads(n) for n in operators)
    buffers = raycast(volume, tf, camera, size, raycast_params=params, normals=normals)
    geometry = view_geometry(volume, camera, size)
    return _Inputs(buffers, buffers.foreground, geometry, VolumeSource(volume, tf))


def time_operators(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    operators: tuple[str, ...],
    radius_mm: float,
    size: tuple[int, int] = (512, 512),
    *,
    params: RaycastParams | None = None,
    repeats: int = 15,
) -> dict[str, float]:
    """Median milliseconds of each operator's term on a ``size`` frame of the scene (for
    ``vom-volume`` the per-frame lookup; its field, built once per transfer function and
    radius, is built by the warm-up call and timed by ``time_field``)."""
    inputs = _inputs(volume, tf, camera, size, operators, params)
    out = {}
    for name in operators:

        def run(name=name):
            return inputs.term(name, radius_mm)

        run()  # warm-up: JIT compile / load from cache
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            run()
            times.append(time.perf_counter() - t)
        out[name] = 1000.0 * float(np.median(times))
    return out


def time_field(
    volume: Volume, tf: TransferFunction, radius_mm: float, *, repeats: int = 5
) -> dict[str, float]:
    """``vom-volume``'s set-up, median milliseconds: ``field`` (the block extinction grid,
    once per transfer function), ``distance`` (its distance to the outside on the finest
    field, also once per transfer function) and ``filter`` (its box filters, once per
    radius), each built from scratch each time (JIT compile time excluded by a warm-up)."""
    from ..occlusion.volume_field import extinction_field, field_block, march_settings

    block = field_block(volume, radius_mm)
    finest = field_block(volume, 0.0)
    sigma_out = march_settings(volume)[3]
    times: dict[str, list[float]] = {"field": [], "distance": [], "filter": []}
    for i in range(repeats + 1):
        t0 = time.perf_counter()
        extinction = extinction_field(volume, tf, block, cache=False)
        t1 = time.perf_counter()
        extinction.filtered(radius_mm)
        t2 = time.perf_counter()
        march = extinction if finest == block else extinction_field(volume, tf, finest, cache=False)
        t3 = time.perf_counter()
        march.distance(sigma_out)
        t4 = time.perf_counter()
        if i:  # the first is the warm-up
            times["field"].append(t1 - t0)
            times["filter"].append(t2 - t1)
            times["distance"].append(t4 - t3)
    return {k: 1000.0 * float(np.median(v)) for k, v in times.items()}


def compare_operators(
    volume: Volume,
    tf: TransferFunction,
    camera: Camera,
    size: tuple[int, int] = (256, 256),
    *,
    radius_mm: float = 20.0,
    rays: int = 256,
    operators: tuple[str, ...] | None = None,
    params: RaycastParams | None = None,
    timing_size: tuple[int, int] | None = (512, 512),
    repeats: int = 15,
    cache: bool = True,
) -> Comparison:
    """Ground truth and every operator (sized ``radius_mm``) on one ``size`` frame (the ground
    truth read from the vomkit cache when ``cache`` and the same frame was computed before)."""
    operators = operator_names() if operators is None else tuple(operators)
    seconds = {}
    t0 = time.perf_counter()
    inputs = _inputs(volume, tf, camera, size, operators, params)
    t1 = time.perf_counter()
    truth = (cached_ground_truth if cache else ground_truth_occlusion)(
        volume, tf, camera, size, radius_mm=radius_mm, rays=rays, params=params
    )
    t2 = time.perf_counter()
    seconds.update(raycast=t1 - t0, ground_truth=t2 - t1)
    buffers = inputs.buffers
    valid = inputs.mask & truth.foreground
    terms = {name: inputs.term(name, radius_mm) for name in operators}
    ms = (
        time_operators(volume, tf, camera, operators, radius_mm, timing_size, params=params,
                       repeats=repeats)
        if timing_size is not None
        else {}
    )  # fmt: skip
    scores = [
        Score(**{**score(n, terms[n], truth.occlusion, valid).__dict__, "ms": ms.get(n)})
        for n in operators
    ]
    return Comparison(buffers, truth, valid, terms, scores, seconds=seconds)


def comparison_figure(comp: Comparison, *, caption: str | None = None) -> np.ndarray:
    """Ground truth | each operator: darkening maps (top) and shaded images (bottom), uint8.

    Each operator's term is mapped onto occlusion by its best affine fit to the ground truth,
    so the maps share one scale; the shaded images are ``RC * (1 - occlusion)``.
    """
    from ..figure import compose_figure

    truth = np.where(comp.valid, comp.truth.occlusion, 0.0)
    estimates = [("ground truth", truth)]
    for s in comp.scores:
        t = comp.terms[s.operator]
        a, b = affine_fit(t[comp.valid], truth[comp.valid])
        occ = np.where(comp.valid, np.clip(a + b * t, 0.0, 1.0), 0.0)
        estimates.append((f"{s.operator} r={s.pearson:.2f}", occ))
    rc = over_background(comp.buffers.color, comp.background)
    maps = [np.repeat((1.0 - occ)[..., None], 3, axis=-1) for _, occ in estimates]
    shaded = [rc * (1.0 - occ[..., None]) for _, occ in estimates]
    titles = tuple(t for t, _ in estimates)
    top = compose_figure(maps, titles)
    bottom = compose_figure(shaded, tuple("" for _ in titles), caption=caption)
    return np.concatenate([top, bottom], axis=0)


def table_header(timing_label: str = "ms @512") -> list[str]:
    cols = ["scan", "R (mm)", "operator", "Pearson r", "Spearman rho", "RMSE (fit)",
            "RMSE (none)", "RMSE ratio", timing_label]  # fmt: skip
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]


def table_rows(scan: str, radius_mm: float, scores: list[Score]) -> list[str]:
    rows = []
    for s in scores:
        ms = f"{s.ms:.2f}" if s.ms is not None else "-"
        rows.append(
            f"| {scan} | {radius_mm:g} | {s.operator} | {s.pearson:.3f} | {s.spearman:.3f} "
            f"| {s.rmse:.4f} | {s.rmse_none:.4f} | {s.rmse_ratio:.3f} | {ms} |"
        )
    return rows


def format_table(
    scan: str, radius_mm: float, scores: list[Score], timing_size: tuple[int, int] | None = None
) -> str:
    label = f"ms @{timing_size[0]}x{timing_size[1]}" if timing_size else "ms"
    return "\n".join([*table_header(label), *table_rows(scan, radius_mm, scores)])
