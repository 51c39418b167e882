"""The built-in scans: the real default (cta-aorta), the phantom, and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

import vomkit
import vomkit.data as data
from vomkit.cli import main
from vomkit.errors import ParameterError
from vomkit.scene import load_scene

pytestmark = pytest.mark.usefixtures("one_phantom")  # one phantom Volume: conftest.py


def cli(*args) -> int:
    try:
        return main([str(a) for a in args])
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1


def test_names_and_errors():
    assert data.names() == ("cta-aorta", "phantom") and data.DEFAULT == "cta-aorta"
    assert data.sample_name("vomkit:phantom") == "phantom"
    assert data.sample_name("scan.nii.gz") is None and data.sample_name(None) is None
    with pytest.raises(ParameterError, match="unknown sample 'liver'; the built-in scans are"):
        data.get("liver")
    with pytest.raises(ParameterError, match="unknown sample"):
        data.sample_name("vomkit:liver")


def test_cta_aorta_is_a_real_ct_with_its_structures():
    vol = data.load("cta-aorta")
    assert vol.shape == (164, 126, 120) and vol.data.dtype == np.int16
    assert np.allclose(vol.spacing, 1.5)
    assert vol.source == "vomkit:cta-aorta"
    lo, hi = vol.value_range
    assert lo < -1000 and hi > 2000  # Hounsfield units: air to contrast and bone
    names = {s.id: s.name for s in vol.structures}
    assert names[1] == "aorta" and len(names) == 7
    aorta = vol.labels == 1
    assert 70_000 < aorta.sum() < 75_000  # the whole vessel, lumens included
    assert vol.data[aorta].mean() > 150  # contrast-filled


def test_default_render_is_the_aorta_with_a_red_halo(tmp_path):
    out, scene = tmp_path / "d.png", tmp_path / "d.json"
    assert cli("render", "--size", "96x96", "-q", "-o", out, "--save-scene", scene) == 0
    saved = load_scene(scene)
    assert saved.volume == "vomkit:cta-aorta" and saved.transfer_function == "ct-vessels"
    assert saved.halo.structures == (1,) and saved.halo.color == (0.85, 0.1, 0.1)
    img = np.asarray(Image.open(out)).astype(int)
    reddish = (img[..., 0] > 150) & (img[..., 1] < 110) & (img[..., 2] < 110)
    assert reddish.sum() > 30  # the halo around the aorta
    # The saved scene names the built-in scan: rendering it again gives the same picture.
    again = tmp_path / "again.png"
    assert cli("render", "--scene", scene, "-q", "-o", again) == 0
    assert np.array_equal(np.asarray(Image.open(again)), np.asarray(Image.open(out)))


def test_sample_phantom_and_options_override_the_sample_scene(tmp_path):
    out, scene = tmp_path / "p.png", tmp_path / "p.json"
    assert cli("render", "--sample", "phantom", "--size", "32x32", "-q", "-o", out,
               "--save-scene", scene) == 0  # fmt: skip
    assert load_scene(scene).volume == "vomkit:phantom"
    assert cli("render", "--preset", "ct-bone", "--no-halo", "--size", "32x32", "-q", "-o", out,
               "--save-scene", scene) == 0  # fmt: skip
    s = load_scene(scene)
    assert s.transfer_function == "ct-bone" and not s.halo.enabled and s.camera.azimuth == 60


def test_info_names_the_source_and_license(capsys):
    assert cli("info") == 0
    text = capsys.readouterr().out
    assert "TotalSegmentator" in text and "Apache-2.0" in text and "aorta" in text
    assert cli("info", "--sample", "phantom", "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["sample"] == "phantom" and doc["format"] == "built-in scan"


def test_bad_sample_is_one_line(capsys):
    assert cli("render", "--sample", "liver", "-o", "x.png") == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'liver'" in err and len(err.strip().splitlines()) == 1


def test_python_api_keeps_the_phantom_as_sample():
    assert vomkit.sample(32).source != "vomkit:cta-aorta"
    # what its docstring says: the built-in scan "phantom", labels 1..5
    assert np.array_equal(vomkit.sample().data, data.load("phantom").data)
    assert vomkit.sample(32).label_ids() == [1, 2, 3, 4, 5]
