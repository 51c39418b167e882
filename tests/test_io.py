"""io/: NIfTI, NRRD and .npy files -> Volume (z, y, x) with a RAS+ affine, and label maps."""

from __future__ import annotations

import os
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pytest
from _helpers import deflated_ct_dataset
from numpy.testing import assert_allclose, assert_array_equal

import vomkit.io as vio
from vomkit.errors import LoadError, ParameterError, VomkitError, VomkitWarning
from vomkit.io import Reader, load, load_labels
from vomkit.io.numpy_format import read_npy
from vomkit.volume import Structure, Volume

# A small array indexed (x, y, z) the way nibabel and pynrrd hold it, every value distinct.
SHAPE_XYZ = (4, 5, 6)
ARRAY_XYZ = np.arange(np.prod(SHAPE_XYZ), dtype=np.int16).reshape(SHAPE_XYZ)
# Anisotropic (1 x 1 x 2 mm) with x flipped and an origin.
AFFINE = np.array(
    [
        [-1.0, 0.0, 0.0, 10.0],
        [0.0, 1.0, 0.0, -20.0],
        [0.0, 0.0, 2.0, 30.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


def save_nifti(path: Path, array_xyz: np.ndarray, affine: np.ndarray = AFFINE) -> Path:
    nib.save(nib.Nifti1Image(array_xyz, affine), path)
    return path


def assert_same_grid_data(volume: Volume, array_xyz: np.ndarray) -> None:
    """``volume.data`` is ``array_xyz`` indexed (z, y, x), C-contiguous, same dtype."""
    assert volume.shape == array_xyz.shape[::-1]
    assert volume.data.flags.c_contiguous
    assert volume.data.dtype == array_xyz.dtype.newbyteorder("=")
    assert_array_equal(volume.data, array_xyz.T)
    i, j, k = 3, 1, 4
    assert volume.data[k, j, i] == array_xyz[i, j, k]


# --- NIfTI -------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".nii", ".nii.gz"])
def test_nifti_round_trip_keeps_data_axes_and_affine(tmp_path, suffix):
    path = save_nifti(tmp_path / f"ct{suffix}", ARRAY_XYZ)
    volume = load(path)
    assert_same_grid_data(volume, ARRAY_XYZ)
    assert_allclose(volume.affine, AFFINE)
    assert volume.spacing == pytest.approx((1.0, 1.0, 2.0))
    assert volume.source == str(path)
    assert volume.labels is None


@pytest.mark.parametrize("dtype", ["uint8", "int16", "uint16", "int32", "float32", "float64"])
def test_nifti_keeps_the_file_dtype(tmp_path, dtype):
    array = ARRAY_XYZ.astype(dtype)
    volume = load(save_nifti(tmp_path / "v.nii.gz", array))
    assert_same_grid_data(volume, array)


def test_nifti_trailing_singleton_dimension_is_squeezed(tmp_path):
    volume = load(save_nifti(tmp_path / "v.nii.gz", ARRAY_XYZ[..., None]))
    assert_same_grid_data(volume, ARRAY_XYZ)


def test_nifti_big_endian_becomes_native(tmp_path):
    header = nib.Nifti1Header(endianness=">")
    header.set_data_dtype(np.uint16)  # a fresh header says float32
    path = tmp_path / "be.nii"
    nib.save(nib.Nifti1Image(ARRAY_XYZ.astype(np.uint16), AFFINE, header=header), path)
    assert nib.load(path).header.endianness == ">"
    volume = load(path)
    assert volume.data.dtype == np.dtype("uint16")
    assert volume.data.dtype.isnative
    assert_array_equal(volume.data, ARRAY_XYZ.T)


# --- NRRD --------------------------------------------------------------------------------

LPS_HEADER = {
    "space": "left-posterior-superior",
    # One row per array axis (x, y, z index): the world step along it, in LPS mm.
    "space directions": np.array([[0.0, 1.5, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, -3.0]]),
    "space origin": np.array([5.0, -7.0, 11.0]),
}


def expected_ras(header: dict, ijk: tuple[int, int, int]) -> np.ndarray:
    """World RAS position of voxel (i, j, k) from an LPS NRRD header, computed by hand."""
    lps = header["space origin"] + np.asarray(ijk, float) @ header["space directions"]
    return lps * np.array([-1.0, -1.0, 1.0])


@pytest.mark.parametrize(
    ("name", "detached", "encoding"),
    [
        ("v.nrrd", False, "gzip"),
        ("v.nrrd", False, "raw"),
        ("v.nhdr", True, "raw"),
        ("v.nhdr", True, "gzip"),
    ],
)
def test_nrrd_round_trip_with_lps_space_gives_ras_affine(tmp_path, name, detached, encoding):
    path = tmp_path / name
    header = {**LPS_HEADER, "encoding": encoding}
    nrrd.write(str(path), ARRAY_XYZ, header, detached_header=detached)
    if detached:
        assert "data file" in path.read_text(errors="replace")
    volume = load(path)
    assert_same_grid_data(volume, ARRAY_XYZ)
    for ijk in [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (3, 4, 5)]:
        assert_allclose(volume.affine @ [*ijk, 1.0], [*expected_ras(LPS_HEADER, ijk), 1.0])
    assert volume.spacing == pytest.approx((1.5, 2.0, 3.0))


def test_nrrd_ras_space_is_kept_as_is(tmp_path):
    path = tmp_path / "ras.nrrd"
    directions = np.diag([0.5, 0.75, 2.0])
    header = {"space": "right-anterior-superior", "space directions": directions}
    header["space origin"] = np.array([1.0, 2.0, 3.0])
    nrrd.write(str(path), ARRAY_XYZ, header)
    affine = load(path).affine
    assert_allclose(affine[:3, :3], directions)
    assert_allclose(affine[:3, 3], [1.0, 2.0, 3.0])


def test_nrrd_without_space_uses_spacings(tmp_path):
    with_spacings, bare = tmp_path / "s.nrrd", tmp_path / "bare.nrrd"
    nrrd.write(str(with_spacings), ARRAY_XYZ, {"spacings": [0.5, 1.0, 2.5]})
    nrrd.write(str(bare), ARRAY_XYZ)
    assert_allclose(load(with_spacings).affine, np.diag([0.5, 1.0, 2.5, 1.0]))
    assert_allclose(load(bare).affine, np.eye(4))


def test_nrrd_big_endian_becomes_native(tmp_path):
    path = tmp_path / "be.nhdr"
    nrrd.write(str(path), ARRAY_XYZ.astype(">u2"), {"encoding": "raw"}, detached_header=True)
    assert "endian: big" in path.read_text()
    volume = load(path)
    assert volume.data.dtype == np.dtype("uint16")
    assert volume.data.dtype.isnative
    assert_array_equal(volume.data, ARRAY_XYZ.T)


def test_nrrd_singleton_non_spatial_axis_is_dropped(tmp_path):
    path = tmp_path / "v.nrrd"
    directions = np.vstack([np.full(3, np.nan), np.diag([1.0, 2.0, 3.0])])
    header = {"space": "RAS", "space directions": directions, "kinds": ["vector"] + 3 * ["domain"]}
    nrrd.write(str(path), ARRAY_XYZ[None], header)
    volume = load(path)
    assert_same_grid_data(volume, ARRAY_XYZ)
    assert volume.spacing == pytest.approx((1.0, 2.0, 3.0))


# --- .npy --------------------------------------------------------------------------------


def test_npy_is_read_as_zyx_with_1mm_spacing(tmp_path):
    array_zyx = ARRAY_XYZ.T.copy()
    path = tmp_path / "v.npy"
    np.save(path, array_zyx)
    volume = load(path)
    assert_array_equal(volume.data, array_zyx)
    assert volume.data.dtype == array_zyx.dtype
    assert volume.shape == (6, 5, 4)
    assert_allclose(volume.affine, np.eye(4))


def test_npy_spacing_and_fortran_order(tmp_path):
    array_zyx = np.asfortranarray(ARRAY_XYZ.T.astype(np.float32))
    path = tmp_path / "f.npy"
    np.save(path, array_zyx)
    volume = read_npy(path, spacing=(0.5, 0.5, 2.0))
    assert volume.data.flags.c_contiguous
    assert_array_equal(volume.data, array_zyx)
    assert_allclose(volume.affine, np.diag([0.5, 0.5, 2.0, 1.0]))


def test_npy_object_array_is_refused(tmp_path):
    path = tmp_path / "objects.npy"
    np.save(path, np.empty((2, 2, 2), dtype=object), allow_pickle=True)
    with pytest.raises(LoadError, match="Python objects") as info:
        load(path)
    assert str(path) in str(info.value)


# --- the registry ------------------------------------------------------------------------


def test_a_new_format_slots_in_with_one_registry_entry(tmp_path, monkeypatch):
    def read_raw_cube(path: Path) -> Volume:
        data = np.fromfile(path, dtype=np.uint8).reshape(2, 2, 2)
        return Volume(data=data, source=str(path))

    raw = Reader("raw cube", (".cube",), read_raw_cube)
    monkeypatch.setattr(vio.registry, "READERS", [*vio.READERS, raw])
    path = tmp_path / "v.cube"
    path.write_bytes(bytes(range(8)))
    assert_array_equal(load(path).data.ravel(), np.arange(8))
    with pytest.raises(LoadError, match=r"raw cube \(\.cube\)"):
        load(tmp_path)


def test_file_is_left_untouched(tmp_path):
    paths = [save_nifti(tmp_path / "v.nii", ARRAY_XYZ), tmp_path / "v.npy"]
    np.save(paths[1], ARRAY_XYZ.T)
    paths.append(tmp_path / "v.nrrd")
    nrrd.write(str(paths[2]), ARRAY_XYZ, {"encoding": "raw"})
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in paths}
    volumes = [load(p) for p in paths]
    for volume in volumes:
        if volume.data.flags.writeable:
            volume.data.fill(0)  # the data must be a copy, not a view of the file
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in paths} == before


# --- labels ------------------------------------------------------------------------------


def make_image(tmp_path: Path) -> Volume:
    return load(save_nifti(tmp_path / "image.nii.gz", ARRAY_XYZ))


def test_binary_float_mask_becomes_label_1_named_after_the_file(tmp_path):
    image = make_image(tmp_path)
    mask = (ARRAY_XYZ % 3 == 0).astype(np.float32)
    volume = load(tmp_path / "image.nii.gz", labels=save_nifti(tmp_path / "aorta.nii.gz", mask))
    assert volume.labels.dtype == np.int32
    assert_array_equal(volume.labels, mask.T.astype(np.int32))
    assert volume.structures == (Structure(id=1, name="aorta"),)
    assert_array_equal(volume.data, image.data)


def test_0_255_mask_becomes_label_1(tmp_path):
    image = make_image(tmp_path)
    mask = np.where(ARRAY_XYZ > 50, 255, 0).astype(np.uint8)
    volume = load_labels(save_nifti(tmp_path / "liver.nii", mask), image)
    assert_array_equal(volume.labels, (mask.T > 0).astype(np.uint8))
    assert volume.structures == (Structure(id=1, name="liver"),)


def test_empty_mask_still_names_its_structure(tmp_path):
    image = make_image(tmp_path)
    path = save_nifti(tmp_path / "renal_arteries.nii.gz", np.zeros(SHAPE_XYZ, np.uint8))
    volume = load_labels(path, image)
    assert volume.label_ids() == []
    assert volume.structures == (Structure(id=1, name="renal_arteries"),)


@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.uint64])
def test_multi_label_map_names_each_id_present(tmp_path, dtype):
    image = make_image(tmp_path)
    label_map = np.zeros(SHAPE_XYZ, dtype)
    label_map[0], label_map[2] = 2, 5
    path = tmp_path / "organs.nrrd"
    nrrd.write(str(path), label_map)
    volume = load_labels(path, image)
    assert volume.label_ids() == [2, 5]
    assert [s.name for s in volume.structures] == ["label 2", "label 5"]
    assert_array_equal(volume.labels, label_map.T)


