"""A procedural CT head phantom: the built-in scan ``phantom`` (``vomkit.sample()``).

:func:`make_phantom` builds, in well under a second at the default size, a CT-like head in
Hounsfield units with a label volume and named, coloured structures. Every structure is
described by a signed distance in millimetres (negative inside) and painted onto the grid
with a one-voxel linear ramp, so surfaces carry partial-volume values and shade smoothly,
and labels follow the same surfaces (a voxel takes a label where its centre lies inside).

Anatomy, in world mm (RAS+: +x right, +y anterior, +z superior; the volume centre is at 0):

- soft tissue ~40 HU in a deformed ellipsoidal cranium joined smoothly to a face, a nose
  bump at +y, ears and a neck stub down -z, with a 3 mm subcutaneous fat layer (-90 HU)
  under 2 mm of skin, and an air-filled airway in the neck;
- a 7 mm skull shell (cortical tables 1200 HU around 750 HU diploe) with orbits (bony
  bowls holding fat and eyes) opening at the face and a foramen magnum at the bottom, a
  mandible, and cervical vertebrae around a spinal cord;
- brain (grey 38 HU, white 26 HU) with a folded surface under a thin CSF rim (8 HU), and
  two crescent-shaped lateral ventricles (CSF, 5 HU);
- contrast-filled arteries (420 HU): carotid and vertebral arteries entering from the neck,
  a circle of Willis, and anterior, middle and posterior cerebral artery trees that branch
  recursively (from ``seed``) and spread along the cortex;
- Gaussian noise (sigma 8 HU).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .volume import Structure, Volume

#: Edge length in mm of the cubic field of view; the anatomy is a fixed size inside it.
FIELD_OF_VIEW_MM = 224.0

SKIN, SKULL, BRAIN, VENTRICLES, VESSELS = 1, 2, 3, 4, 5

STRUCTURES = (
    Structure(SKIN, "skin", (0.93, 0.75, 0.63)),
    Structure(SKULL, "skull", (0.95, 0.92, 0.84)),
    Structure(BRAIN, "brain", (0.9, 0.6, 0.6)),
    Structure(VENTRICLES, "ventricles", (0.4, 0.6, 1.0)),
    Structure(VESSELS, "vessels", (0.85, 0.1, 0.1)),
)

# Hounsfield units of the tissues.
_AIR = -1000.0
_SOFT_TISSUE = 40.0
_FAT = -90.0
_ORBIT_FAT = -80.0
_EYE = 12.0
_CSF_RIM = 8.0
_CSF = 5.0
_GREY = 38.0
_WHITE = 26.0
_DIPLOE = 750.0
_CORTICAL = 1200.0
_THIN_BONE = 1000.0
_VERTEBRA = 900.0
_VESSEL = 420.0
_NOISE_SIGMA = 8.0

# Layers under the scalp, as depths in mm below the cranium surface.
_FAT_DEPTH = (2.0, 5.0)
_SKULL_DEPTH = (7.0, 14.0)
_BRAIN_DEPTH = 16.5
_WHITE_DEPTH = 26.0

# Geometry, in world mm.
_CRANIUM = ((0.0, 0.0, 18.0), (70.0, 85.0, 80.0))
_FACE = ((0.0, 38.0, -30.0), (50.0, 46.0, 60.0))
_NOSE = ((0.0, 82.0, -14.0), (10.0, 15.0, 22.0))
_EAR = ((70.0, -6.0, 2.0), (7.0, 15.0, 27.0))
_NECK = ((0.0, -8.0), (46.0, 44.0), (-104.0, -30.0))  # centre (x, y), radii, z range
_ORBIT_CENTRE = (30.0, 56.0, 2.0)  # and its mirror at -x
_ORBIT_RADIUS = 17.0
_EYE_CENTRE = (30.0, 60.0, 2.0)
_EYE_RADIUS = 11.5
_FORAMEN = ((0.0, -16.0), 16.0)  # centre (x, y) and radius of the foramen magnum
_CORD = ((0.0, -18.0), 7.0)
_AIRWAY = ((0.0, 22.0), 7.0, -46.0)  # centre (x, y), radius, top z
_MANDIBLE = ((0.0, 32.0), (32.0, 36.0), 6.0)  # centre (x, y), radii, thickness


class _Grid:
    """World coordinates (mm) of the voxel centres, and boxes of them for local work."""

    def __init__(self, shape: tuple[int, int, int], spacing: tuple[float, float, float]) -> None:
        self.shape = shape
        self.spacing = spacing
        nz, ny, nx = shape
        sx, sy, sz = spacing
        self.axes = [  # x, y, z voxel-centre coordinates, centred on 0
            ((np.arange(n) - (n - 1) / 2) * s).astype(np.float32)
            for n, s in ((nx, sx), (ny, sy), (nz, sz))
        ]
        # Width of the partial-volume ramp: about one voxel.
        self.ramp = float(np.cbrt(sx * sy * sz))
        # Every point is within half a voxel diagonal of a voxel centre: tubes at least this
        # thick rasterise to 26-connected voxel chains whatever their direction.
        self.min_tube_radius = 0.5 * math.sqrt(sx * sx + sy * sy + sz * sz)

    def box(self, lo: Sequence[float], hi: Sequence[float]):
        """Slices and broadcastable (x, y, z) coordinates of the voxels in [lo, hi] mm."""
        ranges = []
        for c, a, b in zip(self.axes, lo, hi, strict=True):
            i0, i1 = np.searchsorted(c, a), np.searchsorted(c, b, side="right")
            if i0 >= i1:
                return None
            ranges.append(slice(int(i0), int(i1)))
        sx, sy, sz = ranges
        x = self.axes[0][sx][None, None, :]
        y = self.axes[1][sy][None, :, None]
        z = self.axes[2][sz][:, None, None]
        return (sz, sy, sx), x, y, z

    def full(self):
        return self.box((-np.inf,) * 3, (np.inf,) * 3)


def _paint(hu, labels, dist, value, label, ramp: float) -> None:
    """Blend ``value`` into ``hu`` inside the surface ``dist = 0`` (mm, negative inside).

    The blend weight ramps linearly from 0 to 1 over one ``ramp`` across the surface (the
    partial-volume effect); ``labels`` takes ``label`` where the voxel centre is inside.
    """
    w = np.multiply(dist, -1.0 / ramp, dtype=np.float32)
    w += 0.5
    np.clip(w, 0.0, 1.0, out=w)
    hu += (value - hu) * w
    if label is not None:
        labels[dist <= 0] = label


def _ellipsoid_sdf(x, y, z, centre, axes, deform=None):
    """Approximate signed distance (mm) to an ellipsoid, r - 1 over |grad r| (exact near it).

    ``deform(X, Y, Z)`` may return a low-order radius change in the normalised coordinates.
    """
    X, Y, Z = (x - centre[0]) / axes[0], (y - centre[1]) / axes[1], (z - centre[2]) / axes[2]
    X2, Y2, Z2 = X * X, Y * Y, Z * Z  # 1-D for grid axes: cheap
    r2 = X2 + Y2 + Z2
    q2 = X2 / axes[0] ** 2 + Y2 / axes[1] ** 2 + Z2 / axes[2] ** 2
    q2 += 1e-12
    d = np.sqrt(r2)
    d -= 1.0
    if deform is not None:
        d -= deform(X, Y, Z)
    r2 /= q2
    d *= np.sqrt(r2)
    return d


def _cranium_deformation(X, Y, Z):
    """Low-frequency shape of the cranium: narrower forehead, sloped brow, mild asymmetry."""
    return (
        -0.08 * (Y * (X * X))
        + 0.07 * (Y * Z)
        - 0.03 * (Z * Z)
        + 0.012 * (X * Y)
        + 0.015 * (np.sin(2.5 * X + 1.0) * np.sin(2.0 * Y + 0.4))
    )


def _cranium_sdf(x, y, z):
    return _ellipsoid_sdf(x, y, z, *_CRANIUM, deform=_cranium_deformation)


def _face_sdf(x, y, z):
    return _ellipsoid_sdf(x, y, z, *_FACE)


def _smooth_union(a, b, k: float):
    """Polynomial smooth minimum of two distances, blending over ``k`` mm."""
    h = np.subtract(b, a)
    h *= 0.5 / k
    h += 0.5
    np.clip(h, 0.0, 1.0, out=h)
    out = b + (a - b) * h
    h *= h - 1.0
    h *= k
    out += h
    return out


def _merge(grid: _Grid, d_head, sdf, lo, hi, k: float) -> None:
    """Smooth-union a part into the head distance, working only on its padded box."""
    pad = k + 2 * grid.ramp
    box = grid.box([v - pad for v in lo], [v + pad for v in hi])
    if box is None:
        return
    sl, x, y, z = box
    d_head[sl] = _smooth_union(d_head[sl], sdf(x, y, z), k)


def _ellipse_box(centre, axes):
    """The (lo, hi) corners in mm of an axis-aligned ellipsoid's bounding box."""
    c, a = np.asarray(centre, float), np.asarray(axes, float)
    return c - a, c + a


