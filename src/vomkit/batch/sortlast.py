"""One volume across a Dask cluster: its bricks cast on the workers, the partial images
composited in visibility order, the effects run once on the result.

The frame's visible bricks, in their visibility order (``raycaster.streamed``), are cut into
runs, one task each; a worker opens the volume itself from its path (no voxels pass through
the scheduler or the client) and casts its run's bricks as one pass would. A run's rays start
from the state the runs before them leave, which a sort-last split does not know; so:

1. every run is cast from an empty state (in parallel): for a ray that nothing in front of the
   run touched, that is already its part of the one-pass result;
2. the runs' accumulated alphas are composited front to back (``a + (1 - a) b`` per pixel):
   the alpha each run's rays arrive with;
3. each run whose rays arrive partly opaque (alpha above 0 and below the early-termination
   opacity) is cast again for those rays only, from that alpha (in parallel): the depth at the
   opacity threshold, the id there, the normal sums and the colour then come out as one pass
   makes them; rays that arrive terminated take nothing from the run;
4. the runs' parts are composited pairwise, a tree in visibility order (:func:`over`, which
   is associative): colours add, the alpha is the last run's, the depth, id and normal come
   from the run where the threshold was reached.

Dask recomputes the task of a lost worker from the same inputs: the picture is the same.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from ..bricks import remember_ranges
from ..camera import Camera
from ..params import LightingParams, RaycastParams
from ..raycaster.bricked import brick_size
from ..raycaster.buffers import RayBuffers
from ..raycaster.numba_backend import RayState, finish
from ..raycaster.streamed import (
    bytes_per_voxel,
    cast_bricks,
    choose_level,
    level_frame,
    visible_bricks,
)
from ..transfer import TransferFunction


@dataclass(frozen=True)
class VolumeRef:
    """How a worker opens the volume itself: its path or URL, reader options and labels."""

    path: str
    labels: str | None = None
    options: tuple = ()
    memory_limit: int | None = None


_OPENED: OrderedDict = OrderedDict()
_LOCK = threading.Lock()
#: The volumes a worker keeps open, each with its brick cache: the last few (a batch casts
#: its large cases one after another).
KEEP_OPENED = 2


def open_ref(ref: VolumeRef):
    """The volume ``ref`` names, opened once per worker process (its brick cache with it)."""
    from .. import io

    with _LOCK:
        volume = _OPENED.get(ref)
        if volume is None:
            volume = io.open_lazy(ref.path, labels=ref.labels, memory_limit=ref.memory_limit,
                                  **dict(ref.options))  # fmt: skip
            _OPENED[ref] = volume
            while len(_OPENED) > KEEP_OPENED:
                _OPENED.popitem(last=False)
        _OPENED.move_to_end(ref)
    return volume


@dataclass(frozen=True)
class RunJob:
    """One run of bricks to cast: the frame, the bricks (in visibility order), and the alpha
    its rays arrive with (None: an empty state)."""

    ref: VolumeRef
    tf: TransferFunction
    camera: Camera
    size: tuple[int, int]
    raycast_params: RaycastParams
    lighting: LightingParams
    normals: bool
    crop: tuple | None
    level: int
    side: int
    value_range: tuple[float, float, bool]
    bricks: tuple[int, ...]
    budget: int


@dataclass(eq=False)
class Part:
    """A run's part of the frame over the pixel rectangle ``rect`` = (row0, row1, col0, col1):
    the premultiplied colour it adds, the alpha after it, whether the threshold is reached
    after it (``hit``) and in it (``new``), the depth and id taken there, and the normal sums
    it adds before the threshold."""

    rect: tuple[int, int, int, int]
    rgb: np.ndarray  # (h, w, 3) float64
    alpha: np.ndarray  # (h, w) float64
    hit: np.ndarray  # (h, w) bool
    new: np.ndarray  # (h, w) bool
    depth: np.ndarray  # (h, w) float32
    ids: np.ndarray  # (h, w) int32
    normal: np.ndarray | None = None  # (h, w, 3) float32
    reads: int = 0
    extra: dict = field(default_factory=dict)


def _state_part(state: RayState, before: RayState | None, rect) -> Part:
    r0, r1, c0, c1 = rect
    sl = (slice(r0, r1), slice(c0, c1))
    hit = state.hit[sl] != 0
    was = np.zeros_like(hit) if before is None else before.hit[sl] != 0
    normal = None if state.normal is None else state.normal[sl].copy()
    return Part(rect, state.acc[sl][..., :3].copy(), state.acc[sl][..., 3].copy(), hit,
                hit & ~was, state.depth[sl].copy(), state.ids[sl].copy(), normal)  # fmt: skip


def cast_run(job: RunJob, arriving: np.ndarray | None = None) -> Part:
    """Cast ``job``'s bricks here (a worker). ``arriving``: the (H, W) alpha the rays arrive
    with (rays at or above the termination opacity take nothing: 1.0 skips a ray); None:
    every ray arrives empty."""
    volume = open_ref(job.ref)
    lf = level_frame(volume, job.tf, job.camera, job.size, job.raycast_params, job.lighting,
                     job.crop, job.budget, level=job.level, side=job.side,
                     value_range=job.value_range)  # fmt: skip
    width, height = job.size
    state = RayState.empty(height, width, job.normals, lf.lut.segments is not None)
    if arriving is not None:
        state.acc[..., 3] = arriving
        state.hit[...] = arriving >= job.raycast_params.opacity_threshold
    hit_before = state.hit.copy()
    bricks = np.asarray(job.bricks, dtype=np.int64)
    rects = lf.footprints(bricks)
    reads = cast_bricks(volume, lf, bricks, rects, state)
    rect = _union(rects) if len(bricks) else (0, 0, 0, 0)
    r0, r1, c0, c1 = rect
    sl = (slice(r0, r1), slice(c0, c1))
    hit = state.hit[sl] != 0
    normal = None if state.normal is None else state.normal[sl].copy()
    return Part(rect, state.acc[sl][..., :3].copy(), state.acc[sl][..., 3].copy(), hit,
                hit & (hit_before[sl] == 0), state.depth[sl].copy(), state.ids[sl].copy(),
                normal, reads)  # fmt: skip


def _union(rects: np.ndarray) -> tuple[int, int, int, int]:
    return (int(rects[:, 0].min()), int(rects[:, 1].max()), int(rects[:, 2].min()),
            int(rects[:, 3].max()))  # fmt: skip


def _empty(part: Part) -> bool:
    return part.rect[1] <= part.rect[0] or part.rect[3] <= part.rect[2]


def _placed(part: Part, rect) -> dict:
    """``part``'s arrays on the rectangle ``rect`` (which holds its own)."""
    r0, r1, c0, c1 = rect
    p0, p1, q0, q1 = part.rect
    out = {}
    for name, value in _FILL.items():
        a = getattr(part, name)
        if a is None:
            out[name] = None
            continue
        big = np.full((r1 - r0, c1 - c0, *a.shape[2:]), value, dtype=a.dtype)
        big[p0 - r0 : p1 - r0, q0 - c0 : q1 - c0] = a
        out[name] = big
    return out


