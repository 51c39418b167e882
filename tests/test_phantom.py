"""The procedural head phantom: determinism, HU ranges, labels, anatomy and geometry."""

from __future__ import annotations

import numpy as np
import pytest

from vomkit.errors import ParameterError
from vomkit.phantom import (
    BRAIN,
    FIELD_OF_VIEW_MM,
    SKIN,
    SKULL,
    STRUCTURES,
    VENTRICLES,
    VESSELS,
    make_phantom,
)
from vomkit.volume import Volume

SIZE = 64


@pytest.fixture(scope="module")
def phantom() -> Volume:
    return make_phantom(SIZE, seed=0)


def _world(vol: Volume, mask: np.ndarray) -> np.ndarray:
    """World mm (n, 3) of the voxel centres where ``mask`` (z, y, x) is set."""
    ijk = np.argwhere(mask)[:, ::-1].astype(float)  # (k, j, i) -> (i, j, k)
    return ijk @ vol.affine[:3, :3].T + vol.affine[:3, 3]


def _index(vol: Volume, xyz: tuple[float, float, float]) -> tuple[int, int, int]:
    """(z, y, x) index of the voxel nearest to a world point in mm."""
    ijk = np.linalg.solve(vol.affine, [*xyz, 1.0])[:3]
    i, j, k = (int(round(v)) for v in ijk)
    return k, j, i


def _dilate(mask: np.ndarray) -> np.ndarray:
    """One step of 26-neighbour dilation."""
    out = mask.copy()
    for axis in range(3):
        a = np.moveaxis(out, axis, 0)
        b = a.copy()
        a[1:] |= b[:-1]
        a[:-1] |= b[1:]
    return out


def test_same_seed_gives_identical_arrays(phantom):
    again = make_phantom(SIZE, seed=0)
    np.testing.assert_array_equal(again.data, phantom.data)
    np.testing.assert_array_equal(again.labels, phantom.labels)


def test_other_seed_gives_other_vessels(phantom):
    other = make_phantom(SIZE, seed=1)
    assert not np.array_equal(other.labels == VESSELS, phantom.labels == VESSELS)
    # The rest of the anatomy is fixed: the skull (where no vessel crosses it) is the same.
    free = (other.labels != VESSELS) & (phantom.labels != VESSELS)
    np.testing.assert_array_equal(other.labels[free] == SKULL, phantom.labels[free] == SKULL)


def test_types_grid_and_metadata(phantom):
    assert phantom.data.dtype == np.int16
    assert phantom.labels.dtype == np.uint8
    assert phantom.shape == (SIZE,) * 3
    np.testing.assert_allclose(phantom.spacing, (FIELD_OF_VIEW_MM / SIZE,) * 3)
    np.testing.assert_allclose(np.diag(phantom.affine)[:3], phantom.spacing)
    # The volume centre is the world origin.
    np.testing.assert_allclose(phantom.affine @ [*([(SIZE - 1) / 2] * 3), 1.0], [0, 0, 0, 1])
    assert phantom.source == "vomkit phantom (seed=0)"
    assert [(s.id, s.name) for s in phantom.structures] == [
        (1, "skin"),
        (2, "skull"),
        (3, "brain"),
        (4, "ventricles"),
        (5, "vessels"),
    ]
    assert phantom.structures == STRUCTURES
    assert all(len(s.color) == 3 for s in phantom.structures)


def test_default_grid_is_160_voxels_of_1_4_mm():
    vol = make_phantom()
    assert vol.shape == (160, 160, 160)
    np.testing.assert_allclose(vol.spacing, (1.4, 1.4, 1.4))
    head = _world(vol, vol.labels > 0)
    extent = head.max(axis=0) - head.min(axis=0)
    assert 140 < extent[0] < 180  # ear to ear
    assert 170 < extent[1] < 215  # back of the head to the nose: ~ 200 mm across
    assert set(vol.label_ids()) == {1, 2, 3, 4, 5}


def test_labels_cover_every_structure(phantom):
    ids, counts = np.unique(phantom.labels, return_counts=True)
    assert set(ids.tolist()) == {0, SKIN, SKULL, BRAIN, VENTRICLES, VESSELS}
    assert all(counts > 0)


def test_hounsfield_ranges(phantom):
    data, labels = phantom.data.astype(float), phantom.labels
    n = SIZE
    for k in (0, n - 4):
        for j in (0, n - 4):
            for i in (0, n - 4):
                corner = data[k : k + 4, j : j + 4, i : i + 4]
                assert abs(corner.mean() + 1000) < 5
    assert data.min() >= -1024
    assert data[labels == SKULL].mean() > 500
    assert 20 < data[labels == BRAIN].mean() < 50
    assert data[labels == VENTRICLES].mean() < 20
    assert data[labels == VESSELS].mean() > 250
    assert abs(data[labels == SKIN].mean()) < 100  # soft tissue, fat and partial volume


def test_skin_surface_ramps_from_air_to_tissue():
    vol = make_phantom(128)
    # The profile along +x through the head centre: air, then the skin edge, then tissue.
    k, j, _ = _index(vol, (0.0, 0.0, 20.0))
    row = vol.data[k, j, :].astype(float)
    outside = int(np.argmax(vol.labels[k, j, :] > 0)) - 1
    assert row[outside - 3] < -950
    assert -950 < row[outside : outside + 2].mean() < 0  # a partial-volume step
    assert row[outside + 2 : outside + 4].mean() > -200