def _head_sdf(grid: _Grid):
    """Distances to the cranium and to the whole head surface, on the full grid."""
    _, x, y, z = grid.full()
    d_cran = _cranium_sdf(x, y, z)
    d_head = d_cran.copy()
    _merge(grid, d_head, _face_sdf, *_ellipse_box(*_FACE), k=14.0)
    _merge(grid, d_head, lambda x, y, z: _ellipsoid_sdf(x, y, z, *_NOSE), *_ellipse_box(*_NOSE), 6)
    for side in (1.0, -1.0):
        centre = (side * _EAR[0][0], *_EAR[0][1:])
        _merge(
            grid,
            d_head,
            lambda x, y, z, c=centre: _ellipsoid_sdf(x, y, z, c, _EAR[1]),
            *_ellipse_box(centre, _EAR[1]),
            k=5.0,
        )
    (ncx, ncy), (nrx, nry), (z0, z1) = _NECK

    def neck(x, y, z):
        d = _ellipsoid_sdf(x, y, np.float32(0.0), (ncx, ncy, 0.0), (nrx, nry, 1.0))
        return np.maximum(np.maximum(d, z - z1), z0 - z)

    _merge(grid, d_head, neck, (ncx - nrx, ncy - nry, z0), (ncx + nrx, ncy + nry, z1), k=14.0)
    return d_cran, d_head


