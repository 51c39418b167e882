"""vomkit's voxel-to-world affine and napari's, one to the other.

vomkit's affine (:class:`vomkit.Volume`) maps the column ``(i, j, k, 1)``, x index first, to
world millimetres ``(x, y, z, 1)``, RAS+, while the array is indexed ``(z, y, x)``. napari's
affine maps the array's own index order, ``(z, y, x)`` here, to napari's world in the same
order. napari's world is vomkit's in millimetres with its axes listed last first: world axis 0
is z (superior), 1 is y (anterior), 2 is x (the patient's right). Both conversions reverse the
three axes of the matrix and of its translation (``P A P`` with ``P`` the reversal), which is
exact in floating point: a layer made from a vomkit affine gives that affine back bit for bit.
"""

from __future__ import annotations

import numpy as np

from ..errors import VomkitError


def _reversed(matrix: np.ndarray) -> np.ndarray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4) or not np.isfinite(m).all():
        raise VomkitError(f"an affine must be a finite 4x4 matrix, got shape {m.shape}")
    out = np.eye(4)
    out[:3, :3] = m[2::-1, 2::-1]
    out[:3, 3] = m[2::-1, 3]
    return out


def napari_affine(affine: np.ndarray) -> np.ndarray:
    """vomkit's 4x4 affine (``(i, j, k)`` to ``(x, y, z)`` mm) as napari's (the ``(z, y, x)``
    index to world ``(z, y, x)`` mm)."""
    return _reversed(affine)


def vomkit_affine(matrix: np.ndarray) -> np.ndarray:
    """napari's 4x4 data-to-world matrix of a 3-D layer as vomkit's affine."""
    return _reversed(matrix)


def layer_matrix(layer) -> np.ndarray:
    """The 4x4 data-to-world matrix of a 3-D napari layer: its ``affine`` composed with its
    ``scale``, ``translate``, ``rotate`` and ``shear`` (napari's ``affine * (rotate * shear *
    scale + translate)``), in napari's axis order."""
    transform = getattr(layer, "_data_to_world", None)
    matrix = getattr(transform, "affine_matrix", None)
    if matrix is not None and np.shape(matrix) == (4, 4):
        return np.asarray(matrix, dtype=np.float64)
    # Any napari without the composed transform: map the origin and the unit steps.
    origin = np.asarray(layer.data_to_world((0.0, 0.0, 0.0)), dtype=np.float64)
    out = np.eye(4)
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = 1.0
        out[:3, axis] = np.asarray(layer.data_to_world(step), dtype=np.float64) - origin
    out[:3, 3] = origin
    return out


def layer_affine(layer) -> np.ndarray:
    """A 3-D napari layer's data-to-world transform as vomkit's affine."""
    return vomkit_affine(layer_matrix(layer))
