"""Robust analysis: the complex structured singular value and its certificates, uncertainty bounds from
identification data (:mod:`crident.robust.uncertainty`) and the robustness conditions
(:mod:`crident.robust.conditions`), thesis Chapter 4.

``crident.robust`` sits above :mod:`crident.solvers` (the LMI form of the upper bound solves through the
registry) and below the reproductions and the command line.
"""

from crident.robust.conditions import (
    ConditionResult,
    Interconnection,
    Loop,
    StructuredResult,
    Weight,
    braatz_bounds,
    input_weight,
    loop_lines,
    multiplicative_from_additive,
    nominal_performance,
    performance_weight,
    robust_performance,
    robust_stability,
    rp_interconnection,
    siso_rp_measure,
    structured_rp,
    structured_rs,
    weight_4_116,
)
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
from crident.robust.uncertainty import (
    UncertaintyBound,
    arx_bounds,
    check_level,
    circle_radius,
    etfe_bounds,
    fisher_quantile,
    interpolate_bounds,
    normal_quantile,
    spa_bounds,
)

__all__ = ["BlockStructure", "LMIResult", "MuLMI", "MuResult", "UncertaintyBlock", "as_structure", "mu", "mu_lmi",
           "mu_lower", "mu_upper", "osborne", "real_embedding",
           "UncertaintyBound", "arx_bounds", "check_level", "circle_radius", "etfe_bounds", "fisher_quantile",
           "interpolate_bounds", "normal_quantile", "spa_bounds",
           "ConditionResult", "Interconnection", "Loop", "StructuredResult", "Weight", "braatz_bounds", "input_weight",
           "loop_lines", "multiplicative_from_additive", "nominal_performance", "performance_weight",
           "robust_performance", "robust_stability", "rp_interconnection", "siso_rp_measure", "structured_rp",
           "structured_rs", "weight_4_116"]
__all__ += ["LoopshapingBounds", "LoopshapingLFT", "loopshaping_bounds", "loopshaping_lft", "siso_bounds"]
