"""Depth-cue fidelity: ground-truth occlusion and operators that approximate it (issue 7).

- ``groundtruth``: the reference obscurance renderer (numba, slow and exact).
- ``operators``: ``vom`` (SPEC), ``vom-clamped``, ``vom-plane`` (summed-area tables) and
  ``ssao``, ``hbao`` (screen space, normals from the depth buffer), all on the ray caster's
  buffers, each sized in pixels or millimetres (``geometry``); ``vom-volume``
  (``volume_field``) in object space, from the normal buffer and the volume's extinction.
- ``shading``: vicinity shading with any operator, composed with halos.
- ``compare``: the study behind ``vomkit compare``: metrics, figure and table.
"""

from .geometry import ViewGeometry, default_geometry, view_geometry
from .groundtruth import GroundTruth, ground_truth_occlusion
from .operators import OPERATORS, darkening, lookups_per_pixel, occlusion_term
from .shading import operator_darkening, shade_with_operator

__all__ = [
    "OPERATORS",
    "GroundTruth",
    "ViewGeometry",
    "darkening",
    "default_geometry",
    "ground_truth_occlusion",
    "lookups_per_pixel",
    "occlusion_term",
    "operator_darkening",
    "shade_with_operator",
    "view_geometry",
]