def test_vessels_form_one_tree_inside_the_head(phantom):
    vessels = phantom.labels == VESSELS
    # Grow a 26-connected component from the lowest vessel voxel (an artery in the neck).
    start = np.argwhere(vessels)
    start = tuple(start[start[:, 0].argmin()])
    component = np.zeros_like(vessels)
    component[start] = True
    while True:
        grown = _dilate(component) & vessels
        if grown.sum() == component.sum():
            break
        component = grown
    assert component.sum() >= 0.9 * vessels.sum()
    # Vessels run inside tissue: 3 voxels away along x and y there is still no air.
    inside = phantom.labels > 0
    z, y, x = np.nonzero(vessels)
    n = SIZE - 1
    surrounded = np.ones(len(z), bool)
    for dy, dx in ((0, 3), (0, -3), (3, 0), (-3, 0)):
        surrounded &= inside[z, np.clip(y + dy, 0, n), np.clip(x + dx, 0, n)]
    assert surrounded.mean() > 0.9


def test_orientation_face_anterior_neck_inferior(phantom):
    head = _world(phantom, phantom.labels > 0)
    # The nose makes the head reach further to +y (anterior) than to -y.
    assert head[:, 1].max() > -head[:, 1].min() + 5
    # The neck, at -z, is narrower than the cranium.
    labels = phantom.labels
    neck = (labels[_index(phantom, (0.0, 0.0, -80.0))[0]] > 0).sum()
    cranium = (labels[_index(phantom, (0.0, 0.0, 20.0))[0]] > 0).sum()
    assert neck < 0.5 * cranium
    assert head[:, 2].min() < -90 and head[:, 2].max() > 80
    # Left and right are near mirror images (only the asymmetric details differ).
    skull = labels == SKULL
    assert (skull & skull[:, :, ::-1]).sum() > 0.8 * skull.sum()


def test_skull_has_orbits_and_foramen_magnum(phantom):
    labels = phantom.labels
    for side in (1.0, -1.0):
        # The eye socket is open (no bone at its centre) but has a bony back wall.
        assert labels[_index(phantom, (side * 30.0, 58.0, 2.0))] != SKULL
        k, _, i = _index(phantom, (side * 30.0, 0.0, 2.0))
        j0, j1 = _index(phantom, (0, 30.0, 0))[1], _index(phantom, (0, 56.0, 0))[1]
        assert (labels[k, j0 : j1 + 1, i] == SKULL).any()
    # A vertical line through the foramen magnum meets no bone; one in front of it does.
    k0, k1 = _index(phantom, (0, 0, -70.0))[0], _index(phantom, (0, 0, 0.0))[0]
    _, j, i = _index(phantom, (0.0, -16.0, 0.0))
    assert not (labels[k0:k1, j, i] == SKULL).any()
    _, j, i = _index(phantom, (0.0, 40.0, 0.0))
    assert (labels[k0:k1, j, i] == SKULL).any()


def test_ventricles_lie_inside_the_brain(phantom):
    ventricles = phantom.labels == VENTRICLES
    around = _dilate(_dilate(ventricles)) & ~ventricles
    near = phantom.labels[around]
    assert np.isin(near, (BRAIN, VESSELS)).mean() > 0.95
    xyz = _world(phantom, ventricles)
    assert (xyz[:, 0] > 0).any() and (xyz[:, 0] < 0).any()  # a left and a right one
    assert np.abs(xyz[:, 0]).max() < 30


def test_anisotropic_spacing_keeps_the_anatomy_in_mm(phantom):
    spacing = (3.0, 3.5, 4.5)
    aniso = make_phantom(seed=0, spacing=spacing)
    assert aniso.shape == tuple(round(FIELD_OF_VIEW_MM / s) for s in spacing[::-1])
    np.testing.assert_allclose(aniso.spacing, spacing)
    np.testing.assert_allclose(
        aniso.affine @ [*((np.array(aniso.shape[::-1]) - 1) / 2), 1], [0, 0, 0, 1]
    )
    a = _world(phantom, phantom.labels == SKULL)
    b = _world(aniso, aniso.labels == SKULL)
    extent_a = a.max(axis=0) - a.min(axis=0) + phantom.spacing
    extent_b = b.max(axis=0) - b.min(axis=0) + aniso.spacing
    np.testing.assert_allclose(extent_b, extent_a, rtol=0.05)
    assert set(aniso.label_ids()) == {1, 2, 3, 4, 5}


@pytest.mark.parametrize(
    "kwargs",
    [
        {"size": 4},
        {"size": 64.5},
        {"size": True},
        {"spacing": (0.0, 1.0, 1.0)},
        {"spacing": (1.0, 1.0)},
        {"spacing": (1.0, float("nan"), 1.0)},
        {"spacing": (50.0, 50.0, 50.0)},
        {"spacing": "thin"},
        {"seed": -1},
        {"seed": 1.5},
    ],
)
def test_bad_parameters_are_rejected(kwargs):
    with pytest.raises(ParameterError):
        make_phantom(**kwargs)