def _folds(x, y, z, f: float, phase: float):
    """A separable pattern in [-1, 1] with a period of about 2 pi / f mm (cortical folds)."""
    return np.sin(f * x + phase) * np.sin(0.9 * f * y + 2 * phase) * np.sin(1.1 * f * z + 0.7)


def _skull_and_brain(grid: _Grid, hu, labels, d_cran) -> None:
    (cx, cy, cz), (ax, ay, az) = _CRANIUM
    box = grid.box((cx - 1.2 * ax, cy - 1.2 * ay, cz - 1.2 * az), (cx + 1.2 * ax, np.inf, np.inf))
    sl, x, y, z = box
    d = d_cran[sl]
    h, lab = hu[sl], labels[sl]
    outer, inner = _SKULL_DEPTH
    d_bone = np.maximum(d + outer, -(d + inner))
    (fx, fy), fr = _FORAMEN
    d_foramen = np.maximum(np.sqrt((x - fx) ** 2 + (y - fy) ** 2) - fr, z - 0.0)
    np.maximum(d_bone, -d_foramen, out=d_bone)
    # Cortical tables (1200 HU) 2 mm thick either side of the diploe (750 HU).
    t = np.abs(d + (outer + inner) / 2)
    t -= (inner - outer) / 2 - 2.0
    np.clip(t + 0.5, 0.0, 1.0, out=t)
    bone = _DIPLOE + (_CORTICAL - _DIPLOE) * t
    _paint(h, lab, d_bone, bone, SKULL, grid.ramp)
    _paint(h, lab, d + inner, _CSF_RIM, None, grid.ramp)
    _paint(h, lab, d + _BRAIN_DEPTH + 1.5 * _folds(x, y, z, 0.3, 0.3), _GREY, BRAIN, grid.ramp)
    _paint(h, lab, d + _WHITE_DEPTH + 3.0 * _folds(x, y, z, 0.22, 1.3), _WHITE, None, grid.ramp)


