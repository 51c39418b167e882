"""Label maps: folders of masks, 3D Slicer .seg.nrrd, and pairing through world coordinates."""

from __future__ import annotations

from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pytest
from numpy.testing import assert_array_equal

from vomkit.errors import LoadError
from vomkit.io import load, load_labels
from vomkit.volume import Structure, Volume

SHAPE_ZYX = (6, 8, 10)
IMAGE = Volume(
    data=np.arange(np.prod(SHAPE_ZYX), dtype=np.int16).reshape(SHAPE_ZYX),
    affine=np.diag([1.0, 1.0, 2.0, 1.0]),
    source="image",
)


def save_nifti(path: Path, zyx: np.ndarray, affine: np.ndarray = IMAGE.affine) -> Path:
    nib.save(nib.Nifti1Image(np.ascontiguousarray(zyx.T), affine), path)
    return path


def box(z, y, x) -> np.ndarray:
    mask = np.zeros(SHAPE_ZYX, np.uint8)
    mask[z, y, x] = 1
    return mask


# --- folder of binary masks --------------------------------------------------------------


def test_folder_of_masks_becomes_one_map_in_name_order_later_wins(tmp_path):
    folder = tmp_path / "labels"
    folder.mkdir()
    save_nifti(folder / "liver.nii.gz", box(slice(0, 3), slice(None), slice(None)))
    save_nifti(folder / "aorta.nii.gz", box(slice(2, 4), slice(None), slice(None)))
    save_nifti(folder / "empty.nii.gz", np.zeros(SHAPE_ZYX, np.uint8))
    (folder / "notes.txt").write_text("not a mask")
    volume = load_labels(folder, IMAGE)
    assert [(s.id, s.name) for s in volume.structures] == [(1, "aorta"), (2, "empty"), (3, "liver")]
    assert volume.labels[:, 0, 0].tolist() == [3, 3, 3, 1, 0, 0]  # z=2: liver (later) wins
    assert volume.label_ids() == [1, 3]


def test_empty_folder_is_a_clear_error(tmp_path):
    (tmp_path / "labels").mkdir()
    with pytest.raises(LoadError, match="holds no mask files"):
        load_labels(tmp_path / "labels", IMAGE)


# --- 3D Slicer .seg.nrrd -----------------------------------------------------------------


def seg_header(segments, layers: int = 1) -> dict:
    directions = np.diag([1.0, 1.0, 2.0])
    if layers > 1:
        directions = np.vstack([np.full(3, np.nan), directions])
    header = {
        "space": "right-anterior-superior",
        "space directions": directions,
        "space origin": np.zeros(3),
        "kinds": (["list"] if layers > 1 else []) + ["domain"] * 3,
    }
    for i, (name, color, value, layer) in enumerate(segments):
        header[f"Segment{i}_ID"] = f"Segment_{i + 1}"
        header[f"Segment{i}_Name"] = name
        header[f"Segment{i}_Color"] = " ".join(str(c) for c in color)
        header[f"Segment{i}_LabelValue"] = str(value)
        header[f"Segment{i}_Layer"] = str(layer)
    return header


def write_seg(path: Path, data_xyz: np.ndarray, header: dict) -> Path:
    custom = {k: "string" for k in header if k.startswith("Segment")}
    nrrd.write(str(path), data_xyz, header, custom_field_map=custom)
    return path


def test_seg_nrrd_brings_segment_names_and_colors(tmp_path):
    labels = np.zeros(SHAPE_ZYX, np.uint8)
    labels[0:2], labels[4:6] = 3, 7
    header = seg_header([("bone", (1.0, 0.9, 0.8), 3, 0), ("vessel", (0.8, 0.1, 0.1), 7, 0)])
    path = write_seg(tmp_path / "Segmentation.seg.nrrd", labels.T, header)
    volume = load_labels(path, IMAGE)
    assert volume.structures == (
        Structure(3, "bone", (1.0, 0.9, 0.8)),
        Structure(7, "vessel", (0.8, 0.1, 0.1)),
    )
    assert_array_equal(volume.labels, labels)


def test_seg_nrrd_layers_combine_and_overlap_warns(tmp_path):
    layer0 = np.zeros(SHAPE_ZYX, np.uint8)
    layer0[0:3] = 1
    layer1 = np.zeros(SHAPE_ZYX, np.uint8)
    layer1[2:5] = 1  # overlaps layer 0 at z = 2
    data_xyz = np.stack([layer0.T, layer1.T])  # (layer, x, y, z)
    header = seg_header([("skin", (0.9, 0.7, 0.6), 1, 0), ("skull", (1.0, 1.0, 0.9), 1, 1)], 2)
    path = write_seg(tmp_path / "two.seg.nrrd", data_xyz, header)
    with pytest.warns(UserWarning, match=r"overlap in 80 voxels"):
        volume = load_labels(path, IMAGE)
    assert volume.labels[:, 0, 0].tolist() == [1, 1, 2, 2, 2, 0]
    assert [s.name for s in volume.structures] == ["skin", "skull"]


