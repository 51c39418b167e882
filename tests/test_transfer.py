"""Transfer functions: presets, JSON files and their errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import vomkit
from vomkit import (
    TransferFunction,
    VomkitError,
)
from vomkit.transfer import preset
from vomkit.transfer_files import load_transfer_function, save_transfer_function


def test_transfer_function_json_round_trip(tmp_path):
    tf = TransferFunction(
        name="mine",
        description="a test ramp",
        shift=12.5,
        color_points=[(-100, 0.1, 0.2, 0.3), (0, 0.5, 0.5, 0.5), (400.25, 1.0, 0.9, 0.8)],
        opacity_points=[(-100, 0.0), (50, 0.3), (400.25, 0.9)],
    )
    path = tmp_path / "tf.json"
    save_transfer_function(tf, path)
    assert json.loads(path.read_text())["name"] == "mine"
    back = load_transfer_function(path)
    assert back == tf
    values = np.linspace(-200, 500, 101)
    assert np.array_equal(back.evaluate(values), tf.evaluate(values))
    for name in vomkit.preset_names():
        save_transfer_function(preset(name), tmp_path / f"{name}.json")
        assert load_transfer_function(tmp_path / f"{name}.json") == preset(name)
    assert not list(tmp_path.glob(".*")), "no temporary file is left behind"


def test_loading_a_bad_transfer_function_names_the_file(tmp_path):
    missing = tmp_path / "missing.json"
    with pytest.raises(VomkitError, match="missing.json"):
        load_transfer_function(missing)
    bad = tmp_path / "bad.json"
    bad.write_text('{"color_points": [[0, 2, 0, 0]], "opacity_points": [[0, 1]]}')
    with pytest.raises(VomkitError, match="bad.json"):
        load_transfer_function(bad)
