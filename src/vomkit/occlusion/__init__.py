"""Occlusion operators: the vicinity term of vicinity shading, by name.

Each operator is one entry of :data:`~vomkit.occlusion.operators.OPERATORS` (its term, its
numpy reference, what it reads, a note). ``vom`` is the paper's ``max(avg - d, 0)`` (eq. 6 of
``docs/method.md``); ``vom-clamped`` and ``vom-plane`` are built on summed-area tables
(``sat_operators``), ``ssao``, ``hbao`` and ``hbao-smooth`` sample the depth buffer
(``screen_space``, ``hbao_smooth``), ``vom-volume`` reads the volume's extinction
(``volume_field``). Every term is a pure function of arrays; the fidelity study that scores
them against ground truth lives in :mod:`vomkit.study`.
"""

from .inputs import OperatorInput, operator_input, operator_sizes
from .operators import (
    OPERATORS,
    Operator,
    check_operator,
    get_operator,
    lookups_per_pixel,
    occlusion_term,
    occlusion_term_reference,
    operator_names,
    reads,
    register_operator,
    term_darkening,
)

__all__ = [
    "OperatorInput",
    "operator_input",
    "OPERATORS",
    "Operator",
    "check_operator",
    "term_darkening",
    "get_operator",
    "lookups_per_pixel",
    "operator_names",
    "reads",
    "register_operator",
    "occlusion_term",
    "occlusion_term_reference",
    "operator_sizes",
]
