"""The parameters of each stage: validation, normalisation, immutability."""

from __future__ import annotations

from dataclasses import replace

import pytest

from vomkit import (
    Camera,
    HaloParams,
    LightingParams,
    ParameterError,
    RaycastParams,
    TransferFunction,
    VicinityParams,
)
from vomkit.scene import Scene

# --- parameter validation ----------------------------------------------------------------------

BAD_PARAMETERS = {
    "halo mode": lambda: HaloParams(mode="x"),
    "halo size 0": lambda: HaloParams(size_px=0),
    "halo size fractional": lambda: HaloParams(size_px=2.5),
    "halo size too big": lambda: HaloParams(size_px=1000),
    "halo weight negative": lambda: HaloParams(weight=-1),
    "halo color out of range": lambda: HaloParams(color=(1.5, 0, 0)),
    "halo color two numbers": lambda: HaloParams(color=(1, 0)),
    "halo color text": lambda: HaloParams(color="red"),
    "halo structure 0": lambda: HaloParams(structures=(0,)),
    "halo structures empty": lambda: HaloParams(structures=()),
    "halo structure color bad": lambda: HaloParams(structure_colors={5: (2, 0, 0)}),
    "halo structure color id": lambda: HaloParams(structure_colors={"x": (1, 0, 0)}),
    "vicinity size 0": lambda: VicinityParams(size_px=0),
    "vicinity size bool": lambda: VicinityParams(size_px=True),
    "vicinity factor negative": lambda: VicinityParams(factor=-1),
    "vicinity factor nan": lambda: VicinityParams(factor=float("nan")),
    "vicinity power 0": lambda: VicinityParams(power=0),
    "vicinity color out of range": lambda: VicinityParams(color=(0, -0.1, 0)),
    "vicinity color nan": lambda: VicinityParams(color=(0, float("nan"), 0)),
    "vicinity structures text": lambda: VicinityParams(structures=("a",)),
    "vicinity size_mm 0": lambda: VicinityParams(size_mm=0),
    "vicinity size_mm beyond 1000": lambda: VicinityParams(size_mm=1000.5),
    "camera zoom 0": lambda: Camera(zoom=0),
    "camera zoom negative": lambda: Camera(zoom=-1),
    "camera elevation": lambda: Camera(elevation=95),
    "camera projection": lambda: Camera(projection="fisheye"),
    "camera view angle": lambda: Camera(view_angle=0),
    "camera azimuth inf": lambda: Camera(azimuth=float("inf")),
    "camera pan three numbers": lambda: Camera(pan=(1, 2, 3)),
    "raycast sample distance 0": lambda: RaycastParams(sample_distance=0),
    "raycast opacity threshold": lambda: RaycastParams(opacity_threshold=1.5),
    "raycast id search": lambda: RaycastParams(id_search=-1),
    "shading shininess": lambda: LightingParams(shininess=0),
    "shading ambient": lambda: LightingParams(ambient=3),
    "scene size": lambda: Scene(size=(0, 10)),
    "scene background": lambda: Scene(background=(0, 0, 2)),
    "scene shift": lambda: Scene(shift="x"),
    "tf decreasing": lambda: TransferFunction(
        color_points=[(1, 0, 0, 0), (0, 1, 1, 1)], opacity_points=[(0, 0)]
    ),
    "tf opacity out of range": lambda: TransferFunction(
        color_points=[(0, 0, 0, 0)], opacity_points=[(0, 1.5)]
    ),
}


@pytest.mark.parametrize("make", BAD_PARAMETERS.values(), ids=BAD_PARAMETERS.keys())
def test_bad_parameters_raise_parameter_error(make):
    with pytest.raises(ParameterError):
        make()


def test_non_numeric_camera_pan_raises_parameter_error():
    with pytest.raises(ParameterError):
        Camera(pan=("a", "b"))


def test_parameters_are_frozen_and_replaceable():
    halo = HaloParams()
    with pytest.raises(AttributeError):
        halo.size_px = 3  # type: ignore[misc]
    assert replace(halo, size_px=3).size_px == 3
    with pytest.raises(ParameterError):
        replace(halo, mode="x")
    with pytest.raises(TypeError):
        HaloParams(12)  # type: ignore[misc]  # keyword-only


def test_good_parameters_are_normalised():
    v = VicinityParams(size_px=5.0, color=[1, 0, 0], structures=[3, 2, 3])
    assert v.size_px == 5 and isinstance(v.size_px, int)
    assert v.color == (1.0, 0.0, 0.0) and v.structures == (2, 3)
    h = HaloParams(structure_colors={"5": [0, 1, 0]})
    assert h.structure_colors == {5: (0.0, 1.0, 0.0)}
    assert RaycastParams(opacity_threshold=0.995, termination=0.99).termination == 0.995


def test_termination_is_never_below_the_opacity_threshold():
    # The one place this invariant lives: the command line and the viewer only replace
    # opacity_threshold and rely on it.
    base = RaycastParams()
    assert base.termination == 0.99
    raised = replace(base, opacity_threshold=1.0)
    assert raised.opacity_threshold == raised.termination == 1.0
    assert replace(base, opacity_threshold=0.5).termination == 0.99  # above it: kept
    assert replace(raised, opacity_threshold=0.5).termination == 1.0  # never lowered
