"""The Volume model: a scalar grid that carries its own geometry (and, optionally, labels).

Conventions (CONTRIBUTING.md, "How the code should read"):

- ``data`` is indexed ``(z, y, x)``: ``data[k, j, i]`` is the voxel with index ``(i, j, k)``.
- ``affine`` is the 4x4 voxel-to-world matrix in the NIfTI sense: it maps the column vector
  ``(i, j, k, 1)`` (x index first) to world millimetres ``(x, y, z, 1)`` in RAS+ orientation
  (+x towards the patient's Right, +y Anterior, +z Superior; DICOM's LPS is converted on load).
- ``spacing`` is derived from the affine: the length in mm of one step along i, j, k.
- ``labels`` is an integer array on the same grid (same shape), 0 = unlabeled.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .errors import VomkitError

_LABEL_DTYPES = (np.uint8, np.uint16, np.int16, np.int32, np.uint32, np.int64, np.int8)
# Structure ids travel through int32 buffers (``RayBuffers.ids``): larger ids would wrap.
_MAX_LABEL_ID = np.iinfo(np.int32).max


@dataclass(frozen=True)
class Structure:
    """One labelled structure: its id in the label volume, a name and a display color."""

    id: int
    name: str
    color: tuple[float, float, float] | None = None


def find_structure(structures, sid: int) -> Structure | None:
    """The structure of label ``sid`` among ``structures``, or None."""
    return next((s for s in structures if s.id == sid), None)


@dataclass(frozen=True, eq=False)
class Volume:
    """A scalar volume with its geometry, and an optional label volume on the same grid.

    Attributes:
        data: 3-D array indexed (z, y, x), any real dtype (integer volumes are sampled as is).
        affine: 4x4 float64 voxel-index (i, j, k, 1) -> world mm (x, y, z, 1), RAS+.
        labels: optional integer array of ``data.shape``; 0 = unlabeled.
        structures: names and colors for label ids (may be empty; ids not listed are unnamed).
        source: where the volume came from (a path or a description), for messages.
        geometry_assumed: None when the file gave the geometry; else one line saying what
            the reader assumed (e.g. a DICOM image without plane positions: spacing,
            orientation, slice order), which ``vomkit info`` reports.
    """

    data: np.ndarray
    affine: np.ndarray = field(default_factory=lambda: np.eye(4))
    labels: np.ndarray | None = None
    structures: tuple[Structure, ...] = ()
    source: str = "<array>"
    geometry_assumed: str | None = None

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 3:
            raise VomkitError(f"{self.source}: expected a 3-D volume, got shape {data.shape}")
        if min(data.shape) < 2:
            raise VomkitError(
                f"{self.source}: volume of shape {data.shape} (z, y, x) is too thin to "
                "render; every axis needs at least 2 voxels"
            )
        if not (np.issubdtype(data.dtype, np.integer) or np.issubdtype(data.dtype, np.floating)):
            raise VomkitError(f"{self.source}: unsupported voxel type {data.dtype}")
        if data.dtype.byteorder not in ("=", "|"):
            data = data.astype(data.dtype.newbyteorder("="))
        if data.dtype == np.float16:
            data = data.astype(np.float32)
        data = np.ascontiguousarray(data)
        if np.issubdtype(data.dtype, np.floating) and not np.isfinite(data).all():
            raise VomkitError(f"{self.source}: the volume contains NaN or infinite values")
        object.__setattr__(self, "data", data)
        if data.dtype.kind == "f" or data.dtype.itemsize == 8:
            self._check_range()

        affine = np.asarray(self.affine, dtype=np.float64)
        if affine.shape != (4, 4) or not np.isfinite(affine).all():
            raise VomkitError(f"{self.source}: the voxel-to-world affine must be a finite 4x4")
        if abs(np.linalg.det(affine[:3, :3])) < 1e-12:
            raise VomkitError(f"{self.source}: the voxel-to-world affine is singular")
        object.__setattr__(self, "affine", affine)

        if self.labels is not None:
            labels = np.asarray(self.labels)
            if labels.shape != data.shape:
                raise VomkitError(
                    f"{self.source}: label volume of shape {labels.shape} (z, y, x) does not "
                    f"share the image grid {data.shape}"
                )
            if labels.size and (labels.min() < 0 or labels.max() > _MAX_LABEL_ID):
                raise VomkitError(
                    f"{self.source}: label ids must lie in 0 .. 2**31 - 1 (found "
                    f"{labels.min()} .. {labels.max()})"
                )
            if not np.issubdtype(labels.dtype, np.integer):
                if np.issubdtype(labels.dtype, np.floating) and np.all(np.mod(labels, 1) == 0):
                    labels = labels.astype(np.int32)
                else:
                    raise VomkitError(
                        f"{self.source}: label volume must hold integers, got {labels.dtype}"
                    )
            if labels.dtype.byteorder not in ("=", "|") or labels.dtype not in _LABEL_DTYPES:
                labels = labels.astype(np.int32)
            object.__setattr__(self, "labels", np.ascontiguousarray(labels))

    def _check_range(self) -> None:
        """Refuse values the transfer-function table cannot span (float64 or 64-bit ints)."""
        lo, hi = self.value_range
        span = hi - lo
        if not np.isfinite(span) or (span == 0 and lo + 1.0 == lo):
            raise VomkitError(
                f"{self.source}: values {lo:g} .. {hi:g} cannot be rendered (the range "
                "overflows, or a constant beyond 2**53 has no resolution); rescale the data"
            )

    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape (nz, ny, nx)."""
        return tuple(self.data.shape)  # type: ignore[return-value]

    @property
    def spacing(self) -> tuple[float, float, float]:
        """Voxel size in mm along the i, j, k (x, y, z index) axes."""
        return grid_spacing(self.affine)

    @functools.cached_property
    def value_range(self) -> tuple[float, float]:
        """(min, max) of the data, computed once (the data never changes)."""
        return float(self.data.min()), float(self.data.max())

    def with_labels(
        self, labels: np.ndarray | None, structures: tuple[Structure, ...] = ()
    ) -> Volume:
        """A copy with another label volume (checked to share the grid)."""
        return Volume(
            data=self.data,
            affine=self.affine,
            labels=labels,
            structures=structures,
            source=self.source,
            geometry_assumed=self.geometry_assumed,
        )

    def structure(self, sid: int) -> Structure | None:
        return find_structure(self.structures, sid)

    def label_ids(self) -> list[int]:
        """Label ids present in the label volume (0 excluded)."""
        if self.labels is None:
            return []
        return [int(v) for v in np.unique(self.labels) if v != 0]

    def bounds_world(self) -> np.ndarray:
        """The 8 corners (8, 3) in world mm of the box spanned by the voxel centres."""
        return grid_corners(self.shape, self.affine)