_FILL = {"rgb": 0.0, "alpha": 0.0, "hit": False, "new": False, "depth": 1.0, "ids": 0,
         "normal": 0.0}  # fmt: skip


def over(front: Part, back: Part) -> Part:
    """``front``'s part and then ``back``'s (runs in visibility order, each cast from the
    alpha the runs before leave): colours add, the alpha is the larger (it only grows along
    a ray), the depth and id come from the first run that reaches the threshold, the normal
    sums from the runs before it. Associative: a tree of it composites any number of runs."""
    if _empty(front):
        return back
    if _empty(back):
        return front
    rect = (min(front.rect[0], back.rect[0]), max(front.rect[1], back.rect[1]),
            min(front.rect[2], back.rect[2]), max(front.rect[3], back.rect[3]))  # fmt: skip
    f, b = _placed(front, rect), _placed(back, rect)
    first = f["new"]
    normal = None
    if f["normal"] is not None:
        normal = f["normal"] + np.where(f["hit"][..., None], np.float32(0), b["normal"])
    return Part(
        rect, f["rgb"] + b["rgb"], np.maximum(f["alpha"], b["alpha"]), f["hit"] | b["hit"],
        first | (b["new"] & ~f["hit"]), np.where(first, f["depth"], b["depth"]),
        np.where(first, f["ids"], b["ids"]), normal, front.reads + back.reads,
    )  # fmt: skip