def test_mask_stored_with_flipped_axes_is_paired_through_world_coordinates(tmp_path):
    # The image is RAS with positive steps. The mask holds the same grid in LPS, also with
    # positive steps, so in RAS its x and y indices run the other way: mask voxel (a, b, c)
    # sits at RAS (3 - a, 8 - 2b, 3c), i.e. on image voxel (3 - a, 4 - b, c).
    image = Volume(data=ARRAY_XYZ.T, affine=np.diag([1.0, 2.0, 3.0, 1.0]), source="image")
    mask_xyz = np.zeros(SHAPE_XYZ, np.uint8)
    mask_xyz[0, 1, 2] = 1  # the image voxel (3, 3, 2) once x and y are reversed
    header = {
        "space": "left-posterior-superior",
        "space directions": np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]),
        "space origin": np.array([-3.0, -8.0, 0.0]),
    }
    path = tmp_path / "mask.nrrd"
    nrrd.write(str(path), mask_xyz, header)
    volume = load_labels(path, image)
    assert np.argwhere(volume.labels).tolist() == [[2, 3, 3]]  # (z, y, x)


def test_npy_labels_pair_by_index(tmp_path):
    image = make_image(tmp_path)
    labels_zyx = (ARRAY_XYZ.T > 60).astype(np.uint16)
    path = tmp_path / "mask.npy"
    np.save(path, labels_zyx)
    assert_array_equal(load_labels(path, image).labels, labels_zyx)


