"""Robust analysis: the complex structured singular value and its certificates.

``crident.robust`` sits above :mod:`crident.solvers` (the LMI form of the upper bound solves through the
registry) and below the reproductions and the command line.
"""

from crident.robust.bounds import EtfeBound, etfe_bound, fisher_quantile, siso_circle
from crident.robust.lmi import LMIResult, MuLMI, mu_lmi, real_embedding
from crident.robust.loopshaping import (
    LoopshapingBounds,
    LoopshapingLFT,
    loopshaping_bounds,
    loopshaping_lft,
    siso_bounds,
)
from crident.robust.ssv import MuResult, mu, mu_lower, mu_upper, osborne
from crident.robust.structure import BlockStructure, UncertaintyBlock, as_structure

__all__ = ["BlockStructure", "EtfeBound", "LMIResult", "MuLMI", "MuResult", "UncertaintyBlock", "as_structure",
           "etfe_bound", "fisher_quantile", "mu", "mu_lmi", "mu_lower", "mu_upper", "osborne", "real_embedding",
           "siso_circle"]
__all__ += ["LoopshapingBounds", "LoopshapingLFT", "loopshaping_bounds", "loopshaping_lft", "siso_bounds"]