def settled(first: Part, again: Part | None, arriving: np.ndarray, termination: float) -> Part:
    """A run's part of the one-pass result: its cast from an empty state (``first``) where
    its rays arrive empty, its cast from the arriving alpha (``again``) where they arrive
    partly opaque, and nothing (no colour, no alpha: the runs in front hold the ray's) where
    they arrive ended: an arriving alpha composited from casts that began empty overstates
    an ended ray's, and only says that it ended."""
    r0, r1, c0, c1 = first.rect
    a = arriving[r0:r1, c0:c1]
    empty = a == 0.0
    ended = a >= termination
    out = {}
    for name in ("rgb", "alpha", "hit", "new", "depth", "ids", "normal"):
        x = getattr(first, name)
        if x is None:
            out[name] = None
            continue
        y = x if again is None else getattr(again, name)
        shape = empty.shape + (1,) * (x.ndim - 2)
        value = np.where(empty.reshape(shape), x, y)
        out[name] = np.where(ended.reshape(shape), _FILL[name], value).astype(x.dtype)
    reads = first.reads + (0 if again is None else again.reads)
    return Part(first.rect, reads=reads, **out)


def level_ranges(ref: VolumeRef, level: int, side: int):
    """The brick ranges of ``ref``'s level (a task: the voxels are read where it runs)."""
    from ..bricks import brick_ranges

    return brick_ranges(open_ref(ref), level, side)


def resolved_tf(ref: VolumeRef, scene) -> TransferFunction:
    """``scene``'s transfer function for the volume (``auto`` looks at its voxels)."""
    from ..render import tf_data

    return scene.resolve_tf(tf_data(open_ref(ref)))


def _runs(order: np.ndarray, rects: np.ndarray, n: int) -> list[np.ndarray]:
    """``order`` cut into at most ``n`` contiguous runs of about equal image area."""
    if len(order) == 0:
        return []
    area = np.maximum((rects[:, 1] - rects[:, 0]) * (rects[:, 3] - rects[:, 2]), 1)
    edges = np.searchsorted(np.cumsum(area) / area.sum(), np.arange(1, n) / n, side="right")
    return [r for r in np.split(np.arange(len(order)), np.unique(edges)) if len(r)]


@dataclass
class Report:
    """What a distributed frame did: its level, bricks and runs, and the recasts."""

    level: int = 0
    brick: int = 0
    visible: int = 0
    runs: int = 0
    recast: int = 0  # runs cast again from the alpha their rays arrive with
    read: int = 0  # bricks read from the stores, over every worker


def cast_distributed(
    ref: VolumeRef,
    scene,
    client,
    *,
    runs: int | None = None,
    budget: int | None = None,
    report: Report | None = None,
    volume=None,
) -> tuple[RayBuffers, TransferFunction]:
    """Step 1 of ``scene`` for the volume ``ref`` on ``client``'s workers: its visible bricks
    in ``runs`` runs (default: two a worker), composited sort-last (the module's steps 1-4).
    The buffers are one pass's in one process; the transfer function comes resolved. The
    client reads headers only: the voxels, their value ranges included, are read on the
    workers. ``volume``: ``ref`` already opened here (``open_lazy``), else it is opened."""
    from ..io import open_lazy
    from ..render import needs_normals

    if volume is None:
        volume = open_lazy(ref.path, labels=ref.labels, memory_limit=ref.memory_limit,
                           **dict(ref.options))  # fmt: skip
    rp = scene.raycast_params
    tf = client.submit(resolved_tf, ref, scene, pure=False).result()
    level = choose_level(volume, scene.camera, scene.size, rp.level)
    budget = budget or ref.memory_limit or worker_budget(client)
    side = brick_size(
        volume.levels[level].shape, bytes_per_voxel(volume, level, scene.lighting), budget
    )
    ranges = client.submit(level_ranges, ref, level, side).result()
    remember_ranges(volume, level, ranges)  # the client's plan reads no voxel
    known = (*(float(v) for v in ranges.value_range), bool(ranges.whole_numbers))
    plan = level_frame(volume, tf, scene.camera, scene.size, rp, scene.lighting, scene.crop,
                       budget, level=level, side=side, value_range=known)  # fmt: skip
    order, rects, _ = visible_bricks(plan, scene.crop)
    addresses = sorted(client.scheduler_info(n_workers=-1)["workers"])
    workers = max(1, len(addresses))
    normals = needs_normals(scene.vicinity)
    jobs = [
        RunJob(ref, tf, scene.camera, scene.size, rp, scene.lighting, normals, scene.crop,
               level, side, known, tuple(int(b) for b in order[g]), budget)
        for g in _runs(order, rects, runs or 2 * workers)
    ]  # fmt: skip
    width, height = scene.size
    # run g on worker g (mod their number), frame after frame and for its recast: its bricks
    # stay in that worker's cache; another worker takes it where that one is gone
    placed = [
        {"workers": [addresses[g % workers]], "allow_other_workers": True} if addresses else {}
        for g in range(len(jobs))
    ]
    first = [client.submit(cast_run, job, None, **at) for job, at in zip(jobs, placed, strict=True)]
    alphas = client.gather([client.submit(_alpha, f) for f in first])
    arriving = np.zeros((height, width))
    parts, recast = [], 0
    for job, at, f, (rect, alpha) in zip(jobs, placed, first, alphas, strict=True):
        r0, r1, c0, c1 = rect
        a = arriving[r0:r1, c0:c1]
        again = None
        if ((a > 0.0) & (a < rp.termination)).any():
            # empty rays were cast in ``first``: skipped here (an alpha of 1 ends a ray)
            again = client.submit(cast_run, job, np.where(arriving == 0.0, 1.0, arriving), **at)
            recast += 1
        parts.append(client.submit(settled, f, again, arriving.copy(), rp.termination))
        a[...] = a + (1.0 - a) * alpha  # the alpha the next run's rays arrive with
    total = _tree(client, parts)
    part = total.result() if total is not None else None
    if report is not None:
        report.level, report.brick, report.visible = level, side, len(order)
        report.runs, report.recast = len(jobs), recast
        report.read = 0 if part is None else part.reads
    return _buffers(part, scene.size, plan.rays.rays, normals), tf


