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


def _upper_shear(shear) -> np.ndarray:
    """napari's shear of a 3-D layer as a matrix: its upper-triangular coefficients
    (row by row) above a unit diagonal, or the matrix itself."""
    values = np.asarray(shear, dtype=np.float64)
    if values.shape == (3, 3):
        return values
    matrix = np.eye(3)
    matrix[np.triu_indices(3, 1)] = values
    return matrix


def layer_matrix(layer) -> np.ndarray:
    """The 4x4 data-to-world matrix of a 3-D napari layer, in napari's axis order: its
    ``affine`` after its ``rotate``, ``shear``, ``scale`` and ``translate``, as napari
    composes them (``affine * (rotate * shear * scale + translate)``), from the layer's public
    attributes."""
    inner = np.eye(4)
    rotate = np.asarray(getattr(layer, "rotate", np.eye(3)), dtype=np.float64)
    shear = _upper_shear(getattr(layer, "shear", np.zeros(3)))
    scale = np.asarray(getattr(layer, "scale", np.ones(3)), dtype=np.float64)
    inner[:3, :3] = rotate @ shear @ np.diag(scale)
    inner[:3, 3] = np.asarray(getattr(layer, "translate", np.zeros(3)), dtype=np.float64)
    outer = getattr(layer, "affine", None)
    outer = np.eye(4) if outer is None else np.asarray(outer.affine_matrix, dtype=np.float64)
    if outer.shape != (4, 4) or inner.shape != (4, 4):
        raise VomkitError(f"layer {getattr(layer, 'name', '?')!r} is not 3-D")
    return outer @ inner


def layer_affine(layer) -> np.ndarray:
    """A 3-D napari layer's data-to-world transform as vomkit's affine."""
    return vomkit_affine(layer_matrix(layer))
