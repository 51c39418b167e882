"""Frames and figures inline in Jupyter: the PNG, its display width and the alt text."""

from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

import vomkit
from vomkit.errors import ParameterError
from vomkit.figure import Figure, make_figure, strip
from vomkit.inline import DISPLAY_WIDTH


@pytest.fixture(scope="module")
def frame():
    return vomkit.render(vomkit.sample(64), size=(64, 48), transfer_function="ct-bone")


def _png(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_frame_shows_as_its_image_with_the_parameters_as_alt_text(frame):
    data, meta = frame._repr_mimebundle_()
    picture = _png(data["image/png"])
    want = (np.clip(frame.image, 0, 1) * 255 + 0.5).astype(np.uint8)
    np.testing.assert_array_equal(picture, want)
    assert meta["image/png"]["width"] == 64  # small pictures keep their own width
    assert frame._repr_png_() == data["image/png"]
    alt = frame.describe()
    for part in ("64x48", "ct-bone", "azimuth", "vicinity shading vom size 10 px", "halos blend"):
        assert part in alt, (part, alt)
    assert f'alt="{alt}"' in data["text/html"] and data["text/plain"] == alt


def test_the_alt_text_follows_the_effects(frame):
    halo = replace(frame.halo, structures=(5,), structure_colors={5: (1.0, 0.0, 0.0)})
    changed = replace(frame, vicinity=replace(frame.vicinity, enabled=False), halo=halo)
    alt = changed.describe()
    assert "no vicinity shading" in alt and "structures 5" in alt and "5: #ff0000" in alt
    assert "no vicinity shading" not in frame.describe()


def test_wide_pictures_are_shown_scaled_down_and_alt_text_is_escaped():
    fig = Figure(image=np.zeros((10, 1000, 3), np.uint8), alt='a "quoted" <b>name</b>')
    data, meta = fig._repr_mimebundle_()
    assert meta["image/png"]["width"] == DISPLAY_WIDTH < 1000
    assert _png(data["image/png"]).shape == (10, 1000, 3)  # every pixel kept
    assert "<b>" not in data["text/html"] and "&quot;quoted&quot;" in data["text/html"]


def test_figure_one_is_three_panels_with_its_alt_text(frame, tmp_path):
    fig = make_figure(frame, caption="phantom")
    data, _ = fig._repr_mimebundle_()
    picture = _png(data["image/png"])
    assert picture.shape[1] == 3 * 64 + 4 * 8 and picture.shape[0] > 48
    assert fig.alt.startswith("Figure 1") and fig.alt.endswith("; phantom")
    fig.save(tmp_path / "fig.png")
    np.testing.assert_array_equal(_png((tmp_path / "fig.png").read_bytes()), picture)


def test_strip_needs_one_title_per_image_of_one_size():
    a = np.zeros((8, 8, 3), np.float32)
    assert strip([a, a], ["0", "90"]).image.shape[1] == 2 * 8 + 3 * 8
    with pytest.raises(ParameterError, match="title"):
        strip([a, a], ["0"])
    with pytest.raises(ParameterError, match="differ in size"):
        strip([a, np.zeros((9, 8, 3))], ["0", "1"])


def test_ipython_picks_the_png(frame):
    formatters = pytest.importorskip("IPython.core.formatters")
    data, meta = formatters.DisplayFormatter().format(frame)
    assert data["image/png"] == frame._repr_png_() and "text/html" in data
