"""The fidelity study: how well each occlusion operator stands in for ground truth.

Code that measures the product, kept apart from it: ``groundtruth`` renders the reference
obscurance (hemisphere rays through the transfer function's opacity, slow and exact) and
``compare`` scores every operator of :mod:`vomkit.occlusion` against it (Pearson r,
Spearman rho, the RMSE of an affine fit, the time per frame), with the figure and table of
``vomkit compare``. Nothing in the pipeline imports this package.
"""

from .compare import Comparison, Score, compare_operators, pearson, spearman
from .groundtruth import GroundTruth, cached_ground_truth, ground_truth_occlusion

__all__ = [
    "Comparison",
    "GroundTruth",
    "Score",
    "cached_ground_truth",
    "compare_operators",
    "ground_truth_occlusion",
    "pearson",
    "spearman",
]