def _neck(grid: _Grid, hu, labels) -> None:
    """Spinal cord, cervical vertebrae and the airway."""
    box = grid.box((-40.0, -50.0, -np.inf), (40.0, 40.0, -38.0))
    if box is None:
        return
    sl, x, y, z = box
    h, lab = hu[sl], labels[sl]
    (ccx, ccy), cr = _CORD
    rho_cord = np.sqrt((x - ccx) ** 2 + (y - ccy) ** 2)
    d_cord = np.maximum(np.maximum(rho_cord - cr, z + 40.0), _NECK[2][0] - z)
    _paint(h, lab, d_cord, _GREY, BRAIN, grid.ramp)
    # Vertebrae: a body in front of a ring around the cord, 13 mm slabs every 17 mm.
    d_body = np.sqrt(x**2 + (y - 2.0) ** 2) - 10.0
    d_ring = np.maximum(rho_cord - 13.0, 9.0 - rho_cord)
    zloc = np.mod(z + 100.0, 17.0)
    d_slab = np.maximum(np.abs(zloc - 6.5) - 6.5, np.maximum(-100.0 - z, z + 58.0))
    _paint(h, lab, np.maximum(np.minimum(d_body, d_ring), d_slab), _VERTEBRA, SKULL, grid.ramp)
    (ax_, ay_), ar, atop = _AIRWAY
    d_air = np.maximum(np.sqrt((x - ax_) ** 2 + (y - ay_) ** 2) - ar, z - atop)
    _paint(h, lab, d_air, _AIR, 0, grid.ramp)


def _mandible(grid: _Grid, hu, labels, d_cran, d_head) -> None:
    """A U-shaped band of bone in the lower face, its back ends rising towards the skull."""
    (cx, cy), (rx, ry), thickness = _MANDIBLE
    box = grid.box((cx - rx - 2, 0.0, -80.0), (cx + rx + 2, cy + ry + 2, -40.0))
    if box is None:
        return
    sl, x, y, z = box
    d_u = _ellipsoid_sdf(x, y, np.float32(0.0), (cx, cy, 0.0), (rx, ry, 1.0))
    d_u = np.maximum(d_u, -(d_u + thickness))  # (1, ny, nx)
    d_body = np.maximum(np.maximum(z + 56.0, -78.0 - z), 10.0 - y)
    d_ramus = np.maximum(np.maximum(z + 44.0, -78.0 - z), np.abs(y - 12.0) - 6.0)
    d_ramus = np.maximum(d_ramus, -(d_cran[sl] + _SKULL_DEPTH[0]))  # stop at the skull
    d = np.maximum(np.maximum(np.minimum(d_body, d_ramus), d_u), d_head[sl] + 4.0)
    _paint(hu[sl], labels[sl], d, _THIN_BONE, SKULL, grid.ramp)


def _orbits(grid: _Grid, hu, labels, d_cran, d_head) -> None:
    """Eye sockets: fat-filled cavities through the skull, lined with bone, holding eyes."""
    for side in (1.0, -1.0):
        c = (side * _ORBIT_CENTRE[0], *_ORBIT_CENTRE[1:])
        e = (side * _EYE_CENTRE[0], *_EYE_CENTRE[1:])
        pad = _ORBIT_RADIUS + 3 + grid.ramp
        box = grid.box([v - pad for v in c], [v + pad for v in c])
        if box is None:
            continue
        sl, x, y, z = box
        h, lab = hu[sl], labels[sl]
        r = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
        dh = d_head[sl]
        _paint(h, lab, np.maximum(r - _ORBIT_RADIUS, dh + 3.0), _ORBIT_FAT, SKIN, grid.ramp)
        d_lining = np.maximum(np.maximum(r - _ORBIT_RADIUS - 2.5, _ORBIT_RADIUS - r), y - c[1] - 2)
        d_lining = np.maximum(d_lining, d_cran[sl] + _SKULL_DEPTH[0])
        _paint(h, lab, d_lining, _THIN_BONE, SKULL, grid.ramp)
        r_eye = np.sqrt((x - e[0]) ** 2 + (y - e[1]) ** 2 + (z - e[2]) ** 2)
        _paint(h, lab, np.maximum(r_eye - _EYE_RADIUS, dh + 1.5), _EYE, SKIN, grid.ramp)