def test_seg_nrrd_renders_as_a_volume_with_its_structures(tmp_path):
    labels = np.zeros(SHAPE_ZYX, np.uint8)
    labels[1:4, 2:6, 2:8] = 1
    path = write_seg(tmp_path / "s.seg.nrrd", labels.T, seg_header([("tumour", (1, 0, 0), 1, 0)]))
    volume = load(path)
    assert volume.structures == (Structure(1, "tumour", (1.0, 0.0, 0.0)),)
    assert_array_equal(volume.labels, labels)


def test_seg_nrrd_with_a_negative_label_value_is_a_load_error(tmp_path):
    labels = np.zeros(SHAPE_ZYX, np.int8)
    labels[0:2], labels[3] = 1, -128  # a signed layer: found by the fuzz tests
    path = write_seg(tmp_path / "s.seg.nrrd", labels.T, seg_header([("bone", (1, 1, 1), 1, 0)]))
    with pytest.raises(LoadError, match="label ids must be >= 0, found -128") as info:
        load(path)
    assert str(info.value).startswith(f"{path}: ")


# --- world coordinates -------------------------------------------------------------------


def test_shifted_label_grid_is_resampled_through_world_coordinates(tmp_path):
    labels = np.zeros(SHAPE_ZYX, np.uint8)
    labels[1, 2, 3] = 5
    shifted = IMAGE.affine.copy()
    shifted[:3, 3] = [2.0, 1.0, 2.0]  # label voxel (i, j, k) sits on image voxel (i+2, j+1, k+1)
    volume = load_labels(save_nifti(tmp_path / "l.nii.gz", labels, shifted), IMAGE)
    assert np.argwhere(volume.labels).tolist() == [[2, 3, 5]]


def test_coarser_label_grid_is_resampled_nearest_neighbour(tmp_path):
    coarse = np.zeros((3, 4, 5), np.uint8)  # 2x the voxel size on each axis
    coarse[1, 1, 2] = 4
    affine = np.diag([2.0, 2.0, 4.0, 1.0])
    affine[:3, 3] = [0.5, 0.5, 1.0]  # coarse centres halfway between image centres
    volume = load_labels(save_nifti(tmp_path / "c.nii.gz", coarse, affine), IMAGE)
    expected = np.zeros(SHAPE_ZYX, np.uint8)
    expected[2:4, 2:4, 4:6] = 4
    assert_array_equal(volume.labels, expected)
    assert volume.structures == (Structure(4, "label 4"),)


def test_labels_that_miss_the_image_are_a_clear_error(tmp_path):
    far = IMAGE.affine.copy()
    far[:3, 3] = [500.0, 0.0, 0.0]
    path = save_nifti(tmp_path / "far.nii.gz", box(0, 0, 0), far)
    with pytest.raises(LoadError, match="does not overlap the image") as info:
        load_labels(path, IMAGE)
    assert str(info.value).startswith(f"{path}: ")


def test_mr_head_masks_pair_through_world_coordinates(shared_data):
    folder = shared_data / "mr-head"
    volume = load(folder / "mr.nii.gz", labels=folder / "brain-mask.nrrd")
    mask = load(folder / "brain-mask.nrrd")
    assert volume.label_ids() == [1]
    assert int(volume.labels.sum()) == int((mask.data > 0).sum())  # nothing lost
    # Each labelled voxel's world position is inside the mask file at the same place.
    k, j, i = np.argwhere(volume.labels)[0]
    world = volume.affine @ [i, j, k, 1.0]
    mi, mj, mk, _ = np.rint(np.linalg.solve(mask.affine, world)).astype(int)
    assert mask.data[mk, mj, mi] == 1
    # The brain is brighter than the rest of the head on this T1.
    assert volume.data[volume.labels == 1].mean() > 2 * volume.data[volume.labels == 0].mean()


def test_structure_color_name_alone_uses_the_label_files_color(tmp_path):
    from vomkit.cli import build_parser, scene_from_args

    labels = np.zeros(SHAPE_ZYX, np.uint8)
    labels[1:4, 2:6, 2:8] = 2
    header = seg_header([("tumour", (1.0, 0.5, 0.0), 2, 0)])
    path = write_seg(tmp_path / "s.seg.nrrd", labels.T, header)
    volume = load_labels(path, IMAGE)
    args = build_parser().parse_args(["render", "x.nii", "--structure-color", "tumour"])
    scene = scene_from_args(args, volume, "x.nii", str(path))
    assert dict(scene.halo.structure_colors) == {2: (1.0, 0.5, 0.0)}
