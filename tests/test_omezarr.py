"""OME-Zarr in and out: NGFF 0.4 and 0.5 round trips (checked by ome-zarr-py's reader too), the
world of an NGFF image, label images, bad input as one line, a streaming writer, and the CLI."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

zarr = pytest.importorskip("zarr")

from vomkit import io  # noqa: E402
from vomkit.cli import main  # noqa: E402
from vomkit.errors import LoadError, VomkitError, VomkitWarning  # noqa: E402
from vomkit.io import ngff  # noqa: E402
from vomkit.io.downsample import mean_2x2x2, mode_2x2x2  # noqa: E402
from vomkit.io.omezarr import open_ome_zarr, write_ome_zarr  # noqa: E402
from vomkit.lazy import ArrayStore, LazyVolume, Level  # noqa: E402
from vomkit.volume import Structure, Volume  # noqa: E402

VERSIONS = ("0.4", "0.5")
STRUCTURES = (Structure(1, "liver", (0.8, 0.2, 0.2)), Structure(2, "kidney", (0.2, 0.4, 1.0)))


def scan(shape=(21, 18, 27), seed=0) -> Volume:
    """A small anisotropic int16 volume with an origin, and labels 0..2."""
    rng = np.random.default_rng(seed)
    data = rng.integers(-500, 1500, shape).astype(np.int16)
    labels = np.zeros(shape, dtype=np.uint8)
    labels[2:12, 3:10, 4:20] = 1
    labels[10:19, 8:16, 10:25] = 2
    affine = np.diag([0.5, 0.75, 2.0, 1.0])
    affine[:3, 3] = [10.0, -20.0, 30.0]
    return Volume(data, affine, labels, STRUCTURES)


def block_means(a: np.ndarray) -> np.ndarray:
    """The 2x2x2 means the NGFF levels should hold, by a plain loop over the blocks."""
    out = np.empty([-(-n // 2) for n in a.shape])
    for k in range(out.shape[0]):
        for j in range(out.shape[1]):
            for i in range(out.shape[2]):
                out[k, j, i] = a[2 * k : 2 * k + 2, 2 * j : 2 * j + 2, 2 * i : 2 * i + 2].mean()
    return out


def ngff_image(
    path: Path,
    arrays: list[np.ndarray],
    *,
    version: str = "0.4",
    axes: list[dict] | None = None,
    scales: list[list[float]] | None = None,
    translations: list[list[float]] | None = None,
    multiscale_transforms: list[dict] | None = None,
    fill_value: object = 0,
    version_text: str | None = None,
) -> Path:
    """An OME-Zarr image written by hand (zarr arrays and the NGFF attributes), as another
    tool would: axes default z, y, x in micrometres, scales halving per level."""
    fmt = 2 if version == "0.4" else 3
    root = zarr.open_group(str(path), mode="w", zarr_format=fmt)
    axes = axes or [{"name": n, "type": "space", "unit": "micrometer"} for n in "zyx"]
    datasets = []
    for n, a in enumerate(arrays):
        options = {"chunk_key_encoding": {"name": "v2", "separator": "/"}} if fmt == 2 else {}
        arr = root.create_array(
            str(n), shape=a.shape, chunks=tuple(min(8, s) for s in a.shape), dtype=a.dtype,
            fill_value=fill_value, **options,
        )  # fmt: skip
        arr[...] = a
        scale = scales[n] if scales else [2.0**n] * a.ndim
        transforms = [{"type": "scale", "scale": scale}]
        if translations:
            transforms.append({"type": "translation", "translation": translations[n]})
        datasets.append({"path": str(n), "coordinateTransformations": transforms})
    ms: dict = {"axes": axes, "datasets": datasets, "name": "img"}
    if multiscale_transforms:
        ms["coordinateTransformations"] = multiscale_transforms
    v = version if version_text is None else version_text
    if fmt == 2:
        root.attrs.update({"multiscales": [{"version": v, **ms}]})
    else:
        root.attrs.update({"ome": {"version": v, "multiscales": [ms]}})
    return path


def one_line_error(excinfo, *words) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    for w in words:
        assert w in message, message
    return message


# --- round trip ------------------------------------------------------------------------------


@pytest.mark.parametrize("version", VERSIONS)
def test_round_trip_with_labels_and_three_levels(tmp_path, version):
    vol = scan()
    out = tmp_path / "scan.ome.zarr"
    write_ome_zarr(out, vol, labels=vol.labels, structures=vol.structures, chunks=8, levels=3,
                   version=version)  # fmt: skip
    lazy = open_ome_zarr(out)
    assert [lv.shape for lv in lazy.levels] == [(21, 18, 27), (11, 9, 14), (6, 5, 7)]
    level0 = lazy.levels[0].data.read((slice(0, 21), slice(0, 18), slice(0, 27)))
    assert_array_equal(level0, vol.data)
    # each level the rounded 2x2x2 means of the one above, partial blocks included
    above = vol.data
    for n in (1, 2):
        lv = lazy.levels[n]
        got = lv.data.read(tuple(slice(0, s) for s in lv.shape))
        assert_array_equal(got, np.rint(block_means(above)).astype(np.int16))
        above = got
    # level n: voxel size x 2**n, first voxel at the centre of level 0's first 2**n block
    for n, lv in enumerate(lazy.levels):
        expected = np.diag([0.5 * 2**n, 0.75 * 2**n, 2.0 * 2**n, 1.0])
        expected[:3, 3] = (
            np.array([10.0, -20.0, 30.0]) + np.array([0.5, 0.75, 2.0]) * (2**n - 1) / 2
        )
        assert_allclose(lv.affine, expected, atol=1e-12)
    assert lazy.world == "RAS+ mm", "written from a RAS+ scan, read back as one"
    assert lazy.geometry_assumed is None
    labels0 = lazy.levels[0].labels.read((slice(0, 21), slice(0, 18), slice(0, 27)))
    assert_array_equal(labels0, vol.labels)
    assert_array_equal(
        lazy.levels[1].labels.read((slice(0, 11), slice(0, 9), slice(0, 14))),
        mode_2x2x2(vol.labels),
    )
    assert [(s.id, s.name) for s in lazy.structures] == [(1, "liver"), (2, "kidney")]
    for got, want in zip(lazy.structures, STRUCTURES, strict=True):
        assert_allclose(got.color, want.color, atol=0.5 / 255)
    # the in-memory reader: level 0 with its labels
    loaded = io.load(out)
    assert_array_equal(loaded.data, vol.data)
    assert_array_equal(loaded.labels, vol.labels)
    assert_allclose(loaded.affine, vol.affine)


@pytest.mark.parametrize("version", VERSIONS)
def test_ome_zarr_py_reads_what_vomkit_writes(tmp_path, version):
    pytest.importorskip("ome_zarr")
    from ome_zarr.io import parse_url
    from ome_zarr.reader import Reader

    vol = scan()
    out = tmp_path / "scan.ome.zarr"
    write_ome_zarr(out, vol, labels=vol.labels, structures=vol.structures, chunks=8, levels=3,
                   version=version)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ome-zarr-py's own deprecations
        nodes = list(Reader(parse_url(str(out)))())
    image = next(n for n in nodes if not n.metadata.get("properties") and n.data)
    labels = next(n for n in nodes if n.metadata.get("properties"))
    ours = open_ome_zarr(out)
    assert len(image.data) == 3
    for n, lv in enumerate(ours.levels):
        assert_array_equal(
            np.asarray(image.data[n]), lv.data.read(tuple(slice(0, s) for s in lv.shape))
        )
        assert_array_equal(
            np.asarray(labels.data[n]), lv.labels.read(tuple(slice(0, s) for s in lv.shape))
        )
        scale, translation = image.metadata["coordinateTransformations"][n]
        assert_allclose(scale["scale"][::-1], np.diag(lv.affine)[:3])
        assert_allclose(translation["translation"][::-1], lv.affine[:3, 3])
    axes = image.metadata["axes"]
    assert [(a["name"], a["type"], a["unit"]) for a in axes] == [
        (c, "space", "millimeter") for c in "zyx"
    ]
    assert {k: v["name"] for k, v in labels.metadata["properties"].items()} == {
        1: "liver",
        2: "kidney",
    }
    colors = labels.metadata["color"]
    assert_allclose(colors[1], [0.8, 0.2, 0.2, 1.0], atol=0.5 / 255)
    assert_allclose(colors[2], [0.2, 0.4, 1.0, 1.0], atol=0.5 / 255)


@pytest.mark.parametrize("version", VERSIONS)
def test_ngff_models_validate_the_metadata(tmp_path, version):
    pytest.importorskip("ome_zarr_models")
    if version == "0.4":
        from ome_zarr_models.v04.image import Image
        from ome_zarr_models.v04.image_label import ImageLabel
    else:
        from ome_zarr_models.v05.image import Image
        from ome_zarr_models.v05.image_label import ImageLabel

    vol = scan()
    out = tmp_path / "scan.ome.zarr"
    write_ome_zarr(out, vol, labels=vol.labels, structures=vol.structures, chunks=8,
                   version=version)  # fmt: skip
    image = Image.from_zarr(zarr.open_group(str(out), mode="r"))
    label = ImageLabel.from_zarr(zarr.open_group(str(out / "labels" / "labels"), mode="r"))
    attrs = image.attributes.ome if version == "0.5" else image.attributes
    assert len(attrs.multiscales[0].datasets) == 1  # 27 voxels: one level
    assert label is not None


def test_structure_without_color_has_a_color_entry_without_rgba(tmp_path):
    vol = scan().with_labels(scan().labels, (Structure(1, "liver"), Structure(2, "kidney")))
    out = tmp_path / "s.ome.zarr"
    write_ome_zarr(out, vol, levels=1)
    attrs = json.loads((out / "labels" / "labels" / ".zattrs").read_text())["image-label"]
    assert attrs["colors"] == [{"label-value": 1}, {"label-value": 2}]
    assert open_ome_zarr(out).structures == (Structure(1, "liver"), Structure(2, "kidney"))


# --- the world of an NGFF image ----------------------------------------------------------------


def test_world_is_the_ngff_space_in_mm_without_a_flip(tmp_path):
    data = np.arange(4 * 6 * 8, dtype=np.uint16).reshape(4, 6, 8)
    path = ngff_image(
        tmp_path / "um.zarr", [data], scales=[[2.0, 1.0, 0.5]], translations=[[100.0, -50.0, 7.0]]
    )
    lazy = open_ome_zarr(path)
    expected = np.diag([0.5e-3, 1e-3, 2e-3, 1.0])  # x, y, z: micrometres in mm
    expected[:3, 3] = [7e-3, -50e-3, 100e-3]
    assert_allclose(lazy.affine, expected, atol=1e-15)
    assert lazy.world == ngff.NGFF_WORLD
    assert "no flip" in lazy.world and "NGFF" in lazy.world
    # voxel (i, j, k) = (7, 5, 3), the array's [3, 5, 7]: x 7 + 3.5 um, y -50 + 5, z 100 + 6
    assert_allclose(lazy.affine @ [7, 5, 3, 1], [10.5e-3, -45e-3, 106e-3, 1])
    volume = io.load(path)
    assert_array_equal(volume.data, data)
    assert_allclose(volume.affine, expected, atol=1e-15)


def test_multiscale_wide_transforms_compose_after_each_level(tmp_path):
    base = np.zeros((8, 8, 8), dtype=np.uint8)
    path = ngff_image(
        tmp_path / "ms.zarr", [base, base[::2, ::2, ::2]],
        scales=[[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]], translations=[[0, 0, 0], [0.5, 0.5, 0.5]],
        multiscale_transforms=[{"type": "scale", "scale": [3.0, 2.0, 1.0]},
                               {"type": "translation", "translation": [10.0, 20.0, 30.0]}],
    )  # fmt: skip
    lazy = open_ome_zarr(path)
    assert_allclose(np.diag(lazy.levels[0].affine)[:3], [1e-3, 2e-3, 3e-3])
    assert_allclose(lazy.levels[0].affine[:3, 3], [30e-3, 20e-3, 10e-3])
    assert_allclose(np.diag(lazy.levels[1].affine)[:3], [2e-3, 4e-3, 6e-3])
    assert_allclose(lazy.levels[1].affine[:3, 3], [30.5e-3, 21e-3, 11.5e-3])


def test_missing_units_are_taken_as_mm_and_said(tmp_path):
    axes = [{"name": n, "type": "space"} for n in "zyx"]
    path = ngff_image(tmp_path / "nounit.zarr", [np.zeros((3, 3, 3), np.uint8)], axes=axes)
    lazy = open_ome_zarr(path)
    assert_allclose(np.diag(lazy.affine), [1, 1, 1, 1])
    assert "no unit" in lazy.geometry_assumed


def test_rotated_or_flipped_affine_is_kept_for_vomkit_and_warned(tmp_path):
    affine = np.array(
        [[-0.5, 0.0, 0.0, 12.0], [0.0, -0.75, 0.0, 30.0], [0.0, 0.0, 2.0, -40.0], [0, 0, 0, 1]]
    )
    vol = Volume(scan().data, affine)
    out = tmp_path / "lps.ome.zarr"
    with pytest.warns(VomkitWarning, match="other readers will not see the orientation") as w:
        write_ome_zarr(out, vol, levels=2)
    assert len(w) == 1 and "\n" not in str(w[0].message)
    lazy = open_ome_zarr(out)
    assert_allclose(lazy.levels[0].affine, affine)
    # level 1's voxel 0 is the centre of level 0's first 2x2x2 block, through the full affine
    assert_allclose(lazy.levels[1].affine[:3, :3], affine[:3, :3] * 2)
    assert_allclose(lazy.levels[1].affine @ [0, 0, 0, 1], affine @ [0.5, 0.5, 0.5, 1])
    # other readers see the grid with positive scales, voxel 0 at its place
    ms = json.loads((out / ".zattrs").read_text())["multiscales"][0]
    scale, translation = ms["datasets"][0]["coordinateTransformations"]
    assert scale["scale"] == [2.0, 0.75, 0.5]
    assert translation["translation"] == [-40.0, 30.0, 12.0]


# --- non-spatial axes, label images ----------------------------------------------------------


def _tczyx_axes() -> list[dict]:
    return [{"name": "t", "type": "time"}, {"name": "c", "type": "channel"}] + [
        {"name": n, "type": "space", "unit": "millimeter"} for n in "zyx"
    ]


def test_singleton_t_and_c_are_dropped(tmp_path):
    data = np.arange(3 * 4 * 5, dtype=np.uint8).reshape(1, 1, 3, 4, 5)
    path = ngff_image(tmp_path / "tc.zarr", [data], axes=_tczyx_axes(), scales=[[1, 1, 1, 1, 1]])
    assert_array_equal(io.load(path).data, data[0, 0])


def test_channel_axis_needs_a_channel_and_selects_it(tmp_path):
    data = np.arange(3 * 3 * 4 * 5, dtype=np.uint8).reshape(1, 3, 3, 4, 5)
    path = ngff_image(tmp_path / "c3.zarr", [data], axes=_tczyx_axes(), scales=[[1, 1, 1, 1, 1]])
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path)
    one_line_error(e, str(path), "3 channels", "channel=N (0 .. 2)")
    assert_array_equal(io.load(path, channel=2).data, data[0, 2])
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path, channel=3)
    one_line_error(e, "channel=3")


def test_time_axis_needs_a_time_point(tmp_path):
    data = np.arange(2 * 3 * 4 * 5, dtype=np.uint8).reshape(2, 1, 3, 4, 5)
    path = ngff_image(tmp_path / "t2.zarr", [data], axes=_tczyx_axes(), scales=[[1, 1, 1, 1, 1]])
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path)
    one_line_error(e, "2 time points", "time=N")
    assert_array_equal(io.load(path, time=1).data, data[1, 0])


def test_label_option_picks_a_label_image(tmp_path):
    vol = scan()
    out = tmp_path / "two.ome.zarr"
    write_ome_zarr(out, vol, levels=2)
    other = tmp_path / "other.ome.zarr"
    write_ome_zarr(other, vol.with_labels(3 - vol.labels, (Structure(3, "rest"),)), levels=2,
                   label_name="organs")  # fmt: skip
    shutil.copytree(other / "labels" / "organs", out / "labels" / "organs")
    group = zarr.open_group(str(out / "labels"), mode="r+")
    group.attrs.update({"labels": ["labels", "organs"]})
    assert_array_equal(io.load(out).labels, vol.labels)
    picked = io.load(out, label="organs")
    assert_array_equal(picked.labels, 3 - vol.labels)
    assert [s.name for s in picked.structures] == ["rest"]
    with pytest.raises(LoadError) as e:
        io.load(out, label="bones")
    one_line_error(e, "no label image 'bones'", "labels, organs")


def test_a_label_image_read_on_its_own_brings_its_names(tmp_path):
    vol = scan()
    out = tmp_path / "scan.ome.zarr"
    write_ome_zarr(out, vol, levels=2)
    own = io.load(out / "labels" / "labels")
    assert_array_equal(own.data, vol.labels)
    assert_array_equal(own.labels, vol.labels)
    assert [s.name for s in own.structures] == ["liver", "kidney"]
    paired = io.load(out, labels=out / "labels" / "labels")
    assert [s.name for s in paired.structures] == ["liver", "kidney"]
    assert_array_equal(paired.labels, vol.labels)


def test_label_levels_must_match_the_image_grids(tmp_path):
    vol = scan()
    out = tmp_path / "mismatch.ome.zarr"
    write_ome_zarr(out, Volume(vol.data, vol.affine), levels=2)
    other = tmp_path / "other.ome.zarr"  # labels of a grid one voxel shorter along x
    write_ome_zarr(other, Volume(vol.data[:, :, :-1], vol.affine, vol.labels[:, :, :-1]), levels=2)
    shutil.copytree(other / "labels", out / "labels")
    with pytest.raises(LoadError) as e:
        open_ome_zarr(out)
    one_line_error(e, "labels/labels", "level 0", "does not match the image's grid")


def test_a_bioformats2raw_layout_reads_its_series(tmp_path):
    root = tmp_path / "plate.zarr"
    zarr.open_group(str(root), mode="w", zarr_format=2).attrs.update({"bioformats2raw.layout": 3})
    first, second = scan(seed=1), scan(seed=2)
    write_ome_zarr(root / "0", Volume(first.data, first.affine), levels=1)
    write_ome_zarr(root / "1", Volume(second.data, second.affine), levels=1)
    assert io.reader_for(root).name == "OME-Zarr"
    assert_array_equal(io.load(root).data, first.data)
    assert_array_equal(io.load(root, image="1").data, second.data)
    with pytest.raises(LoadError) as e:
        io.load(root, image="7")
    one_line_error(e, "no Zarr group '7' in it")


# --- bad input: one line each ------------------------------------------------------------------


@pytest.mark.parametrize("text", ["0.3", "0.6", ""])
def test_unknown_ngff_version(tmp_path, text):
    path = ngff_image(tmp_path / "v.zarr", [np.zeros((3, 3, 3), np.uint8)], version_text=text)
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path)
    one_line_error(e, str(path), "unknown NGFF", "0.4 and 0.5")


@pytest.mark.parametrize(
    ("scales", "translations", "words"),
    [
        ([[1, 1, 1], [0.5, 2, 2]], None, "along z its voxels of 0.0005 mm"),  # finer than level 0
        ([[1, 1, 1], [2, 2, 2]], [[0, 0, 0], [0, 0, 40]], "along x"),  # moved off the box
        ([[1, 1, 1], [2, 2, 8]], None, "along x"),  # too coarse: a bigger box
    ],
    ids=["finer", "moved", "bigger"],
)
def test_scales_inconsistent_between_levels(tmp_path, scales, translations, words):
    base = np.zeros((8, 8, 8), dtype=np.uint8)
    path = ngff_image(tmp_path / "s.zarr", [base, base[::2, ::2, ::2]], scales=scales,
                      translations=translations)  # fmt: skip
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path)
    one_line_error(e, "level 1 is not a refinement of level 0", words)


def test_other_writers_levels_without_translation_are_accepted(tmp_path):
    base = np.zeros((9, 8, 7), dtype=np.uint8)  # odd sizes, scale only (ome-zarr-py's default)
    path = ngff_image(tmp_path / "ok.zarr", [base, base[::2, ::2, ::2], base[::4, ::4, ::4]])
    assert len(open_ome_zarr(path).levels) == 3


def test_an_axis_other_than_space_time_channel(tmp_path):
    axes = [{"name": "angle", "type": "angle"}] + [{"name": n, "type": "space"} for n in "zyx"]
    data = np.zeros((1, 3, 4, 5), dtype=np.uint8)
    path = ngff_image(tmp_path / "angle.zarr", [data], axes=axes, scales=[[1] * 4])
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path)
    one_line_error(e, str(path), "axis 'angle' of type 'angle'")


def test_two_spatial_axes(tmp_path):
    axes = [{"name": "c", "type": "channel"}] + [{"name": n, "type": "space"} for n in "yx"]
    path = ngff_image(tmp_path / "2d.zarr", [np.zeros((1, 4, 5), np.uint8)], axes=axes,
                      scales=[[1] * 3])  # fmt: skip
    with pytest.raises(LoadError) as e:
        open_ome_zarr(path)
    one_line_error(e, str(path), "2 spatial axes; a volume needs 3")


@pytest.mark.parametrize("version", VERSIONS)
def test_missing_chunk_reads_as_the_fill_value(tmp_path, version):
    data = np.full((16, 8, 8), 7, dtype=np.uint16)
    path = ngff_image(tmp_path / "f.zarr", [data], version=version, scales=[[1, 1, 1]])
    chunk = path / "0" / ("1/0/0" if version == "0.4" else "c/1/0/0")
    assert chunk.is_file()
    chunk.unlink()
    got = io.load(path).data
    assert (got[:8] == 7).all() and (got[8:] == 0).all()


def test_missing_chunk_without_a_fill_value_is_an_error_naming_it(tmp_path):
    data = np.full((16, 8, 8), 7, dtype=np.uint16)
    path = ngff_image(tmp_path / "nofill.zarr", [data], scales=[[1, 1, 1]], fill_value=None)
    assert json.loads((path / "0" / ".zarray").read_text())["fill_value"] is None
    (path / "0" / "1" / "0" / "0").unlink()
    with pytest.raises(LoadError) as e:
        io.load(path)
    one_line_error(e, "chunk 1/0/0 is missing", "no fill value")
    store = open_ome_zarr(path).levels[0].data
    assert (store.read((slice(0, 8), slice(0, 8), slice(0, 8))) == 7).all(), "present: read"


def test_unreachable_store(tmp_path):
    pytest.importorskip("fsspec")
    pytest.importorskip("aiohttp")
    url = "http://127.0.0.1:9/scan.ome.zarr"  # the discard port: connection refused
    with pytest.raises(LoadError) as e:
        open_ome_zarr(url)
    one_line_error(e, url)
    with pytest.raises(LoadError) as e:
        io.load(url)
    one_line_error(e, url)
    with pytest.raises(LoadError) as e:
        open_ome_zarr(tmp_path / "nothing.ome.zarr")
    one_line_error(e, "no such folder")


def test_a_folder_without_ngff_metadata(tmp_path):
    plain = tmp_path / "plain.zarr"
    zarr.open_group(str(plain), mode="w", zarr_format=2).create_array(
        "0", shape=(3, 3, 3), dtype=np.uint8
    )
    with pytest.raises(LoadError) as e:
        io.load(plain)
    one_line_error(e, str(plain), "unknown NGFF no version")


def test_read_through_fsspec_memory_url():
    fsspec = pytest.importorskip("fsspec")
    vol = scan()
    fs = fsspec.filesystem("memory")
    root = zarr.open_group(zarr.storage.FsspecStore.from_url("memory://vk/scan.ome.zarr"),
                           mode="w", zarr_format=2)  # fmt: skip
    try:
        arr = root.create_array("0", shape=vol.shape, chunks=(8, 8, 8), dtype=vol.data.dtype,
                                chunk_key_encoding={"name": "v2", "separator": "/"})  # fmt: skip
        arr[...] = vol.data
        root.attrs.update(
            {"multiscales": [{"version": "0.4", "axes": ngff.axis_dicts(),
                              "datasets": [{"path": "0", "coordinateTransformations": [
                                  {"type": "scale", "scale": [2.0, 0.75, 0.5]}]}]}]}
        )  # fmt: skip
        loaded = io.load("memory://vk/scan.ome.zarr")
        assert_array_equal(loaded.data, vol.data)
        assert loaded.source == "memory://vk/scan.ome.zarr"
        assert open_ome_zarr("memory://vk/scan.ome.zarr").key == "", "in memory: no disk cache"
    finally:
        fs.rm("/vk", recursive=True)


# --- the in-memory reader: levels and the memory limit ----------------------------------------


def test_load_takes_the_finest_level_that_fits_and_says_which(tmp_path):
    vol = scan(shape=(40, 40, 40))
    out = tmp_path / "big.ome.zarr"
    write_ome_zarr(out, vol, levels=3)
    # level 0: 64,000 voxels x (2 + 1 label + 1) bytes; level 1: 8,000 x 4; level 2: 1,000 x 4
    with pytest.warns(VomkitWarning, match="reading level 1") as w:
        loaded = io.load(out, memory_limit=100_000)
    assert "level 0 (40 x 40 x 40 voxels)" in str(w[0].message)
    assert loaded.shape == (20, 20, 20) and loaded.labels.shape == (20, 20, 20)
    assert_allclose(loaded.spacing, [1.0, 1.5, 4.0])
    assert io.load(out, level=2).shape == (10, 10, 10)
    with pytest.raises(LoadError) as e:
        io.load(out, level=3)
    one_line_error(e, "level 3 does not exist (levels 0 .. 2)")
    with pytest.raises(LoadError) as e:
        io.load(out, memory_limit=1000)
    one_line_error(e, "over the memory limit", "--downsample")


def test_ome_zarr_is_recognised_whatever_its_suffix(tmp_path):
    vol = scan()
    out = tmp_path / "scan.ome.zarr"
    write_ome_zarr(out, vol, levels=1, version="0.5")
    renamed = tmp_path / "no-suffix"
    out.rename(renamed)
    assert io.reader_for(renamed).name == "OME-Zarr"
    assert_array_equal(io.load(renamed).data, vol.data)
    with pytest.raises(LoadError) as e:
        io.load(renamed, spacing=(1, 1, 1))
    one_line_error(e, "option spacing does not apply to OME-Zarr")


# --- the chunk cache -----------------------------------------------------------------------------


def test_overlapping_windows_decompress_each_chunk_once(tmp_path):
    vol = scan(shape=(32, 32, 32))
    out = tmp_path / "c.ome.zarr"
    write_ome_zarr(out, vol, chunks=8, levels=1)
    store = open_ome_zarr(out).levels[0].data
    # bricks of 8 with an apron of 2: every window touches up to 27 chunks, 64 in all
    for k in range(0, 32, 8):
        for j in range(0, 32, 8):
            for i in range(0, 32, 8):
                box = tuple(slice(max(0, a - 2), min(32, a + 10)) for a in (k, j, i))
                assert_array_equal(store.read(box), vol.data[box])
    assert store.chunk_reads == 64


def test_chunk_cache_is_bounded(tmp_path):
    vol = scan(shape=(32, 32, 32))
    out = tmp_path / "c.ome.zarr"
    write_ome_zarr(out, vol, chunks=8, levels=1)
    chunk_bytes = 8**3 * 2
    store = open_ome_zarr(out, cache_bytes=4 * chunk_bytes).levels[0].data
    for _ in range(2):
        for k in range(0, 32, 8):  # 64 chunks, 4 kept: the second pass reads them again
            for j in range(0, 32, 8):
                store.read((slice(k, k + 8), slice(j, j + 8), slice(0, 8)))
    assert store.chunk_reads == 32 and store._cached <= 4 * chunk_bytes


def test_store_reads_from_threads(tmp_path):
    vol = scan(shape=(32, 32, 32))
    out = tmp_path / "t.ome.zarr"
    write_ome_zarr(out, vol, chunks=8, levels=1)
    store = open_ome_zarr(out).levels[0].data
    boxes = [tuple(slice(a, a + 12) for a in (k, j, i)) for k in (0, 6, 20) for j in (0, 10, 20)
             for i in (0, 7, 20)]  # fmt: skip
    errors: list = []

    def work(offset: int) -> None:
        try:
            for box in boxes[offset:] + boxes[:offset]:
                assert_array_equal(store.read(box), vol.data[box])
        except Exception as exc:  # noqa: BLE001 - reported by the main thread
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert errors == [] and not any(t.is_alive() for t in threads)
    assert store.chunk_reads == 64, "each chunk read once, whichever thread asked first"


# --- the writer: streaming, whole or nothing --------------------------------------------------


class Slabs:
    """A sequential source (a stream): slabs of a given array, raising ``fail`` at ``fail_at``."""

    def __init__(self, data, affine=None, fail_at=None, fail=KeyboardInterrupt):
        self.data, self.fail_at, self.fail = data, fail_at, fail
        self.shape, self.dtype = data.shape, data.dtype
        self.affine = np.eye(4) if affine is None else affine
        self.thickness: list[int] = []

    def slabs(self, thickness):
        self.thickness.append(thickness)
        for z0 in range(0, self.shape[0], thickness):
            if self.fail_at is not None and z0 >= self.fail_at:
                raise self.fail
            yield z0, self.data[z0 : z0 + thickness].copy()


def test_writer_takes_a_slab_source_and_its_labels_as_a_stream(tmp_path):
    vol = scan(shape=(37, 20, 21))
    out = tmp_path / "s.ome.zarr"
    src, labels = Slabs(vol.data, vol.affine), Slabs(vol.labels)
    write_ome_zarr(out, src, labels=labels, structures=STRUCTURES, chunks=(8, 16, 16), levels=4)
    assert src.thickness == [8] and labels.thickness == [8]
    lazy = open_ome_zarr(out)
    assert [lv.shape for lv in lazy.levels] == [(37, 20, 21), (19, 10, 11), (10, 5, 6), (5, 3, 3)]
    expected = vol.data
    for lv in lazy.levels[1:]:
        expected = mean_2x2x2(expected)
        assert_array_equal(lv.data.read(tuple(slice(0, s) for s in lv.shape)), expected)
    assert_array_equal(lazy.levels[0].labels.read((slice(0, 37), slice(0, 20), slice(0, 21))),
                       vol.labels)  # fmt: skip


@pytest.mark.parametrize(
    ("fail", "raised"),
    [(KeyboardInterrupt, KeyboardInterrupt), (RuntimeError("decoder"), RuntimeError),
     (OSError(28, "No space left on device"), VomkitError)],
    ids=["interrupt", "error", "disk-full"],
)  # fmt: skip
def test_an_interrupted_or_failed_write_leaves_nothing(tmp_path, fail, raised):
    vol = scan(shape=(40, 16, 16))
    out = tmp_path / "x.ome.zarr"
    with pytest.raises(raised) as e:
        write_ome_zarr(out, Slabs(vol.data, fail_at=16, fail=fail), chunks=8)
    if raised is VomkitError:
        one_line_error(e, str(out), "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rewrite_keeps_the_existing_image(tmp_path):
    vol = scan(shape=(40, 16, 16))
    out = tmp_path / "x.ome.zarr"
    write_ome_zarr(out, vol, chunks=8)
    with pytest.raises(KeyboardInterrupt):
        write_ome_zarr(out, Slabs(vol.data * 0, fail_at=16), chunks=8)
    assert [p.name for p in tmp_path.iterdir()] == ["x.ome.zarr"]
    assert_array_equal(io.load(out).data, vol.data)
    write_ome_zarr(out, Volume(vol.data[:20]), chunks=8)  # a successful one replaces it
    assert io.load(out).shape == (20, 16, 16)


def test_writer_refuses_to_replace_what_is_not_an_ome_zarr(tmp_path):
    (tmp_path / "notes.ome.zarr").mkdir()
    (tmp_path / "notes.ome.zarr" / "notes.txt").write_text("mine")
    with pytest.raises(Exception, match="is not an OME-Zarr; it is not replaced"):
        write_ome_zarr(tmp_path / "notes.ome.zarr", scan())
    assert (tmp_path / "notes.ome.zarr" / "notes.txt").read_text() == "mine"


_PEAK_SCRIPT = textwrap.dedent(
    """
    import json, resource, sys
    import numpy as np
    import numcodecs, zarr  # noqa: F401  (imported before the baseline)
    from vomkit.io.omezarr import write_ome_zarr

    path, out, nz, ny, nx = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])

    class FileSlabs:  # reads the file slab by slab (np.fromfile: no mapping kept resident)
        shape, dtype, affine = (nz, ny, nx), np.dtype(np.uint16), np.eye(4)

        def slabs(self, t):
            with open(path, "rb") as fh:
                for z0 in range(0, nz, t):
                    n = min(t, nz - z0)
                    yield z0, np.fromfile(fh, np.uint16, count=n * ny * nx).reshape(n, ny, nx)

    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    write_ome_zarr(out, FileSlabs())
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"base": base, "peak": peak}))
    """
)


@pytest.mark.slow
def test_writer_streams_a_volume_far_larger_than_its_slabs(tmp_path):
    nz, ny, nx = 1024, 512, 512  # 512 MiB of uint16; a slab of 64 planes is 32 MiB
    raw = tmp_path / "volume.raw"
    m = np.memmap(raw, np.uint16, "w+", shape=(nz, ny, nx))
    y, x = np.mgrid[0:ny, 0:nx]
    for z in range(0, nz, 64):
        m[z : z + 64] = (np.arange(z, z + 64)[:, None, None] + y + x) % 4096
    m.flush()
    del m
    out = tmp_path / "volume.ome.zarr"
    run = subprocess.run(
        [sys.executable, "-c", _PEAK_SCRIPT, str(raw), str(out), str(nz), str(ny), str(nx)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    rss = json.loads(run.stdout)
    grown = rss["peak"] - rss["base"]
    size = nz * ny * nx * 2
    assert grown < 0.3 * size, (
        f"peak grew by {grown / 2**20:.0f} MiB for a {size / 2**20:.0f} MiB volume"
    )
    lazy = open_ome_zarr(out)
    assert [lv.shape[0] for lv in lazy.levels] == [1024, 512, 256, 128, 64]
    block = [(z + yy + xx) % 4096 for z in (1022, 1023) for yy in (510, 511) for xx in (0, 1)]
    assert lazy.levels[1].data.read((slice(511, 512), slice(255, 256), slice(0, 1))) == np.rint(
        np.mean(block)
    )


# --- the command line --------------------------------------------------------------------------


@pytest.fixture
def nifti_scan(tmp_path) -> tuple[Path, Path]:
    import nibabel as nib

    vol = scan(shape=(30, 28, 26))
    path, mask = tmp_path / "scan.nii.gz", tmp_path / "organs.nii.gz"
    nib.save(nib.Nifti1Image(vol.data.T, vol.affine), path)
    nib.save(nib.Nifti1Image(vol.labels.T, vol.affine), mask)
    return path, mask


def test_cli_convert_then_info(nifti_scan, tmp_path, capsys):
    path, mask = nifti_scan
    out = tmp_path / "scan.ome.zarr"
    args = ["convert", str(path), str(out), "--labels", str(mask), "--chunks", "16", "--ngff",
            "0.5", "--levels", "2"]  # fmt: skip
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "26x28x30 voxels, 2 levels, NGFF 0.5, with its labels" in printed
    assert json.loads((out / "zarr.json").read_text())["attributes"]["ome"]["version"] == "0.5"
    lazy = open_ome_zarr(out)
    assert lazy.levels[0].data.chunks == (16, 16, 16)
    assert_array_equal(io.load(out).data, io.load(path).data)
    assert_array_equal(io.load(out).labels, io.load(path, labels=mask).labels)
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "format       OME-Zarr" in text
    assert "world        RAS+ mm" in text
    assert "ngff         0.5, image 'scan', 2 levels" in text
    assert "level 0    26 x 28 x 30 voxels of 0.5 x 0.75 x 2 mm, chunks 16 x 16 x 16" in text
    assert "level 1    13 x 14 x 15 voxels of 1 x 1.5 x 4 mm" in text
    assert "label image  labels (of labels)" in text
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["levels"][1]["bytes"] == 13 * 14 * 15 * 2
    assert info["label_image"] == "labels"


def test_cli_info_prints_the_ngff_world(tmp_path, capsys):
    data = np.arange(4 * 6 * 8, dtype=np.uint16).reshape(4, 6, 8)
    path = ngff_image(tmp_path / "cells.zarr", [data], scales=[[2.0, 1.0, 0.5]])
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert f"world        {ngff.NGFF_WORLD}" in text
    assert "orientation  " not in text, "NGFF states no orientation: none is printed"
    assert "spacing      0.0005 x 0.001 x 0.002 mm" in text


def test_cli_convert_errors_are_one_line(nifti_scan, tmp_path, capsys):
    path, mask = nifti_scan
    out = tmp_path / "scan.ome.zarr"
    assert main(["convert", str(path), str(out), "--write-labels", str(tmp_path / "l.nii")]) == 1
    assert "keeps its labels inside" in capsys.readouterr().err
    assert main(["convert", str(path), str(tmp_path / "s.nii"), "--chunks", "8"]) == 1
    assert "--chunks: only for an OME-Zarr output" in capsys.readouterr().err
    assert not out.exists()


def test_cli_render_an_ome_zarr(tmp_path, capsys):
    from PIL import Image

    from vomkit.phantom import make_phantom

    phantom = make_phantom(48)
    out = tmp_path / "head.ome.zarr"
    write_ome_zarr(out, phantom, levels=2)
    png = tmp_path / "a.png"
    assert main(["render", str(out), "--size", "32x32", "-q", "-o", str(png)]) == 0
    image = np.asarray(Image.open(png))
    assert image.shape == (32, 32, 3)
    assert image.min() < 200, "the head is drawn over the white background"


def test_cli_convert_keeps_the_ngff_world(tmp_path, capsys):
    data = np.arange(4 * 6 * 8, dtype=np.uint16).reshape(4, 6, 8)
    path = ngff_image(tmp_path / "cells.zarr", [data], scales=[[2.0, 1.0, 0.5]])
    out = tmp_path / "copy.ome.zarr"
    assert main(["convert", str(path), str(out), "-q"]) == 0
    assert open_ome_zarr(out).world == ngff.NGFF_WORLD
    assert "vomkit" not in json.loads((out / ".zattrs").read_text())


def test_lazy_levels_of_an_in_memory_store_write_as_they_are(tmp_path):
    data = np.arange(10 * 12 * 14, dtype=np.float32).reshape(10, 12, 14)
    lazy = LazyVolume((Level(ArrayStore(data, (4, 4, 4)), np.diag([1.0, 2.0, 3.0, 1.0])),),
                      world=ngff.NGFF_WORLD)  # fmt: skip
    out = tmp_path / "f.ome.zarr"
    write_ome_zarr(out, lazy, levels=2, compressor="lz4")
    back = open_ome_zarr(out)
    assert back.world == ngff.NGFF_WORLD
    assert back.levels[0].data.dtype == np.float32
    assert_array_equal(back.levels[1].data.read((slice(0, 5), slice(0, 6), slice(0, 7))),
                       mean_2x2x2(data))  # fmt: skip


def test_a_write_leaves_only_its_output(tmp_path):
    vol = scan()
    write_ome_zarr(tmp_path / "a.ome.zarr", vol)
    assert sorted(os.listdir(tmp_path)) == ["a.ome.zarr"]