def _ventricles(grid: _Grid, hu, labels) -> None:
    """Two lateral ventricles: tubes along a crescent arc over the thalamus, in y-z.

    The arc runs from the frontal horn (anterior, slightly down) over the top to the
    occipital horn (posterior, down); the tube is thickest in the body and diverges
    laterally towards the back.
    """
    yc, zc, radius = -4.0, 16.0, 26.0
    theta0 = math.radians(115.0)  # angle from +z towards +y: frontal horn at +theta0
    for side in (1.0, -1.0):
        x0, x1 = sorted((side * 4.0, side * 30.0))
        box = grid.box((x0, yc - 40.0, zc - 20.0), (x1, yc + 40.0, zc + radius + 10.0))
        if box is None:
            continue
        sl, x, y, z = box
        dy, dz = y - yc, z - zc  # (1, ny, 1), (nz, 1, 1)
        theta = np.clip(np.arctan2(dy, dz), -theta0, theta0)  # (nz, ny, 1)
        t = (theta0 - theta) / (2 * theta0)  # 0 frontal .. 1 occipital
        d_arc = np.sqrt((dy - radius * np.sin(theta)) ** 2 + (dz - radius * np.cos(theta)) ** 2)
        xc = side * (9.0 + 8.0 * t)
        tube = 3.5 + 5.0 * np.sin(np.pi * np.clip(t * 1.15, 0.0, 1.0))
        d = np.sqrt((1.25 * d_arc) ** 2 + (x - xc) ** 2) - tube
        _paint(hu[sl], labels[sl], d, _CSF, VENTRICLES, grid.ramp)


# --- arteries -------------------------------------------------------------------------------

_MAX_GENERATION = 7
_MIN_RADIUS = 0.25


def _inside_brain(p: np.ndarray) -> bool:
    if float(_cranium_sdf(p[0], p[1], p[2])) > -15.5:
        return False
    for side in (1.0, -1.0):
        c = (side * _ORBIT_CENTRE[0], *_ORBIT_CENTRE[1:])
        if np.hypot(np.hypot(p[0] - c[0], p[1] - c[1]), p[2] - c[2]) < _ORBIT_RADIUS + 5:
            return False
    return True


def _outward(p: np.ndarray) -> np.ndarray:
    (c, a) = _CRANIUM
    n = (p - np.asarray(c)) / np.asarray(a) ** 2
    return n / np.linalg.norm(n)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _grow_tree(rng, p, u, length, radius, segments) -> None:
    """Grow one artery tree from ``p`` along ``u``, appending (a, b, radius) segments.

    Each branch is three slightly wiggling steps; deep in the brain it heads for the
    cortex, near the cortex it turns along the surface; a step that would leave the brain
    (or enter an orbit) is turned tangential once, then the branch ends. A branch splits
    into two thinner, shorter children until ``_MAX_GENERATION`` or ``_MIN_RADIUS``.
    """
    stack = [(np.asarray(p, float), _unit(np.asarray(u, float)), length, radius, 0)]
    while stack:
        p, u, length, radius, gen = stack.pop()
        alive = True
        for _ in range(3):
            n = _outward(p)
            depth = -float(_cranium_sdf(p[0], p[1], p[2]))
            u = u + 0.3 * rng.standard_normal(3)
            if depth < 28.0:
                u = u - max(float(u @ n), 0.0) * n
            else:
                u = u + 0.25 * n
            u = _unit(u)
            q = p + u * (length / 3)
            if not _inside_brain(q):
                u = _unit(u - float(u @ n) * n - 0.3 * n)
                q = p + u * (length / 3)
                if not _inside_brain(q):
                    alive = False
                    break
            segments.append((p, q, radius))
            p = q
        if not alive or gen >= _MAX_GENERATION or radius * 0.62 < _MIN_RADIUS:
            continue
        w = np.cross(u, rng.standard_normal(3))
        w = _unit(w)
        a1, a2 = rng.uniform(0.3, 0.6), rng.uniform(0.5, 0.9)
        stack.append((p, np.cos(a2) * u - np.sin(a2) * w, 0.8 * length, 0.62 * radius, gen + 1))
        stack.append((p, np.cos(a1) * u + np.sin(a1) * w, 0.85 * length, 0.8 * radius, gen + 1))


def _polyline(points, radius, segments) -> None:
    pts = [np.asarray(p, float) for p in points]
    segments.extend((a, b, radius) for a, b in zip(pts[:-1], pts[1:], strict=True))


