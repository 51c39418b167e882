"""MetaImage, TIFF stacks, raw files, .npy spacing, and reader options through io.load."""

from __future__ import annotations

import metaimageio
import numpy as np
import pytest
import tifffile
from numpy.testing import assert_allclose, assert_array_equal
from PIL import Image

import vomkit
from vomkit.errors import LoadError
from vomkit.io import load, reader_for
from vomkit.io.tiff import natural_key

ZYX = np.arange(3 * 4 * 5, dtype=np.uint16).reshape(3, 4, 5)  # (z, y, x), every value distinct


# --- MetaImage ---------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".mha", ".mhd"])
@pytest.mark.parametrize("compress", [False, True])
def test_metaimage_round_trip_gives_ras_affine(tmp_path, suffix, compress):
    path = tmp_path / f"ct{suffix}"
    direction = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # columns: axes
    metaimageio.write(
        path,
        ZYX,
        ElementSpacing=[0.5, 1.0, 2.0],
        Offset=[10.0, 20.0, 30.0],
        TransformMatrix=direction.T.ravel().tolist(),  # ITK writes the directions in turn
        CompressedData=compress,
    )
    volume = load(path)
    assert_array_equal(volume.data, ZYX)
    lps = np.eye(4)
    lps[:3, :3] = direction * [0.5, 1.0, 2.0]
    lps[:3, 3] = [10.0, 20.0, 30.0]
    assert_allclose(volume.affine, np.diag([-1.0, -1.0, 1.0, 1.0]) @ lps)
    assert volume.spacing == pytest.approx((0.5, 1.0, 2.0))


def test_metaimage_with_channels_is_refused(tmp_path):
    path = tmp_path / "rgb.mha"
    metaimageio.write(path, np.zeros((3, 4, 5, 3), np.uint8), ElementNumberOfChannels=3)
    with pytest.raises(LoadError, match="3-D scalar volume"):
        load(path)


def test_metaimage_huge_header_is_refused_before_reading(tmp_path):
    path = tmp_path / "huge.mha"
    path.write_bytes(
        b"NDims = 3\nDimSize = 100000 100000 100000\nElementType = MET_FLOAT\n"
        b"ElementDataFile = LOCAL\n\x00\x00"
    )
    with pytest.raises(LoadError, match="over the memory limit.*--downsample"):
        load(path)


# --- TIFF --------------------------------------------------------------------------------


def test_multipage_tiff_without_metadata_has_1mm_voxels(tmp_path):
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, ZYX, photometric="minisblack")
    volume = load(path)
    assert_array_equal(volume.data, ZYX)
    assert_allclose(volume.affine, np.eye(4))


def test_imagej_tiff_spacing_is_read_in_mm(tmp_path):
    path = tmp_path / "stack.tif"
    meta = {"spacing": 2.5, "unit": "um", "axes": "ZYX"}
    tifffile.imwrite(path, ZYX, imagej=True, resolution=(1 / 0.5, 1 / 0.25), metadata=meta)
    assert load(path).spacing == pytest.approx((0.5e-3, 0.25e-3, 2.5e-3))


def test_ome_tiff_spacing_and_the_spacing_option_wins(tmp_path):
    path = tmp_path / "stack.ome.tif"
    meta = {"axes": "ZYX", "PhysicalSizeX": 0.5, "PhysicalSizeXUnit": "mm",
            "PhysicalSizeY": 0.25, "PhysicalSizeYUnit": "mm", "PhysicalSizeZ": 2000.0}  # fmt: skip
    tifffile.imwrite(path, ZYX, ome=True, metadata=meta, photometric="minisblack")
    assert load(path).spacing == pytest.approx((0.5, 0.25, 2.0))  # Z in the default µm
    assert load(path, spacing=(1.0, 2.0, 3.0)).spacing == pytest.approx((1.0, 2.0, 3.0))


def test_folder_of_single_page_tiffs_sorts_naturally(tmp_path):
    folder = tmp_path / "slices"
    folder.mkdir()
    for k in (2, 0, 10, 1):  # slice10 must come last, not after slice1
        tifffile.imwrite(folder / f"slice{k}.tif", np.full((4, 5), k, np.uint16))
    volume = load(folder, spacing=(0.5, 0.5, 2.0))
    assert volume.data[:, 0, 0].tolist() == [0, 1, 2, 10]
    assert volume.spacing == pytest.approx((0.5, 0.5, 2.0))
    assert [p.name for p in sorted(folder.iterdir(), key=natural_key)][-1] == "slice10.tif"


