"""The ``vomkit`` command line.

Commands run in-process through ``vomkit.cli.main(argv)`` (fast, and an uncaught exception
fails the test); one test runs ``python -m vomkit`` in a subprocess to prove the entry point.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from _helpers import changed, within
from PIL import Image

from vomkit.cli import build_parser, main
from vomkit.effects import over_background
from vomkit.phantom import VESSELS
from vomkit.transfer import preset
from vomkit.transfer_files import save_transfer_function

SIZE = "48x48"
BUFFERS = {
    "color": (4, np.float32),
    "depth": (None, np.float32),
    "ids": (None, np.int32),
    "image": (3, np.float32),
}


# Every command of the module reads the one phantom Volume (conftest.one_phantom); the
# subprocess test reads its own.
pytestmark = pytest.mark.usefixtures("one_phantom")


def cli(*args) -> int:
    """``main(argv)``, with argparse's SystemExit turned into its exit code."""
    try:
        return main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1


def read_png(path: Path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.mode == "RGB"
        return np.asarray(im)


def read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


class Renderer:
    """Run ``render --sample --size 48x48 OPTIONS``; return the buffers and the PNG pixels."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.n = 0

    def __call__(
        self,
        *options,
        scan: tuple = (
            "--sample",
            "phantom",
        ),
        size: str = SIZE,
    ) -> dict[str, np.ndarray]:
        self.n += 1
        png, npz = self.folder / f"r{self.n}.png", self.folder / f"r{self.n}.npz"
        args = ("render", *scan, "--size", size, "-q", "-o", png, "--buffers", npz, *options)
        rc = cli(*args)
        assert rc == 0, f"vomkit {' '.join(map(str, args))} exited {rc}"
        out = read_npz(npz)
        out["png"] = read_png(png)
        return out


@pytest.fixture
def render(tmp_path) -> Renderer:
    return Renderer(tmp_path)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, one_phantom) -> dict[str, np.ndarray]:
    """The phantom at 48x48 with every default."""
    return Renderer(tmp_path_factory.mktemp("baseline"))()


# --- render: outputs ---------------------------------------------------------------------------


def test_render_writes_an_rgb_png_of_the_requested_size(tmp_path, capsys):
    out = tmp_path / "out.png"
    assert cli("render", "--sample", "phantom", "--size", "64x48", "-o", out) == 0
    image = read_png(out)
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    assert image.min() < 128 and image.max() == 255, "a head on a white background"
    captured = capsys.readouterr()
    # stderr holds nothing but, on a machine that has not compiled the kernels, their notices
    assert [line for line in captured.err.splitlines() if " for first use " not in line] == []
    assert captured.out.count("\n") == 1 and "out.png" in captured.out and "64x48" in captured.out
    assert [p.name for p in tmp_path.iterdir()] == ["out.png"], "no stray temporary file"


def test_quiet_prints_nothing(tmp_path, capsys):
    assert (
        cli("render", "--sample", "phantom", "--size", "16x16", "-q", "-o", tmp_path / "q.png") == 0
    )
    assert capsys.readouterr() == ("", "")


def test_buffers_hold_color_depth_ids_image_matching_the_png(tmp_path):
    out, npz = tmp_path / "out.png", tmp_path / "out.npz"
    assert (
        cli("render", "--sample", "phantom", "--size", "64x48", "-q", "-o", out, "--buffers", npz)
        == 0
    )
    bufs = read_npz(npz)
    assert set(bufs) == set(BUFFERS)
    for name, (channels, dtype) in BUFFERS.items():
        expected = (48, 64) if channels is None else (48, 64, channels)
        assert bufs[name].shape == expected, name
        assert bufs[name].dtype == dtype, name
    assert np.all(bufs["depth"][bufs["depth"] >= 1.0] == 1.0)
    assert (bufs["depth"] < 1.0).any() and (bufs["depth"] == 1.0).any()
    assert np.all(np.abs(read_png(out) / 255.0 - bufs["image"]) <= 1.0 / 255.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz", "out.png"]


def test_save_scene_then_render_scene_gives_the_identical_png(tmp_path):
    a, b, scene = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "s.json"
    options = (
        "--size 64x48 --preset ct-vessels --shift 50 --azimuth 30 --elevation 10 --zoom 1.3 "
        "--projection orthographic --sample-distance 0.7 --vicinity-size 5 --vicinity-factor 6 "
        "--vicinity-color 1,0.5,0.5 --halo-size 6 --halo-weight 2 --halo-color 0,0,0.5 "
        "--structures 5,2 --structure-color 5:1,0,0 --background 0.9,0.9,0.8"
    ).split()
    assert cli("render", "--sample", "phantom", *options, "-q", "-o", a, "--save-scene", scene) == 0
    saved = json.loads(scene.read_text())
    assert saved["size"] == [64, 48] and saved["transfer_function"] == "ct-vessels"
    assert saved["halo"]["structures"] == [2, 5] and saved["halo"]["structure_colors"] == {
        "5": [1.0, 0.0, 0.0]
    }
    assert cli("render", "--scene", scene, "-q", "-o", b) == 0
    assert np.array_equal(read_png(a), read_png(b))
    assert a.read_bytes() == b.read_bytes()
    # an option given with --scene overrides the saved value
    c = tmp_path / "c.png"
    assert cli("render", "--scene", scene, "--halo-size", "2", "-q", "-o", c) == 0
    assert not np.array_equal(read_png(a), read_png(c))


def test_scene_keeps_a_transfer_function_file(tmp_path):
    tf = replace(preset("ct-bone"), color_points=((-1000, 0.2, 0.9, 0.2), (3000, 0.2, 0.9, 0.2)))
    save_transfer_function(tf, tmp_path / "green.json")
    a, b, scene = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "s.json"
    args = ("--size", "32x32", "-q", "--tf", tmp_path / "green.json", "--save-scene", scene)
    assert cli("render", "--sample", "phantom", *args, "-o", a) == 0
    (tmp_path / "green.json").unlink()  # the scene holds the function itself
    assert cli("render", "--scene", scene, "-q", "-o", b) == 0
    assert a.read_bytes() == b.read_bytes()


def test_figure_writes_three_titled_panels(tmp_path, capsys):
    fig = tmp_path / "fig.png"
    assert cli("figure", "--sample", "phantom", "--size", "64x64", "-o", fig) == 0
    image = read_png(fig)
    h, w, _ = image.shape
    assert 3 * 64 < w < 3 * 64 + 64, "three 64-pixel panels side by side"
    assert h > 64, "titles above the panels"
    assert "fig.png" in capsys.readouterr().out
    captioned = tmp_path / "cap.png"
    assert (
        cli(
            "figure",
            "--sample",
            "phantom",
            "--size",
            "64x64",
            "-q",
            "-o",
            captioned,
            "--caption",
            "phantom",
        )
        == 0
    )
    assert read_png(captioned).shape[0] > h
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap.png", "fig.png"]


def test_figure_panels_are_plain_vicinity_and_halos(tmp_path, render):
    """Panel (a) is the ray casting alone, (c) the full default image."""
    fig = tmp_path / "fig.png"
    assert cli("figure", "--sample", "phantom", "--size", SIZE, "-q", "-o", fig) == 0
    image = read_png(fig)
    plain = render("--no-vicinity", "--no-halo")["png"]
    full = render()["png"]

    # find each 48x48 panel as an exact sub-image of the figure
    def found(panel: np.ndarray) -> bool:
        for y in range(image.shape[0] - 47):
            for x in range(image.shape[1] - 47):
                if np.array_equal(image[y : y + 48, x : x + 48], panel):
                    return True
        return False

    assert found(plain), "panel (a) is the plain ray casting"
    assert found(full), "panel (c) is the default image"


def test_python_m_vomkit_entry_point(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "vomkit",
            "render",
            "--sample",
            "phantom",
            "--size",
            "48x48",
            "-o",
            "out.png",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "out.png" in proc.stdout
    assert read_png(tmp_path / "out.png").shape == (48, 48, 3)


def test_outputs_get_the_usual_file_permissions(tmp_path):
    """Atomic writes go through mkstemp (0600): outputs must still get the umask's mode."""
    umask = os.umask(0o022)
    os.umask(umask)
    out, npz, scene = tmp_path / "out.png", tmp_path / "out.npz", tmp_path / "s.json"
    args = ("-o", out, "--buffers", npz, "--save-scene", scene)
    assert cli("render", "--sample", "phantom", "--size", "16x16", "-q", *args) == 0
    for path in (out, npz, scene):
        assert path.stat().st_mode & 0o777 == 0o666 & ~umask, path.name


# --- render: every option is accepted and has its effect ---------------------------------------

# Options that only change the effects: the ray-cast buffers stay as they were.
EFFECT_OPTIONS = [
    ("--no-vicinity",),
    ("--no-halo",),
    ("--halo-color", "1,0,0"),
    ("--halo-color", "#ff0000"),
    ("--halo-mode", "additive"),
    ("--halo-size", "4"),
    ("--halo-weight", "0.5"),
    ("--vicinity-size", "3"),
    ("--vicinity-factor", "10"),
    ("--vicinity-power", "2"),
    ("--vicinity-color", "0,1,1"),
    ("--background", "0,0,0"),
    ("--structures", "5"),
    ("--structures", "vessels"),
    ("--vicinity-structures", "2"),
    ("--halo-structures", "5"),
    ("--structure-color", "5:1,0,0"),
]

# Options that change the ray casting itself.
RAY_OPTIONS = [
    ("--azimuth", "90"),
    ("--elevation", "30"),
    ("--roll", "90"),
    ("--zoom", "2"),
    ("--pan", "20,0"),
    ("--projection", "orthographic"),
    ("--view-angle", "20"),
    ("--sample-distance", "1"),
    ("--opacity-threshold", "0.5"),
    ("--no-lighting",),
    ("--ambient", "0.5"),
    ("--diffuse", "0.3"),
    ("--specular", "1"),
    ("--shininess", "50"),
    ("--preset", "ct-skin-bone"),
    ("--preset", "ct-vessels"),
    ("--preset", "mr-default"),
    ("--shift", "300"),
    ("--crop", "-50,50,-200,200,-200,200"),
]


@pytest.mark.parametrize("option", EFFECT_OPTIONS, ids=" ".join)
def test_effect_option_changes_the_image_not_the_buffers(option, render, baseline):
    out = render(*option)
    for name in ("color", "depth", "ids"):
        assert np.array_equal(out[name], baseline[name]), f"{option} re-cast the rays ({name})"
    assert not np.array_equal(out["image"], baseline["image"]), f"{option} had no effect"


@pytest.mark.parametrize("option", RAY_OPTIONS, ids=" ".join)
def test_ray_option_changes_the_rendering(option, render, baseline):
    out = render(*option)
    assert not (
        np.array_equal(out["color"], baseline["color"])
        and np.array_equal(out["depth"], baseline["depth"])
    ), f"{option} had no effect on the ray casting"
    assert not np.array_equal(out["image"], baseline["image"])


def test_no_effects_is_the_plain_color_over_the_background(render):
    for bg in ("1,1,1", "0,0,0", "0.2,0.4,0.6"):
        out = render("--no-vicinity", "--no-halo", "--background", bg)
        rgb = tuple(float(v) for v in bg.split(","))
        assert np.array_equal(out["image"], over_background(out["color"], rgb).astype(np.float32))
        assert np.allclose(out["image"][out["color"][..., 3] == 0], rgb)


def test_zero_strength_effects_equal_effects_off(render):
    assert np.array_equal(render("--halo-weight", "0")["image"], render("--no-halo")["image"])
    assert np.array_equal(
        render("--vicinity-factor", "0")["image"], render("--no-vicinity")["image"]
    )
    # additive mode adds the halo color: a black additive halo adds nothing
    assert np.array_equal(render("--halo-mode", "additive")["image"], render("--no-halo")["image"])


def test_halo_options_act_on_background_vicinity_options_on_foreground(render, baseline):
    fg = baseline["depth"] < 1.0
    for option in (("--halo-color", "1,0,0"), ("--halo-size", "4"), ("--halo-weight", "0.5")):
        diff = changed(render(*option)["image"], baseline["image"])
        assert diff.any() and not diff[fg].any(), option
    for option in (
        ("--vicinity-color", "0,1,1"),
        ("--vicinity-size", "3"),
        ("--vicinity-power", "2"),
    ):
        diff = changed(render(*option)["image"], baseline["image"])
        assert diff.any() and np.all(fg[diff]), option


def test_red_halo_is_red(render):
    red = render("--no-vicinity", "--halo-color", "1,0,0")
    plain = render("--no-vicinity", "--no-halo")
    diff = changed(red["image"], plain["image"])
    assert diff.any()
    assert np.all(red["image"][diff][:, 0] >= plain["image"][diff][:, 0] - 1e-6)
    assert np.all(red["image"][diff][:, 1:] < plain["image"][diff][:, 1:])


def test_opacity_threshold_moves_the_depth_sample_forward(render, baseline):
    early = render("--opacity-threshold", "0.5")
    fg = baseline["depth"] < 1.0
    assert np.all(early["depth"][fg] <= baseline["depth"][fg] + 1e-6)
    assert np.any(early["depth"][fg] < baseline["depth"][fg])
    assert (early["depth"] < 1.0).sum() >= fg.sum()


def test_zoom_magnifies(render, baseline):
    assert (render("--zoom", "2")["depth"] < 1.0).sum() > 2 * (baseline["depth"] < 1.0).sum()


def test_structures_by_id_and_by_name_agree_and_restrict_halos(render):
    by_id = render("--no-vicinity", "--structures", "5")
    by_name = render("--no-vicinity", "--structures", "VESSELS")
    assert np.array_equal(by_id["image"], by_name["image"])
    plain = render("--no-vicinity", "--no-halo")
    everywhere = render("--no-vicinity")
    vessel_halo = changed(by_id["image"], plain["image"])
    all_halo = changed(everywhere["image"], plain["image"])
    assert 0 < vessel_halo.sum() < all_halo.sum()
    selected = (by_id["depth"] < 1.0) & (by_id["ids"] == VESSELS)
    assert selected.any()
    assert not vessel_halo[selected].any()
    assert np.all(within(selected, 12)[vessel_halo]), "halos lie within halo size of vessels"


def test_structure_color_tints_that_structures_halo(render):
    plain = render("--no-vicinity", "--structures", "5")
    red = render("--no-vicinity", "--structures", "5", "--structure-color", "5:1,0,0")
    diff = changed(red["image"], plain["image"])
    assert diff.any()
    assert np.all(red["image"][diff][:, 0] > plain["image"][diff][:, 0])
    assert np.array_equal(red["color"], plain["color"])


def test_presets_are_accepted_and_distinct(render, baseline):
    colors = {
        name: render("--preset", name)["color"]
        for name in ("ct-bone", "ct-vessels", "ct-skin-bone", "mr-default", "auto")
    }
    # the phantom is in HU: auto picks ct-bone, the default
    assert np.array_equal(colors["ct-bone"], baseline["color"])
    assert np.array_equal(colors["auto"], baseline["color"])
    names = ["ct-bone", "ct-vessels", "ct-skin-bone", "mr-default"]
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert not np.array_equal(colors[a], colors[b]), (a, b)


def test_tf_file_is_used(tmp_path, render, baseline):
    save_transfer_function(preset("ct-bone"), tmp_path / "bone.json")
    assert np.array_equal(render("--tf", tmp_path / "bone.json")["image"], baseline["image"])
    green = replace(preset("ct-bone"), color_points=((-1000, 0.1, 0.8, 0.1), (3000, 0.1, 0.8, 0.1)))
    save_transfer_function(green, tmp_path / "green.json")
    out = render("--tf", tmp_path / "green.json", "--no-vicinity", "--no-halo", "--no-lighting")
    fg = out["color"][..., 3] > 0.5
    assert fg.any()
    rgb = out["color"][fg][:, :3] / out["color"][fg][:, 3:4]
    assert np.allclose(rgb, (0.1, 0.8, 0.1), atol=1e-4)


def test_shift_moves_the_transfer_function(render, baseline):
    assert np.array_equal(render("--shift", "0")["image"], baseline["image"])
    # shifting the ramp up by 300 HU makes less of the phantom opaque
    shifted = render("--shift", "300")
    assert (shifted["depth"] < 1.0).sum() < (baseline["depth"] < 1.0).sum()


# --- errors ------------------------------------------------------------------------------------


@pytest.fixture
def folders(tmp_path) -> tuple[Path, Path]:
    """(inputs, outputs): a small .npy scan, a label of another shape, broken JSON files."""
    inp, out = tmp_path / "in", tmp_path / "out"
    inp.mkdir()
    out.mkdir()
    rng = np.random.default_rng(0)
    np.save(inp / "scan.npy", rng.normal(size=(10, 12, 14)).astype(np.float32))
    np.save(inp / "lab_wrong.npy", np.zeros((10, 12, 13), np.uint8))
    (inp / "bad.json").write_text('{"halo": {"size_px": 3,')
    (inp / "badhalo.json").write_text('{"halo": {"mode": "x"}}')
    (inp / "badtf.json").write_text('{"color_points": [[0, 2, 0, 0]], "opacity_points": [[0, 1]]}')
    (inp / "cam_text.json").write_text('{"camera": "abc"}')
    (inp / "pan_text.json").write_text('{"camera": {"pan": ["a", "b"]}}')
    (inp / "deep.json").write_text("[" * 100_000 + "]" * 100_000)  # json recurses a level
    (inp / "deep_halo.json").write_text('{"halo": {"color": ' + "[" * 40 + "]" * 40 + "}}")
    (out / "dir.png").mkdir()
    return inp, out


# (arguments, the output to use, words the error line must contain); IN / OUT are replaced
# by the two folders. Every case must exit non-zero, print one line on stderr and write nothing.
ERRORS = {
    "missing scan": (["render", "IN/missing.nii.gz"], "OUT/o.png", ["missing.nii.gz"]),
    "unknown preset": (
        ["render", "--sample", "phantom", "--preset", "nope"],
        "OUT/o.png",
        ["nope"],
    ),
    "bad halo color": (
        ["render", "--sample", "phantom", "--halo-color", "2,0,0"],
        "OUT/o.png",
        ["2,0,0"],
    ),
    "bad background": (
        ["render", "--sample", "phantom", "--background", "red"],
        "OUT/o.png",
        ["red"],
    ),
    "label grid mismatch": (
        ["render", "IN/scan.npy", "--labels", "IN/lab_wrong.npy"],
        "OUT/o.png",
        ["lab_wrong.npy", "(10, 12, 13)", "(10, 12, 14)"],
    ),
    "structure not in labels": (
        ["render", "--sample", "phantom", "--structures", "99"],
        "OUT/o.png",
        ["99"],
    ),
    "structures without labels": (
        ["render", "IN/scan.npy", "--structures", "1"],
        "OUT/o.png",
        ["label"],
    ),
    "unknown structure name": (
        ["render", "--sample", "phantom", "--structures", "liver"],
        "OUT/o.png",
        ["liver"],
    ),
    "unknown option": (["render", "--sample", "phantom", "--bogus"], "OUT/o.png", ["--bogus"]),
    "bad choice": (
        ["render", "--sample", "phantom", "--halo-mode", "x"],
        "OUT/o.png",
        ["--halo-mode"],
    ),
    "no command": ([], None, ["command"]),
    "output folder missing": (["render", "--sample", "phantom"], "OUT/nodir/o.png", ["nodir"]),
    "output is a folder": (["render", "--sample", "phantom"], "OUT/dir.png", ["dir.png", "folder"]),
    "output not png": (["render", "--sample", "phantom"], "OUT/o.jpg", ["o.jpg", ".png"]),
    "buffers not npz": (
        ["render", "--sample", "phantom", "--buffers", "OUT/b.txt"],
        "OUT/o.png",
        ["b.txt"],
    ),
    "save-scene not json": (
        ["render", "--sample", "phantom", "--save-scene", "OUT/s.txt"],
        "OUT/o.png",
        ["s.txt"],
    ),
    "corrupt scene json": (["render", "--scene", "IN/bad.json"], "OUT/o.png", ["bad.json"]),
    "bad value in scene": (["render", "--scene", "IN/badhalo.json"], "OUT/o.png", ["badhalo.json"]),
    "missing scene": (["render", "--scene", "IN/none.json"], "OUT/o.png", ["none.json"]),
    "missing tf": (
        ["render", "--sample", "phantom", "--tf", "IN/none.json"],
        "OUT/o.png",
        ["none.json"],
    ),
    "bad tf": (
        ["render", "--sample", "phantom", "--tf", "IN/badtf.json"],
        "OUT/o.png",
        ["badtf.json"],
    ),
    "preset and tf": (
        ["render", "--sample", "phantom", "--preset", "ct-bone", "--tf", "IN/badtf.json"],
        "OUT/o.png",
        ["--tf"],
    ),
    "missing labels": (
        ["render", "--sample", "phantom", "--labels", "IN/none.nii.gz"],
        "OUT/o.png",
        ["none.nii.gz"],
    ),
    "unsupported scan type": (["render", "IN/bad.json"], "OUT/o.png", ["bad.json"]),
    "scan and sample": (
        ["render", "IN/scan.npy", "--sample"],
        "OUT/o.png",
        ["--sample"],
    ),
    "size 0x10": (["render", "--sample", "phantom", "--size", "0x10"], "OUT/o.png", ["0x10"]),
    "size without x": (["render", "--sample", "phantom", "--size", "10"], "OUT/o.png", ["10"]),
    "zoom 0": (["render", "--sample", "phantom", "--zoom", "0"], "OUT/o.png", ["zoom"]),
    "elevation": (
        ["render", "--sample", "phantom", "--elevation", "100"],
        "OUT/o.png",
        ["elevation"],
    ),
    "halo size 0": (
        ["render", "--sample", "phantom", "--halo-size", "0"],
        "OUT/o.png",
        ["size_px", "0"],
    ),
    "opacity threshold 0": (
        ["render", "--sample", "phantom", "--opacity-threshold", "0"],
        "OUT/o.png",
        ["opacity_threshold"],
    ),
    "bad structure color": (
        ["render", "--sample", "phantom", "--structure-color", "99"],  # not in the labels
        "OUT/o.png",
        ["--structure-color"],
    ),
    "bad pan": (["render", "--sample", "phantom", "--pan", "1"], "OUT/o.png", ["pan"]),
    "figure unknown preset": (
        ["figure", "--sample", "phantom", "--preset", "nope"],
        "OUT/f.png",
        ["nope"],
    ),
    "figure output not png": (["figure", "--sample", "phantom"], "OUT/f.jpg", ["f.jpg"]),
    "scene camera not an object": (
        ["render", "--scene", "IN/cam_text.json"],
        "OUT/o.png",
        ["cam_text.json", "camera"],
    ),
    "scene pan not numbers": (
        ["render", "--scene", "IN/pan_text.json"],
        "OUT/o.png",
        ["pan_text.json", "pan"],
    ),
    "scene nested 100,000 deep": (
        ["render", "--scene", "IN/deep.json"],
        "OUT/o.png",
        ["deep.json", "nested more than 32 levels"],
    ),
    "scene nested 40 deep": (
        ["render", "--scene", "IN/deep_halo.json"],
        "OUT/o.png",
        ["deep_halo.json", "nested more than 32 levels"],
    ),
    "tf nested 100,000 deep": (
        ["render", "--sample", "phantom", "--tf", "IN/deep.json"],
        "OUT/o.png",
        ["deep.json", "nested more than 32 levels"],
    ),
}


def _fill(arg: str, inp: Path, out: Path) -> str:
    return arg.replace("IN/", f"{inp}/").replace("OUT/", f"{out}/")


def _tree(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): p.read_bytes() if p.is_file() else b"<dir>"
        for p in sorted(folder.rglob("*"))
    }