def _alpha(part: Part):
    return part.rect, part.alpha


def _tree(client, parts: list):
    """``over`` of ``parts`` in their order, pairwise: a tree of depth log2(n)."""
    while len(parts) > 1:
        pairs = zip(parts[0:-1:2], parts[1::2], strict=True)
        paired = [client.submit(over, a, b) for a, b in pairs]
        parts = paired + (parts[-1:] if len(parts) % 2 else [])
    return parts[0] if parts else None


def _buffers(part: Part | None, size, rays, normals: bool) -> RayBuffers:
    """The frame's buffers from the composited part (the rest of the image: background)."""
    width, height = size
    state = RayState.empty(height, width, normals)
    if part is not None and not _empty(part):
        r0, r1, c0, c1 = part.rect
        state.acc[r0:r1, c0:c1, :3] = part.rgb
        state.acc[r0:r1, c0:c1, 3] = part.alpha
        state.hit[r0:r1, c0:c1] = part.hit
        state.depth[r0:r1, c0:c1] = part.depth
        state.ids[r0:r1, c0:c1] = part.ids
        if normals and part.normal is not None:
            state.normal[r0:r1, c0:c1] = part.normal
    return finish(state, rays)


def worker_budget(client) -> int:
    """Half the smallest worker's memory limit (bytes; 2 GiB where the workers state none)."""
    workers = client.scheduler_info(n_workers=-1)["workers"].values()
    known = [w.get("memory_limit") or 0 for w in workers]
    known = [m for m in known if m]
    return int(min(known) * 0.5) if known else 2 << 30


def render_distributed(
    scan: str,
    scene,
    client,
    *,
    labels: str | None = None,
    options: dict | None = None,
    memory_limit: int | None = None,
    runs: int | None = None,
    report: Report | None = None,
):
    """``scene`` of the volume at ``scan`` (a path or URL every worker can read), cast on
    ``client``'s workers (:func:`cast_distributed`), its effects applied once here on the
    composited buffers: a :class:`vomkit.render.Frame`, the one ``vomkit.render`` makes."""
    from ..camera import view_geometry
    from ..io import open_lazy
    from ..render import Frame, apply_effects, volume_source

    ref = VolumeRef(str(scan), labels, tuple(sorted((options or {}).items())), memory_limit)
    t0 = time.perf_counter()
    volume = open_lazy(ref.path, labels=labels, memory_limit=memory_limit, **dict(ref.options))
    buffers, tf = cast_distributed(ref, scene, client, runs=runs, report=report, volume=volume)
    t1 = time.perf_counter()
    geometry = view_geometry(volume, scene.camera, scene.size)
    source = volume_source(volume, tf, scene.crop)
    image = apply_effects(buffers, scene.vicinity, scene.halo, scene.background,
                          geometry=geometry, source=source)  # fmt: skip
    t2 = time.perf_counter()
    return Frame(
        color=buffers.color, depth=buffers.depth, ids=buffers.ids, image=image,
        vicinity=scene.vicinity, halo=scene.halo, background=scene.background,
        timings={"raycast": t1 - t0, "effects": t2 - t1}, backend="cpu", geometry=geometry,
        normal=buffers.normal, source=source, scene=scene,
    )  # fmt: skip