def test_tiff_folder_with_mixed_page_sizes_is_refused(tmp_path):
    folder = tmp_path / "slices"
    folder.mkdir()
    tifffile.imwrite(folder / "a.tif", np.zeros((4, 5), np.uint8))
    tifffile.imwrite(folder / "b.tif", np.zeros((4, 6), np.uint8))
    with pytest.raises(LoadError, match="b.tif: page of shape"):
        load(folder)


def test_two_d_tiff_is_refused(tmp_path):
    path = tmp_path / "page.tif"
    tifffile.imwrite(path, np.zeros((4, 5), np.uint8))
    with pytest.raises(LoadError, match="3-D stack"):
        load(path)


# --- raw ---------------------------------------------------------------------------------


@pytest.mark.parametrize("endian", ["little", "big"])
def test_raw_with_shape_dtype_endian_spacing_offset(tmp_path, endian):
    path = tmp_path / "scan.bin"
    order = "<" if endian == "little" else ">"
    path.write_bytes(b"HEADER" + ZYX.astype(f"{order}u2").tobytes())
    volume = load(path, shape=(5, 4, 3), dtype="uint16", endian=endian,
                  spacing=(0.5, 1.0, 2.0), offset=6)  # fmt: skip
    assert_array_equal(volume.data, ZYX)
    assert volume.data.dtype == np.uint16 and volume.data.dtype.isnative
    assert_allclose(volume.affine, np.diag([0.5, 1.0, 2.0, 1.0]))


def test_raw_size_mismatch_is_a_clear_error(tmp_path):
    path = tmp_path / "scan.raw"
    path.write_bytes(ZYX.tobytes()[:-2])
    with pytest.raises(LoadError, match=r"has 118 bytes but 5x4x3 uint16 voxels .* need 120"):
        load(path, shape=(5, 4, 3), dtype="uint16")


def test_raw_without_shape_says_what_it_needs(tmp_path):
    path = tmp_path / "scan.raw"
    path.write_bytes(ZYX.tobytes())
    with pytest.raises(LoadError, match="needs --shape X,Y,Z and --dtype"):
        load(path)


def test_raw_unknown_dtype(tmp_path):
    path = tmp_path / "scan.raw"
    path.write_bytes(ZYX.tobytes())
    with pytest.raises(LoadError, match="unknown voxel type 'uint17'"):
        load(path, shape=(5, 4, 3), dtype="uint17")


# --- options -----------------------------------------------------------------------------


def test_npy_spacing_option(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, ZYX)
    assert load(path, spacing=(0.5, 1.0, 2.0)).spacing == pytest.approx((0.5, 1.0, 2.0))


def test_option_that_does_not_apply_is_an_error(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, ZYX)
    with pytest.raises(LoadError, match="option shape does not apply to NumPy files") as info:
        load(path, shape=(5, 4, 3))
    assert str(info.value).startswith(f"{path}: ")


def test_none_options_are_ignored(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, ZYX)
    assert load(path, series=None, shape=None).shape == (3, 4, 5)
    assert reader_for(path, spacing=None).name == "NumPy"


def test_raw_options_pick_the_raw_reader_for_any_suffix(tmp_path):
    path = tmp_path / "scan.dat"
    path.write_bytes(ZYX.tobytes())
    assert reader_for(path, shape=(5, 4, 3), dtype="uint16").name == "raw"
    with pytest.raises(LoadError, match="unsupported file type '.dat'"):
        reader_for(path)