def grid_spacing(affine: np.ndarray) -> tuple[float, float, float]:
    """Voxel size in mm along the i, j, k (x, y, z index) axes of a voxel-to-world affine."""
    return tuple(float(v) for v in np.linalg.norm(affine[:3, :3], axis=0))  # type: ignore[return-value]


def grid_corners(shape: tuple[int, int, int], affine: np.ndarray) -> np.ndarray:
    """The 8 corners (8, 3) in world mm of the box spanned by the centres of the voxels of
    ``shape`` ``(nz, ny, nx)``."""
    nz, ny, nx = shape
    corners = np.array(
        [[i, j, k, 1.0] for i in (0, nx - 1) for j in (0, ny - 1) for k in (0, nz - 1)]
    )
    return (affine @ corners.T).T[:, :3]


def volume_from_array(
    data: np.ndarray,
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
    *,
    labels: np.ndarray | None = None,
    source: str = "<array>",
) -> Volume:
    """Build a Volume from a (z, y, x) array and an (x, y, z) voxel spacing in mm."""
    sx, sy, sz = (float(v) for v in spacing)
    if min(sx, sy, sz) <= 0 or not np.isfinite([sx, sy, sz]).all():
        raise VomkitError(f"{source}: voxel spacing must be positive, got {spacing}")
    return Volume(data=data, affine=np.diag([sx, sy, sz, 1.0]), labels=labels, source=source)


def parse_structures(volume: Volume, text: str, what: str, *, missing: str) -> tuple[int, ...]:
    """``ID[,ID...]`` (label ids or structure names, any case) as ids present in ``volume``'s
    labels; a :class:`ParameterError` names ``what`` (``missing``: how to give labels)."""
    from .errors import ParameterError

    has_labels = getattr(volume, "has_labels", None)
    if (volume.labels is None) if has_labels is None else not has_labels:
        raise ParameterError(f"{what} needs a label volume: {missing}")
    present = volume.label_ids()
    names = {s.name.lower(): s.id for s in volume.structures}
    ids = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        if item.lstrip("-").isdigit():
            sid = int(item)
        elif item.lower() in names:
            sid = names[item.lower()]
        else:
            known = ", ".join(sorted(names)) or "none"
            raise ParameterError(f"{what}: unknown structure {item!r} (names: {known})")
        if sid not in present:
            shown = ", ".join(str(i) for i in present[:20]) or "none"
            raise ParameterError(
                f"{what}: structure {sid} is not in the label volume (ids present: {shown})"
            )
        ids.append(sid)
    if not ids:
        raise ParameterError(f"{what}: no structure given")
    return tuple(ids)