def _artery_segments(rng) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The arterial tree as straight tube segments (a, b, radius) in world mm."""
    segs: list[tuple[np.ndarray, np.ndarray, float]] = []
    basilar_top = (0.0, -8.0, -32.0)
    for s in (1.0, -1.0):
        ica_top = (s * 14.0, 8.0, -30.0)
        aca_start = (s * 3.0, 26.0, -24.0)
        # Internal carotid (with its siphon) and vertebral arteries from the neck.
        _polyline(
            [
                (s * 20, 10, -102),
                (s * 19, 10, -75),
                (s * 16, 12, -50),
                (s * 15, 16, -38),
                ica_top,
            ],
            2.4,
            segs,
        )
        vertebral = [(s * 15, -14, -102), (s * 13, -16, -80), (s * 8, -20, -62), (s * 2, -15, -48)]
        _polyline(vertebral, 1.6, segs)
        # Circle of Willis: posterior communicating artery and the A1 segment.
        _polyline([ica_top, (s * 6, -6, -32)], 0.8, segs)
        _polyline([ica_top, aca_start], 1.3, segs)
    _polyline([(0.0, -15.0, -48.0), basilar_top], 1.8, segs)
    _polyline([(-3.0, 26.0, -24.0), (3.0, 26.0, -24.0)], 0.7, segs)  # anterior communicating
    for s in (1.0, -1.0):
        # Middle, anterior and posterior cerebral arteries, then their branching trees.
        _grow_tree(rng, (s * 14.0, 8.0, -30.0), (s * 1.0, 0.15, 0.25), 28.0, 1.5, segs)
        _grow_tree(rng, (s * 3.0, 26.0, -24.0), (s * 0.05, 0.5, 0.85), 26.0, 1.2, segs)
        _grow_tree(rng, basilar_top, (s * 0.6, -0.7, 0.35), 26.0, 1.3, segs)
    return segs


def _paint_segment(grid: _Grid, hu, labels, a, b, radius: float) -> None:
    """Rasterise a tube by distance to the segment, on the segment's bounding box only."""
    r = max(radius, grid.min_tube_radius)  # thin vessels stay connected on the grid
    pad = r + grid.ramp
    box = grid.box(np.minimum(a, b) - pad, np.maximum(a, b) + pad)
    if box is None:
        return
    sl, x, y, z = box
    bx, by, bz = (float(v) for v in b - a)
    px, py, pz = x - float(a[0]), y - float(a[1]), z - float(a[2])
    t = px * bx + py * by + pz * bz
    t *= 1.0 / max(bx * bx + by * by + bz * bz, 1e-12)
    np.clip(t, 0.0, 1.0, out=t)
    d2 = (px - t * bx) ** 2
    d2 += (py - t * by) ** 2
    d2 += (pz - t * bz) ** 2
    d = np.sqrt(d2)
    d -= r
    _paint(hu[sl], labels[sl], d, _VESSEL, VESSELS, grid.ramp)


# --- public API -------------------------------------------------------------------------------


def _grid_geometry(size: int, spacing) -> tuple[tuple[int, int, int], tuple[float, float, float]]:
    if spacing is None:
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
            raise ParameterError(f"phantom size must be a whole number of voxels, got {size!r}")
        if not 16 <= size <= 1024:
            raise ParameterError(f"phantom size must be in [16, 1024] voxels, got {size}")
        s = FIELD_OF_VIEW_MM / int(size)
        return (int(size),) * 3, (s, s, s)
    try:
        sp = tuple(float(v) for v in spacing)
    except (TypeError, ValueError):
        raise ParameterError(
            f"phantom spacing must be three numbers in mm, got {spacing!r}"
        ) from None
    if len(sp) != 3 or not all(np.isfinite(sp)) or min(sp) <= 0:
        raise ParameterError(
            f"phantom spacing must be three positive mm (x, y, z), got {spacing!r}"
        )
    nx, ny, nz = (round(FIELD_OF_VIEW_MM / s) for s in sp)
    if not all(16 <= n <= 1024 for n in (nx, ny, nz)):
        raise ParameterError(
            f"phantom spacing {sp} mm gives a grid of {nx}x{ny}x{nz} voxels; each axis must "
            f"have 16..1024 (the field of view is {FIELD_OF_VIEW_MM:g} mm)"
        )
    return (nz, ny, nx), sp  # type: ignore[return-value]


def _check_seed(seed) -> None:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"phantom seed must be a non-negative integer, got {seed!r}")