def test_cli_render_reads_a_raw_file(tmp_path):
    from vomkit.cli import main

    data = np.zeros((8, 8, 8), np.int16)
    data[2:6, 2:6, 2:6] = 1000
    path = tmp_path / "cube.raw"
    path.write_bytes(data.tobytes())
    out = tmp_path / "cube.png"
    args = ["render", str(path), "--shape", "8,8,8", "--dtype", "int16", "--spacing", "1,1,2",
            "--size", "16x16", "--backend", "reference", "-o", str(out), "-q"]  # fmt: skip
    assert main(args) == 0
    with Image.open(out) as im:
        png = np.asarray(im.convert("RGB"))

    def picture(spacing):
        volume = load(path, shape=(8, 8, 8), dtype="int16", spacing=spacing)
        image = vomkit.render(volume, size=(16, 16), backend="reference").image
        return (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)

    assert_array_equal(png, picture((1.0, 1.0, 2.0)))  # the reader got every option
    assert not np.array_equal(png, picture((1.0, 1.0, 1.0)))  # the spacing shows


def test_cli_option_on_the_wrong_format_is_one_line(tmp_path, capsys):
    from vomkit.cli import main

    path = tmp_path / "a.npy"
    np.save(path, ZYX)
    assert main(["info", str(path), "--dtype", "uint8"]) == 1
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "option dtype does not apply to NumPy" in err


# --- 3D Slicer transfer functions --------------------------------------------------------

VP = """1
1
0.1
0.9
0.2
10
8 -1000 0 100 0 300 0.5 3000 0.8
4 0 1 255 1
12 -1000 0.3 0.3 1 300 1 0.9 0.8 3000 1 1 1
"""
PRESETS = """<?xml version="1.0" encoding="UTF-8"?>
<volumeProperties>
  <VolumeProperty name="CT-Bone" interpolation="1" shade="1" ambient="0.1" diffuse="0.9"
    specular="0.2" specularPower="10" scalarOpacity="8 -3024 0 -16 0 641 0.72 3071 0.71"
    gradientOpacity="4 0 1 255 1"
    colorTransfer="16 -3024 0 0 0 -16 0.73 0.25 0.30 641 0.90 0.82 0.56 3071 1 1 1"/>
  <VolumeProperty name="MR-Default" scalarOpacity="4 0 0 255 1"
    colorTransfer="8 0 0 0 0 255 1 1 1"/>
</volumeProperties>
"""


def test_slicer_vp_file_loads_as_transfer_function(tmp_path):
    from vomkit.transfer_files import load_transfer_function
    from vomkit.transfer_slicer import read_vp

    path = tmp_path / "bone.vp"
    path.write_text(VP)
    tf = load_transfer_function(path)
    assert tf.opacity_points == ((-1000, 0), (100, 0), (300, 0.5), (3000, 0.8))
    assert tf.color_points[1] == (300, 1, 0.9, 0.8)
    shading = read_vp(path).shading
    assert shading.shade and shading.specular_power == 10


def test_slicer_presets_xml_by_name(tmp_path):
    from vomkit.errors import VomkitError
    from vomkit.transfer_files import load_transfer_function

    path = tmp_path / "presets.xml"
    path.write_text(PRESETS)
    assert load_transfer_function(path, "ct-bone").name == "CT-Bone"
    with pytest.raises(VomkitError, match="holds 2 presets.*CT-Bone, MR-Default"):
        load_transfer_function(path)
    with pytest.raises(VomkitError, match="no preset named 'CT-AAA'"):
        load_transfer_function(path, "CT-AAA")


def test_slicer_vp_with_a_wrong_count_is_one_line(tmp_path):
    from vomkit.errors import VomkitError
    from vomkit.transfer_files import load_transfer_function

    path = tmp_path / "bad.vp"
    path.write_text(VP.replace("8 -1000", "9 -1000"))
    with pytest.raises(VomkitError, match="scalar opacity announces 9 numbers, has 8"):
        load_transfer_function(path)


def test_cli_render_with_slicer_preset(tmp_path, one_phantom):
    from vomkit.cli import main

    path = tmp_path / "presets.xml"
    path.write_text(PRESETS)
    pictures = {}
    for name in ("CT-Bone", "MR-Default"):
        out = tmp_path / f"{name}.png"
        args = ["render", "--sample", "phantom", "--tf", str(path), "--tf-name", name,
                "--size", "16x16", "-o", str(out), "-q"]  # fmt: skip
        assert main(args) == 0
        with Image.open(out) as im:
            pictures[name] = np.asarray(im.convert("RGB")).astype(int)
    assert pictures["CT-Bone"].shape == (16, 16, 3)
    assert np.abs(pictures["CT-Bone"] - pictures["MR-Default"]).max() > 50  # the named preset