@pytest.mark.parametrize(("args", "output", "words"), ERRORS.values(), ids=ERRORS.keys())
def test_error_is_one_line_and_writes_nothing(args, output, words, folders, capsys):
    inp, out = folders
    argv = [_fill(a, inp, out) for a in args]
    if output is not None:
        argv += ["-o", _fill(output, inp, out)]
    before_in, before_out = _tree(inp), _tree(out)
    rc = cli(*argv)
    captured = capsys.readouterr()
    assert rc != 0
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    assert "error" in lines[0]
    for word in words:
        assert word.lower() in lines[0].lower(), (word, lines[0])
    assert _tree(out) == before_out, "an output or temporary file was left"
    assert _tree(inp) == before_in


@pytest.mark.parametrize(
    "section", ['{"halo": {"bogus": 1}}', '{"vicinity": "x"}'], ids=["unknown key", "not a dict"]
)
def test_scene_errors_name_the_file_once(section, tmp_path, capsys):
    scene = tmp_path / "s.json"
    scene.write_text(section)
    assert cli("render", "--scene", scene, "-o", tmp_path / "o.png") != 0
    (line,) = capsys.readouterr().err.splitlines()
    assert line.count("s.json") == 1, line


@pytest.mark.parametrize(
    "failure",
    [["--preset", "nope"], ["--structures", "99"], ["--halo-color", "2,0,0"], ["--size", "0x10"]],
    ids=" ".join,
)
def test_failed_render_does_not_clobber_existing_outputs(failure, tmp_path, capsys):
    png, npz, scene = tmp_path / "o.png", tmp_path / "o.npz", tmp_path / "o.json"
    for path in (png, npz, scene):
        path.write_bytes(b"sentinel " + path.name.encode())
    rc = cli(
        "render",
        "--sample",
        "phantom",
        *failure,
        "-o",
        png,
        "--buffers",
        npz,
        "--save-scene",
        scene,
    )
    assert rc != 0
    assert len(capsys.readouterr().err.splitlines()) == 1
    for path in (png, npz, scene):
        assert path.read_bytes() == b"sentinel " + path.name.encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.json", "o.npz", "o.png"]


