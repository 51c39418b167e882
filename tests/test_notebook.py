"""The example notebook (docs/notebooks/quickstart.ipynb) runs in a real Jupyter kernel, and
its outputs hold the pictures as PNG."""

from __future__ import annotations

import base64
import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

NOTEBOOK = Path(__file__).resolve().parents[1] / "docs" / "notebooks" / "quickstart.ipynb"

nbformat = pytest.importorskip("nbformat", reason="pip install -e '.[test]' (nbformat)")
nbclient = pytest.importorskip("nbclient", reason="pip install -e '.[test]' (nbclient)")
pytest.importorskip("ipykernel", reason="pip install -e '.[test]' (ipykernel)")

pytestmark = pytest.mark.docs


def _pngs(cell) -> list[np.ndarray]:
    found = []
    for out in cell.get("outputs", []):
        data = out.get("data", {})
        if "image/png" in data:
            raw = base64.b64decode(data["image/png"])
            found.append(np.asarray(Image.open(io.BytesIO(raw)).convert("RGB")))
    return found


def test_the_quickstart_notebook_runs_and_shows_its_pictures(tmp_path):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()
    code = [c for c in nb.cells if c.cell_type == "code"]
    errors = [o for c in code for o in c.outputs if o.output_type == "error"]
    assert not errors, errors
    frame_pngs, figure_pngs = _pngs(code[0]), _pngs(code[1])
    assert [p.shape for p in frame_pngs] == [(256, 256, 3)]
    assert len(figure_pngs) == 1 and figure_pngs[0].shape[1] == 3 * 256 + 4 * 8
    # a rendered picture, not a blank one: the aorta's red halo is in it
    frame = frame_pngs[0].astype(int)
    assert frame.std() > 10 and ((frame[..., 0] - frame[..., 1]) > 80).any()
    html = code[0].outputs[0]["data"]["text/html"]
    assert 'alt="vomkit frame 256x256' in html and "ct-vessels" in html
    assert "(256, 256, 3)" in "".join(o.get("text", "") for o in code[2].outputs)