# --- bad input -------------------------------------------------------------------------


def _missing(tmp_path):
    return tmp_path / "nope.nii.gz"


def _directory(tmp_path):
    (tmp_path / "series").mkdir()
    return tmp_path / "series"


def _unknown_suffix(tmp_path):
    path = tmp_path / "ct.xyz"
    path.write_bytes(b"ObjectType = Image\n")
    return path


def _truncated_nii_gz(tmp_path):
    rng = np.random.default_rng(0)
    full = save_nifti(tmp_path / "full.nii.gz", rng.integers(0, 999, (20, 20, 20), np.int16))
    data = full.read_bytes()
    path = tmp_path / "cut.nii.gz"
    path.write_bytes(data[: len(data) // 2])
    return path


def _random_bytes_nrrd(tmp_path):
    path = tmp_path / "noise.nrrd"
    path.write_bytes(np.random.default_rng(1).bytes(2000))
    return path


def _nrrd_magic_then_garbage(tmp_path):
    path = tmp_path / "garbage.nrrd"
    path.write_bytes(b"NRRD0004\n" + np.random.default_rng(2).bytes(2000))
    return path


def _two_d(tmp_path):
    return save_nifti(tmp_path / "slice.nii.gz", ARRAY_XYZ[:, :, 0])


def _four_d(tmp_path):
    return save_nifti(tmp_path / "series.nii.gz", np.stack([ARRAY_XYZ] * 2, axis=-1))


def _all_nan(tmp_path):
    return save_nifti(tmp_path / "nan.nii.gz", np.full(SHAPE_XYZ, np.nan, np.float32))


def _thin(tmp_path):
    return save_nifti(tmp_path / "thin.nii.gz", ARRAY_XYZ[:, :, :1])


def _complex(tmp_path):
    return save_nifti(tmp_path / "complex.nii", ARRAY_XYZ.astype(np.complex64))


def _detached_without_data_file(tmp_path):
    path = tmp_path / "lost.nhdr"
    nrrd.write(str(path), ARRAY_XYZ, {"encoding": "raw"}, detached_header=True)
    (tmp_path / "lost.raw").unlink()
    return path


def _short_nrrd_data(tmp_path):
    path = tmp_path / "short.nhdr"
    nrrd.write(str(path), ARRAY_XYZ, {"encoding": "raw"}, detached_header=True)
    raw = tmp_path / "short.raw"
    raw.write_bytes(raw.read_bytes()[:-10])
    return path


def _truncated_npy(tmp_path):
    path = tmp_path / "cut.npy"
    np.save(path, ARRAY_XYZ.T)
    path.write_bytes(path.read_bytes()[:-10])
    return path


BAD_INPUT = [
    (_missing, "no such file"),
    (_directory, "is a directory.*supported formats: NIfTI"),
    (_unknown_suffix, r"unsupported file type '\.xyz'.*NRRD \(\.nrrd, \.nhdr\)"),
    (_truncated_nii_gz, "truncated or corrupt"),
    (_random_bytes_nrrd, "not a readable NRRD file: Invalid NRRD magic line"),
    (_nrrd_magic_then_garbage, "malformed NRRD header"),
    (_two_d, "expected a 3-D volume, got 2-D data of size 4 x 5"),
    (_four_d, "expected a 3-D volume, got 4-D data"),
    (_all_nan, "all 120 voxels are NaN or infinite: nothing to render"),
    (_thin, r"shape \(1, 5, 4\) \(z, y, x\) is too thin to render"),
    (_complex, "unsupported voxel type complex64"),
    (_detached_without_data_file, "its data file .*lost.raw does not exist"),
    (_short_nrrd_data, "the data hold 230 bytes, fewer than the 240 the header declares"),
    (_truncated_npy, "not a readable NumPy .npy file"),
]


@pytest.mark.parametrize(
    ("make", "problem"),
    [pytest.param(make, problem, id=make.__name__.strip("_")) for make, problem in BAD_INPUT],
)
def test_bad_input_is_a_load_error_naming_the_file(tmp_path, make, problem):
    path = make(tmp_path)
    with pytest.raises(LoadError, match=problem) as info:
        load(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    # Raised "from None": the CLI shows one line, never the library's traceback.
    assert info.value.__cause__ is None
    assert info.value.__context__ is None or info.value.__suppress_context__


def test_label_grid_mismatch_names_the_label_file(tmp_path):
    # A file without geometry pairs by index, so its shape must match (a NIfTI of another
    # shape is resampled through world coordinates instead: see test_labels.py).
    image = make_image(tmp_path)
    path = tmp_path / "small.npy"
    np.save(path, np.zeros((6, 5, 3), np.uint8))
    with pytest.raises(LoadError, match="does not share the image grid") as info:
        load_labels(path, image)
    assert str(info.value).startswith(f"{path}: label volume of shape (6, 5, 3)")


def test_non_integer_labels_are_refused(tmp_path):
    image = make_image(tmp_path)
    path = save_nifti(tmp_path / "soft.nii.gz", np.full(SHAPE_XYZ, 0.5, np.float32))
    with pytest.raises(LoadError, match="integer") as info:
        load_labels(path, image)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("name", ["v.nii.gz", "v.nrrd", "v.npy"])
def test_volume_too_large_for_memory_is_refused_before_reading(tmp_path, monkeypatch, name):
    path = tmp_path / name
    if name == "v.npy":
        np.save(path, ARRAY_XYZ.T)
    elif name == "v.nrrd":
        nrrd.write(str(path), ARRAY_XYZ)
    else:
        save_nifti(path, ARRAY_XYZ)
    monkeypatch.setattr("vomkit.memory.available_memory", lambda: 100)
    with pytest.raises(
        LoadError, match="over the memory limit of 0 MiB .half of the 0 MiB"
    ) as info:
        load(path)
    assert str(path) in str(info.value) and "--downsample" in str(info.value)


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads unreadable files"
)
def test_unreadable_file_is_a_load_error(tmp_path):
    path = save_nifti(tmp_path / "secret.nii.gz", ARRAY_XYZ)
    path.chmod(0)
    try:
        with pytest.raises(LoadError, match="permission denied"):
            load(path)
    finally:
        path.chmod(0o644)


def test_library_permission_error_becomes_a_load_error(tmp_path):
    # Root (as in CI containers) reads any file, so the translation is tested on its own.
    path = tmp_path / "secret.nii.gz"
    with pytest.raises(LoadError, match="permission denied") as info:
        with vio._common.reader_errors(path, "NIfTI"):
            raise PermissionError(13, "Permission denied", str(path))
    assert str(info.value) == f"{path}: permission denied"


# --- real data (../shared/data) ----------------------------------------------------------


def data_file(shared_data: Path, relative: str) -> Path:
    path = shared_data / relative
    if not path.exists():
        pytest.skip(f"{relative} is not in {shared_data}")
    return path


def test_real_ct_head_detached_gzip_nrrd(shared_data):
    volume = load(data_file(shared_data, "ct-head/CThead.nhdr"))
    assert volume.shape == (113, 256, 256)
    assert volume.spacing == pytest.approx((1.0, 1.0, 2.0))
    assert volume.data.dtype == np.dtype("uint16")
    assert volume.data.dtype.isnative
    assert volume.value_range == (0.0, 3272.0)


def test_real_ct_tooth_raw_big_endian(shared_data):
    path = data_file(shared_data, "ct-tooth/tooth.nhdr")
    volume = load(path)
    assert volume.shape == (161, 94, 103)
    assert volume.data.dtype == np.dtype("uint16")
    assert volume.data.dtype.isnative
    # The raw file holds x fastest, so read as (z, y, x) it must equal the volume.
    raw = np.fromfile(path.with_name("tooth.raw"), dtype=">u2").reshape(161, 94, 103)
    assert_array_equal(volume.data, raw)


def test_real_cta_aorta_with_label_mask(shared_data):
    ct = data_file(shared_data, "cta-aorta/ct.nii.gz")
    volume = load(ct, labels=data_file(shared_data, "cta-aorta/labels/aorta.nii.gz"))
    assert volume.shape == (164, 126, 120)
    assert volume.data.dtype == np.int16
    assert volume.spacing == pytest.approx((1.5, 1.5, 1.5))
    assert volume.label_ids() == [1]
    assert volume.structures == (Structure(id=1, name="aorta"),)
    assert 0 < np.count_nonzero(volume.labels) < volume.labels.size
    # Contrast-filled aorta: bright in HU.
    assert volume.data[volume.labels == 1].mean() > 200


def test_real_mr_head_masks_pair_through_world_coordinates(shared_data):
    # README: the NIfTI's voxel order is flipped in x and y relative to the NRRD masks.
    mask_path = data_file(shared_data, "mr-head/brain-mask.nrrd")
    volume = load(data_file(shared_data, "mr-head/mr.nii.gz"), labels=mask_path)
    as_stored = load(mask_path).data
    assert_array_equal(volume.labels, as_stored[:, ::-1, ::-1])


def test_nrrd_header_with_nan_sizes_is_a_load_error(tmp_path):
    # Found by the fuzz tests: numpy's cast warning escaped instead of a LoadError.
    import nrrd

    path = tmp_path / "nan.nrrd"
    nrrd.write(str(path), np.zeros((3, 3, 3), np.uint8))
    path.write_bytes(path.read_bytes().replace(b"sizes: 3 3 3", b"sizes: nan"))
    with pytest.raises(LoadError, match="nan.nrrd"):
        load(path)


# --- downsampling, the memory estimate, degenerate data -----------------------------------------


def _write_every_format(folder: Path, array_xyz: np.ndarray) -> dict[str, tuple[Path, dict]]:
    """The array in each format that takes ``downsample``, with the options to read it."""
    import metaimageio
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    zyx = np.ascontiguousarray(array_xyz.T)
    nrrd.write(str(folder / "v.nrrd"), array_xyz)
    np.save(folder / "v.npy", zyx)
    zyx.astype("<i2").tofile(folder / "v.raw")
    metaimageio.write(folder / "v.mha", zyx)
    tifffile.imwrite(folder / "v.tif", zyx)
    raw = {"shape": array_xyz.shape, "dtype": "int16"}
    return {
        "nifti": (save_nifti(folder / "v.nii.gz", array_xyz), {}),
        "nrrd": (folder / "v.nrrd", {}),
        "npy": (folder / "v.npy", {}),
        "raw": (folder / "v.raw", raw),
        "metaimage": (folder / "v.mha", {}),
        "tiff": (folder / "v.tif", {}),
    }


@pytest.mark.parametrize("fmt", ["nifti", "nrrd", "npy", "raw", "metaimage", "tiff"])
@pytest.mark.parametrize("factor", [2, 3])
def test_downsample_keeps_every_nth_voxel_and_scales_the_affine(tmp_path, fmt, factor):
    array = np.arange(7 * 8 * 9, dtype=np.int16).reshape(7, 8, 9)
    path, options = _write_every_format(tmp_path, array)[fmt]
    full = load(path, **options)
    small = load(path, downsample=factor, **options)
    assert_array_equal(small.data, full.data[::factor, ::factor, ::factor])
    # Voxel (1, 1, 1) of the small grid is voxel (n, n, n) of the full one, in the world too.
    assert_allclose(small.affine @ [1, 1, 1, 1], full.affine @ [factor, factor, factor, 1])
    assert_allclose(small.spacing, np.array(full.spacing) * factor)


def test_downsample_of_a_tiff_folder_skips_files(tmp_path):
    import tifffile

    folder = tmp_path / "pages"
    folder.mkdir()
    zyx = np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7)
    for k, page in enumerate(zyx):
        tifffile.imwrite(folder / f"p{k}.tif", page)
    (folder / "p3.tif").write_bytes(b"not a tiff")  # skipped with downsample=2: never read
    with pytest.raises(LoadError, match="p3.tif"):
        load(folder)
    assert_array_equal(load(folder, downsample=2).data, zyx[::2, ::2, ::2])


@pytest.mark.parametrize("bad", [0, -2, 1.5, "two", True])
def test_downsample_must_be_a_whole_number_of_at_least_1(tmp_path, bad):
    path = save_nifti(tmp_path / "v.nii.gz", ARRAY_XYZ)
    with pytest.raises(LoadError, match="downsample must be a whole number >= 1") as info:
        load(path, downsample=bad)
    assert str(info.value).startswith(str(path))


def test_downsample_that_leaves_one_voxel_is_too_thin(tmp_path):
    path = save_nifti(tmp_path / "v.nii.gz", ARRAY_XYZ)  # 4 x 5 x 6
    with pytest.raises(LoadError, match="too thin to render"):
        load(path, downsample=4)


def test_cli_downsample_reaches_the_reader(tmp_path, capsys):
    import json

    from vomkit.cli import main

    path = save_nifti(tmp_path / "v.nii.gz", ARRAY_XYZ)
    assert main(["info", str(path), "--downsample", "2", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dimensions"] == [2, 3, 3]
    assert info["spacing"] == [2.0, 2.0, 4.0]


def test_memory_estimate_counts_the_voxels_and_what_the_renderer_keeps(tmp_path, monkeypatch):
    from vomkit.io._memory import check_memory, parse_size, rendered_bytes

    assert rendered_bytes((10, 10, 10), 2) == 5000  # int16 + the uint8 cells + uint16 codes
    assert parse_size("8GB") == 8 * 10**9 and parse_size("500MB") == 500 * 10**6
    assert parse_size("2GiB") == 2 * 2**30 and parse_size("1.5k") == 1500
    assert parse_size(4096) == 4096
    for bad in ("lots", "-1GB", "0"):
        with pytest.raises(ParameterError, match="memory limit"):
            parse_size(bad)
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", "5000")
    check_memory("v", (10, 10, 10), 2)  # exactly at the limit: accepted
    with pytest.raises(LoadError, match=r"v: the volume \(10 x 10 x 11 voxels\) needs about"):
        check_memory("v", (10, 10, 11), 2)
    check_memory("v", (20, 20, 20), 2, downsample=2)
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", "plenty")
    with pytest.raises(ParameterError, match="VOMKIT_MEMORY_LIMIT 'plenty'"):
        load(save_nifti(tmp_path / "v.nii.gz", ARRAY_XYZ))


def test_memory_limit_applies_to_every_format(tmp_path):
    array = np.arange(7 * 8 * 9, dtype=np.int16).reshape(7, 8, 9)  # 504 voxels x 5 bytes
    for fmt, (path, options) in _write_every_format(tmp_path, array).items():
        with pytest.raises(LoadError, match="over the memory limit") as info:
            load(path, memory_limit=1000, **options)
        assert str(info.value).startswith(str(path)), fmt
        assert load(path, memory_limit=1000, downsample=2, **options).shape == (5, 4, 4)


def _nan_and_inf_array() -> np.ndarray:
    array = ARRAY_XYZ.astype(np.float32)
    array[1, 1, 1] = np.nan
    array[2, 2, 2] = np.inf
    array[0, 1, 2] = -np.inf
    return array


def test_nan_and_inf_are_replaced_with_a_warning_and_render(tmp_path):
    import vomkit

    path = save_nifti(tmp_path / "nan.nii.gz", _nan_and_inf_array())
    with pytest.warns(VomkitWarning) as record:
        volume = load(path)
    (message,) = (str(w.message) for w in record)
    assert message == (
        f"{path}: 3 NaN or infinite voxel(s) of 120 replaced (NaN and -inf by the lowest "
        "finite value 0, +inf by the highest 119)"
    )
    data_xyz = volume.data.T
    assert data_xyz[1, 1, 1] == 0 and data_xyz[0, 1, 2] == 0 and data_xyz[2, 2, 2] == 119
    assert np.isfinite(volume.data).all()
    image = vomkit.render(volume, size=(16, 16)).image
    assert image.shape == (16, 16, 3) and np.isfinite(image).all()


def test_nan_in_an_array_is_a_one_line_error_before_rendering():
    from vomkit import volume_from_array

    with pytest.raises(VomkitError, match="^<array>: the volume contains NaN or infinite values$"):
        volume_from_array(_nan_and_inf_array().T)


@pytest.mark.parametrize(
    "array",
    [
        np.full((4, 5, 6), 7, np.int16),
        np.zeros((4, 5, 6), np.float32),
        np.full((4, 5, 6), -1e6, np.float64),
        np.full((2, 2, 2), 255, np.uint8),
    ],
    ids=["int16", "float32-zero", "float64-large", "uint8-2x2x2"],
)
def test_constant_and_small_volumes_load_and_render(tmp_path, array):
    import vomkit

    path = tmp_path / "c.npy"
    np.save(path, array)
    volume = load(path)
    assert volume.value_range == (float(array.flat[0]),) * 2
    image = vomkit.render(volume, size=(16, 16)).image
    assert np.isfinite(image).all()


@pytest.mark.parametrize(
    ("array", "problem"),
    [
        (np.ones((1, 5, 6), np.float32), "too thin to render"),
        (np.array([1e308, -1e308] * 60).reshape(4, 5, 6), "cannot be rendered"),
        (np.full((4, 5, 6), 2**63, np.uint64), "cannot be rendered"),
        (np.full((4, 5, 6), 1e30), "cannot be rendered"),
    ],
    ids=["one-slice", "range-overflows", "uint64-constant-beyond-2**53", "float-constant"],
)
def test_unrenderable_volumes_are_one_line_errors(tmp_path, array, problem):
    from vomkit import volume_from_array

    path = tmp_path / "v.npy"
    np.save(path, array)
    with pytest.raises(LoadError, match=problem) as info:
        load(path)
    assert str(info.value).startswith(f"{path}: ") and "\n" not in str(info.value)
    with pytest.raises(VomkitError, match=f"^<array>: .*{problem}"):
        volume_from_array(array)


@pytest.mark.parametrize(
    ("ids", "dtype"),
    [
        (-1, np.int16),
        (2**31, np.uint32),
        (2**40, np.int64),
        (2**63, np.uint64),
        (2**33, np.float64),
    ],
)
def test_label_ids_out_of_range_are_refused_on_load_and_render(tmp_path, ids, dtype):
    import vomkit

    image = make_image(tmp_path)
    labels = np.zeros(image.shape, dtype=dtype)
    labels[1, 1, 1] = ids
    path = tmp_path / "ids.npy"
    np.save(path, labels)
    with pytest.raises(LoadError, match="label ids must") as info:
        load_labels(path, image)
    assert str(info.value).startswith(str(path))
    with pytest.raises(VomkitError, match=r"label ids must lie in 0 \.\. 2\*\*31 - 1"):
        vomkit.render(image.with_labels(labels), size=(16, 16))


def test_largest_label_id_renders(tmp_path):
    import vomkit
    from vomkit.transfer import TransferFunction

    image = make_image(tmp_path)
    labels = np.full(image.shape, 2**31 - 1, dtype=np.int64)
    seen = TransferFunction(color_points=[(0, 1, 1, 1)], opacity_points=[(0, 0.0), (60, 1.0)])
    frame = vomkit.render(image.with_labels(labels), size=(16, 16), transfer_function=seen)
    fg = frame.depth < 1
    assert fg.sum() > 10  # the labelled voxels are seen
    assert (frame.ids[fg] == 2**31 - 1).all() and (frame.ids[~fg] == 0).all()


# --- reading to the declared size; header problems said, not guessed ------------------------


def _nrrd_bytes(encoding: str, data: bytes, extra: str = "") -> bytes:
    x, y, z = SHAPE_XYZ
    header = (
        f"NRRD0004\ntype: short\ndimension: 3\nsizes: {x} {y} {z}\nendian: little\n"
        f"encoding: {encoding}\n{extra}\n"
    )
    return header.encode() + data


def _encoded(encoding: str, raw: bytes) -> bytes:
    import bz2
    import gzip

    if encoding == "gzip":
        return gzip.compress(raw)
    if encoding == "bzip2":
        return bz2.compress(raw)
    if encoding == "ascii":
        return " ".join(str(v) for v in np.frombuffer(raw, "<i2")).encode()
    return raw


_SKIPS = {
    "plain": (b"", ""),
    "byte-skip": (b"\x00" * 7, "byte skip: 7\n"),  # skipped after decompressing
    "line-skip": (b"junk\nmore junk\n", "line skip: 2\n"),  # before decompressing
    "byte-skip-1": (b"\x01" * 9, "byte skip: -1\n"),  # the data are the last bytes
}


@pytest.mark.parametrize(
    ("encoding", "skip"),
    [
        (e, k)
        for e in ("raw", "gzip", "bzip2", "ascii")
        for k in _SKIPS
        if not (e == "ascii" and k == "byte-skip-1")  # -1: raw and compressed data only
    ],
)
def test_nrrd_encodings_and_skips_read_the_declared_voxels(tmp_path, encoding, skip):
    prefix, fields = _SKIPS[skip]
    raw = np.ascontiguousarray(ARRAY_XYZ.T).astype("<i2").tobytes()  # x fastest
    if "line skip" in fields:
        data = prefix + _encoded(encoding, raw)
    elif encoding in ("gzip", "bzip2"):
        data = _encoded(encoding, prefix + raw)
    elif encoding == "ascii":
        data = prefix.replace(b"\x00", b" ") + _encoded(encoding, raw)
    else:
        data = prefix + raw
    (tmp_path / "v.raw").write_bytes(data)
    (tmp_path / "v.nhdr").write_bytes(_nrrd_bytes(encoding, b"", fields + "data file: v.raw\n"))
    (tmp_path / "v.nrrd").write_bytes(_nrrd_bytes(encoding, data, fields))
    for name in ("v.nhdr", "v.nrrd"):
        assert_same_grid_data(load(tmp_path / name), ARRAY_XYZ)


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        ("data file: a.raw\ndatafile: b.raw\n", "names its data file twice"),
        ("byte skip: 1\nbyteskip: 2\n", "gives its byte skip twice"),
        ("data file: s%03d.raw 1 3 1\n", "in 3 files"),
        ("data file: LIST\na.raw\nb.raw\n", "in 2 files"),
        ("byte skip: 999999\n", "a byte skip of 999,999 into compressed data"),
    ],
)
def test_nrrd_headers_that_name_their_data_ambiguously_are_refused(tmp_path, fields, words):
    path = tmp_path / "v.nhdr"
    path.write_bytes(_nrrd_bytes("gzip", b"", fields))
    with pytest.raises(LoadError, match=words) as err:
        load(path)
    assert str(err.value).startswith(str(path))


def test_nrrd_data_longer_or_shorter_than_declared_are_refused(tmp_path):
    raw = np.ascontiguousarray(ARRAY_XYZ.T).astype("<i2").tobytes()
    import gzip

    for name, data, words in [
        ("long.nrrd", gzip.compress(raw + b"\x00\x00"), "gzip stream expands beyond the 240"),
        ("short.nrrd", gzip.compress(raw[:-2]), "gzip stream ends after 238 bytes, before the 240"),
    ]:
        (tmp_path / name).write_bytes(_nrrd_bytes("gzip", data))
        with pytest.raises(LoadError, match=words):
            load(tmp_path / name)


@pytest.mark.parametrize(
    ("spacings", "words"),
    [
        ("0 1 1", r"spacings of the volume axes \(0 1 1\) hold 0 or inf"),
        ("1 inf 1", r"spacings of the volume axes \(1 inf 1\) hold 0 or inf"),
        ("1 1", "the NRRD spacings give 2 values for 3 axes"),
        ("1 1 1 1", "the NRRD spacings give 4 values for 3 axes"),
    ],
)
def test_nrrd_spacings_of_0_inf_or_the_wrong_count_are_refused(tmp_path, spacings, words):
    raw = np.ascontiguousarray(ARRAY_XYZ.T).astype("<i2").tobytes()
    path = tmp_path / "v.nrrd"
    path.write_bytes(_nrrd_bytes("raw", raw, f"spacings: {spacings}\n"))
    with pytest.raises(LoadError, match=words):
        load(path)


def test_nrrd_unknown_spacing_is_1mm_with_a_warning(tmp_path):
    raw = np.ascontiguousarray(ARRAY_XYZ.T).astype("<i2").tobytes()
    path = tmp_path / "v.nrrd"
    path.write_bytes(_nrrd_bytes("raw", raw, "spacings: 2 nan 3\n"))
    with pytest.warns(VomkitWarning, match=r"spacing of axis y is unknown \(nan\): 1 mm"):
        volume = load(path)
    assert volume.spacing == pytest.approx((2.0, 1.0, 3.0))


def test_nrrd_space_origin_infinite_is_refused_and_without_directions_said_ignored(tmp_path):
    raw = np.ascontiguousarray(ARRAY_XYZ.T).astype("<i2").tobytes()
    bad, ignored = tmp_path / "inf.nrrd", tmp_path / "ignored.nrrd"
    bad.write_bytes(_nrrd_bytes("raw", raw, "spacings: 1 1 1\nspace origin: (inf,0,0)\n"))
    ignored.write_bytes(_nrrd_bytes("raw", raw, "spacings: 1 1 1\nspace origin: (5,6,7)\n"))
    with pytest.raises(LoadError, match="space origin is not a finite 3-D point"):
        load(bad)
    with pytest.warns(VomkitWarning, match="space origin is ignored"):
        assert_allclose(load(ignored).affine, np.eye(4))
    directed = tmp_path / "directed.nrrd"
    directed.write_bytes(
        _nrrd_bytes(
            "raw",
            raw,
            "space: RAS\nspace directions: (1,0,0) (0,1,0) (0,0,1)\nspace origin: (1,2,inf)\n",
        )  # fmt: skip
    )
    with pytest.raises(LoadError, match="space origin is not a finite 3-D point"):
        load(directed)


def test_nibabel_repairs_are_one_warning(tmp_path):
    path = save_nifti(tmp_path / "odd.nii", ARRAY_XYZ)
    header = bytearray(path.read_bytes())
    header[252:254] = (99).to_bytes(2, "little")  # qform_code 99: nibabel sets it to 0
    path.write_bytes(bytes(header))
    with pytest.warns(VomkitWarning, match="nibabel repaired the header: qform_code 99"):
        load(path)


def test_a_repaired_nifti_that_fails_later_is_one_line_and_nothing_else(tmp_path):
    """In a fresh process: nibabel's handler writes to the stderr of its import."""
    import subprocess
    import sys

    path = save_nifti(tmp_path / "bad.nii", ARRAY_XYZ[:, :, :1])  # too thin to render
    header = bytearray(path.read_bytes())
    header[0:4] = (12).to_bytes(4, "little")  # sizeof_hdr 12: nibabel repairs it and says so
    path.write_bytes(bytes(header))
    code = "import sys; from vomkit.cli import main; sys.exit(main(sys.argv[1:]))"
    run = subprocess.run(
        [sys.executable, "-c", code, "info", str(path)], capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 1
    lines = run.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vomkit info: error: {path}: "), lines
    assert "too thin" in run.stderr and "sizeof_hdr" not in run.stderr


@pytest.mark.parametrize("value", ["0", "-1GB", "plenty"])
def test_a_bad_memory_limit_is_said_as_such(tmp_path, monkeypatch, value):
    path = tmp_path / "v.nrrd"
    nrrd.write(str(path), ARRAY_XYZ)
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", value)
    with pytest.raises(ParameterError, match=f"VOMKIT_MEMORY_LIMIT '{value}'") as err:
        load(path)
    assert "readable" not in str(err.value)


def test_a_deflated_dicom_series_loads_within_the_memory_limit(tmp_path, monkeypatch):
    pydicom = pytest.importorskip("pydicom")

    for k in range(3):
        ds = deflated_ct_dataset(6, 5, (np.arange(30, dtype="<u2") + 100 * k).tobytes())
        ds.SeriesInstanceUID = "1.2.826.0.1.3680043.8.498.1"
        ds.ImagePositionPatient, ds.ImageOrientationPatient = [0, 0, k], [1, 0, 0, 0, 1, 0]
        ds.PixelSpacing = [1, 1]
        ds.save_as(tmp_path / f"{k}.dcm", enforce_file_format=True)
    volume = load(tmp_path)
    assert volume.shape == (3, 6, 5)
    assert_array_equal(volume.data[2].ravel(), np.arange(30) + 200)
    monkeypatch.setenv("VOMKIT_MEMORY_LIMIT", "1000")  # below the three slices' data sets
    with pytest.raises(LoadError, match="inflate to more than the memory limit"):
        load(tmp_path)
    assert pydicom.dcmread(tmp_path / "0.dcm").Rows == 6  # the files are untouched


def test_metaimage_data_files_are_those_metaimageio_opens(tmp_path, monkeypatch):
    """vomkit parses the header as metaimageio does: the files it checks are those read."""
    import metaimageio

    from vomkit.io.metaimage import read_header

    zyx = np.arange(24, dtype=np.int16).reshape(2, 3, 4)
    for k in range(2):
        (tmp_path / f"s{k}.raw").write_bytes(zyx[k].tobytes())
    head = "NDims = 3\nDimSize = 4 3 2\nElementType = MET_SHORT\n"
    headers = {
        "list.mhd": head + "ElementDataFile = LIST\ns0.raw\ns1.raw\n",
        "format.mhd": head + "ElementDataFile = s%d.raw 0 1 1\n",
        "one.mhd": head + "ElementDataFile = both.raw\n",
    }
    (tmp_path / "both.raw").write_bytes(zyx.tobytes())
    opened: list[str] = []
    real_open = Path.open

    def recording(self, *args, **kwargs):
        opened.append(self.name)
        return real_open(self, *args, **kwargs)

    for name, text in headers.items():
        (tmp_path / name).write_text(text)
        monkeypatch.setattr(Path, "open", recording)
        opened.clear()
        image, _ = metaimageio.read(tmp_path / name)
        monkeypatch.setattr(Path, "open", real_open)
        assert read_header(tmp_path / name).data_files == [n for n in opened if n != name]
        assert_array_equal(load(tmp_path / name).data, image)


@pytest.mark.parametrize(
    ("lines", "words"),
    [
        ("ElementDataFile = s0.raw\nDimSize = 99 99 99\n", "DimSize follows ElementDataFile"),
        ("ElementDataFile = LIST\ns0.raw\nDimSize = 9 9 9\n", "DimSize follows ElementDataFile"),
        ("ElementDataFile = LIST\ns0.raw\ns0.raw\ns0.raw\n", "names 3 data files for 2 slices"),
        ("ElementDataFile = s%d.raw 1 100000 1\n", "over 65,536"),
    ],
)
def test_metaimage_headers_that_metaimageio_would_read_otherwise_are_refused(
    tmp_path, lines, words
):
    path = tmp_path / "v.mhd"
    path.write_text("NDims = 3\nDimSize = 4 3 2\nElementType = MET_SHORT\n" + lines)
    with pytest.raises(LoadError, match=words):
        load(path)


@pytest.mark.parametrize("encoding", ["raw", "gzip"])
def test_vomkit_open_reads_nrrd_data_files_and_skips_by_the_same_rules(tmp_path, encoding):
    import gzip

    import vomkit

    raw = np.ascontiguousarray(ARRAY_XYZ.T).astype("<i2").tobytes()
    data = gzip.compress(b"\x00" * 6 + raw) if encoding == "gzip" else b"\x00" * 6 + raw
    (tmp_path / "v.raw").write_bytes(data)
    (tmp_path / "ok.nhdr").write_bytes(_nrrd_bytes(encoding, b"", "datafile: v.raw\nbyteskip: 6\n"))
    level = vomkit.open(tmp_path / "ok.nhdr").levels[0]
    whole = tuple(slice(0, n) for n in level.shape)
    assert_array_equal(level.data.read(whole), ARRAY_XYZ.T)
    (tmp_path / "two.nhdr").write_bytes(
        _nrrd_bytes(encoding, b"", "data file: v.raw\ndatafile: other.raw\n")
    )
    with pytest.raises(LoadError, match="names its data file twice"):
        vomkit.open(tmp_path / "two.nhdr")