def test_successful_render_replaces_an_existing_output(tmp_path):
    png = tmp_path / "o.png"
    png.write_bytes(b"old")
    assert cli("render", "--sample", "phantom", "--size", "16x16", "-q", "-o", png) == 0
    assert read_png(png).shape == (16, 16, 3)
    assert [p.name for p in tmp_path.iterdir()] == ["o.png"]


# --- real data (skipped without ../shared/data) ------------------------------------------------


def test_ct_head_renders_bone(shared_data, render):
    scan = shared_data / "ct-head" / "CThead.nhdr"
    if not scan.exists():
        pytest.skip(f"{scan} not found")
    out = render("--preset", "ct-bone", "--shift", "1024", scan=(scan,), size="64x64")
    assert out["depth"].shape == (64, 64)
    fg = out["depth"] < 1.0
    assert fg.any(), "the skull should be opaque"
    assert not fg.all()
    assert np.all(out["ids"] == 0), "no labels given"


def test_cta_aorta_halos_only_around_the_aorta(shared_data, render):
    ct = shared_data / "cta-aorta" / "ct.nii.gz"
    labels = shared_data / "cta-aorta" / "labels" / "aorta.nii.gz"
    if not (ct.exists() and labels.exists()):
        pytest.skip(f"{ct} or {labels} not found")
    args = ("--labels", labels, "--preset", "ct-vessels", "--halo-size", "8")
    halo = render(*args, "--structures", "1", scan=(ct,), size="64x64")
    no_halo = render(*args, "--structures", "1", "--no-halo", scan=(ct,), size="64x64")
    assert 1 in halo["ids"]
    assert np.array_equal(halo["ids"], no_halo["ids"])
    diff = changed(halo["image"], no_halo["image"])
    assert diff.any(), "halos were drawn"
    assert np.all(halo["ids"][diff] != 1), "no halo on the aorta itself"
    aorta = (halo["depth"] < 1.0) & (halo["ids"] == 1)
    assert np.all(within(aorta, 8)[diff]), "halos lie within halo size of the aorta"
    # a binary mask's structure is named after its file
    by_name = render(*args, "--structures", "aorta", scan=(ct,), size="64x64")
    assert np.array_equal(by_name["image"], halo["image"])


def test_no_jitter_renders_the_unjittered_rays(render, baseline, tmp_path):
    still = render("--no-jitter", "--save-scene", tmp_path / "s.json")
    assert not np.array_equal(still["color"], baseline["color"])  # the jitter is real
    scene = json.loads((tmp_path / "s.json").read_text())
    assert scene["raycast_params"]["jitter"] is False
    again = render("--scene", tmp_path / "s.json")
    assert np.array_equal(again["color"], still["color"])


def test_no_lighting_turns_phong_off_and_the_old_spelling_is_refused(render, capsys):
    lit_off = render("--no-lighting")
    assert not np.array_equal(lit_off["color"], render()["color"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["render", "--no-shading"])
    assert "--no-shading" in capsys.readouterr().err