def make_phantom(
    size: int = 160,
    *,
    seed: int = 0,
    spacing: tuple[float, float, float] | None = None,
) -> Volume:
    """Build the procedural CT head phantom (HU, int16) with labels and structures.

    The field of view is a fixed cube of :data:`FIELD_OF_VIEW_MM` (224 mm) centred on the
    world origin, and the anatomy keeps its size in mm whatever the grid.

    Args:
        size: voxels along each axis of the default isotropic grid (spacing 224 / size mm:
            1.4 mm at 160). Ignored when ``spacing`` is given.
        seed: seeds the branching of the artery trees and the noise; the same seed gives
            identical arrays.
        spacing: voxel size (sx, sy, sz) in mm, possibly anisotropic. The grid then has
            ``round(224 / s)`` voxels along each axis, so the number of voxels changes and
            the head does not.

    Returns:
        A :class:`Volume` of int16 HU indexed (z, y, x), with uint8 labels (1 skin and
        other soft tissue: scalp, fat, neck, eyes and the CSF rim around the brain; 2 skull
        and other bone: mandible, vertebrae; 3 brain and spinal cord; 4 ventricles;
        5 vessels, which override the others; 0 air), :data:`STRUCTURES`, and the RAS+
        affine ``diag(sx, sy, sz, 1)`` translated so that the volume centre is at world
        (0, 0, 0): +x right, +y anterior (the face), +z superior (the neck at -z).
    """
    shape, sp = _grid_geometry(size, spacing)
    _check_seed(seed)
    rng = np.random.default_rng(seed)
    grid = _Grid(shape, sp)

    d_cran, d_head = _head_sdf(grid)
    hu = np.full(shape, _AIR, dtype=np.float32)
    labels = np.zeros(shape, dtype=np.uint8)
    _paint(hu, labels, d_head, _SOFT_TISSUE, SKIN, grid.ramp)
    fat_outer, fat_inner = _FAT_DEPTH
    _paint(hu, labels, np.maximum(d_head + fat_outer, -(d_head + fat_inner)), _FAT, None, grid.ramp)
    _skull_and_brain(grid, hu, labels, d_cran)
    _neck(grid, hu, labels)
    _mandible(grid, hu, labels, d_cran, d_head)
    _orbits(grid, hu, labels, d_cran, d_head)
    _ventricles(grid, hu, labels)
    for a, b, r in _artery_segments(rng):
        _paint_segment(grid, hu, labels, a, b, r)

    hu += rng.standard_normal(shape, dtype=np.float32) * _NOISE_SIGMA
    np.clip(hu, -1024, 3071, out=hu)
    data = np.rint(hu).astype(np.int16)

    nz, ny, nx = shape
    sx, sy, sz = sp
    affine = np.diag([sx, sy, sz, 1.0])
    affine[:3, 3] = [-(nx - 1) / 2 * sx, -(ny - 1) / 2 * sy, -(nz - 1) / 2 * sz]
    return _phantom_volume(data, labels, affine, seed)


def _phantom_volume(data, labels, affine, seed) -> Volume:
    return Volume(
        data=data,
        affine=affine,
        labels=labels,
        structures=STRUCTURES,
        source=f"vomkit phantom (seed={seed})",
    )


CACHE_MAX_SIZE = 256  # grids up to 256^3 (48 MB on disk) go to the cache; larger are rare


def cached_phantom(size: int = 160, *, seed: int = 0) -> Volume:
    """:func:`make_phantom` on the default grid, kept in vomkit's disk cache (:mod:`vomkit.cache`).

    Building the phantom takes about 0.6 s at 160^3; reading it back takes milliseconds. The
    entry's key covers this module's source and numpy's version, so a change of either
    builds it again. Grids above :data:`CACHE_MAX_SIZE` are built each time.
    """
    from .cache import cached_arrays, source_digest

    shape, _ = _grid_geometry(size, None)  # the errors of make_phantom, before any file
    _check_seed(seed)
    if shape[0] > CACHE_MAX_SIZE:
        return make_phantom(size, seed=seed)

    def compute() -> dict[str, np.ndarray]:
        vol = make_phantom(size, seed=seed)
        return {"data": vol.data, "labels": vol.labels, "affine": vol.affine}

    def valid(a: dict[str, np.ndarray]) -> bool:
        return (
            a["data"].shape == shape
            and a["data"].dtype == np.int16
            and a["labels"].shape == shape
            and a["labels"].dtype == np.uint8
            and a["affine"].shape == (4, 4)
        )

    digest = source_digest(Path(__file__).read_bytes(), np.__version__, f"{size} {seed}")
    a = cached_arrays(f"phantom-{size}-{seed}", digest, compute, valid)
    return _phantom_volume(a["data"], a["labels"], a["affine"], seed)
