"""Robust analysis: the complex structured singular value and its certificates.

``crident.robust`` sits above :mod:`crident.solvers` (the LMI form of the upper bound solves through the
registry) and below the reproductions and the command line.
"""

from crident.robust.ssv import MuResult, mu, mu_lower, mu_upper
from crident.robust.structure import BlockStructure, UncertaintyBlock, as_structure

__all__ = ["BlockStructure", "MuResult", "UncertaintyBlock", "as_structure", "mu", "mu_lower", "mu_upper"]
